"""Level of detail (thesis chapter 6, :mod:`solver.lod`): its Table 6.1 on the office scenes,
and the heavy-object case the thesis names as its weakness.

1. Office scenes (§5.3; 1,679 ... 26,834 surfaces): localisation alone against LOD +
   localisation at the same recursion depth, seconds (final gather at every corner
   included), surfaces, faces before/after LOD, elements, links, and LOD's difference
   against LOD off: total reflected flux and per-vertex RMS relative E/pi without the
   corners where parts touch or are buried in each other
   (:func:`scenes.description.contact_corners`: wheels on the floor, a monitor on the
   desk, a leaf's base in its stem -- a limit along a contact line, or the few shadow rays
   that leak out of a part, which one stray ray moves by tens of per cent). ``--noise`` adds LOD off with seed 1: its RMS against
   seed 0 is the solver's own seed-to-seed difference, the floor of the RMS column (a
   changed sub-scene is another random realisation of its refinement and final gather).
   Target (issue 7): >= 1.5x faster at 26,833 surfaces with RMS <= 3 % and flux within
   1 %. The "loc" row's speed-up column is the ceiling LOD has on the scene
   (:func:`lod_work`): the speed-up if every solve LOD may shrink took no time at all.
2. Heavy objects (:func:`scenes.heavy.heavy_scene`, three displaced tori on a floor) at the
   given triangle counts, LOD on (and off with ``--heavy-off`` up to a size): seconds, peak
   memory of the case (each case in its own subprocess) -- the larger of its process's
   ``ru_maxrss`` and the peak, sampled every 0.25 s, of the proportional set size (PSS)
   summed over it and its worker processes (the clusters are solved in forked workers,
   which share the parent's pages until they write them) -- and faces before/after.
   Target: 1M triangles in <= 120 s within 8 GB.

    python benchmarks/lod.py --preset DRAFT --offices 1 4 16 --heavy 100000 300000 1000000
    python benchmarks/lod.py --offices 1 --heavy 100000 --heavy-off 100000   # a quick look
    python benchmarks/lod.py --offices 2 --noise --heavy                     # RMS vs noise
    python benchmarks/lod.py --offices --heavy 100000 --profile              # pyinstrument

Recursion depth defaults to 1, the thesis's "LOD + recursive localisation" against
recursive localisation alone (``--depth 0``: without the recursion). Depth 1 costs about
what depth 0 does since footprints stopped being clipped onto their receiver's rim
(office x16 DRAFT: 136.8 s at depth 1, 136.5 s at depth 0).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import bpy  # noqa: E402,F401  (mathutils, for the CDT, exists only after `import bpy`)

from scenes.description import contact_corners, corner_rms, to_solver_scene  # noqa: E402
from scenes.heavy import heavy_scene  # noqa: E402
from scenes.office import office_scene  # noqa: E402
from solver import SolverSettings, solve_localised  # noqa: E402

CONTACT = 0.01  # m: corners this close to another object's surface are contact points


def _pss_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/smaps_rollup", encoding="ascii") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", encoding="ascii") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


class TreeMemory:
    """Peak PSS (GB) of this process and its children, sampled on a thread (Linux)."""

    def __init__(self, interval: float = 0.25):
        self.peak_kb, self._stop = 0, threading.Event()
        self._thread = threading.Thread(target=self._run, args=(interval,), daemon=True)

    def _run(self, interval):
        me = os.getpid()
        while not self._stop.wait(interval):
            self.peak_kb = max(self.peak_kb, sum(_pss_kb(p) for p in [me] + _children(me)))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    @property
    def peak_gb(self) -> float:
        return self.peak_kb / 2 ** 20


def run(scene, settings):
    t0 = time.perf_counter()
    sol = solve_localised(scene, settings)
    values = sol.corner_values("IRRADIANCE")
    return sol, values, time.perf_counter() - t0


def lod_work(node) -> tuple[float, float]:
    """(seconds of the solves that LOD may shrink, seconds of every solve) in a localised
    report's cluster hierarchy (``report["hierarchy"]``): the clusters solved in one piece,
    which get a stand-in, and their coupling re-solves; not the environments, nor a
    recursed cluster's re-solve in its parent's coupling rounds (solved at full detail).
    ``all / (all - shrinkable)`` bounds what LOD can give: the speed-up if those solves
    took no time at all (the rest, serial parts included, is unchanged)."""
    if node.get("kind") != "localised":
        s = float(node.get("seconds", 0.0))
        return s, s
    shrink, total = 0.0, float(node["environment"]["seconds"])
    for c in node["clusters"]:
        a, b = lod_work(c)
        shrink, total = shrink + a, total + b
    for r in node["coupling"]:
        total += r["environment"]["seconds"]
        for c in r.get("clusters", []):
            total += c["seconds"]
            if node["clusters"][c["cluster"]].get("kind") != "localised":
                shrink += c["seconds"]
    return shrink, total


def offices(args):
    print(f"Table 6.1 (offices), preset {args.preset}, recursion depth {args.depth}; "
          "seconds include the final gather at every corner")
    # warm-up (imports, the CDT's first call): otherwise the first row pays for it
    run(to_solver_scene(office_scene(1, seed=1))[0], SolverSettings.preset(args.preset))
    print(f"{'scene':10s} {'surfaces':>8s} {'method':10s} {'seconds':>8s} {'speed-up':>8s} "
          f"{'faces':>13s} {'elements':>9s} {'links':>9s} {'dFlux':>7s} {'RMS':>6s}")
    for n in args.offices:
        scene, _ = to_solver_scene(office_scene(n, seed=n))
        touch = contact_corners(scene, CONTACT)
        ref = None
        runs = [("loc", False, 0), ("LOD+loc", True, 0)]
        runs += [("loc seed 1", False, 1)] if args.noise else []
        for name, use, seed in runs:
            st = SolverSettings.preset(args.preset, recursion_depth=args.depth, use_lod=use,
                                       seed=seed)
            sol, values, sec = run(scene, st)
            c = sol.report["counts"]
            refl = float(sol.flux()["reflected"].max())
            if ref is None:
                ref = (sec, refl, values)
                shrink, total = lod_work(sol.report["hierarchy"])
                ceiling = total / max(total - shrink, 1e-300)
                extra = f"{'<=' + format(ceiling, '.2f'):>8s} {'':>13s}"
                d_flux = rms = float("nan")
            else:
                extra = (f"{ref[0] / sec:8.2f} " + (
                    f"{c['lod_faces_before']:6d}>{c['lod_faces_after']:<6d}" if use else
                    f"{'':>13s}"))
                d_flux, rms = refl / ref[1] - 1, corner_rms(values, ref[2], touch)
            print(f"office x{n:<2d} {scene.n_triangles:8d} {name:10s} {sec:8.2f} {extra} "
                  f"{c['elements']:9d} {c['links']:9d} {d_flux:+7.3f} {rms:6.3f}", flush=True)


def heavy_case(n: int, use_lod: bool, preset: str, profile: bool) -> dict:
    scene, _ = to_solver_scene(heavy_scene(n))
    st = SolverSettings.preset(preset, recursion_depth=0, use_lod=use_lod)
    prof = None
    if profile:
        from pyinstrument import Profiler
        prof = Profiler()
        prof.start()
    with TreeMemory() as mem:
        sol, values, sec = run(scene, st)
    if prof is not None:
        prof.stop()
        print(prof.output_text(unicode=False, color=False, show_all=False), file=sys.stderr)
    c = sol.report["counts"]
    return dict(triangles=scene.n_triangles, lod=use_lod, seconds=sec,
                phases={k: round(v, 2) for k, v in sol.report["phases"].items()},
                faces_before=c.get("lod_faces_before"), faces_after=c.get("lod_faces_after"),
                elements=c["elements"], links=c["links"], finite=bool(np.isfinite(values).all()),
                reflected=float(sol.flux()["reflected"].max()),
                maxrss_gb=max(mem.peak_gb,
                              resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20))


def heavy(args):
    print(f"\nheavy objects (3 displaced tori on a floor), preset {args.preset}, depth 0; "
          "each case in its own process")
    print(f"{'triangles':>9s} {'LOD':>4s} {'seconds':>8s} {'peak GB':>8s} {'faces':>15s} "
          f"{'elements':>9s} {'links':>9s}  phases")
    for n in args.heavy:
        for use in ([True, False] if n <= args.heavy_off else [True]):
            cmd = [sys.executable, __file__, "--one", str(n), "--preset", args.preset]
            cmd += ["--lod"] if use else []
            cmd += ["--profile"] if args.profile and use else []
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{n:9d} {str(use):>4s} failed: {out.stderr.strip().splitlines()[-1:]}")
                continue
            if args.profile and use:
                print(out.stderr)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            faces = (f"{r['faces_before']}>{r['faces_after']}" if use else "")
            print(f"{r['triangles']:9d} {str(use):>4s} {r['seconds']:8.2f} "
                  f"{r['maxrss_gb']:8.2f} {faces:>15s} {r['elements']:9d} {r['links']:9d}"
                  f"  {r['phases']}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="DRAFT")
    ap.add_argument("--depth", type=int, default=1)
    ap.add_argument("--offices", type=int, nargs="*", default=[1, 4, 16])
    ap.add_argument("--heavy", type=int, nargs="*", default=[100000, 300000, 1000000])
    ap.add_argument("--noise", action="store_true",
                    help="also solve the offices LOD off with seed 1 (the RMS yardstick)")
    ap.add_argument("--heavy-off", type=int, default=0,
                    help="also run LOD off for heavy scenes up to this many triangles")
    ap.add_argument("--profile", action="store_true", help="pyinstrument the LOD heavy runs")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--lod", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(heavy_case(args.one, args.lod, args.preset, args.profile)))
        return
    if args.offices:
        offices(args)
    if args.heavy:
        heavy(args)


if __name__ == "__main__":
    main()
