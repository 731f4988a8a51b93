"""The ``radiosity_bake`` command-line handler, called as ``run(argv)`` with the bpy module
(the same function ``blender --background --command radiosity_bake -- ...`` calls)."""
from __future__ import annotations

import hashlib
import importlib
import json

import bpy
import numpy as np


def _cli(addon):
    return importlib.import_module(f"{addon.__name__}.operators.cli")


def _sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _save_scene(path, lit=True, name="Floor"):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2)
    bpy.context.object.name = name
    if lit:
        ld = bpy.data.lights.new("Lamp", 'POINT')
        ld.energy = 100.0
        ob = bpy.data.objects.new("Lamp", ld)
        ob.location = (0, 0, 2)
        bpy.context.scene.collection.objects.link(ob)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)


def test_cli_command_is_registered(addon):
    assert _cli(addon)._handle is not None


def test_missing_file_fails_with_one_line_reason(addon, clean_scene, tmp_path, capsys):
    code = _cli(addon).run([str(tmp_path / "nope.blend"), "--output", str(tmp_path / "o.blend")])
    assert code != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.blend" in err[0] and "not found" in err[0]
    assert not (tmp_path / "o.blend").exists()


def test_usage_errors(addon, clean_scene, tmp_path, capsys):
    cli = _cli(addon)
    a, b = str(tmp_path / "a.blend"), str(tmp_path / "b.blend")
    assert cli.run([a, b, "--output", "x.blend"]) == 2
    assert cli.run([a]) == 2  # no destination
    assert cli.run(["--bogus"]) == 2
    capsys.readouterr()


def test_no_lights_fails_and_leaves_the_file(addon, clean_scene, tmp_path, capsys):
    src = tmp_path / "dark.blend"
    _save_scene(src, lit=False)
    before = _sha(src)
    code = _cli(addon).run([str(src), "--in-place", "--report", str(tmp_path / "r.json")])
    assert code == 1
    err = capsys.readouterr().err
    assert "FAILED" in err and "no lights" in err
    assert _sha(src) == before
    doc = json.load(open(tmp_path / "r.json"))
    assert doc["files"][0]["ok"] is False and "no lights" in doc["files"][0]["error"]


def test_cli_bakes_a_saved_file(addon, clean_scene, tmp_path, solver):
    src = tmp_path / "scene.blend"
    _save_scene(src)
    before = _sha(src)
    out = tmp_path / "out" / "baked.blend"
    # as Blender calls it: everything after the command's name, the usage's "--" included
    code = _cli(addon).run(["--", "--quality", "DRAFT", str(src), "--output", str(out),
                            "--report", str(tmp_path / "r.json")])
    assert code == 0
    assert _sha(src) == before  # the input is not touched
    report = json.load(open(tmp_path / "r.json"))
    assert set(report["phases"]) >= {"extract", "cluster", "localise", "link", "solve",
                                     "write"}
    assert report["counts"]["input_triangles"] == 2 * 6 * 6
    bpy.ops.wm.open_mainfile(filepath=str(out))
    me = bpy.data.objects["Floor"].data
    attr = me.color_attributes["Radiosity"]
    col = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", col)
    assert (col.reshape(-1, 4)[:, :3] > 0).all()
    assert bpy.context.scene.radiosity.quality == 'DRAFT'


def test_cli_several_files_to_a_folder(addon, clean_scene, tmp_path, solver, capsys):
    srcs = [tmp_path / "a.blend", tmp_path / "b.blend", tmp_path / "dark.blend"]
    _save_scene(srcs[0], name="A")
    _save_scene(srcs[1], name="B")
    _save_scene(srcs[2], lit=False)
    out = tmp_path / "baked"
    code = _cli(addon).run([*map(str, srcs), "--output-dir", str(out), "--quality", "DRAFT",
                            "--report", str(tmp_path / "r.json")])
    assert code == 1  # one of three failed; the others are still baked
    assert (out / "a.blend").exists() and (out / "b.blend").exists()
    assert not (out / "dark.blend").exists()
    doc = json.load(open(tmp_path / "r.json"))
    assert [f["ok"] for f in doc["files"]] == [True, True, False]
    assert "dark.blend" in capsys.readouterr().err
