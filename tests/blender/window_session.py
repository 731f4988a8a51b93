"""Run inside a real Blender with a window (``blender --enable-event-simulate scene.blend
--python window_session.py -- RESULT.json SHOTS_DIR SESSION``), by test_blender_window.py:
what an artist does in the interface, driven by a timer, observed, written to RESULT.json.

SESSION 'bake':

1. Render Properties, maximised (on a display tall enough for the engine's panels and
   all of the Radiosity ones), show the Radiosity panels (every panel's ``draw`` is
   counted); a screenshot (``idle.png``).
2. Bake as the panel's button does (``radiosity.bake`` invoked: the modal bake). While it
   runs, each tick records the job's progress and whether the panels redrew; a screenshot
   mid-way (``running.png``). The colour attribute it wrote is read back.
3. Bake again and press Esc (a simulated key event, as a user's) once the job is under
   way: the job must end cancelled and the first bake's colours stay as they were.

SESSION 'preview': the 3D viewport, maximised and framing the scene (``before.png``);
Preview Clusters (its viewport overlay drawn by its ``gpu`` draw handlers, the members
in their clusters' colours: ``preview.png``); Clear Preview (``cleared.png``).

Screenshots are X screenshots of the whole display (ImageMagick's ``import -window root``):
Blender's own ``screen.screenshot`` reads the GPU front buffer, which software OpenGL
under Xvfb returns black. They are compared in Blender's image API, inside an area (the
Properties editor, the status bar, the 3D viewport).
"""
import json
import os
import subprocess
import sys
import time
import traceback

import bpy
import numpy as np

RESULT, SHOTS, SESSION = sys.argv[sys.argv.index("--") + 1:][:3]
MODULE = "bl_ext.user_default.radiosity_baker"
TICK = 0.1
TIMEOUT = 600.0

ops_bake = sys.modules[MODULE + ".operators.bake"]
panels = sys.modules[MODULE + ".ui.panel"]
out = {"draws": {}, "progress": [], "errors": [], "shots": {}, "diff": {}, "brightness": {}}
state = {"step": 0, "t0": time.monotonic(), "job": None, "since": 0.0}
draws_in_job = []


def counted(cls):
    draw = cls.draw

    def wrapped(self, context):
        out["draws"][cls.__name__] = out["draws"].get(cls.__name__, 0) + 1
        if ops_bake.running_job() is not None:
            draws_in_job.append(cls.__name__)
        return draw(self, context)
    cls.draw = wrapped


for name in dir(panels):
    obj = getattr(panels, name)
    if (isinstance(obj, type) and issubclass(obj, bpy.types.Panel)
            and name.startswith("RADIOSITY_PT")):
        counted(obj)


AREA = 'PROPERTIES' if SESSION == "bake" else 'VIEW_3D'   # the editor the session uses


def window():
    win = bpy.context.window_manager.windows[0]
    return win, next(a for a in win.screen.areas if a.type == AREA)


def override():
    win, area = window()
    region = next(r for r in area.regions if r.type == 'WINDOW')
    return bpy.context.temp_override(window=win, screen=win.screen, area=area, region=region)


def redraw():
    win, _ = window()
    with bpy.context.temp_override(window=win, screen=win.screen):
        bpy.ops.wm.redraw_timer(type='DRAW_WIN_SWAP', iterations=1)


def shot(name):
    redraw()
    path = os.path.join(SHOTS, name + ".png")
    subprocess.run(["import", "-window", "root", path], check=True, timeout=60)
    out["shots"][name] = path
    out["brightness"][name] = float(pixels(path).mean())


def pixels(path):
    img = bpy.data.images.load(path)
    px = np.empty(img.size[0] * img.size[1] * img.channels, np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(img.size[1], img.size[0], img.channels)[..., :3]  # rows from the bottom
    bpy.data.images.remove(img)
    return px


def compare(a, b):
    """Mean absolute difference of two screenshots inside the session's maximised area
    and the status bar (window coordinates; the window fills the display)."""
    win, area = window()
    pa, pb = pixels(out["shots"][a]), pixels(out["shots"][b])
    # the status bar is a global area of the window (not in screen.areas): the rows
    # below the maximised area
    boxes = dict(area=(area.y, area.y + area.height, area.x, area.x + area.width),
                 statusbar=(0, area.y, 0, win.width))
    return {key: float(np.abs(pa[y0:y1, x0:x1] - pb[y0:y1, x0:x1]).mean())
            for key, (y0, y1, x0, x1) in boxes.items()}


def colours():
    vals = []
    for ob in bpy.context.scene.objects:
        if ob.type != 'MESH':
            continue
        attr = ob.data.color_attributes.get(bpy.context.scene.radiosity.attribute_name)
        if attr is None:
            return None
        c = np.empty(len(attr.data) * 4, np.float32)
        attr.data.foreach_get("color", c)
        vals.append(c)
    return np.concatenate(vals) if vals else None


def start_bake():
    with override():
        res = bpy.ops.radiosity.bake('INVOKE_DEFAULT')
    state["job"] = ops_bake.running_job()
    state["since"] = time.monotonic()
    return res


def finish(error=None):
    if error:
        out["errors"].append(error)
    out["seconds"] = time.monotonic() - state["t0"]
    with open(RESULT, "w") as f:
        json.dump(out, f, indent=1)
    bpy.ops.wm.quit_blender()


def tick():
    try:
        return step()
    except Exception:
        finish(traceback.format_exc())
        return None


def goto(step: int, wait: float) -> float:
    """Go on with ``step`` in ``wait`` seconds (the timer's return value)."""
    state["step"] = step
    return wait


def preview_step():
    s = state["step"]
    if s == 0:     # the 3D viewport, maximised, solid shading, framing the scene
        # without the viewport's temporal antialiasing, whose samples keep accumulating
        # on a still view: two screenshots of one view differed along every silhouette
        bpy.context.preferences.system.viewport_aa = 'OFF'
        with override():
            bpy.ops.screen.screen_full_area()
        _, view = window()
        view.spaces.active.shading.type = 'SOLID'
        with override():
            bpy.ops.view3d.view_all()
        return goto(1, 1.0)
    if s == 1:
        shot("before")
        with override():
            out["preview"] = sorted(bpy.ops.radiosity.preview_clusters())
        out["clusters"] = len(bpy.context.scene.radiosity.preview_clusters)
        return goto(2, 1.0)
    if s == 2:
        shot("preview")
        out["diff"]["preview"] = compare("preview", "before")
        with override():
            out["clear"] = sorted(bpy.ops.radiosity.clear_preview())
        return goto(3, 1.0)
    shot("cleared")
    out["diff"]["cleared"] = compare("cleared", "before")
    finish()
    return None


def step():
    s = state["step"]
    now = time.monotonic()
    if now - state["t0"] > TIMEOUT:
        finish(f"timed out at step {s}")
        return None
    if SESSION == "preview":
        return preview_step()
    win, props = window()
    if s == 0:     # Render Properties, maximised; the Workbench engine has few panels of its own
        bpy.context.scene.render.engine = 'BLENDER_WORKBENCH'
        props.spaces.active.context = 'RENDER'
        with override():
            bpy.ops.screen.screen_full_area()
        return goto(1, 1.0)
    if s == 1:
        shot("idle")
        out["draws_idle"] = dict(out["draws"])
        out["invoke"] = sorted(start_bake())
        out["job_started"] = state["job"] is not None
        return goto(2, TICK)
    if s == 2:     # the first bake, running
        job = state["job"]
        running = ops_bake.running_job() is job and job is not None
        out["progress"].append([now - state["since"], job.overall, job.phase, running])
        if running and "running" not in out["shots"] and 0.3 <= job.overall <= 0.8:
            shot("running")
            out["diff"]["running"] = compare("running", "idle")
        if running:
            return TICK
        out["bake"] = dict(seconds=now - state["since"], cancelled=job.cancelled,
                           error=job.error, draws_while_running=len(draws_in_job))
        c = colours()
        out["bake"]["written"] = c is not None
        if c is not None:
            rgb = c.reshape(-1, 4)[:, :3]
            out["bake"].update(values=int(len(rgb)), finite=bool(np.isfinite(rgb).all()),
                               min=float(rgb.min()), max=float(rgb.max()))
        state["first"] = c
        shot("done")
        out["diff"]["done"] = compare("done", "idle")
        start_bake()
        return goto(3, TICK)
    if s == 3:     # the second bake: Esc once it is under way
        job = state["job"]
        if ops_bake.running_job() is job and job is not None and job.overall < 0.05:
            return TICK
        if ops_bake.running_job() is job and job is not None:
            out["esc_at"] = job.overall
            win.event_simulate(type='ESC', value='PRESS')
            win.event_simulate(type='ESC', value='RELEASE')
            state["esc"] = now
        return goto(4, TICK)
    if s == 4:
        job = state["job"]
        if ops_bake.running_job() is job and job is not None:
            return TICK
        c = colours()
        first = state["first"]
        out["cancel"] = dict(
            cancelled=bool(job is not None and job.cancelled), error=job.error if job else None,
            seconds_after_esc=now - state.get("esc", now),
            unchanged=bool(c is not None and first is not None and np.array_equal(c, first)))
        finish()
        return None
    return None


bpy.app.timers.register(tick, first_interval=2.0)
