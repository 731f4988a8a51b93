"""Lightmap bake of the Cornell-like box (issue 5) against Cycles' image bake of the same UVs.

    python benchmarks/lightmap.py [--densities 64 128 256] [--preset DRAFT] [--grid 8]
                                  [--samples 16 64 256] [--reference-samples 1024]
                                  [--spacing 1 2 4] [--reference-only] [--reference-chunk 256]
                                  [--reference-cache ~/.cache/radiosity-baker/lightmap-reference]

For each density (texels per metre): seconds of unwrap, rasterise, evaluate, dilate, save of
``blender.lightmap.write_lightmaps`` (plus the solve), then Cycles (DIFFUSE, DIRECT +
INDIRECT, no COLOR, IMAGE_TEXTURES, the same UVs) at a ladder of sample counts, each
compared per texel (RMS relative error over the texels ``cycles_reference.texel_masks``
keeps: baked by both, away from chart edges and the dark) with a high-sample Cycles
reference. Reported: our error, and Cycles' seconds at the
sample count interpolated to reach the same error. The noise model is Cycles' error^2 =
k (1/n + 1/n_ref) against the reference (fitted on the ladder); our deterministic bake's
error^2 against the reference is its own error^2 + k / n_ref, so Cycles matches it at
n = k / (error^2 - k / n_ref). Target: the whole
lightmap bake at least 10x faster than Cycles at equal error. With several ``--spacing``
values (``lightmap_sample_spacing``), each is baked (solve included) and compared with the
same Cycles reference and ladder.

The reference (hours of both cores at 256 texels/m and 1024 spp) is the mean of independent
bakes of ``--reference-chunk`` samples each (seeds 1000, 1001, ...; the mean of four
256-spp bakes is a 1024-spp bake), each cached under the user's cache dir as soon as it is
done, keyed by grid, density, chunk samples, seed and a hash of the UVs (xatlas is
deterministic, so a later run with the same code reuses them; a changed unwrap makes new
ones): an interrupted run loses one chunk at most.
``--reference-only`` makes the references and stops (run it niced in the background, then
time the rest on a quiet machine).

Runs the installed extension in a private profile (as the tests do).
"""
from __future__ import annotations

import argparse
import hashlib
import importlib
import os
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))

import importlib.util  # noqa: E402

# the user's cache, before the private profile points HOME elsewhere
USER_CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
spec = importlib.util.spec_from_file_location("rb_profile", REPO / "scripts" / "profile.py")
rb_profile = importlib.util.module_from_spec(spec)
sys.modules["rb_profile"] = rb_profile
spec.loader.exec_module(rb_profile)
rb_profile.make_profile()

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import cycles_reference as cref  # noqa: E402
from scenes.blender_build import build  # noqa: E402
from scenes.cornell import cornell_box  # noqa: E402


def pixels(img) -> np.ndarray:
    a = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(img.size[1], img.size[0], 4)[..., :3].mean(2).astype(float)


def rms(a: dict, ref: dict, masks: dict) -> float:
    """RMS relative error per texel over the masked texels of every image."""
    x = np.concatenate([a[n][masks[n]] for n in masks])
    b = np.concatenate([ref[n][masks[n]] for n in masks])
    return float(np.sqrt(np.mean(((x - b) / b) ** 2)))


def cached_reference(path: Path, uv_key: str, make):
    """The reference bake ({name: (h, w)}, seconds) from ``path`` when it was made for the
    same UVs (``uv_key``), else ``make()``'s, saved there."""
    if path.exists():
        with np.load(path) as z:
            if str(z["uv_key"]) == uv_key:
                names = [str(n) for n in z["names"]]
                return {n: z[f"value/{n}"] for n in names}, float(z["seconds"])
    ref, secs = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, uv_key=uv_key, names=np.array(list(ref)), seconds=secs,
                        **{f"value/{n}": v.astype(np.float32) for n, v in ref.items()})
    os.replace(tmp, path)
    return ref, secs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--densities", type=float, nargs="+", default=[64, 128, 256])
    ap.add_argument("--preset", default="DRAFT")
    ap.add_argument("--grid", type=int, default=8)
    ap.add_argument("--samples", type=int, nargs="+", default=[16, 64, 256])
    ap.add_argument("--reference-samples", type=int, default=1024)
    ap.add_argument("--spacing", type=float, nargs="+", default=[1.0],
                    help="lightmap_sample_spacing: texels between evaluations (0 = every texel)")
    ap.add_argument("--reference-chunk", type=int, default=256,
                    help="samples per cached reference bake (the reference is their mean)")
    ap.add_argument("--reference-only", action="store_true",
                    help="make (or check) the cached references and stop")
    ap.add_argument("--reference-cache", type=Path,
                    default=USER_CACHE / "radiosity-baker" / "lightmap-reference")
    args = ap.parse_args()
    addon = rb_profile.install_extension(rb_profile.build_zip())
    mod = lambda n: importlib.import_module(f"{addon.__name__}.{n}")  # noqa: E731
    extract, lm, slm, solver = (mod("blender.extract"), mod("blender.lightmap"),
                                mod("solver.lightmap"), mod("solver"))
    for density in args.densities:
        bpy.ops.wm.read_homefile(use_empty=True)
        desc = cornell_box(args.grid)
        objs = build(desc)
        names = [o.name for o in desc.objects]
        runs = []
        for spacing in ([] if args.reference_only else args.spacing):
            props = SimpleNamespace(lightmap_resolution=density, lightmap_margin=2,
                                    lightmap_sample_spacing=spacing,
                                    lightmap_format="OPEN_EXR", output="IRRADIANCE",
                                    lightmap_folder=tempfile.mkdtemp() + os.sep)
            t0 = time.perf_counter()
            ex = extract.extract(bpy.context.evaluated_depsgraph_get(), bpy.context.scene)
            sol = solver.solve(ex.scene, solver.SolverSettings.preset(args.preset))
            t_solve = time.perf_counter() - t0
            rep = lm.write_lightmaps(ex, sol, props)
            total = time.perf_counter() - t0
            ours = {n: pixels(bpy.data.images[f"Lightmap {n}"]) for n in names}
            runs.append((spacing, t_solve, rep, total, ours))
        if args.reference_only:     # UVs and images as a bake makes them, without timing it
            ex = extract.extract(bpy.context.evaluated_depsgraph_get(), bpy.context.scene)
            lm.write_lightmaps(ex, solver.solve(ex.scene, solver.SolverSettings.preset("DRAFT")),
                               SimpleNamespace(lightmap_resolution=density, lightmap_margin=2,
                                               lightmap_sample_spacing=4.0,
                                               lightmap_format="OPEN_EXR",
                                               output="IRRADIANCE",
                                               lightmap_folder=tempfile.mkdtemp() + os.sep))
        uv_hash = hashlib.sha256()
        masks = {}
        for t, target in enumerate(ex.targets):
            rows = np.flatnonzero(ex.tri_target == t)
            uv = np.empty(len(target.mesh.loops) * 2, np.float32)
            target.mesh.uv_layers["RadiosityLightmap"].uv.foreach_get("vector", uv)
            uv_hash.update(uv.tobytes())
            w, h = bpy.data.images[f"Lightmap {target.mesh.name}"].size
            r = slm.rasterise(uv.reshape(-1, 2)[ex.tri_loops[rows]] * [w, h], w, h,
                              conservative=False)
            masks[target.mesh.name] = r.mask()
        images = {n: bpy.data.images[f"Lightmap {n}"] for n in names}
        meshes = {n: objs[n] for n in names}
        chunk = min(args.reference_chunk, args.reference_samples)
        if args.reference_samples % chunk:
            raise SystemExit("--reference-samples must be a multiple of --reference-chunk")
        parts = [cached_reference(
            args.reference_cache / f"cornell_g{args.grid}_d{density:g}_n{chunk}_s{seed}.npz",
            uv_hash.hexdigest(),
            lambda seed=seed: cref.image_bake(bpy.context.scene, meshes, images, chunk,
                                              seed=seed))
            for seed in range(1000, 1000 + args.reference_samples // chunk)]
        ref = {n: np.mean([p[0][n] for p in parts], 0) for n in names}
        t_ref = sum(p[1] for p in parts)
        if args.reference_only:
            print(f"{density:g} texels/m: reference of {args.reference_samples} spp "
                  f"({t_ref:.0f} s) in {args.reference_cache}", flush=True)
            continue
        masks = {n: cref.texel_masks(masks[n], ref[n])[1] for n in names}
        texels = sum(int(m.sum()) for m in masks.values())
        ladder = []
        for i, s in enumerate(args.samples):
            vals, secs = cref.image_bake(bpy.context.scene, meshes, images, s, seed=1 + i)
            ladder.append((s, secs, rms(vals, ref, masks)))
        ls = np.array([x[0] for x in ladder], float)
        lt = np.array([x[1] for x in ladder])
        le = np.array([x[2] for x in ladder])
        k = np.median(le ** 2 / (1 / ls + 1 / args.reference_samples))
        per_sample = (lt[-1] - lt[0]) / max(ls[-1] - ls[0], 1)
        print(f"\n{density:g} texels/m: {texels} texels compared in {len(names)} images")
        for s, secs, e in ladder:
            print(f"  Cycles {s:5d} spp: {secs:7.2f} s, RMS rel err {e:.4f}")
        print(f"  Cycles reference {args.reference_samples} spp: {t_ref:.1f} s")
        ref_noise2 = k / args.reference_samples   # the reference's own noise, squared
        print(f"  the reference's own noise: {np.sqrt(ref_noise2):.4f} RMS rel (k = {k:.3f})")
        for spacing, t_solve, rep, total, ours in runs:
            err = rms(ours, ref, masks)
            # ours is deterministic: its squared error against the noisy reference is its
            # error against the converged image plus the reference's noise (the model the
            # ladder is fitted with); Cycles matches it at k / n = that error squared
            own2 = err ** 2 - ref_noise2
            n_eq = k / own2 if own2 > 0 else np.inf
            t_eq = lt[0] + per_sample * (n_eq - ls[0])
            print(f"  spacing {spacing:g}: solve {t_solve:.2f} s; lightmap steps "
                  + ", ".join(f"{k_} {v:.2f} s" for k_, v in rep["seconds"].items())
                  + f"; total {total:.2f} s; RMS rel err vs the reference {err:.4f}, vs the "
                  f"converged image ~{np.sqrt(max(own2, 0.0)):.4f}; Cycles at equal error "
                  f"~{n_eq:.0f} spp, ~{t_eq:.1f} s -> speed-up {t_eq / total:.2f}x "
                  f"(target >= 10x)", flush=True)


if __name__ == "__main__":
    main()
