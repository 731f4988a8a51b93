"""Cornell-like box (issue 2): solve seconds, counts, and the RMS relative error of E/pi per
vertex against the cached Cycles reference (benchmarks/data/cornell_cycles.npz, 4096
samples, made by scripts/cycles_reference.py).

    python benchmarks/cornell.py [--preset DRAFT|MEDIUM|HIGH] [--profile]

Target: <= 5 % RMS relative error in <= 1.3 s of solve time on a 2-core machine.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import bpy  # noqa: E402,F401  (mathutils for the solver's CDT)
import numpy as np  # noqa: E402

from scenes.cornell import cornell_box  # noqa: E402
from scenes.description import per_vertex, to_solver_scene  # noqa: E402
from solver import SolverSettings, solve, solve_localised  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="DRAFT")
    ap.add_argument("--method", default="HIERARCHICAL", choices=("HIERARCHICAL", "LOCALISED"))
    ap.add_argument("--profile", action="store_true", help="print a pyinstrument profile")
    ap.add_argument("--no-leaf-gather", action="store_true",
                    help="leave out the leaves' own gather (settings.leaf_gather), to compare")
    args = ap.parse_args()
    ref = np.load(REPO / "benchmarks" / "data" / "cornell_cycles.npz", allow_pickle=True)
    desc = cornell_box(int(ref["grid"]))
    scene, corners = to_solver_scene(desc)
    settings = SolverSettings.preset(args.preset, method=args.method,
                                     leaf_gather=not args.no_leaf_gather)
    profiler = None
    if args.profile:
        from pyinstrument import Profiler
        profiler = Profiler()
        profiler.start()
    t0 = time.perf_counter()
    sol = (solve_localised if args.method == "LOCALISED" else solve)(scene, settings)
    values = sol.corner_values("IRRADIANCE")  # the final gather is part of the bake's cost
    seconds = time.perf_counter() - t0
    if profiler:
        profiler.stop()
    pv = per_vertex(desc, corners, values)
    rels, rels_open = [], []
    print(f"preset {args.preset}, {args.method}, leaf gather {settings.leaf_gather}: solve + "
          f"evaluation at every corner {seconds:.2f} s")
    print("phases:", {k: round(v, 3) for k, v in sol.report["phases"].items()})
    print("counts:", sol.report["counts"])
    print(f"{'object':10s} {'mean ours / Cycles (r, g, b)':32s} RMS rel")
    for name in ref["objects"]:
        r = ref[f"value/{name}"]
        v = pv[str(name)]
        ok = r > 1e-6
        rel = np.abs(v - r)[ok] / r[ok]
        rels.append(rel)
        # vertices where a box stands on the floor: Cycles samples exactly on the contact
        # line there (about 7x darker than the limit from the box side); shown apart
        contact = np.zeros(v.shape, bool)
        if "box" in str(name):
            contact[desc.object(str(name)).vertices[:, 2] < 1e-9] = True
        rels_open.append(np.abs(v - r)[ok & ~contact] / r[ok & ~contact])
        ratio = v.mean(0) / r.mean(0)
        print(f"{name:10s} {np.array2string(ratio, precision=3):32s} {np.sqrt((rel ** 2).mean()):.3f}")
    rms = float(np.sqrt((np.concatenate(rels) ** 2).mean()))
    print(f"RMS relative error over all vertices: {rms:.4f} (target 0.05)")
    rms_open = float(np.sqrt((np.concatenate(rels_open) ** 2).mean()))
    print(f"... without the {sum(int((desc.object(str(n)).vertices[:, 2] < 1e-9).sum()) for n in ref['objects'] if 'box' in str(n))} "
          f"vertices on the boxes' contact lines with the floor: {rms_open:.4f}")
    print(f"Cycles reference: {int(ref['samples'])} samples in {float(ref['seconds']):.0f} s; "
          f"Cycles reaches 5 % at about {float(ref['samples_for_5pct']):.0f} samples, "
          f"{float(ref['seconds_for_5pct']):.0f} s")
    print(f"target met: {rms <= 0.05 and seconds <= 1.3}")
    if profiler:
        print(profiler.output_text(unicode=False, color=False))


if __name__ == "__main__":
    main()
