"""The artist's side in a real Blender window, under Xvfb: the Radiosity panels drawn in
Render Properties, the modal bake started as the panel's button starts it, its progress
shown while the interface keeps drawing, Esc cancelling a second bake with nothing
written; and the cluster preview's viewport overlay, cleared without a trace.
``window_session.py`` drives Blender from a timer and writes what it observed; its
screenshots (X screenshots of the display) are kept in the test's temporary folder.

Needs the ``blender`` fixture's executable, a display (``$DISPLAY`` or ``xvfb-run``) and
ImageMagick's ``import`` where Blender runs (``make blender`` provides all three);
skipped, with the reason, without them. The bpy module has no window: in background
mode there are no timers, no modal operators and no draw calls.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
HAS_IMPORT = "import shutil; print('IMPORT', shutil.which('import'))"
PANELS = ("RADIOSITY_PT_bake", "RADIOSITY_PT_lights", "RADIOSITY_PT_objects",
          "RADIOSITY_PT_quality", "RADIOSITY_PT_localisation", "RADIOSITY_PT_output",
          "RADIOSITY_PT_last_bake")


@pytest.fixture(scope="module")
def window(blender):
    """Runs window_session.py in a real window: ``run(name, scene expression, tmp)`` ->
    what it observed (its JSON, with Blender's stderr)."""
    if os.environ.get("DISPLAY"):
        wrap = ()
    elif shutil.which("xvfb-run"):
        # tall enough to show every Radiosity panel below the engine's in the maximised
        # Properties editor
        wrap = ("xvfb-run", "-a", "-s", "-screen 0 1280x1900x24")
    else:
        pytest.skip("no display: neither $DISPLAY nor xvfb-run")
    probe = blender.run("--python-expr", HAS_IMPORT)
    if "IMPORT None" in probe.stdout or "IMPORT" not in probe.stdout:
        pytest.skip("no ImageMagick `import` where Blender runs (screenshots)")

    def run(name: str, scene_expr: str, tmp: Path) -> dict:
        scene, result, shots = tmp / "scene.blend", tmp / "result.json", tmp / "shots"
        shots.mkdir()
        blender.build(scene_expr, scene, quality="DRAFT")
        proc = blender.run("--enable-event-simulate", str(scene), "--python",
                           str(HERE / "window_session.py"), "--", str(result), str(shots),
                           name, background=False, wrap=wrap)
        assert result.is_file(), proc.stdout + proc.stderr
        out = json.loads(result.read_text())
        out["stderr"] = proc.stderr
        print(f"window session {name!r} screenshots:", *sorted(out["shots"].values()))
        return out
    return run


@pytest.fixture(scope="module")
def session(window, tmp_path_factory):
    """The 'bake' session: the Cornell box baked at DRAFT, then a bake cancelled."""
    return window("bake", "cornell_box(16)", tmp_path_factory.mktemp("window-bake"))


@pytest.fixture(scope="module")
def preview(window, tmp_path_factory):
    """The 'preview' session: two chairs on a floor (two clusters), previewed, cleared."""
    return window("preview", "chairs_scene(2, seed=2)", tmp_path_factory.mktemp("window-preview"))


def test_the_session_ran_without_errors(session):
    assert session["errors"] == []
    # a panel whose draw fails prints its traceback (and Blender carries on)
    assert "Traceback" not in session["stderr"], session["stderr"]


def test_the_panels_are_drawn_in_render_properties(session):
    idle = session["draws_idle"]
    assert all(idle.get(p, 0) > 0 for p in PANELS), idle


def test_the_modal_bake_shows_progress_and_the_interface_keeps_drawing(session):
    assert session["invoke"] == ["RUNNING_MODAL"] and session["job_started"]
    bake = session["bake"]
    assert not bake["cancelled"] and bake["error"] is None
    running = [(f, phase) for _, f, phase, r in session["progress"] if r]
    # progress rises step by step through the solve's phases while the job runs (seen at
    # the session's ticks, 0.1 s apart, or slower on a busy machine: the two longest
    # phases at least), and the panels redraw meanwhile; the job ends at 100 %
    fractions = [f for f, _ in running]
    assert fractions == sorted(fractions) and len(set(fractions)) >= 5, running
    assert {"link", "evaluate"} <= {phase for _, phase in running}, running
    assert session["progress"][-1][1:] == [1.0, "done", False]
    assert bake["draws_while_running"] >= 5
    # the bake wrote finite, lit colours on every mesh (the attribute is read back)
    assert bake["written"] and bake["finite"] and bake["min"] >= 0.0 and bake["max"] > 0.0
    assert bake["values"] > 0


def test_the_screenshots_show_the_progress(session):
    # mid-bake the Properties area (its progress bar, the Esc hint) and the status bar
    # (the phase and percentage) differ from the idle screenshot
    diff = session["diff"]["running"]
    assert diff["area"] > 0.001 and diff["statusbar"] > 0.001, diff
    # drawn screens (Blender's dark theme), not black ones
    assert all(b > 0.05 for b in session["brightness"].values()), session["brightness"]


def test_escape_cancels_a_bake_and_nothing_is_written(session):
    assert 0.0 < session["esc_at"] < 1.0        # Esc came while the job was under way
    cancel = session["cancel"]
    assert cancel["cancelled"] and cancel["error"] == "bake cancelled"
    assert cancel["unchanged"]                  # the first bake's colours, bit for bit
    assert cancel["seconds_after_esc"] < 30.0


def test_the_cluster_preview_draws_in_the_viewport_and_clears_without_a_trace(preview):
    assert preview["errors"] == []
    # a draw handler that fails prints its traceback at every redraw
    assert "Traceback" not in preview["stderr"], preview["stderr"]
    assert preview["preview"] == ["FINISHED"] and preview["clusters"] >= 2
    assert preview["clear"] == ["FINISHED"]
    diff = preview["diff"]
    # the overlay's boxes and labels, and the members in their clusters' colours, show in
    # the viewport (measured: a mean difference of 0.013); Clear Preview gives the
    # viewport back as it was, pixel for pixel
    assert diff["preview"]["area"] > 0.002, diff
    assert diff["cleared"]["area"] == 0.0, diff
    assert all(b > 0.05 for b in preview["brightness"].values()), preview["brightness"]
