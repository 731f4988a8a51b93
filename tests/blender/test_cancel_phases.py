"""Cancellation at every phase boundary (issue 8): the job's steps and the solver's phases
as they are reported; every cancelled bake leaves the file's data and bytes as they were."""
from __future__ import annotations

import importlib

import bpy
import pytest

from scenes.blender_build import floor_cube_lamp


def _scene():
    floor_cube_lamp(4)
    bpy.context.scene.radiosity.quality = 'DRAFT'


def _phases(bake, scene):
    seen = []
    bake.BakeJob(scene, bpy.context.evaluated_depsgraph_get(), threaded=False,
                 write_report=False, progress=lambda p, f, m: seen.append(p)).run()
    return list(dict.fromkeys(seen))


@pytest.mark.usefixtures("solver")
@pytest.mark.parametrize("method", ["HIERARCHICAL", "LOCALISED"])
def test_cancel_at_every_phase_leaves_nothing(addon, clean_scene, file_guard, tmp_path,
                                              method):
    bake = importlib.import_module(f"{addon.__name__}.blender.bake")
    _scene()
    clean_scene.radiosity.method = method
    clean_scene.radiosity.report_path = str(tmp_path / "r.json")
    guard = file_guard()
    phases = _phases(bake, bpy.context.scene)
    assert {"extract", "solve", "write"} <= set(phases)
    assert method == "LOCALISED" or "link" in phases
    bpy.ops.wm.open_mainfile(filepath=guard.path)      # the trial bake wrote: reload
    assert not (tmp_path / "r.json").exists()
    for phase in phases:
        state = {"on": False}

        def progress(p, f, m, phase=phase):
            state["on"] = state["on"] or p == phase

        job = bake.BakeJob(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                           threaded=False, progress=progress, cancel=lambda: state["on"])
        job.run()
        if phase in ("done",):
            continue
        assert job.cancelled and job.error == "bake cancelled", phase
        assert job.result is None
        guard.assert_unchanged()
        assert not (tmp_path / "r.json").exists()


@pytest.mark.usefixtures("solver")
def test_a_scene_solved_in_one_piece_reports_its_phases_and_hears_a_cancel(addon, clean_scene):
    """A localised bake of a closed room (solved in one piece: localise.one_piece) shows
    the solve's own phases as it goes, as a HIERARCHICAL bake does, and stops at the next
    batch of the phase a cancel comes in. (It showed 'solve' at its start for the whole
    bake and heard a cancel only once the solve was done: seen in a real window.)"""
    from scenes.blender_build import build
    from scenes.cornell import cornell_box

    bake = importlib.import_module(f"{addon.__name__}.blender.bake")
    build(cornell_box(8))
    clean_scene.radiosity.quality = 'DRAFT'
    seen = []
    job = bake.BakeJob(clean_scene, bpy.context.evaluated_depsgraph_get(), threaded=False,
                       write_report=False, progress=lambda p, f, m: seen.append((p, f)))
    job.run()
    assert job.error is None and "one_piece" in job.result["solver"]["hierarchy"]
    phases = list(dict.fromkeys(p for p, _ in seen))
    assert [p for p in phases if p in ("link", "solve", "evaluate")] == \
        ["link", "solve", "evaluate"]
    for phase in ("link", "solve", "evaluate"):     # each moves while it runs
        assert len({f for p, f in seen if p == phase}) >= 2, (phase, seen)

    after = []

    def progress(p, f, m):
        if state["cancel"]:
            after.append(p)
        state["cancel"] = state["cancel"] or (p == "link" and f > 0)

    state = {"cancel": False}
    bpy.ops.wm.read_homefile(use_empty=True)
    build(cornell_box(8))
    bpy.context.scene.radiosity.quality = 'DRAFT'
    job = bake.BakeJob(bpy.context.scene, bpy.context.evaluated_depsgraph_get(),
                       threaded=False, write_report=False, progress=progress,
                       cancel=lambda: state["cancel"])
    job.run()
    assert job.cancelled and job.error == "bake cancelled"
    assert not {"solve", "evaluate", "write"} & set(after), after
