"""The thesis's localisation experiments (chapter 5): HIERARCHICAL against LOCALISED with
recursion depth 0 and 1 on the chair scenes (§5.2) and the office scenes (§5.3).

For each scene and method it prints seconds per phase (cluster, localise, link, solve,
evaluate), elements, links, rays, clusters, and the differences against HIERARCHICAL (total
reflected flux, per-vertex RMS relative E/pi without the corners where parts touch:
wheels on the floor, a monitor on the desk, :func:`scenes.description.contact_corners`;
on chairs x2 also against a Cycles bake per corner, :data:`CYCLES`),
then the slope of log(time) against
log(surfaces) per method (the target: LOCALISED <= 1.1 from 550 to 26,833 surfaces).

    python benchmarks/localisation.py --preset DRAFT --chairs 1 2 4 8 --offices 1 2 4 8 16
    python benchmarks/localisation.py --chairs 1 2 --offices       # a quick look
    python benchmarks/localisation.py --preset MEDIUM --chairs 1 --offices --noise
    python benchmarks/localisation.py --chairs --offices 1 4 8 --indirect
    python benchmarks/localisation.py --chairs --offices 16 --repeat 2   # best of 2 runs

``--indirect`` splits the incident light into direct and inter-reflected: each method
solves the scene once more with every reflectance times :data:`PROBE_RHO`, whose incident
flux is the direct light (plus PROBE_RHO of the first bounce); the full solve's incident
less that is the inter-reflected light, and ``dIndir`` its difference against
HIERARCHICAL's -- the light a localised bake loses or gains between its parts (the
direct light of the two agrees to 0.2 % on office x1, 0.03 % on x4, 0.02 % on x8).

HIERARCHICAL is cancelled once it has run ``--hierarchical-limit`` seconds (the issue's 10
minutes), and not run on the larger scenes after that one (it grows faster than linearly);
``--max-hierarchical`` skips it by size instead. The speed-up of each LOCALISED depth is
printed at the largest scene where HIERARCHICAL finished (the issue's target: >= 5x there).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import bpy  # noqa: E402,F401  (mathutils, for the CDT, exists only after `import bpy`)

from scenes.description import (contact_corners, corner_rms, reference_corners,  # noqa: E402
                                to_solver_scene)
from scenes.office import chairs_scene, office_scene  # noqa: E402
from solver import Cancelled, SolverSettings, solve, solve_localised  # noqa: E402

PHASES = ("cluster", "localise", "link", "solve", "evaluate")
PROBE_RHO = 0.01  # --indirect: reflectances are scaled by this for the direct-light solve
CONTACT = 0.01  # m: corners this close to another object's surface are contact points
# Cycles per-corner references (scripts/cycles_reference.py --scene chairs2): the RMS of
# every method against Cycles, HIERARCHICAL's own error included (column vsCyc)
CYCLES = {"chairs x2": REPO / "benchmarks" / "data" / "chairs2_cycles.npz"}


def run(scene, settings, method, limit=None):
    """Bake ``scene`` with ``method``: (solution, corner values, seconds); ``limit``: cancel
    HIERARCHICAL after this many seconds (raises Cancelled)."""
    t0 = time.perf_counter()
    if method == "HIERARCHICAL":
        late = None if limit is None else (lambda: time.perf_counter() - t0 > limit)
        sol = solve(scene, settings, cancel=late)
    else:
        sol = solve_localised(scene, settings)
    values = sol.corner_values("IRRADIANCE")  # the final gather is part of the bake
    return sol, values, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="DRAFT")
    ap.add_argument("--chairs", type=int, nargs="*", default=[1, 2, 4, 8])
    ap.add_argument("--offices", type=int, nargs="*", default=[1, 2, 4, 8, 16])
    ap.add_argument("--max-hierarchical", type=int, default=10 ** 9,
                    help="skip HIERARCHICAL above this many surfaces (default: none)")
    ap.add_argument("--hierarchical-limit", type=float, default=600.0,
                    help="cancel HIERARCHICAL after this many seconds, and skip it on the "
                         "larger scenes (default: the issue's 10 minutes)")
    ap.add_argument("--depths", type=int, nargs="*", default=[0, 1],
                    help="recursion depths of LOCALISED to run")
    ap.add_argument("--indirect", action="store_true",
                    help="also solve each scene with its reflectances times PROBE_RHO: "
                         "the inter-reflected light and its difference against "
                         "HIERARCHICAL (columns indirect, dIndir)")
    ap.add_argument("--noise", action="store_true",
                    help="also solve HIERARCHICAL with another seed: its RMS against the "
                         "first is the noise floor of the RMS column")
    ap.add_argument("--repeat", type=int, default=1,
                    help="solve each scene this many times with every method, one method "
                         "after another, and report each method's fastest run (the "
                         "others' seconds in a last column): on a noisy machine")
    args = ap.parse_args()
    scenes = [(f"chairs x{n}", chairs_scene(n, seed=n)) for n in args.chairs]
    scenes += [(f"office x{n}", office_scene(n, seed=n)) for n in args.offices]
    methods = [("HIERARCHICAL", {})] + [(f"LOCALISED d{d}", dict(recursion_depth=d))
                                         for d in args.depths]
    if args.noise:
        # the yardstick for the RMS column: HIERARCHICAL against itself with another seed
        methods.insert(1, ("HIER seed+1", dict(seed=1)))
    print(f"preset {args.preset}; seconds include the final gather at every corner")
    head = (f"{'scene':12s} {'surfaces':>8s} {'method':13s} {'total s':>8s} "
            + " ".join(f"{p:>8s}" for p in PHASES)
            + f" {'elements':>9s} {'links':>9s} {'rays':>10s} {'clusters':>8s}"
            + f" {'dFlux':>7s} {'RMS':>6s} {'vsCyc':>6s}"
            + (f" {'indirect':>9s} {'dIndir':>7s}" if args.indirect else ""))
    print(head)
    times: dict[str, list] = {m: [] for m, _ in methods if "seed" not in m}
    seconds: dict[tuple, tuple] = {}     # (scene, method) -> (surfaces, seconds)
    too_slow = False                     # HIERARCHICAL was cancelled on a smaller scene
    for name, desc in scenes:
        scene, _ = to_solver_scene(desc)
        n = scene.n_triangles
        ref = None
        # corners where parts touch (wheels on the floor, a monitor on the desk) are
        # singular -- lit from one side, dark from the other, a few leaking rays --, and
        # left out of the RMS column, as the LOD benchmark and the Cornell box leave them
        touch = contact_corners(scene, CONTACT)
        cycles = (reference_corners(desc, np.load(CYCLES[name]))
                  if name in CYCLES and CYCLES[name].exists() else None)
        dim = replace(scene, rho=scene.rho * PROBE_RHO) if args.indirect else None
        # every method once per round, --repeat rounds (interleaved, so that a slow spell
        # of the machine falls on all of them), each method's fastest run reported
        best: dict[str, tuple] = {}
        runs: dict[str, list] = {}
        cancelled = set()
        for _ in range(args.repeat):
            for method, extra in methods:
                if method.startswith("HIER") and (n > args.max_hierarchical or too_slow):
                    continue
                st = SolverSettings.preset(args.preset, **extra)
                try:
                    got = run(scene, st, "LOCALISED" if method.startswith("LOC")
                              else "HIERARCHICAL", args.hierarchical_limit)
                except Cancelled:
                    print(f"{name:12s} {n:8d} {method:13s}  cancelled after "
                          f"{args.hierarchical_limit:g} s", flush=True)
                    too_slow = True
                    cancelled.add(method)
                    continue
                runs.setdefault(method, []).append(got[2])
                if method not in best or got[2] < best[method][2]:
                    best[method] = got
        for method, extra in methods:
            if method not in best:
                skipped = n > args.max_hierarchical or too_slow
                if method not in cancelled and method.startswith("HIER") and skipped:
                    why = (f"> {args.max_hierarchical} surfaces" if n > args.max_hierarchical
                           else f"a smaller scene took over {args.hierarchical_limit:g} s")
                    print(f"{name:12s} {n:8d} {method:13s}  skipped ({why})")
                continue
            st = SolverSettings.preset(args.preset, **extra)
            sol, values, sec = best[method]
            rep = sol.report
            ph = rep["phases"]
            c = rep["counts"]
            refl = sol.flux()["reflected"].max()
            d_flux = rms = float("nan")
            if method == "HIERARCHICAL":
                ref = (refl, values)
            elif ref is not None:
                d_flux = refl / ref[0] - 1
                rms = corner_rms(values, ref[1], touch)
            vs_cycles = (corner_rms(values, cycles, touch) if cycles is not None
                         else float("nan"))
            indirect = d_ind = float("nan")
            if dim is not None:
                # the same method on the dim scene: its incident light is the direct light
                # (its flux only: no final gather at the corners)
                probe = (solve_localised if method.startswith("LOC") else solve)(dim, st)
                indirect = float(sol.flux()["incident"].max()
                                 - probe.flux()["incident"].max())
                if method == "HIERARCHICAL":
                    ref_indirect = indirect
                elif ref is not None:
                    d_ind = indirect / ref_indirect - 1
            if method in times:
                times[method].append((n, sec))
            seconds[(name, method)] = (n, sec)
            print(f"{name:12s} {n:8d} {method:13s} {sec:8.2f} "
                  + " ".join(f"{ph.get(p, 0.0):8.2f}" for p in PHASES)
                  + f" {c.get('elements', 0):9d} {c.get('links', 0):9d} {c.get('rays', 0):10d}"
                  + f" {c.get('clusters', 0):8d} {d_flux:+7.3f} {rms:6.3f} {vs_cycles:6.3f}"
                  + (f" {indirect:9.2f} {d_ind:+7.3f}" if dim is not None else "")
                  + ("  runs " + " ".join(f"{t:.2f}" for t in runs[method])
                     if args.repeat > 1 else ""), flush=True)
    for method, pts in times.items():
        if len(pts) >= 2:
            x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
            slope = np.polyfit(x, y, 1)[0]
            print(f"slope of log(time) against log(surfaces), {method}: {slope:.2f}")
    hier = [(n, sec, name) for (name, m), (n, sec) in seconds.items() if m == "HIERARCHICAL"]
    if hier:
        n, sec, name = max(hier)
        within = "within" if sec <= 600 else "NOT within"
        for method in times:
            if method != "HIERARCHICAL" and (name, method) in seconds:
                print(f"{method} against HIERARCHICAL at the largest scene it solved ({name}, "
                      f"{sec:.1f} s, {within} 10 min): {sec / seconds[(name, method)][1]:.1f}x "
                      "faster (target >= 5x)")


if __name__ == "__main__":
    main()
