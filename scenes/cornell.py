"""A Cornell-like box as a :class:`~.description.SceneDescription` (numpy only).

Geometry (metres, z up, open at the front = the -y side):

- ``floor`` z=0, ``ceiling`` z=2, ``back`` y=+1: white (0.75, 0.75, 0.75);
  ``left`` x=-1: red (0.75, 0.1, 0.1); ``right`` x=+1: green (0.1, 0.75, 0.1).
  Each wall is a ``grid`` x ``grid`` quad mesh ((grid+1)^2 vertices, vertex ``j*(grid+1)+i``)
  whose front face points into the box.
- ``short_box`` 0.6 x 0.6 x 0.6 m at (+0.33, -0.30), rotated -17 deg about z, and
  ``tall_box`` 0.6 x 0.6 x 1.2 m at (-0.33, +0.30), rotated +17 deg, white, standing on the
  floor. Five faces each (no bottom face: it would lie in the floor's plane), faces pointing
  outward; every face is its own quad grid (no vertex shared between faces, so per-vertex
  values stay per face) with about the walls' cell size.
- one AREA light: 0.5 m square, 20 W, white, at (0, 0, 1.98) facing down (-z).
  No emissive meshes.
"""
from __future__ import annotations

import numpy as np

from .description import MeshObject, SceneDescription

WHITE, RED, GREEN = (0.75, 0.75, 0.75), (0.75, 0.1, 0.1), (0.1, 0.75, 0.1)


def grid_quad(origin, eu, ev, n: int, m: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """An n x m quad grid over the parallelogram origin + s*eu + t*ev, s, t in [0, 1].

    Returns vertices ((n+1)*(m+1), 3) f8 (index ``j*(n+1)+i`` at s=i/n, t=j/m) and faces
    (n*m, 4) i8 wound so the front normal is along ``eu x ev``.
    """
    m = n if m is None else m
    S, T = np.meshgrid(np.linspace(0.0, 1.0, n + 1), np.linspace(0.0, 1.0, m + 1))  # [j, i]
    verts = (np.asarray(origin, float) + S.reshape(-1, 1) * np.asarray(eu, float)
             + T.reshape(-1, 1) * np.asarray(ev, float))
    i, j = np.meshgrid(np.arange(n), np.arange(m))
    a = (j * (n + 1) + i).reshape(-1)
    faces = np.stack([a, a + 1, a + n + 2, a + n + 1], axis=1)
    return verts, faces


def _merge(parts):
    """Concatenate (verts, faces) pairs into one mesh without sharing vertices."""
    offs = np.cumsum([0] + [len(v) for v, _ in parts])
    return (np.concatenate([v for v, _ in parts]),
            np.concatenate([f + o for (_, f), o in zip(parts, offs)]))


def box_mesh(center_xy, size, angle_deg: float, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """A box standing on z=0, rotated about z: 5 outward quad-grid faces (no bottom).

    Each face gets ``round(edge length / cell)`` (at least 1) cells along each edge.
    """
    sx, sy, sz = size
    hx, hy = sx / 2, sy / 2
    faces = [  # (origin, eu, ev) with eu x ev pointing outward, in box-local coordinates
        ((-hx, -hy, sz), (sx, 0, 0), (0, sy, 0)),     # top    +z
        ((-hx, -hy, 0), (sx, 0, 0), (0, 0, sz)),      # front  -y
        ((hx, hy, 0), (-sx, 0, 0), (0, 0, sz)),       # back   +y
        ((hx, -hy, 0), (0, sy, 0), (0, 0, sz)),       # right  +x
        ((-hx, hy, 0), (0, -sy, 0), (0, 0, sz)),      # left   -x
    ]
    cells = lambda e: max(1, int(round(np.linalg.norm(e) / cell)))  # noqa: E731
    parts = [grid_quad(o, u, v, cells(u), cells(v)) for o, u, v in faces]
    verts, quads = _merge(parts)
    a = np.radians(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return verts @ rot.T + np.array([center_xy[0], center_xy[1], 0.0]), quads


def cornell_box(grid: int = 32) -> SceneDescription:
    """The Cornell-like box described in the module docstring."""
    walls = [  # name, rho, origin, eu, ev (eu x ev = into the box)
        ("floor", WHITE, (-1, -1, 0), (2, 0, 0), (0, 2, 0)),
        ("ceiling", WHITE, (-1, -1, 2), (0, 2, 0), (2, 0, 0)),
        ("back", WHITE, (-1, 1, 0), (2, 0, 0), (0, 0, 2)),
        ("left", RED, (-1, -1, 0), (0, 2, 0), (0, 0, 2)),
        ("right", GREEN, (1, -1, 0), (0, 0, 2), (0, 2, 0)),
    ]
    objects = [MeshObject(name, *grid_quad(o, u, v, grid), rho=rho)
               for name, rho, o, u, v in walls]
    for name, c, size, ang in (("short_box", (0.33, -0.30), (0.6, 0.6, 0.6), -17.0),
                               ("tall_box", (-0.33, 0.30), (0.6, 0.6, 1.2), 17.0)):
        objects.append(MeshObject(name, *box_mesh(c, size, ang, 2.0 / grid), rho=WHITE))
    light = dict(kind="AREA", position=(0.0, 0.0, 1.98), direction=(0.0, 0.0, -1.0),
                 axis_u=(1.0, 0.0, 0.0), axis_v=(0.0, 1.0, 0.0), color=(1.0, 1.0, 1.0),
                 energy=20.0, exposure=0.0, radius=0.0, angle=0.0, soft_falloff=True,
                 spot_size=float(np.radians(45.0)), spot_blend=0.15, shape="SQUARE",
                 size=0.5, size_y=0.5, normalize=True)
    return SceneDescription(objects=objects, lights=[light])
