"""Create a :class:`~.description.SceneDescription` in a Blender scene (imports ``bpy``).

:func:`build` adds, to ``scene`` (default: the context scene):

- one mesh object per :class:`~.description.MeshObject` (world-space vertices, identity
  transform), filled with ``foreach_set`` (no per-vertex Python loop), with one material:
  Diffuse BSDF (roughness 0) of base colour ``rho``, plus, where ``emission > 0``, an
  Emission shader (colour ``emission / max(emission)``, strength ``max(emission)``) added
  to it with an Add Shader -- Cycles' Emission emits from both faces;
- one light object per light dict, oriented so its local -Z is ``direction`` and local X is
  ``axis_u`` (local Y = Z x X), with every parameter the dict holds: energy, color, exposure,
  normalize (all kinds); shadow_soft_size = radius, use_soft_falloff (POINT, SPOT);
  spot_size, spot_blend (SPOT); angle (SUN); shape, size, size_y (AREA);
- a black world, and Cycles as the render engine.

Blender 5.0 names checked with ``bpy.types.<Kind>Light.bl_rna.properties``: ``normalize``
exists on every light type; ``use_soft_falloff`` only on point and spot lights. Blender 4.2
and 4.3 have neither ``exposure`` nor ``normalize`` (checked on 4.3.2).
"""
from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from .description import SceneDescription

_LIGHT_TYPES = {"POINT": "POINT", "SPOT": "SPOT", "SUN": "SUN", "AREA": "AREA"}
_DEFAULTS = dict(position=(0.0, 0.0, 0.0), direction=(0.0, 0.0, -1.0), axis_u=(1.0, 0.0, 0.0),
                 color=(1.0, 1.0, 1.0), energy=10.0, exposure=0.0, radius=0.0, angle=0.0,
                 soft_falloff=True, spot_size=float(np.radians(45.0)), spot_blend=0.15,
                 shape="SQUARE", size=1.0, size_y=1.0, normalize=True)


def make_mesh(name: str, vertices: np.ndarray, faces: np.ndarray) -> bpy.types.Mesh:
    """A mesh from (V,3) vertices and (F,k) faces (one face size), via ``foreach_set``."""
    v = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1)
    f = np.ascontiguousarray(faces, dtype=np.int32)
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(vertices))
    me.vertices.foreach_set("co", v)
    me.loops.add(f.size)
    me.loops.foreach_set("vertex_index", f.reshape(-1))
    me.polygons.add(len(f))
    me.polygons.foreach_set("loop_start", np.arange(0, f.size, f.shape[1], dtype=np.int32))
    me.update(calc_edges=True)
    me.validate()
    return me


def make_material(name: str, rho, emission) -> bpy.types.Material:
    """Diffuse BSDF (colour ``rho``), plus an added Emission shader if ``emission > 0``."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    diff = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diff.inputs["Color"].default_value = (*map(float, rho), 1.0)
    diff.inputs["Roughness"].default_value = 0.0
    shader = diff.outputs["BSDF"]
    emission = np.asarray(emission, dtype=float)
    if emission.max() > 0:
        em = nt.nodes.new("ShaderNodeEmission")
        s = float(emission.max())
        em.inputs["Color"].default_value = (*map(float, emission / s), 1.0)
        em.inputs["Strength"].default_value = s
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(shader, add.inputs[0])
        nt.links.new(em.outputs["Emission"], add.inputs[1])
        shader = add.outputs["Shader"]
    nt.links.new(shader, out.inputs["Surface"])
    return mat


def light_matrix(position, direction, axis_u) -> Matrix:
    """World matrix with local -Z = ``direction``, X = ``axis_u`` (made orthogonal)."""
    z = -np.asarray(direction, float)
    z /= np.linalg.norm(z)
    x = np.asarray(axis_u, float)
    x = x - z * (x @ z)
    if np.linalg.norm(x) < 1e-9:                 # axis_u parallel to direction: any normal
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, position
    return Matrix(m.tolist())


def make_light(name: str, row: dict) -> bpy.types.Object:
    """A light object from a ``Lights.from_list`` dict (missing keys: Blender defaults)."""
    r = {**_DEFAULTS, **row}
    kind = _LIGHT_TYPES[r["kind"]]
    la = bpy.data.lights.new(name, kind)
    la.energy = float(r["energy"])
    la.color = tuple(map(float, r["color"]))
    # exposure and normalize are Blender 4.4+: before, a light's power is scaled by
    # 2^exposure through its energy, and every light is normalised
    if hasattr(la, "exposure"):
        la.exposure = float(r["exposure"])
    else:
        la.energy *= 2.0 ** float(r["exposure"])
    if hasattr(la, "normalize"):
        la.normalize = bool(r["normalize"])
    elif not r["normalize"]:
        raise ValueError(f"{name}: Blender {bpy.app.version_string} has no unnormalised lights")
    if kind in ("POINT", "SPOT"):
        la.shadow_soft_size = float(r["radius"])
        la.use_soft_falloff = bool(r["soft_falloff"])
    if kind == "SPOT":
        la.spot_size = float(r["spot_size"])
        la.spot_blend = float(r["spot_blend"])
    if kind == "SUN":
        la.angle = float(r["angle"])
    if kind == "AREA":
        la.shape = r["shape"] if isinstance(r["shape"], str) else (
            "SQUARE", "RECTANGLE", "DISK", "ELLIPSE")[int(r["shape"])]
        la.size = float(r["size"])
        la.size_y = float(r["size_y"])
    ob = bpy.data.objects.new(name, la)
    ob.matrix_world = light_matrix(r["position"], r["direction"], r["axis_u"])
    return ob


def build(desc: SceneDescription, scene: bpy.types.Scene | None = None) -> dict:
    """Create ``desc`` in ``scene``; return ``{name: bpy object}`` (meshes, then lights
    named ``Light.000``, ``Light.001``, ...)."""
    scene = scene or bpy.context.scene
    created = {}
    for o in desc.objects:
        ob = bpy.data.objects.new(o.name, make_mesh(o.name, o.vertices, o.faces))
        ob.data.materials.append(make_material(o.name, o.rho, o.emission))
        scene.collection.objects.link(ob)
        created[o.name] = ob
    for i, row in enumerate(desc.lights):
        ob = make_light(f"Light.{i:03d}", row)
        scene.collection.objects.link(ob)
        created[ob.name] = ob
    world = bpy.data.worlds.new("Black")
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        bg.inputs["Strength"].default_value = 0.0
    world.color = (0.0, 0.0, 0.0)
    scene.world = world
    scene.render.engine = "CYCLES"
    return created


def floor_cube_lamp(cuts: int = 6) -> tuple:
    """The jobs' small test scene, made the way a user makes it (primitive operators): a
    4 m grid floor of ``cuts`` x ``cuts`` quads named "Floor", a 0.6 m cube
    on it (neither has a material), a 150 W point lamp 2 m above. Returns (floor, cube)."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=cuts, y_subdivisions=cuts, size=4.0)
    floor = bpy.context.object
    floor.name = "Floor"
    bpy.ops.mesh.primitive_cube_add(size=0.6, location=(0.4, 0.2, 0.3))
    cube = bpy.context.object
    ld = bpy.data.lights.new("Lamp", 'POINT')
    ld.energy = 150.0
    lamp = bpy.data.objects.new("Lamp", ld)
    lamp.location = (0, 0, 2)
    bpy.context.scene.collection.objects.link(lamp)
    return floor, cube
