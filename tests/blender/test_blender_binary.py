"""The real ``blender`` executable (4.2 or newer; the ``blender`` fixture): the built zip
installed with Blender's own command line into a private profile, then headless batch
bakes through ``--command radiosity_bake``, as a technical director runs them (vertex
colours, several files, lightmaps), and the same files read and baked there as in the bpy
module. Skipped, with the reason, where there is no such executable: the bpy-module tests
(test_cli.py) run the same handler, but only a real Blender passes it its arguments (the
usage's ``--`` included) and runs it in its own Python."""
from __future__ import annotations

import json
import re
from pathlib import Path

import bpy
import numpy as np

SCENE_SCRIPT = """
import bpy
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2)
bpy.context.object.name = "Floor"
if {lit}:
    ld = bpy.data.lights.new("Lamp", 'POINT')
    ld.energy = 100.0
    ob = bpy.data.objects.new("Lamp", ld)
    ob.location = (0, 0, 2)
    bpy.context.scene.collection.objects.link(ob)
bpy.ops.wm.save_as_mainfile(filepath=r"{path}")
"""
CHECK_SCRIPT = """
import bpy, sys
me = bpy.data.objects["Floor"].data
a = me.color_attributes.get("Radiosity")
ok = a is not None and a.domain == 'CORNER' and a.data_type == 'FLOAT_COLOR'
vals = [c.color[0] for c in a.data] if ok else []
print("CHECK", ok, len(vals), min(vals) if vals else -1, max(vals) if vals else -1)
sys.stdout.flush()
"""


def _save(blender, path, lit=True):
    proc = blender.run("--python-expr", SCENE_SCRIPT.format(path=path, lit=lit))
    assert proc.returncode == 0 and path.is_file(), proc.stderr


def test_batch_bake_with_the_real_binary(blender, tmp_path):
    scene = tmp_path / "scene.blend"
    _save(blender, scene)
    out, report = tmp_path / "out.blend", tmp_path / "r.json"
    proc = blender.run(str(scene), "--command", "radiosity_bake", "--", "--output",
                       str(out), "--report", str(report), "--quality", "DRAFT")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rep = json.loads(report.read_text())
    assert rep["counts"]["input_triangles"] == 72
    proc = blender.run(str(out), "--python-expr", CHECK_SCRIPT)
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("CHECK"))
    _, ok, n, lo, hi = line.split()
    assert ok == "True" and int(n) == 144 and float(lo) >= 0 and float(hi) > 0


def test_batch_bake_help_lists_the_options(blender):
    """The README's `blender --background --command radiosity_bake -- --help`."""
    proc = blender.run("--command", "radiosity_bake", "--", "--help")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for option in ("--output", "--output-dir", "--in-place", "--report", "--quality",
                   "--method"):
        assert option in proc.stdout, proc.stdout


def test_batch_bake_fails_clearly_on_a_missing_file(blender, tmp_path):
    missing = tmp_path / "missing.blend"
    proc = blender.run("--command", "radiosity_bake", "--", str(missing), "--output",
                       str(tmp_path / "o.blend"))
    assert proc.returncode != 0
    assert re.search(r"radiosity_bake: FAILED .*missing\.blend", proc.stderr)
    assert not (tmp_path / "o.blend").exists()


def test_batch_bake_of_several_files_reports_each(blender, tmp_path):
    """A night's batch: several files in one call; the one that cannot bake (no lights)
    fails with its one line and is not written, the others are baked and saved, the exit
    status says that one failed, and the report lists every file."""
    srcs = [tmp_path / "a.blend", tmp_path / "dark.blend", tmp_path / "b.blend"]
    for src in srcs:
        _save(blender, src, lit=src.name != "dark.blend")
    out, report = tmp_path / "baked", tmp_path / "r.json"
    proc = blender.run("--command", "radiosity_bake", "--", *map(str, srcs), "--output-dir",
                       str(out), "--report", str(report), "--quality", "DRAFT")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    failed = [ln for ln in proc.stderr.splitlines() if ln.startswith("radiosity_bake: FAILED")]
    assert len(failed) == 1 and "dark.blend" in failed[0] and "no lights" in failed[0]
    assert sorted(p.name for p in out.iterdir()) == ["a.blend", "b.blend"]
    doc = json.loads(report.read_text())
    assert [(f["input"], f["ok"]) for f in doc["files"]] == [(str(s), s.name != "dark.blend")
                                                            for s in srcs]
    assert all(f["report"]["counts"]["input_triangles"] == 72 for f in doc["files"] if f["ok"])



# what the extension reads from the open file (its SolverScene's arrays) into ``path``,
# run in either Blender
SCENE_ARRAYS = """
import dataclasses, importlib
import bpy, numpy as np
ex = importlib.import_module("bl_ext.user_default.radiosity_baker.blender.extract")
s = ex.extract(bpy.context.evaluated_depsgraph_get(), bpy.context.scene).scene
arrays = {f.name: np.asarray(getattr(s, f.name)) for f in dataclasses.fields(s)
          if f.name != "lights" and getattr(s, f.name) is not None}
arrays.update({"light_" + f.name: np.asarray(getattr(s.lights, f.name))
               for f in dataclasses.fields(s.lights)})
np.savez(path, **arrays)
"""


def _corner_colours():
    out = {}
    for ob in sorted(bpy.data.objects, key=lambda o: o.name):
        if ob.type == 'MESH':
            a = ob.data.color_attributes["Radiosity"]
            c = np.empty(len(a.data) * 4, np.float32)
            a.data.foreach_get("color", c)
            out[ob.name] = c.reshape(-1, 4)[:, :3]
    return out


def _rms(a: dict, b: dict) -> float:
    x, y = np.concatenate(list(a.values())), np.concatenate(list(b.values()))
    lit = y > 0.01 * y.max()
    return float(np.sqrt(np.mean(((x - y)[lit] / y[lit]) ** 2)))


def _assert_read_alike(blender, path: Path, tmp_path: Path) -> None:
    """The extension reads the same SolverScene from the file at ``path`` in the real
    Blender as in the bpy module (which it leaves open), array for array."""
    proc = blender.run(str(path), "--python-expr",
                       f"path = r'{tmp_path / 'theirs.npz'}'\n" + SCENE_ARRAYS)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bpy.ops.wm.open_mainfile(filepath=str(path))
    exec(SCENE_ARRAYS, {"path": str(tmp_path / "ours.npz")})
    a, b = np.load(tmp_path / "theirs.npz"), np.load(tmp_path / "ours.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        assert a[k].shape == b[k].shape and np.array_equal(a[k], b[k]), k


def test_the_real_blender_reads_every_light_type_as_the_bpy_module(blender, addon,
                                                                   clean_scene, tmp_path):
    """Point (with a radius too), spot with blend, sun, the four area shapes and an
    emissive mesh, made in the real Blender (4.3 has no light exposure or normalize) and
    read there and in the bpy module (5.0): the same lights, array for array."""
    scene = tmp_path / "lights.blend"
    blender.build("all_lights_scene()", scene)
    _assert_read_alike(blender, scene, tmp_path)


def test_the_real_blender_bakes_what_the_bpy_module_bakes(blender, addon, clean_scene,
                                                          tmp_path):
    """The Cornell box made and baked in the real Blender (its own Python, numpy and
    bundled wheels: Debian 13's Blender 4.3 runs Python 3.13 and numpy 2) against the bpy
    module (Blender 5.0, Python 3.11, numpy 1.26) on the same file: the extension reads
    the same scene from it, array for array, and the two bakes differ as two seeds of one
    bake do, not more: the numpy builds round differently in the last bits, which changes
    a ray budget somewhere (a HIERARCHICAL solve of this box: the same 10,294 elements and
    189,562 links in both, 1,817,339 against 1,817,409 rays), and from there the random
    draws are another seed's (measured: 1.75 % per corner, and 1.75 % between seeds 0 and
    1), while each mesh's mean agrees within 1 % (measured: 0.4 %)."""

    scene, out = tmp_path / "cornell.blend", tmp_path / "baked.blend"
    blender.build("cornell_box(8)", scene)
    proc = blender.run(str(scene), "--command", "radiosity_bake", "--", "--output", str(out),
                       "--quality", "DRAFT")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bpy.ops.wm.open_mainfile(filepath=str(out))
    theirs = _corner_colours()
    _assert_read_alike(blender, scene, tmp_path)     # and leaves the file open
    bpy.context.scene.radiosity.quality = 'DRAFT'
    baked = {}
    for seed in (0, 1):
        bpy.context.scene.radiosity.seed = seed
        assert bpy.ops.radiosity.bake() == {'FINISHED'}
        baked[seed] = _corner_colours()
    assert list(theirs) == list(baked[0]) and len(theirs) == 7
    across, seeds = _rms(theirs, baked[0]), _rms(baked[1], baked[0])
    means = {k: float(theirs[k].mean() / baked[0][k].mean() - 1) for k in theirs}
    print(f"real Blender against the bpy module: per-corner RMS {across:.4f} (seed 1 against "
          f"seed 0: {seeds:.4f}); per-mesh means", {k: round(v, 4) for k, v in means.items()})
    assert across < 1.5 * seeds
    assert max(map(abs, means.values())) < 0.01


LIGHTMAP_SCRIPT = """
import bpy
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2)
bpy.context.object.name = "Floor"
bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.2, 0.1, 0.25))
ld = bpy.data.lights.new("Lamp", 'POINT')
ld.energy = 100.0
ob = bpy.data.objects.new("Lamp", ld)
ob.location = (0, 0, 2)
bpy.context.scene.collection.objects.link(ob)
p = bpy.context.scene.radiosity
p.target, p.lightmap_resolution, p.lightmap_folder = 'LIGHTMAP', 32, r"{folder}"
bpy.ops.wm.save_as_mainfile(filepath=r"{path}")
"""
LIGHTMAP_CHECK = """
import bpy, numpy as np
for name in ("Floor", "Cube"):
    me = bpy.data.objects[name].data
    img = bpy.data.images["Lightmap " + me.name]   # an atlas per mesh, named for it
    assert img.get("radiosity_baker_lightmap")
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(-1, 4)
    on = px[:, 3] > 0
    print("LIGHTMAP", name, "RadiosityLightmap" in me.uv_layers, img.filepath_from_user(),
          int(on.sum()), float(px[on, :3].max()), bool(np.isfinite(px).all()))
"""


def test_a_lightmap_bake_with_the_real_binary(blender, tmp_path):
    """Lightmaps through the real Blender (its xatlas and embreex wheels for its own
    Python, its image writer): each mesh gets its UV map and an EXR image on disk, lit
    and finite, that the saved file refers to."""
    scene, out, maps = tmp_path / "scene.blend", tmp_path / "out.blend", tmp_path / "maps"
    proc = blender.run("--python-expr", LIGHTMAP_SCRIPT.format(folder=maps, path=scene))
    assert proc.returncode == 0 and scene.is_file(), proc.stderr
    proc = blender.run(str(scene), "--command", "radiosity_bake", "--", "--output", str(out),
                       "--quality", "DRAFT")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = blender.run(str(out), "--python-expr", LIGHTMAP_CHECK)
    lines = [ln.split() for ln in proc.stdout.splitlines() if ln.startswith("LIGHTMAP")]
    assert len(lines) == 2, proc.stdout + proc.stderr
    for _, name, has_uv, path, texels, brightest, finite in lines:
        assert has_uv == "True" and finite == "True", (name, proc.stdout)
        assert path.endswith(".exr") and Path(path).parent == maps and Path(path).is_file(), path
        assert int(texels) > 100 and float(brightest) > 0.0, (name, texels, brightest)
