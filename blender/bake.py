"""The bake as a steppable job, shared by the modal operator, scripts and the command line.

:class:`BakeJob` runs extract -> checks -> solve -> write -> report as a sequence of
*steps*: ``job.step()`` advances it and returns True while there is more to do. Extraction
and writing run on the calling (main) thread, inside ``step()``; the solve runs in a worker
thread (``threaded=True``, the modal operator) that ``step()`` polls, or inline
(``threaded=False``, :func:`bake_scene`). The solver never touches ``bpy``: its
``progress`` callback stores the state under a lock and its ``cancel`` callback reads a
flag that :meth:`BakeJob.cancel` sets.

Everything that can fail is checked before the first write, so a failed or cancelled job
(``job.error`` set) leaves the file exactly as it was. The write step re-checks that every
target mesh still exists with the same corners (the user may edit while a modal bake runs).

:func:`bake_scene` runs a job to completion synchronously (scripts, ``--background``, the
command line) and raises :class:`BakeError` on failure.

Progress state: ``job.phase`` (str, one of :data:`STEPS` or a solver phase), ``job.fraction``
(float in [0, 1], of that phase), ``job.message`` (str) and ``job.overall`` (float in [0, 1],
monotone, of the whole job).
"""
from __future__ import annotations

import dataclasses
import json
import os
import threading
import time

import bpy
import numpy as np

from ..properties import scene_settings, solver_settings
from ..solver import Cancelled, SolverError, solve, solve_localised
from ..solver.parallel import STALL_SECONDS, stalled_workers
from . import lightmap
from .extract import ExtractError, check_bakeable, extract
from .lightmap import LightmapError
from .write import check_writable, write_attributes

PHASES = ("extract", "cluster", "localise", "link", "solve", "write")
COUNTS = ("input_triangles", "clusters", "elements", "links", "rays")
STEPS = ("start", "extract", "solve", "write", "done")

# where each phase starts in the whole job's progress, and its share of it
_SPAN = {"start": (0.0, 0.0), "extract": (0.0, 0.05), "prepare": (0.05, 0.05),
         "cluster": (0.10, 0.05), "localise": (0.15, 0.05), "link": (0.20, 0.35),
         "solve": (0.55, 0.25), "evaluate": (0.80, 0.12), "write": (0.92, 0.08),
         "done": (1.0, 0.0)}


class BakeError(Exception):
    """A bake that cannot run; the message is meant for the user (one line)."""


def _report_file(props) -> str | None:
    if not props.report_path:
        return None
    path = bpy.path.abspath(props.report_path)
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        raise BakeError(f"report folder '{folder}' does not exist")
    if os.path.isdir(path):
        raise BakeError(f"report path '{path}' is a folder, not a file")
    return path


def console_progress(min_interval: float = 1.0):
    """A progress callback that prints a line per phase change and at most one a second."""
    state = {"phase": None, "t": 0.0}

    def cb(phase: str, fraction: float, message: str = "") -> None:
        now = time.monotonic()
        if phase != state["phase"] or now - state["t"] >= min_interval or fraction >= 1.0:
            state.update(phase=phase, t=now)
            print(f"Radiosity: {phase:<9} {100.0 * fraction:5.1f}%  {message}".rstrip(),
                  flush=True)
    return cb


def _mesh_key(mesh) -> str:
    return mesh.name


class BakeJob:
    """One bake, advanced by :meth:`step` (module docstring).

    Parameters
    ----------
    scene, depsgraph
        The scene to bake and its evaluated depsgraph (read in the first steps).
    progress : callable(phase, fraction, message) or None
        Called on the thread that calls :meth:`step`, whenever the state changed.
    cancel : callable() -> bool or None
        An extra cancel check, polled by the solver (inline: on the calling thread).
    write_report : bool
        Also write the JSON report to ``scene.radiosity.report_path`` when that is set.
    threaded : bool
        Solve in a worker thread that :meth:`step` polls (the UI), or inline in one step.
    poll_interval : float
        Seconds one :meth:`step` waits for the worker thread before returning.

    After the job: ``result`` (the report dict) or ``error`` (one-line message; nothing was
    written), ``cancelled`` (True when it stopped on :meth:`cancel`).
    """

    def __init__(self, scene, depsgraph, progress=None, cancel=None, write_report=True,
                 threaded=True, poll_interval=0.02):
        self.scene_name = scene.name
        self._scene = scene
        self._depsgraph = depsgraph
        self._user_progress = progress
        self._user_cancel = cancel
        self.write_report = write_report
        self.threaded = threaded
        self.poll_interval = poll_interval
        self.state = "start"
        self.phase, self.fraction, self.message = "start", 0.0, "starting"
        self.overall = 0.0
        self.result: dict | None = None
        self.error: str | None = None
        self.cancelled = False
        self._cancel = threading.Event()
        self._lock = threading.Lock()
        self._reported = None
        self._thread: threading.Thread | None = None
        self._solved = None          # (solution, values) or an exception, from the solve
        self._t_start = time.perf_counter()
        self._stalled0 = stalled_workers()

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        return self.state == "done"

    def _on_progress(self, phase: str, fraction: float, message: str = "") -> None:
        """The solver's progress callback (any thread): store the state."""
        fraction = min(max(float(fraction), 0.0), 1.0)
        start, share = _SPAN.get(phase, (self.overall, 0.0))
        with self._lock:
            self.phase, self.fraction, self.message = phase, fraction, message
            self.overall = max(self.overall, min(1.0, start + share * fraction))
        if not self.threaded:
            self._forward()

    def _forward(self) -> None:
        """Hand the latest state to the caller's progress callback (calling thread)."""
        if self._user_progress is None:
            return
        with self._lock:
            state = (self.phase, self.fraction, self.message)
        if state != self._reported:
            self._reported = state
            self._user_progress(*state)

    def _is_cancelled(self) -> bool:
        return self._cancel.is_set() or bool(self._user_cancel and self._user_cancel())

    def cancel(self) -> None:
        """Ask the job to stop: the solver stops at its next batch, nothing is written.
        Keep calling :meth:`step` (or :meth:`run`) until it returns False."""
        self._cancel.set()

    def _user_errors(self) -> tuple:
        """Exceptions whose message is meant for the user."""
        return (ExtractError, SolverError, ValueError, LightmapError)

    def _fail(self, message: str, cancelled: bool = False) -> bool:
        self.error, self.cancelled, self.state = message, cancelled, "done"
        self.message = message
        return False

    # ------------------------------------------------------------------ steps
    def step(self) -> bool:
        """Advance the job by one step; True while there is more to do."""
        if self.state == "done":
            return False
        if self._is_cancelled() and self.state != "solve":
            return self._fail("bake cancelled", cancelled=True)
        try:
            more = getattr(self, "_step_" + self.state)()
        except BakeError as e:
            more = self._fail(str(e))
        except Exception:
            self._fail("internal error (see the console)")
            raise
        self._forward()
        return more

    def run(self) -> "BakeJob":
        """Step to the end (synchronously); returns the job."""
        while self.step():
            pass
        return self

    def _step_start(self) -> bool:
        scene = self._scene
        self.props = props = scene_settings(scene)
        self.lightmap = None
        if props.target == 'LIGHTMAP':
            self.lightmap = lightmap
        elif props.target != 'VERTEX_COLORS':
            raise BakeError(f"unknown target {props.target!r}")
        try:
            self.settings = solver_settings(props)
        except SolverError as e:
            raise BakeError(f"invalid settings: {e}") from None
        if self.settings.use_lod and props.lod_use_camera and scene.camera is not None:
            # the camera's position, read here: the solve runs without bpy
            self.settings = dataclasses.replace(self.settings, lod_camera=tuple(
                float(c) for c in scene.camera.matrix_world.translation))
        self.report_path = _report_file(props) if self.write_report else None
        self._on_progress("extract", 0.0, "reading the scene")
        self.state = "extract"
        return True

    def _step_extract(self) -> bool:
        props = self.props
        try:
            ex = extract(self._depsgraph, self._scene)
            check_bakeable(ex)
        except self._user_errors() as e:
            raise BakeError(str(e)) from None
        self._check_target(ex, props)
        self.ex = ex
        self._mesh_keys = [_mesh_key(t.mesh) for t in ex.targets]
        self.output = str(props.output)
        self._on_progress("extract", 1.0, f"{ex.scene.n_triangles} triangles, "
                                          f"{len(ex.scene.lights)} lights, "
                                          f"{len(ex.targets)} meshes")
        self._depsgraph = None
        self.state = "solve"
        return True

    def _solve(self) -> None:
        """The solve (worker thread or inline): no bpy in here."""
        try:
            method = solve_localised if self.settings.method == "LOCALISED" else solve
            solution = method(self.ex.scene, self.settings, progress=self._on_progress,
                              cancel=self._is_cancelled)
            values = None if self.lightmap is not None else solution.corner_values(self.output)
            if self.settings.use_lod and self.settings.method != "LOCALISED":
                solution.report.setdefault("notes", []).append(
                    "level of detail applies to localised bakes only (method LOCALISED): "
                    "the hierarchical solve used the full-resolution meshes")
            self._solved = (solution, values)
        except BaseException as e:  # handed to the main thread by _step_solve
            self._solved = e

    def _step_solve(self) -> bool:
        if not self.threaded:
            self._solve()
        else:
            if self._thread is None:
                self._thread = threading.Thread(target=self._solve, name="radiosity-solve",
                                                daemon=True)
                self._thread.start()
            self._thread.join(self.poll_interval)
            if self._thread.is_alive():
                return True
        out, self._solved = self._solved, None
        if isinstance(out, Cancelled):
            return self._fail("bake cancelled", cancelled=True)
        if isinstance(out, SolverError):
            raise BakeError(f"solver: {out}")
        if isinstance(out, BaseException):
            raise out
        self.solution, values = out
        ex = self.ex
        if values is not None:
            if values.shape != (ex.scene.n_triangles, 3, 3):
                raise BakeError(f"solver returned values of shape {values.shape}, expected "
                                f"({ex.scene.n_triangles}, 3, 3)")
            finite = np.isfinite(values).all(axis=(1, 2))
            if not finite.all():
                bad = sorted({ex.object_names[i]
                              for i in np.unique(ex.scene.object_id[~finite])})
                raise BakeError(f"solver returned non-finite values on "
                                f"{int((~finite).sum())} triangles of {', '.join(bad[:5])}; "
                                f"nothing was written")
        self.values = values
        self._on_progress("write", 0.0, "writing colour attributes" if values is not None
                          else "writing lightmaps")
        self.state = "write"
        return True

    def _revalidate(self) -> None:
        """The targets as they are now (a modal bake lets the user edit meanwhile)."""
        ex = self.ex
        for t, key in zip(ex.targets, self._mesh_keys):
            try:
                mesh = bpy.data.meshes.get(key)
            except ReferenceError:
                mesh = None
            if mesh is None or len(mesh.loops) != t.n_loops:
                raise BakeError(f"mesh '{key}' was removed or changed while baking: bake "
                                f"again")
            t.mesh = mesh
        scene = bpy.data.scenes.get(self.scene_name)
        if scene is None:
            raise BakeError(f"scene '{self.scene_name}' was removed while baking")
        self._scene = scene
        self.props = props = scene_settings(scene)
        self._check_target(ex, props)

    def _check_target(self, ex, props) -> None:
        """The bake target can be written (before solving, and again before writing)."""
        try:
            if self.lightmap is not None:
                self.lightmap.check_lightmap_target(ex, props)
            else:
                check_writable(ex, props.attribute_name)
        except self._user_errors() as e:
            raise BakeError(str(e)) from None

    def _step_write(self) -> bool:
        self._revalidate()
        ex, props = self.ex, self.props
        files: list = []
        if self.lightmap is not None:
            t0 = time.perf_counter()
            try:
                info = self.lightmap.write_lightmaps(ex, self.solution, props) or {}
            except self._user_errors() as e:
                raise BakeError(f"lightmaps: {e}") from None
            t_write = time.perf_counter() - t0
            for key in ("files", "paths", "images"):
                if info.get(key):
                    files = [str(f) for f in info[key]]
                    break
        else:
            t_write = write_attributes(ex, self.values, props.attribute_name)
            info = {}
        self._on_progress("write", 1.0, "done")
        self.result = report = self._report(t_write, files, info)
        if self.report_path:
            with open(self.report_path, "w", encoding="utf-8") as f:
                json.dump(report, f, indent=2, default=_json_default)
        store_summary(self._scene, report)
        self.state = "done"
        self.phase, self.fraction, self.overall = "done", 1.0, 1.0
        self.message = f"baked in {report['seconds_total']:.2f} s"
        return False

    def _report(self, t_write: float, files: list, info: dict) -> dict:
        ex, props, settings = self.ex, self.props, self.settings
        sreport = getattr(self.solution, "report", None) or {}
        phases = {k: 0.0 for k in PHASES}
        phases.update({k: float(v) for k, v in sreport.get("phases", {}).items()})
        phases["extract"] = ex.seconds
        phases["write"] = t_write
        counts = {k: 0 for k in COUNTS}
        counts.update({k: (v.item() if hasattr(v, "item") else v)
                       for k, v in sreport.get("counts", {}).items()})
        counts["input_triangles"] = ex.scene.n_triangles
        counts["lights"] = len(ex.scene.lights)
        counts["meshes_written"] = len(ex.targets)
        report = {
            "file": bpy.data.filepath,
            "scene": self.scene_name,
            "method": props.method,
            "target": props.target,
            "output": props.output,
            "attribute_name": props.attribute_name,
            "quality": props.quality,
            "settings": {k: v for k, v in dataclasses.asdict(settings).items()},
            "phases": phases,
            "counts": counts,
            "seconds_total": time.perf_counter() - self._t_start,
            "meshes": [{"mesh": t.mesh.name, "users": t.users} for t in ex.targets],
            "warnings": list(ex.warnings),
        }
        stalled = stalled_workers() - self._stalled0
        if stalled:
            report["warnings"].append(
                f"{stalled} worker process(es) stopped (no CPU time for {STALL_SECONDS:.0f} s) "
                "and their parts were computed in Blender's own process: the bake is "
                "complete, only slower")
        if files:
            report["files"] = files
        if info:
            report["lightmaps"] = {k: v for k, v in info.items() if k not in ("images",)}
        extra = {k: v for k, v in sreport.items() if k not in ("phases", "counts")}
        if extra:
            report["solver"] = extra
        return report


def store_summary(scene, report: dict) -> None:
    """Keep the last bake's summary in ``scene.radiosity.last_bake`` (shown in the panel)."""
    props = scene.radiosity
    if not hasattr(props, "last_bake"):
        return
    s = props.last_bake
    c = report["counts"]
    s.valid = True
    s.seconds = float(report["seconds_total"])
    s.clusters = int(c.get("clusters", 0))
    s.elements = int(c.get("elements", 0))
    s.triangles = int(c.get("input_triangles", 0))
    s.meshes = int(c.get("meshes_written", 0))
    s.method = str(report["method"])
    s.when = time.strftime("%Y-%m-%d %H:%M:%S")
    if report.get("files"):
        folder = os.path.dirname(report["files"][0])
        s.output = f"{len(report['files'])} file(s) in {folder}"
    elif report["target"] == 'LIGHTMAP':
        s.output = "lightmap images (not saved)"
    else:
        s.output = f"colour attribute '{report['attribute_name']}' on {s.meshes} mesh(es)"


def bake_scene(scene, depsgraph, progress=None, cancel=None, write_report=True) -> dict:
    """Bake ``scene`` synchronously; returns the report dict. Raises :class:`BakeError`
    (nothing written).

    ``progress(phase, fraction, message)`` and ``cancel() -> bool`` are handed to the solver
    (default in ``--background``: progress lines on the console). With ``write_report`` the
    report also goes to ``scene.radiosity.report_path`` when set.
    """
    if progress is None and bpy.app.background:
        progress = console_progress()
    job = BakeJob(scene, depsgraph, progress=progress, cancel=cancel,
                  write_report=write_report, threaded=False).run()
    if job.error is not None:
        raise BakeError(job.error)
    return job.result


def _json_default(o):
    try:
        import numpy as np
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:
        pass
    return str(o)
