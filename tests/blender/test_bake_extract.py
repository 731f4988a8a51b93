"""The adapter: mirrored objects, collection instances and modifier stacks extract (and
bake) like their applied equivalents; lights and materials give the expected parameters."""
from __future__ import annotations

import importlib
import math

import bpy
import numpy as np
import pytest
from mathutils import Matrix


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def _extract(addon, scene):
    return _mod(addon, "blender.extract").extract(bpy.context.evaluated_depsgraph_get(), scene)


def canonical(tri: np.ndarray) -> np.ndarray:
    """Triangles as a sorted (n, 9) array, each rotated (winding kept) so that its
    lexicographically smallest corner comes first: equal sets of oriented triangles give
    equal arrays whatever the order of triangles or of their corners."""
    t = np.round(np.asarray(tri, float), 5)
    keys = [tuple(c) for c in t.reshape(-1, 3)]
    order = np.argsort(np.lexsort(np.array(keys).T[::-1]))  # rank of every corner
    rank = order.reshape(-1, 3)
    first = rank.argmin(axis=1)
    idx = (first[:, None] + np.arange(3)[None, :]) % 3
    rot = np.take_along_axis(t, idx[:, :, None], axis=1).reshape(-1, 9)
    return rot[np.lexsort(rot.T[::-1])]


def light(name, kind, **kw):
    ld = bpy.data.lights.new(name, kind)
    for k, v in kw.items():
        setattr(ld, k, v)
    ob = bpy.data.objects.new(name, ld)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def add_cube(name, **kw):
    bpy.ops.mesh.primitive_cube_add(size=1, **kw)
    ob = bpy.context.object
    ob.name = ob.data.name = name
    return ob


def test_mirrored_object_extracts_like_applied(addon, clean_scene):
    """Scale (-1, 1, 1) plus rotation: same oriented triangles as the transform-applied
    copy, with normals pointing out of the (closed) mesh."""
    import bmesh
    light("Sun", 'SUN')
    a = add_cube("Mirrored", location=(1, 2, 3), rotation=(0.3, 0.5, 0.7))
    a.scale = (-1.0, 2.0, 0.5)
    # triangulated, so that applying the transform (which reverses each face's loops)
    # cannot pick the other diagonal of a quad
    bm = bmesh.new()
    bm.from_mesh(a.data)
    bmesh.ops.triangulate(bm, faces=bm.faces[:])
    bm.to_mesh(a.data)
    bm.free()
    ex = _extract(addon, clean_scene)
    tri_m = ex.scene.triangles
    n = np.cross(tri_m[:, 1] - tri_m[:, 0], tri_m[:, 2] - tri_m[:, 0])
    out = np.einsum("ij,ij->i", n, tri_m.mean(axis=1) - np.array(a.matrix_world.translation))
    assert (out > 0).all(), "mirrored object's faces point inwards"

    bpy.ops.object.select_all(action='DESELECT')
    a.select_set(True)
    bpy.context.view_layer.objects.active = a
    bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
    assert np.linalg.det(np.array(a.matrix_world)[:3, :3]) > 0
    # Applying a negative scale keeps each face's loop order, so the applied mesh faces
    # inwards; its equivalent (what Cycles renders for the mirrored object) is flipped.
    a.data.flip_normals()
    ex2 = _extract(addon, clean_scene)
    np.testing.assert_allclose(canonical(tri_m), canonical(ex2.scene.triangles), atol=2e-5)


def test_collection_instances_extract_like_real_copies(addon, clean_scene):
    light("Sun", 'SUN')
    coll = bpy.data.collections.new("Prop")
    bpy.context.scene.collection.children.link(coll)
    cube = add_cube("Box", location=(0.2, 0, 0))
    for c in cube.users_collection:
        c.objects.unlink(cube)
    coll.objects.link(cube)
    bpy.context.view_layer.layer_collection.children["Prop"].exclude = True
    mats = [Matrix.Translation((3, 0, 0)),
            Matrix.Translation((0, 4, 1)) @ Matrix.Rotation(0.6, 4, 'Z')
            @ Matrix.Diagonal((1, 1, -1, 1))]  # a mirrored instance too
    for i, m in enumerate(mats):
        e = bpy.data.objects.new(f"Inst{i}", None)
        e.instance_type = 'COLLECTION'
        e.instance_collection = coll
        e.matrix_world = m
        bpy.context.scene.collection.objects.link(e)
    ex = _extract(addon, clean_scene)
    assert sorted(ex.object_names) == ["Inst0 > Box", "Inst1 > Box"]
    assert len(ex.targets) == 1 and ex.targets[0].mesh.name == "Box"
    inst_tri = ex.scene.triangles

    bpy.ops.object.select_all(action='SELECT')
    bpy.ops.object.duplicates_make_real()
    for i in range(2):
        bpy.data.objects.remove(bpy.data.objects[f"Inst{i}"])
    ex2 = _extract(addon, clean_scene)
    assert len(ex2.object_names) == 2
    np.testing.assert_allclose(canonical(inst_tri), canonical(ex2.scene.triangles), atol=2e-5)


def test_modifier_stack_extracts_like_applied(addon, clean_scene):
    light("Sun", 'SUN')
    ob = add_cube("Stack", location=(0, 0, 1))
    ob.modifiers.new("Bevel", 'BEVEL').width = 0.1
    arr = ob.modifiers.new("Array", 'ARRAY')
    arr.count = 3
    ob.modifiers.new("Mirror", 'MIRROR').use_axis = (False, True, False)
    ob.modifiers.new("Subsurf", 'SUBSURF').levels = 1
    ex = _extract(addon, clean_scene)
    assert ex.scene.n_triangles > 12 * 3 * 2 * 4
    # topology changed: it still shadows but cannot take a corner attribute
    assert not ex.scene.baked.any() and ex.scene.occluder.all() and not ex.targets
    assert any("change its topology" in w for w in ex.warnings)

    bpy.ops.object.select_all(action='DESELECT')
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.convert(target='MESH')
    ex2 = _extract(addon, clean_scene)
    assert len(ex2.targets) == 1
    np.testing.assert_allclose(canonical(ex.scene.triangles), canonical(ex2.scene.triangles),
                               atol=2e-5)


def test_deforming_modifiers_bake_onto_the_original_mesh(addon, clean_scene):
    """Deform-only stacks keep the corners, so the object is baked; its triangles are the
    deformed ones."""
    light("Sun", 'SUN')
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2)
    ob = bpy.context.object
    ob.name = "Bent"
    m = ob.modifiers.new("Bend", 'SIMPLE_DEFORM')
    m.deform_method = 'BEND'
    m.angle = 1.0
    ob.modifiers.new("Displace", 'DISPLACE').strength = 0.3
    ex = _extract(addon, clean_scene)
    assert len(ex.targets) == 1 and ex.scene.baked.all()
    deformed = ex.scene.triangles
    bpy.ops.object.convert(target='MESH')
    ex2 = _extract(addon, clean_scene)
    np.testing.assert_allclose(canonical(deformed), canonical(ex2.scene.triangles), atol=2e-5)
    # the loop map addresses the same corners: write world z and compare per corner
    np.testing.assert_array_equal(ex.tri_loops, ex2.tri_loops)


def test_hidden_ignored_and_occluder_objects(addon, clean_scene):
    light("Sun", 'SUN')
    names = ["Bake", "Occ", "Ign", "NoRender", "Hidden", "InHiddenColl"]
    obs = {n: add_cube(n, location=(3 * i, 0, 0)) for i, n in enumerate(names)}
    obs["Occ"].radiosity.participation = 'OCCLUDER'
    obs["Ign"].radiosity.participation = 'IGNORE'
    obs["NoRender"].hide_render = True
    obs["Hidden"].hide_set(True)
    coll = bpy.data.collections.new("Off")
    bpy.context.scene.collection.children.link(coll)
    for c in obs["InHiddenColl"].users_collection:
        c.objects.unlink(obs["InHiddenColl"])
    coll.objects.link(obs["InHiddenColl"])
    coll.hide_render = True
    ex = _extract(addon, clean_scene)
    assert ex.object_names == ["Bake", "Occ"]
    assert [t.mesh.name for t in ex.targets] == ["Bake"]
    baked = ex.scene.baked
    oid = ex.scene.object_id
    assert baked[oid == 0].all() and not baked[oid == 1].any()
    assert ex.scene.occluder.all()


def test_light_parameters(addon, clean_scene):
    lt = _mod(addon, "solver.scene")
    rot = Matrix.Rotation(0.4, 4, 'X') @ Matrix.Rotation(-0.3, 4, 'Y')
    p = light("P", 'POINT', energy=123.0, color=(1.0, 0.5, 0.25), shadow_soft_size=0.3,
              use_soft_falloff=False, exposure=1.5)
    p.location = (1, 2, 3)
    s = light("S", 'SPOT', energy=50.0, shadow_soft_size=0.1, spot_size=math.radians(60),
              spot_blend=0.4)
    s.matrix_world = Matrix.Translation((0, 0, 4)) @ rot
    sun = light("Sun", 'SUN', energy=3.0, angle=math.radians(5))
    sun.matrix_world = rot
    shapes = {}
    for shape in ('SQUARE', 'RECTANGLE', 'DISK', 'ELLIPSE'):
        a = light(f"A{shape}", 'AREA', energy=40.0, shape=shape, size=0.5, size_y=0.25)
        a.matrix_world = Matrix.Translation((0, 0, 2)) @ rot @ Matrix.Diagonal((2, 3, 1, 1))
        shapes[shape] = a
    shapes['DISK'].data.normalize = False
    off = light("Off", 'POINT')
    off.hide_render = True
    bpy.ops.mesh.primitive_plane_add()
    ex = _extract(addon, clean_scene)
    L = ex.scene.lights
    assert len(L) == 7
    names = ["P", "S", "Sun", "ASQUARE", "ARECTANGLE", "ADISK", "AELLIPSE"]
    order = {n: i for i, n in enumerate(o.name for o in bpy.context.scene.objects
                                         if o.type == 'LIGHT' and not o.hide_render)}
    row = {n: order[n] for n in names}
    R = np.array(rot)[:3, :3]

    i = row["P"]
    assert L.kind[i] == lt.POINT
    np.testing.assert_allclose(L.position[i], (1, 2, 3))
    np.testing.assert_allclose(L.direction[i], (0, 0, -1), atol=1e-7)
    np.testing.assert_allclose(L.color[i], (1.0, 0.5, 0.25))
    assert (L.energy[i], L.exposure[i]) == (pytest.approx(123.0), pytest.approx(1.5))
    assert L.radius[i] == pytest.approx(0.3) and not L.soft_falloff[i]

    i = row["S"]
    assert L.kind[i] == lt.SPOT and L.soft_falloff[i]
    np.testing.assert_allclose(L.position[i], (0, 0, 4), atol=1e-6)
    np.testing.assert_allclose(L.direction[i], -R[:, 2], atol=1e-6)
    assert L.spot_size[i] == pytest.approx(math.radians(60), rel=1e-6)
    assert L.spot_blend[i] == pytest.approx(0.4, rel=1e-6)
    assert L.radius[i] == pytest.approx(0.1, rel=1e-6)

    i = row["Sun"]
    assert L.kind[i] == lt.SUN and L.energy[i] == pytest.approx(3.0)
    np.testing.assert_allclose(L.direction[i], -R[:, 2], atol=1e-6)
    assert L.angle[i] == pytest.approx(math.radians(5), rel=1e-6)

    expect = {"ASQUARE": (lt.RECTANGLE, 1.0, 1.5), "ARECTANGLE": (lt.RECTANGLE, 1.0, 0.75),
              "ADISK": (lt.ELLIPSE, 1.0, 1.5), "AELLIPSE": (lt.ELLIPSE, 1.0, 0.75)}
    for n, (shape, size, size_y) in expect.items():
        i = row[n]
        assert L.kind[i] == lt.AREA and L.shape[i] == shape, n
        assert (L.size[i], L.size_y[i]) == (pytest.approx(size), pytest.approx(size_y)), n
        np.testing.assert_allclose(L.axis_u[i], R[:, 0], atol=1e-6)
        np.testing.assert_allclose(L.axis_v[i], R[:, 1], atol=1e-6)
        np.testing.assert_allclose(L.direction[i], -R[:, 2], atol=1e-6)
        np.testing.assert_allclose(L.position[i], (0, 0, 2), atol=1e-6)
        assert L.normalize[i] == (n != "ADISK"), n


def test_uniformly_scaled_area_light_keeps_its_shape(addon, clean_scene):
    lt = _mod(addon, "solver.scene")
    a = light("A", 'AREA', shape='DISK', size=0.5)
    a.scale = (2, 2, 2)
    ex = _extract(addon, clean_scene)
    assert ex.scene.lights.shape[0] == lt.DISK and ex.scene.lights.size[0] == pytest.approx(1.0)


def test_light_in_instanced_collection(addon, clean_scene):
    coll = bpy.data.collections.new("Rig")
    ob = bpy.data.objects.new("L", bpy.data.lights.new("L", 'POINT'))
    ob.location = (1, 0, 0)
    coll.objects.link(ob)
    e = bpy.data.objects.new("E", None)
    e.instance_type = 'COLLECTION'
    e.instance_collection = coll
    e.location = (0, 5, 0)
    bpy.context.scene.collection.objects.link(e)
    ex = _extract(addon, clean_scene)
    np.testing.assert_allclose(ex.scene.lights.position, [[1, 5, 0]])


def _material(name, build):
    m = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        m.use_nodes = True
    nt = m.node_tree
    for n in list(nt.nodes):
        if n.type != 'OUTPUT_MATERIAL':
            nt.nodes.remove(n)
    out = next(n for n in nt.nodes if n.type == 'OUTPUT_MATERIAL')
    shader = build(nt)
    nt.links.new(shader.outputs[0], out.inputs["Surface"])
    return m


def test_materials(addon, clean_scene):
    mats = _mod(addon, "blender.materials")

    def principled(nt):
        n = nt.nodes.new("ShaderNodeBsdfPrincipled")
        n.inputs["Base Color"].default_value = (0.5, 0.25, 0.125, 1)
        n.inputs["Emission Color"].default_value = (1.0, 0.5, 0.0, 1)
        n.inputs["Emission Strength"].default_value = 4.0
        return n

    def diffuse_tex(nt):
        n = nt.nodes.new("ShaderNodeBsdfDiffuse")
        img = bpy.data.images.new("T", 4, 2, float_buffer=True)
        px = np.zeros((8, 4), np.float32)
        px[:, 3] = 1
        px[:4, 0] = 0.8   # half the texels red 0.8
        px[:, 1] = 0.3
        img.pixels.foreach_set(px.ravel())
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = img
        nt.links.new(tex.outputs["Color"], n.inputs["Color"])
        return n

    def emission(nt):
        n = nt.nodes.new("ShaderNodeEmission")
        n.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1)
        n.inputs["Strength"].default_value = 5.0
        return n

    info = mats.material_info(_material("P", principled))
    np.testing.assert_allclose(info.rho, (0.5, 0.25, 0.125), rtol=1e-6)
    np.testing.assert_allclose(info.emission, (4.0, 2.0, 0.0), rtol=1e-6)
    info = mats.material_info(_material("D", diffuse_tex))
    np.testing.assert_allclose(info.rho, (0.4, 0.3, 0.0), rtol=1e-5)
    info = mats.material_info(_material("E", emission))
    np.testing.assert_allclose(info.rho, 0.0)
    np.testing.assert_allclose(info.emission, (1.0, 2.0, 3.0), rtol=1e-6)
    assert mats.material_info(None).rho == (0.8, 0.8, 0.8)

    # per-triangle through extraction: two material slots on one mesh
    bpy.ops.mesh.primitive_plane_add()
    ob = bpy.context.object
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.subdivide()
    bpy.ops.object.mode_set(mode='OBJECT')
    ob.data.materials.append(bpy.data.materials["P"])
    ob.data.materials.append(bpy.data.materials["E"])
    mi = np.zeros(len(ob.data.polygons), np.int32)
    mi[::2] = 1
    ob.data.polygons.foreach_set("material_index", mi)
    ob.data.update()
    ex = _extract(addon, clean_scene)
    em = ex.scene.emission
    assert ex.n_emissive == ex.scene.n_triangles
    assert (np.isclose(em[:, 2], 3.0).sum(), np.isclose(em[:, 0], 4.0).sum()) == (4, 4)
    assert len(np.unique(ex.scene.material_id)) == 2


# --- the same bakes (needs the solver) ---------------------------------------------------





def _stage(scene):
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=8, y_subdivisions=8, size=4)
    bpy.context.object.name = "Floor"
    ld = bpy.data.lights.new("Lamp", 'POINT')
    ld.energy = 200.0
    lamp = bpy.data.objects.new("Lamp", ld)
    lamp.location = (0.3, -0.2, 3.0)
    scene.collection.objects.link(lamp)
    scene.radiosity.output = 'IRRADIANCE'
    scene.radiosity.quality = 'MEDIUM'


def _corner_table(ob, name="Radiosity"):
    """{(polygon index, vertex index): rgb} of a mesh's baked attribute."""
    me = ob.data
    attr = me.color_attributes[name]
    col = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", col)
    vi = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", vi)
    start = np.empty(len(me.polygons), np.int32)
    me.polygons.foreach_get("loop_start", start)
    total = np.empty(len(me.polygons), np.int32)
    me.polygons.foreach_get("loop_total", total)
    poly = np.repeat(np.arange(len(start)), total)
    order = np.lexsort((vi, poly))
    return np.stack([poly, vi], 1)[order], col.reshape(-1, 4)[order, :3]


def _triangulate(ob):
    import bmesh
    bm = bmesh.new()
    bm.from_mesh(ob.data)
    bmesh.ops.triangulate(bm, faces=bm.faces[:])
    bm.to_mesh(ob.data)
    bm.free()


def _assert_same_bake(k1, v1, k2, v2):
    """Same corners, same light. The solver's jittered rays make a bake depend on its
    input triangles (another quad diagonal or seed moves penumbrae by several %), but not
    measurably on their order or starting corner (0.2 %), so the scenes compared here have
    identical triangle sets."""
    np.testing.assert_array_equal(k1, k2)
    assert abs(v1.mean() / v2.mean() - 1) < 0.01
    np.testing.assert_allclose(v1, v2, rtol=0, atol=0.02 * v2.max())


def test_mirrored_object_bakes_like_applied(addon, clean_scene, solver):
    _stage(clean_scene)
    a = add_cube("Mirrored", location=(0.5, 0.2, 1.5), rotation=(0.3, 0.5, 0.7))
    a.scale = (-1.0, 1.2, 0.8)
    _triangulate(a)
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    k1, v1 = _corner_table(a)
    f1 = _corner_table(bpy.data.objects["Floor"])[1]
    bpy.ops.object.select_all(action='DESELECT')
    a.select_set(True)
    bpy.context.view_layer.objects.active = a
    bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
    a.data.flip_normals()
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    k2, v2 = _corner_table(a)
    _assert_same_bake(k1, v1, k2, v2)
    # the floor sees the cube's shadow, whose penumbra moves with the jittered rays:
    # only its mean is compared (seed-to-seed it moves by a few %)
    f2 = _corner_table(bpy.data.objects["Floor"])[1]
    print("floor mean ratio", f1.mean() / f2.mean())
    assert abs(f1.mean() / f2.mean() - 1) < 0.03
    assert v1.max() > 0.1 * f1.max() > 0  # the cube is lit, not black


def test_instanced_collection_bakes_like_real_copies(addon, clean_scene, solver):
    _stage(clean_scene)
    coll = bpy.data.collections.new("Prop")
    clean_scene.collection.children.link(coll)
    cube = add_cube("Box")
    for c in cube.users_collection:
        c.objects.unlink(cube)
    coll.objects.link(cube)
    bpy.context.view_layer.layer_collection.children["Prop"].exclude = True
    for i, loc in enumerate([(-1, 0, 0.5), (1, 0.5, 0.5)]):
        e = bpy.data.objects.new(f"Inst{i}", None)
        e.instance_type = 'COLLECTION'
        e.instance_collection = coll
        e.location = loc
        clean_scene.collection.objects.link(e)
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    k1, v1 = _corner_table(cube)
    bpy.ops.object.select_all(action='SELECT')
    bpy.ops.object.duplicates_make_real()
    for i in range(2):
        bpy.data.objects.remove(bpy.data.objects[f"Inst{i}"])
    real = [o for o in clean_scene.objects
            if o.data is not None and o.data.name == "Box" and o.name != "Box"]
    assert len(real) == 2
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    k2, v2 = _corner_table(real[0])
    _assert_same_bake(k1, v1, k2, v2)


def test_deforming_modifier_stack_bakes_like_applied(addon, clean_scene, solver):
    _stage(clean_scene)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=1.5,
                                    location=(0, 0, 1.0))
    ob = bpy.context.object
    ob.name = "Bent"
    ob.rotation_euler = (math.pi, 0, 0)  # facing down at the floor
    m = ob.modifiers.new("Bend", 'SIMPLE_DEFORM')
    m.deform_method = 'BEND'
    m.angle = 0.8
    ob.modifiers.new("Displace", 'DISPLACE').strength = 0.2
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    k1, v1 = _corner_table(ob)
    bpy.ops.object.select_all(action='DESELECT')
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.convert(target='MESH')
    assert not ob.modifiers
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    k2, v2 = _corner_table(ob)
    _assert_same_bake(k1, v1, k2, v2)
    assert v1.max() > 0


def test_geometry_node_instances(addon, clean_scene):
    """Instance on Points of an object: each instance is extracted in world space and
    written back to the instanced object's mesh; the instancer's own (now empty) mesh adds
    nothing."""
    light("Sun", 'SUN')
    cube = add_cube("Piece")
    cube.location = (0, 0, -10)  # the original stays visible, as a separate object
    bpy.ops.mesh.primitive_plane_add(size=2, location=(0, 0, 1))
    host = bpy.context.object
    host.name = "Scatter"
    ng = bpy.data.node_groups.new("Scatter", 'GeometryNodeTree')
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    gi, go = ng.nodes.new('NodeGroupInput'), ng.nodes.new('NodeGroupOutput')
    iop = ng.nodes.new('GeometryNodeInstanceOnPoints')
    info = ng.nodes.new('GeometryNodeObjectInfo')
    info.inputs["Object"].default_value = cube
    info.inputs["As Instance"].default_value = True
    ng.links.new(gi.outputs[0], iop.inputs["Points"])
    ng.links.new(info.outputs["Geometry"], iop.inputs["Instance"])
    ng.links.new(iop.outputs[0], go.inputs[0])
    host.modifiers.new("GN", 'NODES').node_group = ng
    ex = _extract(addon, clean_scene)
    assert sorted(ex.object_names) == ["Piece"] + ["Scatter > Piece"] * 4
    assert [t.mesh.name for t in ex.targets] == ["Piece"]
    assert len(ex.targets[0].users) == 5
    tri = ex.scene.triangles
    inst = np.array([n.startswith("Scatter") for n in ex.object_names])[ex.scene.object_id]
    centres = tri[inst].reshape(4, -1, 3, 3).mean(axis=(1, 2))  # 12 triangles per cube
    corners = np.array([[x, y, 1.0] for x in (-1, 1) for y in (-1, 1)])
    np.testing.assert_allclose(centres[np.lexsort(centres.T[::-1])],
                               corners[np.lexsort(corners.T[::-1])], atol=1e-6)
