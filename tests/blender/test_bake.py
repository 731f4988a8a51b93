"""bpy.ops.radiosity.bake() and the write-back: the attribute, ownership, failures.

Everything runs against the installed zip (``addon`` fixture) and the real ``bpy``.
"""
from __future__ import annotations

import hashlib
import importlib
import json

import bpy
import numpy as np
import pytest


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def _sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()




needs_solver = pytest.mark.usefixtures("solver")




def grid_plane(name, size=2.0, cuts=4, location=(0, 0, 0)):
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=cuts, y_subdivisions=cuts, size=size,
                                    location=location)
    ob = bpy.context.object
    ob.name = name
    ob.data.name = name
    return ob


def point_light(location=(0, 0, 2), energy=100.0):
    ld = bpy.data.lights.new("Lamp", 'POINT')
    ld.energy = energy
    ld.shadow_soft_size = 0.0
    ob = bpy.data.objects.new("Lamp", ld)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    return ob


def corner_positions(ob) -> np.ndarray:
    me = ob.data
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    vi = np.empty(len(me.loops), dtype=np.int32)
    me.loops.foreach_get("vertex_index", vi)
    return co.reshape(-1, 3)[vi]


def colours(me, name) -> np.ndarray:
    attr = me.color_attributes[name]
    out = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color", out)
    return out.reshape(-1, 4)


def test_written_attribute_survives_save_and_reload(addon, clean_scene, tmp_path):
    """write_attributes() stores exactly the given per-corner values, as a CORNER
    FLOAT_COLOR attribute that is active and the render colour, and they come back from
    disk unchanged."""
    extract = _mod(addon, "blender.extract")
    write = _mod(addon, "blender.write")
    ob = grid_plane("Floor")
    ob.location = (1.0, 2.0, 3.0)
    ob.rotation_euler = (0.3, 0.2, 0.1)
    point_light()
    ex = extract.extract(bpy.context.evaluated_depsgraph_get(), clean_scene)
    assert [t.mesh.name for t in ex.targets] == ["Floor"]
    # a value that identifies each corner: its world position
    values = ex.scene.triangles.copy()
    write.write_attributes(ex, values, "Radiosity")

    me = ob.data
    attr = me.color_attributes["Radiosity"]
    assert (attr.domain, attr.data_type) == ('CORNER', 'FLOAT_COLOR')
    assert me.color_attributes.active_color_name == "Radiosity"
    assert me.color_attributes[me.color_attributes.render_color_index].name == "Radiosity"
    mw = np.array(ob.matrix_world)
    world = corner_positions(ob) @ mw[:3, :3].T + mw[:3, 3]
    got = colours(me, "Radiosity")
    np.testing.assert_allclose(got[:, :3], world, rtol=0, atol=1e-5)
    np.testing.assert_array_equal(got[:, 3], 1.0)

    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    me2 = bpy.data.objects["Floor"].data
    np.testing.assert_array_equal(colours(me2, "Radiosity"), got)
    assert me2.color_attributes.active_color_name == "Radiosity"
    assert list(me2[write.OWNER_KEY]) == ["Radiosity"]


def test_failed_bake_no_lights_changes_nothing(addon, clean_scene, tmp_path):
    """No lights and no emitters: ERROR report, CANCELLED, and the data is exactly as it
    was: a copy saved after the failed bake is byte-for-byte the copy saved before it, the
    file on disk is untouched, and no report file appears."""
    grid_plane("Floor")
    clean_scene.radiosity.report_path = str(tmp_path / "report.json")
    path = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    on_disk = _sha(path)
    before = str(tmp_path / "before.blend")
    bpy.ops.wm.save_as_mainfile(filepath=before, copy=True)

    with pytest.raises(RuntimeError, match="no lights and no emissive"):
        bpy.ops.radiosity.bake()

    after = str(tmp_path / "after.blend")
    bpy.ops.wm.save_as_mainfile(filepath=after, copy=True)
    assert _sha(after) == _sha(before)
    assert _sha(path) == on_disk
    assert not (tmp_path / "report.json").exists()
    assert len(bpy.data.objects["Floor"].data.color_attributes) == 0


def test_nothing_to_bake_is_an_error(addon, clean_scene):
    ob = grid_plane("Floor")
    ob.radiosity.participation = 'OCCLUDER'
    point_light()
    with pytest.raises(RuntimeError, match="nothing to bake"):
        bpy.ops.radiosity.bake()
    assert len(ob.data.color_attributes) == 0


def test_user_attribute_of_the_same_name_is_never_replaced(addon, clean_scene):
    ob = grid_plane("Floor")
    point_light()
    mine = ob.data.color_attributes.new("Radiosity", 'BYTE_COLOR', 'POINT')
    mine.data.foreach_set("color", np.full(len(mine.data) * 4, 0.5, dtype=np.float32))
    with pytest.raises(RuntimeError, match="did not create"):
        bpy.ops.radiosity.bake()
    attr = ob.data.color_attributes["Radiosity"]
    assert (attr.domain, attr.data_type) == ('POINT', 'BYTE_COLOR')
    assert len(ob.data.color_attributes) == 1
    assert "radiosity_baker_attributes" not in ob.data


def test_rebake_replaces_only_its_own_attribute(addon, clean_scene):
    """A second write replaces the bake's attribute; the user's own attributes stay
    bit-for-bit, and the user's active colour is the only other thing that changes."""
    extract = _mod(addon, "blender.extract")
    write = _mod(addon, "blender.write")
    ob = grid_plane("Floor")
    point_light()
    user = ob.data.color_attributes.new("Paint", 'FLOAT_COLOR', 'CORNER')
    paint = np.random.default_rng(1).random(len(user.data) * 4).astype(np.float32)
    user.data.foreach_set("color", paint)
    uv_before = len(ob.data.uv_layers)
    n_attr_before = len(ob.data.attributes)
    for k in (1.0, 2.0):
        ex = extract.extract(bpy.context.evaluated_depsgraph_get(), clean_scene)
        write.write_attributes(ex, np.full((ex.scene.n_triangles, 3, 3), k), "Radiosity")
    me = ob.data
    assert [a.name for a in me.color_attributes] == ["Paint", "Radiosity"]
    assert len(me.attributes) == n_attr_before + 1
    assert len(me.uv_layers) == uv_before
    np.testing.assert_array_equal(colours(me, "Paint").ravel(), paint)
    np.testing.assert_array_equal(colours(me, "Radiosity")[:, :3], 2.0)


def test_linked_library_mesh_is_an_error(addon, clean_scene, tmp_path):
    lib_path = str(tmp_path / "lib.blend")
    grid_plane("LibFloor")
    bpy.ops.wm.save_as_mainfile(filepath=lib_path)
    bpy.ops.wm.read_homefile(use_empty=True)
    with bpy.data.libraries.load(lib_path, link=True) as (src, dst):
        dst.objects = ["LibFloor"]
    bpy.context.scene.collection.objects.link(dst.objects[0])
    point_light()
    with pytest.raises(RuntimeError, match="linked from .* read-only"):
        bpy.ops.radiosity.bake()
    # as an occluder it is fine to have it in the scene (nothing to bake, though)
    assert dst.objects[0].data.library is not None


def test_multi_user_mesh_gets_the_mean_of_its_users(addon, clean_scene):
    extract = _mod(addon, "blender.extract")
    write = _mod(addon, "blender.write")
    a = grid_plane("A")
    b = bpy.data.objects.new("B", a.data)
    b.location = (0, 0, 4)
    clean_scene.collection.objects.link(b)
    point_light(location=(0, 0, 2))
    ex = extract.extract(bpy.context.evaluated_depsgraph_get(), clean_scene)
    assert len(ex.targets) == 1 and sorted(ex.targets[0].users) == ["A", "B"]
    values = np.repeat(ex.scene.triangles[:, :, 2:3], 3, axis=2)  # z: 0 for A, 4 for B
    write.write_attributes(ex, values, "Radiosity")
    np.testing.assert_allclose(colours(a.data, "Radiosity")[:, :3], 2.0, atol=1e-6)


@needs_solver
def test_bake_operator_end_to_end(addon, clean_scene, tmp_path):
    """The real solver through the operator: attribute, report, and a lit plane."""
    ob = grid_plane("Floor", cuts=8)
    point_light(location=(0, 0, 2), energy=100.0)
    props = clean_scene.radiosity
    props.output = 'IRRADIANCE'
    props.quality = 'MEDIUM'
    props.report_path = str(tmp_path / "r.json")
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    got = colours(ob.data, "Radiosity")[:, :3]
    # point light, radius 0: E/pi = P/(4 pi) cos / r^2 / pi, below the light: 100/(4 pi^2 4)
    pos = corner_positions(ob)
    r2 = (pos ** 2).sum(1) + 4.0
    expected = 100.0 / (4 * np.pi) * (2.0 / np.sqrt(r2)) / r2 / np.pi
    assert abs(got.mean() / expected.mean() - 1) < 0.03
    report = json.load(open(tmp_path / "r.json"))
    assert set(report["phases"]) >= {"extract", "cluster", "localise", "link", "solve",
                                     "write"}
    assert set(report["counts"]) >= {"input_triangles", "clusters", "elements", "links",
                                     "rays"}
    assert report["counts"]["input_triangles"] == 2 * 8 * 8
    assert report["method"] == "LOCALISED" and report["settings"]["bf_epsilon"] > 0
    path = str(tmp_path / "b.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    np.testing.assert_array_equal(colours(bpy.data.objects["Floor"].data, "Radiosity")[:, :3],
                                  got)


def test_scene_settings_to_solver_settings(addon, clean_scene):
    props_mod = _mod(addon, "properties")
    SolverSettings = _mod(addon, "solver").SolverSettings
    props = clean_scene.radiosity
    assert (props.target, props.output, props.attribute_name, props.method,
            props.recursion_depth, props.quality) == ('VERTEX_COLORS', 'RADIANCE',
                                                      "Radiosity", 'LOCALISED', 1, 'MEDIUM')
    props.seed = 7
    props.quality = 'HIGH'
    high = SolverSettings.preset("HIGH")
    s = props_mod.solver_settings(props)
    assert s == SolverSettings.preset("HIGH", seed=7, **{
        k: v for k, v in dict(method='LOCALISED', recursion_depth=1, use_lod=False).items()
        if k in {f.name for f in __import__("dataclasses").fields(SolverSettings)}})
    # the preset's thresholds are shown in the expert fields
    assert props.shadow_rays == high.shadow_rays
    assert props.bf_epsilon == pytest.approx(high.bf_epsilon, rel=1e-6)
    # editing a threshold by hand switches to CUSTOM, and CUSTOM uses the fields
    props.shadow_rays = 3
    assert props.quality == 'CUSTOM'
    props.bf_epsilon = 0.02
    props.link_epsilon = 0.001
    s = props_mod.solver_settings(props)
    assert (s.shadow_rays, s.seed) == (3, 7)
    assert s.bf_epsilon == pytest.approx(0.02, rel=1e-6)
    assert s.link_eps == pytest.approx(0.001, rel=1e-6)
    with pytest.raises(__import__("dataclasses").FrozenInstanceError):
        s.seed = 1
    bpy.ops.mesh.primitive_plane_add()
    o = bpy.context.object.radiosity
    assert (o.participation, o.role) == ('BAKE', 'AUTO')


def test_every_property_has_a_tooltip_and_the_panel_is_registered(addon):
    props_mod = _mod(addon, "properties")
    for cls in props_mod.classes:
        for p in cls.bl_rna.properties:
            if p.identifier in ("rna_type", "name"):
                continue
            assert p.description, f"{cls.__name__}.{p.identifier} has no tooltip"
    panel = getattr(bpy.types, "RADIOSITY_PT_bake")
    assert panel.bl_context == "render"
    assert hasattr(bpy.types, "RADIOSITY_OT_bake")
    assert bpy.types.RADIOSITY_OT_bake.bl_idname == "radiosity.bake"
    assert {'REGISTER', 'UNDO'} <= set(bpy.types.RADIOSITY_OT_bake.bl_options)


def test_solver_error_is_reported_and_nothing_written(addon, clean_scene):
    """A scene the solver rejects (a NaN vertex) is an ERROR report, not a traceback."""
    ob = grid_plane("Floor")
    good = grid_plane("Good", location=(0, 0, -1))
    point_light()
    ob.data.vertices[0].co = (float("nan"), 0.0, 0.0)
    with pytest.raises(RuntimeError, match="non-finite"):
        bpy.ops.radiosity.bake()
    assert len(ob.data.color_attributes) == 0 and len(good.data.color_attributes) == 0


@needs_solver
def test_radiance_is_reflectance_times_irradiance(addon, clean_scene, capfd):
    """Output RADIANCE = rho E/pi on a non-emitting surface; IRRADIANCE = E/pi; and the
    background bake prints progress lines."""
    ob = grid_plane("Floor", cuts=4)
    mat = bpy.data.materials.new("Grey")
    bsdf = next(n for n in mat.node_tree.nodes if n.type == 'BSDF_PRINCIPLED')
    bsdf.inputs["Base Color"].default_value = (0.5, 0.25, 0.75, 1.0)
    ob.data.materials.append(mat)
    point_light()
    props = clean_scene.radiosity
    props.quality = 'DRAFT'
    props.output = 'IRRADIANCE'
    bpy.ops.radiosity.bake()
    irr = colours(ob.data, "Radiosity")[:, :3].copy()
    props.output = 'RADIANCE'
    bpy.ops.radiosity.bake()
    rad = colours(ob.data, "Radiosity")[:, :3]
    np.testing.assert_allclose(rad, irr * np.array([0.5, 0.25, 0.75]), rtol=1e-5)
    assert irr.min() > 0
    if bpy.app.background:
        out = capfd.readouterr().out
        assert "Radiosity: extract" in out and "Radiosity: write" in out


@needs_solver
def test_localised_method_bakes_through_the_operator(addon, clean_scene, tmp_path):
    """method='LOCALISED' runs the localised solve: a box on a floor is one detached
    cluster, and the floor's light matches the hierarchical bake of the same scene."""
    floor = grid_plane("Floor", size=6.0, cuts=12)
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.8, 0.3, 0.25))
    point_light(location=(0, 0, 2), energy=200.0)
    props = clean_scene.radiosity
    props.output = 'IRRADIANCE'
    props.quality = 'DRAFT'
    got = {}
    for method in ('HIERARCHICAL', 'LOCALISED'):
        props.method = method
        props.report_path = str(tmp_path / f"{method}.json")
        assert bpy.ops.radiosity.bake() == {'FINISHED'}
        got[method] = colours(floor.data, "Radiosity")[:, :3].copy()
    report = json.load(open(tmp_path / "LOCALISED.json"))
    assert report["method"] == "LOCALISED" and report["counts"]["clusters"] == 1
    assert np.isfinite(got['LOCALISED']).all()
    assert abs(got['LOCALISED'].mean() / got['HIERARCHICAL'].mean() - 1) < 0.02


@needs_solver
def test_undo_after_a_bake_restores_the_scene(addon, clean_scene):
    """One undo step takes the bake back: the attribute is gone, the mesh as it was. (From
    a script Blender pushes no undo step for an operator; the UI pushes one after every
    UNDO operator, as this test does by hand.)"""
    floor = grid_plane("Floor", cuts=4)
    point_light(location=(0, 0, 2))
    clean_scene.radiosity.quality = 'DRAFT'
    before = corner_positions(floor).copy()
    assert bpy.ops.ed.undo_push(message="before bake") == {'FINISHED'}
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    assert "Radiosity" in bpy.data.objects["Floor"].data.color_attributes
    assert bpy.ops.ed.undo_push(message="Bake Radiosity") == {'FINISHED'}
    assert bpy.ops.ed.undo() == {'FINISHED'}
    me = bpy.data.objects["Floor"].data
    assert "Radiosity" not in me.color_attributes and len(me.color_attributes) == 0
    np.testing.assert_array_equal(corner_positions(bpy.data.objects["Floor"]), before)


def test_a_bake_whose_workers_get_stuck_finishes_and_says_so(addon, clean_scene, tmp_path,
                                                             monkeypatch):
    """Two boxes far apart are two clusters, solved in forked workers. Workers that hang
    (as on a lock of one of Blender's threads that the fork copied held) are replaced by
    Blender's own process after STALL_SECONDS: the bake writes the colours a normal bake
    writes, and its report says what happened."""
    import threading
    parallel = _mod(addon, "solver.parallel")
    floor = grid_plane("Floor", size=8.0, cuts=8)
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(-2.5, 0.0, 0.25))
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(2.5, 0.0, 0.25))
    point_light(location=(0, 0, 2), energy=200.0)
    props = clean_scene.radiosity
    props.output, props.quality, props.method = 'IRRADIANCE', 'DRAFT', 'LOCALISED'
    props.report_path = str(tmp_path / "normal.json")
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    normal = json.load(open(tmp_path / "normal.json"))
    assert normal["counts"]["clusters"] == 2
    want = colours(floor.data, "Radiosity").copy()
    monkeypatch.setattr(parallel, "_serve", lambda conn: threading.Event().wait())
    monkeypatch.setattr(parallel, "STALL_SECONDS", 1.0)
    props.report_path = str(tmp_path / "stuck.json")
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    report = json.load(open(tmp_path / "stuck.json"))
    assert not any("worker" in w for w in normal["warnings"])
    assert [w for w in report["warnings"] if "worker process(es) stopped" in w]
    np.testing.assert_array_equal(colours(floor.data, "Radiosity"), want)
