"""Small scenes for every kind of light (tests of the Blender tier, in the bpy module and in
a real Blender): a floor (3 x 3 m at z = 0) and a back wall (y = +1.5 m, 2 m high), 12 x
12 quads each, lit by one light of :data:`LIGHTS` or an emissive panel
(:func:`light_scene`), or by all of them at once (:func:`all_lights_scene`).
"""
from __future__ import annotations

import numpy as np

from .cornell import grid_quad
from .description import MeshObject, SceneDescription


def _down(tilt_x=0.0, tilt_y=0.0):
    d = np.array([tilt_x, tilt_y, -1.0])
    return tuple(d / np.linalg.norm(d))


LIGHTS = {
    "point": dict(kind="POINT", position=(0.3, -0.2, 1.4), energy=60.0, radius=0.0),
    "point_radius": dict(kind="POINT", position=(0.3, -0.2, 1.4), energy=60.0, radius=0.4,
                         soft_falloff=True),
    "spot_blend": dict(kind="SPOT", position=(0.0, -0.6, 1.6), direction=_down(0.0, 0.5),
                       energy=150.0, radius=0.0, spot_size=float(np.radians(70)),
                       spot_blend=0.4),
    "sun": dict(kind="SUN", direction=_down(0.4, 0.7), energy=2.0, angle=0.0),
    "area_square": dict(kind="AREA", position=(0.0, -0.3, 1.5), direction=_down(0.2, 0.1),
                        shape="SQUARE", size=0.6, energy=40.0),
    "area_rectangle": dict(kind="AREA", position=(0.0, -0.3, 1.5), direction=_down(0, 0.2),
                           shape="RECTANGLE", size=0.8, size_y=0.3, energy=40.0),
    "area_disk": dict(kind="AREA", position=(0.0, -0.3, 1.5), direction=_down(),
                      shape="DISK", size=0.6, energy=40.0),
    "area_ellipse": dict(kind="AREA", position=(0.0, -0.3, 1.5), direction=_down(0.1, 0),
                         shape="ELLIPSE", size=0.8, size_y=0.4, energy=40.0),
}


def light_scene(kind: str) -> SceneDescription:
    """The floor and wall, lit by ``LIGHTS[kind]`` or, for 'emissive_mesh', a 0.6 m square
    panel emitting from both faces."""
    objects = [
        MeshObject("floor", *grid_quad((-1.5, -1.5, 0), (3, 0, 0), (0, 3, 0), 12), rho=0.6),
        MeshObject("wall", *grid_quad((-1.5, 1.5, 0), (3, 0, 0), (0, 0, 2), 12),
                   rho=(0.7, 0.5, 0.3)),
    ]
    lights = []
    if kind == "emissive_mesh":
        # a 0.6 m square panel at z = 1.5, emitting from both faces (Emission shader)
        objects.append(MeshObject("panel", *grid_quad((-0.3, -0.6, 1.5), (0, 0.6, 0),
                                                      (0.6, 0, 0), 1),
                                  rho=0.0, emission=(12.0, 12.0, 12.0)))
    else:
        row = dict(LIGHTS[kind])
        d = np.array(row.get("direction", (0, 0, -1.0)))
        u = np.cross((0, 1.0, 0), d) if abs(d[1]) < 0.9 else np.cross((1.0, 0, 0), d)
        row.setdefault("axis_u", tuple(u / np.linalg.norm(u)))
        lights.append(row)
    return SceneDescription(objects=objects, lights=lights)


def all_lights_scene() -> SceneDescription:
    """The floor and wall with every light of :data:`LIGHTS` and the emissive panel."""
    desc = light_scene("emissive_mesh")
    lights = [light_scene(kind).lights[0] for kind in LIGHTS]
    return SceneDescription(objects=desc.objects, lights=lights)
