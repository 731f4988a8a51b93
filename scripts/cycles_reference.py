"""Cycles reference bakes of the test scenes, saved as ``.npz`` for tests and benchmarks.

Usage::

    python scripts/cycles_reference.py --scene cornell --samples 4096 \
        --out benchmarks/data/cornell_cycles.npz [--ladder] [--grid 32]
    python scripts/cycles_reference.py --scene chairs2 --samples 65536 \
        --out benchmarks/data/chairs2_cycles.npz
    python scripts/cycles_reference.py --verify     # check DESIGN.md's light conventions

The bake: Cycles DIFFUSE, pass_filter {DIRECT, INDIRECT} (no COLOR) into a CORNER-domain
FLOAT_COLOR attribute (target VERTEX_COLORS), so the stored value is E/pi (W/m^2/sr);
max_bounces = diffuse_bounces = 64, no clamping, no denoising, no adaptive sampling, CPU.
Corner values are averaged per vertex.

Output ``.npz`` layout (``name`` = object name, ``V`` its vertex count):

=========================  ==========  ===================================================
key                        shape/dtype meaning
=========================  ==========  ===================================================
objects                    (k,) str    object names, in the description's order
value/<name>               (V,3) f8    per-vertex E/pi, RGB (mean of the vertex's corners;
                                       'chairs2': a vertex is a face corner, see
                                       :func:`scene_by_name`)
position/<name>            (V,3) f8    vertex positions, world space
samples, seed, seconds     ()          reference bake: samples, Cycles seed, wall seconds
grid, threads, blender     ()          scene grid, Cycles threads, Blender version string
ladder_samples             (j,) i8     (with --ladder) sample counts 16, 64, 256, 1024
ladder_seeds               (j,) i8     their seeds (distinct from the reference's)
ladder_seconds             (j,) f8     their bake wall seconds
ladder_rms_rel_err         (j,) f8     RMS over (vertex, channel) with ref > 1e-6 of
                                       |a - ref| / ref
ladder_rms_rel_err_noisefree (j,) f8   the same with the reference's own noise removed,
                                       assuming error^2 = k (1/n + 1/N)
samples_for_5pct           ()  f8      k / 0.05^2: samples Cycles needs for 5 % RMS error
seconds_for_5pct           ()  f8      that, times the ladder's seconds per sample
                                       (fitted on the two largest ladder bakes)
=========================  ==========  ===================================================
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:                       # as tests/conftest.py: `import scenes`
    sys.path.insert(0, ROOT)

import bpy  # noqa: E402

from scenes.blender_build import build  # noqa: E402
from scenes.cornell import cornell_box, grid_quad  # noqa: E402
from scenes.description import MeshObject, SceneDescription, split_corners  # noqa: E402
from scenes.office import chairs_scene  # noqa: E402

ATTR = "CyclesBake"
LADDER = (16, 64, 256, 1024)


def setup_cycles(scene, samples: int, seed: int) -> None:
    """Cycles settings of the reference bake (see the module docstring)."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.seed = seed
    c.use_animated_seed = False
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.max_bounces = c.diffuse_bounces = 64
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    b = scene.render.bake
    b.target = "VERTEX_COLORS"
    b.use_pass_direct = b.use_pass_indirect = True
    b.use_pass_color = False


def new_scene(desc: SceneDescription) -> dict:
    """Empty file, then ``desc`` built into it; a CORNER FLOAT_COLOR attribute per mesh."""
    bpy.ops.wm.read_homefile(use_empty=True)
    objs = build(desc)
    for o in desc.objects:
        me = objs[o.name].data
        me.color_attributes.active_color = me.color_attributes.new(ATTR, "FLOAT_COLOR",
                                                                  "CORNER")
    return objs


def bake(desc: SceneDescription, objs: dict, samples: int, seed: int
         ) -> tuple[dict[str, np.ndarray], float]:
    """Bake every mesh of ``desc``; return ({name: (V,3) per-vertex E/pi}, seconds)."""
    scene = bpy.context.scene
    setup_cycles(scene, samples, seed)
    meshes = [objs[o.name] for o in desc.objects]
    bpy.context.view_layer.update()
    for ob in scene.objects:
        ob.select_set(ob in meshes)
    bpy.context.view_layer.objects.active = meshes[0]
    t0 = time.perf_counter()
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT"},
                        target="VERTEX_COLORS", use_clear=True)
    seconds = time.perf_counter() - t0
    out = {}
    for o, ob in zip(desc.objects, meshes):
        me = ob.data
        col = np.empty(len(me.loops) * 4, dtype=np.float32)
        me.color_attributes[ATTR].data.foreach_get("color", col)
        vi = np.empty(len(me.loops), dtype=np.int64)
        me.loops.foreach_get("vertex_index", vi)
        n = np.bincount(vi, minlength=len(me.vertices))
        s = np.stack([np.bincount(vi, col[c::4].astype(float), len(me.vertices))
                      for c in range(3)], axis=1)
        out[o.name] = s / np.maximum(n, 1)[:, None]
    return out, seconds


def rms_rel_err(a: dict, ref: dict) -> float:
    """RMS of |a - ref| / ref over all (vertex, channel) with ref > 1e-6."""
    x = np.concatenate([a[k].ravel() for k in ref])
    b = np.concatenate([ref[k].ravel() for k in ref])
    m = b > 1e-6
    return float(np.sqrt(np.mean(((x[m] - b[m]) / b[m]) ** 2)))


def image_bake(scene, objs: dict, images: dict, samples: int, seed: int) -> tuple[dict, float]:
    """Cycles' IMAGE_TEXTURES bake (DIFFUSE, DIRECT + INDIRECT, no COLOR = E/pi) of the
    objects ``objs`` {name: object} into new float images of the sizes of ``images``
    {name: image}, through each object's active UV map. Returns ({name: (h, w) f8 mean of
    RGB}, seconds); the images are removed again."""
    setup_cycles(scene, samples, seed)
    scene.render.bake.target = "IMAGE_TEXTURES"
    scene.render.bake.margin = 0
    made, nodes = {}, []
    for name, ob in objs.items():
        w, h = images[name].size
        made[name] = bpy.data.images.new(f"cycles {name} {samples} {seed}", w, h,
                                         float_buffer=True)
        nt = ob.data.materials[0].node_tree
        node = nt.nodes.new("ShaderNodeTexImage")
        node.image = made[name]
        nt.nodes.active = node
        nodes.append((nt, node))
    for ob in scene.objects:
        ob.select_set(ob.name in objs)
    bpy.context.view_layer.objects.active = next(iter(objs.values()))
    t0 = time.perf_counter()
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT"},
                        target="IMAGE_TEXTURES", use_clear=True)
    secs = time.perf_counter() - t0
    out = {}
    for name, img in made.items():
        a = np.empty(img.size[0] * img.size[1] * 4, np.float32)
        img.pixels.foreach_get(a)
        out[name] = a.reshape(img.size[1], img.size[0], 4)[..., :3].mean(2).astype(float)
        bpy.data.images.remove(img)
    for nt, node in nodes:
        nt.nodes.remove(node)
    return out, secs


def texel_masks(covered, ref) -> tuple:
    """The texels a lightmap is compared on against Cycles' image bake ``ref`` (h, w):
    (baked, inner). ``baked``: covered by our raster (``covered`` (h, w) bool, texel
    centres on a triangle) and by Cycles. xatlas's bilinear packing puts chart edges on
    texel centres, which Cycles skips (it shifts UVs by -0.001 texel): such texels stay 0
    in its image. ``inner``: baked texels whose 8 neighbours are baked too and that are not
    in the dark (< 10 % of the mean): Cycles averages the texel's square (sub-texel
    jitter), a lightmap stores the centre's value, so texels at chart edges (contact
    lines, corners) differ by construction."""
    baked = covered & (ref > 0)
    h, w = baked.shape
    pad = np.pad(baked, 1)
    inner = baked.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inner &= pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    inner &= ref > 0.1 * ref[baked].mean()
    return baked, inner


def scene_by_name(name: str, grid: int) -> SceneDescription:
    """'cornell': the Cornell box (``grid``); 'chairs2': the localisation benchmark's two
    chairs (``chairs_scene(2, seed=2)``) with every face corner its own vertex
    (:func:`scenes.description.split_corners`): their vertices join faces of unlike
    normals, and Blender's vertex bake evaluates a shared vertex on one face only."""
    if name == "cornell":
        return cornell_box(grid)
    if name == "chairs2":
        return split_corners(chairs_scene(2, seed=2))
    raise SystemExit(f"unknown scene {name!r} (known: cornell, chairs2)")


def run_reference(args) -> None:
    desc = scene_by_name(args.scene, args.grid)
    objs = new_scene(desc)
    ref, secs = bake(desc, objs, args.samples, seed=0)
    print(f"reference: {args.samples} samples, {secs:.1f} s", flush=True)
    data = dict(objects=np.array([o.name for o in desc.objects]), samples=args.samples,
                seed=0, seconds=secs, grid=args.grid,
                threads=bpy.context.scene.render.threads, blender=bpy.app.version_string)
    for o in desc.objects:
        data[f"value/{o.name}"] = ref[o.name]
        data[f"position/{o.name}"] = o.vertices
    if args.ladder:
        ls, lt, le = [], [], []
        for i, n in enumerate(LADDER):
            vals, t = bake(desc, objs, n, seed=1 + i)
            e = rms_rel_err(vals, ref)
            ls.append(n), lt.append(t), le.append(e)
            print(f"ladder: {n:5d} samples, {t:7.1f} s, RMS relative error {e:.4f}",
                  flush=True)
        ls, lt, le = np.array(ls), np.array(lt), np.array(le)
        k = le ** 2 / (1.0 / ls + 1.0 / args.samples)        # error^2 = k (1/n + 1/N)
        n5 = float(np.median(k)) / 0.05 ** 2
        per_sample = (lt[-1] - lt[-2]) / (ls[-1] - ls[-2])
        t5 = lt[-1] + per_sample * (n5 - ls[-1])
        data.update(ladder_samples=ls, ladder_seeds=np.arange(1, 1 + len(LADDER)),
                    ladder_seconds=lt, ladder_rms_rel_err=le,
                    ladder_rms_rel_err_noisefree=np.sqrt(k / ls),
                    samples_for_5pct=n5, seconds_for_5pct=t5)
        print(f"noise-free RMS error: {np.round(np.sqrt(k / ls), 4).tolist()}; "
              f"5 % needs ~{n5:.0f} samples, ~{t5:.1f} s", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    np.savez_compressed(args.out, **data)
    print(f"wrote {args.out} ({os.path.getsize(args.out) / 1e6:.2f} MB)")


# --- convention checks (DESIGN.md, "Physical conventions") ----------------------------------

def _plane(n: int = 16) -> MeshObject:
    v, f = grid_quad((-1, -1, 0), (2, 0, 0), (0, 2, 0), n)
    return MeshObject("plane", v, f, rho=(0.8, 0.8, 0.8))


def _area_irradiance(p, h: float, sx: float, sy: float, L, ellipse=False, m=400):
    """E/pi at points ``p`` (n,3) (normal +z) from an emitter of radiance ``L`` (3,) facing
    down at height ``h`` centred over the origin: an sx x sy rectangle or its inscribed
    ellipse; midpoint quadrature on m x m cells."""
    u, v = np.meshgrid((np.arange(m) + 0.5) / m - 0.5, (np.arange(m) + 0.5) / m - 0.5)
    keep = (u ** 2 + v ** 2 <= 0.25).ravel() if ellipse else np.ones(u.size, bool)
    q = np.column_stack([u.ravel() * sx, v.ravel() * sy, np.full(u.size, h)])[keep]
    d = q[None] - p[:, None]
    r2 = (d ** 2).sum(-1)
    g = (d[..., 2] ** 2 / r2 / r2).sum(1) * sx * sy / m ** 2   # cos_recv = cos_light = dz/r
    return g[:, None] * np.asarray(L, float) / np.pi


def _pointlike(p, P, h=1.0, R=0.0, color=(1, 1, 1), spot=None):
    """E/pi from DESIGN.md's point/spot rule at (0, 0, h), spot axis -z."""
    d = np.array([0.0, 0.0, h]) - p
    r2 = (d ** 2).sum(1)
    cos = d[:, 2] / np.sqrt(r2)                   # receiver cos = spot's cos(alpha)
    mask = np.ones(len(p))
    if spot is not None:
        size, blend = spot
        ch = np.cos(size / 2)
        x = np.clip((cos - ch) / ((1 - ch) * blend), 0, 1)
        mask = np.where(cos > ch, x * x * (3 - 2 * x), 0.0)
    E = P / (4 * np.pi) * cos / (r2 + R * R) * mask
    return E[:, None] * np.asarray(color, float) / np.pi


def verify(samples: int) -> None:
    """Bake a plane (2 x 2 m, 16 x 16 grid, normal +z) under single lights and compare with
    DESIGN.md's conventions; print baked / expected over the vertices where expected > 1 %
    of its maximum."""
    P, c3 = 100.0, (1.0, 0.5, 0.25)
    cases = [
        ("POINT r=0 (I = P/4pi, E = I cos/r^2)",
         dict(kind="POINT", position=(0, 0, 1), energy=P, radius=0.0),
         lambda p: _pointlike(p, P)),
        ("POINT r=0, colour, exposure 1",
         dict(kind="POINT", position=(0, 0, 1), energy=P, radius=0.0, color=c3, exposure=1.0),
         lambda p: _pointlike(p, 2 * P, color=c3)),
        ("POINT r=0.25 soft falloff (E = I cos/(r^2+R^2))",
         dict(kind="POINT", position=(0, 0, 1), energy=P, radius=0.25, soft_falloff=True),
         lambda p: _pointlike(p, P, R=0.25)),
        ("SPOT r=0 size 90deg blend 0.5 (smoothstep, I = P/4pi)",
         dict(kind="SPOT", position=(0, 0, 1), energy=P, radius=0.0,
              spot_size=float(np.radians(90.0)), spot_blend=0.5),
         lambda p: _pointlike(p, P, spot=(np.radians(90.0), 0.5))),
        ("SUN 30deg, strength 3, angle 0 (E = S cos)",
         dict(kind="SUN", direction=(np.sin(np.pi / 6), 0, -np.cos(np.pi / 6)), energy=3.0,
              angle=0.0),
         lambda p: np.full((len(p), 3), 3.0 * np.cos(np.pi / 6) / np.pi)),
        ("AREA square 0.5, normalize (L = P/(pi A))",
         dict(kind="AREA", position=(0, 0, 1), energy=P, shape="SQUARE", size=0.5),
         lambda p: _area_irradiance(p, 1.0, 0.5, 0.5, [P / (np.pi * 0.25)] * 3)),
        ("AREA square 0.5, normalize off (L = P/pi)",
         dict(kind="AREA", position=(0, 0, 1), energy=10.0, shape="SQUARE", size=0.5,
              normalize=False),
         lambda p: _area_irradiance(p, 1.0, 0.5, 0.5, [10.0 / np.pi] * 3)),
        ("AREA rectangle 0.6 x 0.3, colour, exposure 1",
         dict(kind="AREA", position=(0, 0, 1), energy=P, shape="RECTANGLE", size=0.6,
              size_y=0.3, color=c3, exposure=1.0),
         lambda p: _area_irradiance(p, 1.0, 0.6, 0.3, 2 * P * np.array(c3) / (np.pi * 0.18))),
        ("AREA disk 0.5 (A = pi size^2/4)",
         dict(kind="AREA", position=(0, 0, 1), energy=P, shape="DISK", size=0.5),
         lambda p: _area_irradiance(p, 1.0, 0.5, 0.5, [P / (np.pi * np.pi * 0.25 / 4)] * 3,
                                    ellipse=True)),
        ("AREA ellipse 0.6 x 0.3 (A = pi size size_y/4)",
         dict(kind="AREA", position=(0, 0, 1), energy=P, shape="ELLIPSE", size=0.6,
              size_y=0.3),
         lambda p: _area_irradiance(p, 1.0, 0.6, 0.3, [P / (np.pi * np.pi * 0.18 / 4)] * 3,
                                    ellipse=True)),
        ("Emission S=20, square 0.5 facing away (two-sided)", None,
         lambda p: _area_irradiance(p, 1.0, 0.5, 0.5, [20.0] * 3)),
    ]
    for name, light, expected in cases:
        objs_ = [_plane()]
        if light is None:                           # emitter faces +z, away from the plane
            v, f = grid_quad((-0.25, -0.25, 1.0), (0.5, 0, 0), (0, 0.5, 0), 1)
            objs_.append(MeshObject("emitter", v, f, rho=(0, 0, 0), emission=(20, 20, 20)))
        desc = SceneDescription(objs_, [light] if light else [])
        objs = new_scene(desc)
        vals, secs = bake(desc, objs, samples, seed=0)
        p = desc.objects[0].vertices
        e = expected(p)
        m = e > 0.01 * e.max()
        ratio = vals["plane"][m] / e[m]
        centre = np.argmin(np.linalg.norm(p[:, :2], axis=1))
        print(f"{name}: {samples} spp {secs:.2f} s | baked/expected centre "
              f"{np.round(vals['plane'][centre] / e[centre], 4).tolist()}, all: mean "
              f"{ratio.mean():.4f} min {ratio.min():.4f} max {ratio.max():.4f} "
              f"| elsewhere max |baked - expected| / max expected: "
              f"{np.abs(vals['plane'] - e)[~m].max(initial=0) / e.max():.1e}",
              flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="cornell")
    ap.add_argument("--grid", type=int, default=32)
    ap.add_argument("--samples", type=int, default=4096)
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "data",
                                                  "cornell_cycles.npz"))
    ap.add_argument("--ladder", action="store_true",
                    help=f"also bake at {LADDER} samples and store time and error")
    ap.add_argument("--verify", action="store_true",
                    help="check the light conventions on a plane instead")
    args = ap.parse_args(argv)
    if args.verify:
        verify(args.samples)
    else:
        run_reference(args)


if __name__ == "__main__":
    main()
