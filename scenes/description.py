"""A Blender-free scene description, and its conversion to the solver's input.

Layout
------
:class:`MeshObject` (one per object, object-local = world space, metres):

=========  ===========  ==========================================================
field      shape/dtype  meaning
=========  ===========  ==========================================================
name       str          unique object name
vertices   (V,3) f8     vertex positions
faces      (F,3)|(F,4)  vertex indices per face (triangles or quads, int); the front
           int          face is given by the winding (counter-clockwise seen from front)
rho        (3,) f8      diffuse reflectance (linear RGB)
emission   (3,) f8      emitted radiance L = strength * colour (0 = not emissive);
                        emitted from both faces (Blender's Emission shader)
role       str          localisation role: 'AUTO', 'ENVIRONMENT' or 'CLUSTER'
=========  ===========  ==========================================================

:class:`SceneDescription` holds ``objects`` (list of :class:`MeshObject`) and ``lights``
(list of dicts with exactly the keys of :meth:`solver.scene.Lights.from_list`: kind,
position, direction, axis_u, axis_v, color, energy, exposure, radius, angle, soft_falloff,
spot_size, spot_blend, shape, size, size_y, normalize).

:func:`to_solver_scene` fan-triangulates every face (triangle ``k`` of a face
``(f0, f1, ..., f_{m-1})`` is ``(f0, f_{k+1}, f_{k+2})``, keeping the winding) and returns
the :class:`~solver.scene.SolverScene` plus ``corners`` (n_tri, 3) i8: for each triangle
corner, the vertex index within its object (``object_id`` says which object). Triangles of
object ``i`` are contiguous and in face order; ``object_id == i``.
:func:`per_vertex` averages corner values onto the objects' vertices, and
:func:`contact_corners` finds the corners where objects touch (left out of per-vertex
comparisons). :func:`split_corners` gives every face corner its own vertex (for a Cycles
reference per corner: Blender's vertex bake evaluates a shared vertex on one face only),
and :func:`reference_corners` lays such a reference out as the solver's corner values.

The solver is imported lazily, relatively when ``scenes`` is a subpackage of the add-on,
else as the top-level ``solver`` (the repository root on ``sys.path``, as ``tests/`` do).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

LIGHT_KEYS = ("kind", "position", "direction", "axis_u", "axis_v", "color", "energy",
              "exposure", "radius", "angle", "soft_falloff", "spot_size", "spot_blend",
              "shape", "size", "size_y", "normalize")


@dataclass
class MeshObject:
    """One diffuse mesh object; see the module docstring for the array layout."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rho: np.ndarray = field(default_factory=lambda: np.full(3, 0.8))
    emission: np.ndarray = field(default_factory=lambda: np.zeros(3))
    role: str = "AUTO"

    def __post_init__(self):
        self.vertices = np.asarray(self.vertices, dtype=float).reshape(-1, 3)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        if self.faces.ndim != 2 or self.faces.shape[1] not in (3, 4):
            raise ValueError(f"{self.name}: faces must have shape (F,3) or (F,4)")
        if self.faces.size and (self.faces.min() < 0 or self.faces.max() >= len(self.vertices)):
            raise ValueError(f"{self.name}: face index out of range")
        self.rho = np.broadcast_to(np.asarray(self.rho, dtype=float), (3,)).copy()
        self.emission = np.broadcast_to(np.asarray(self.emission, dtype=float), (3,)).copy()

    def triangles(self) -> np.ndarray:
        """Fan triangulation as vertex indices, (F*(m-2), 3) i8, face-major order."""
        f = self.faces
        fans = [f[:, [0, k + 1, k + 2]] for k in range(f.shape[1] - 2)]
        return np.stack(fans, axis=1).reshape(-1, 3)


@dataclass
class SceneDescription:
    """Mesh objects plus analytic lights (dicts for ``Lights.from_list``)."""

    objects: list[MeshObject] = field(default_factory=list)
    lights: list[dict] = field(default_factory=list)

    def object(self, name: str) -> MeshObject:
        return next(o for o in self.objects if o.name == name)


def split_corners(desc: SceneDescription) -> SceneDescription:
    """``desc`` with no vertex shared between faces: every face corner its own vertex,
    numbered face by face (vertex ``m i + c`` is corner ``c`` of face ``i``, ``m`` the
    faces' corner count), the geometry unchanged. Blender's vertex bake evaluates a vertex
    once, on one of its faces, so a Cycles reference per corner (a chair's edges, where
    faces of unlike normals meet) is baked on this."""
    objects = [replace(o, vertices=o.vertices[o.faces.ravel()],
                       faces=np.arange(o.faces.size).reshape(o.faces.shape))
               for o in desc.objects]
    return SceneDescription(objects=objects, lights=list(desc.lights))


def to_solver_scene(desc: SceneDescription):
    """Convert to the solver's input.

    Returns
    -------
    scene : SolverScene
        ``object_id`` = index into ``desc.objects``; ``material_id`` = 0.
    corners : (n_tri, 3) i8
        Vertex index, within its object, of every triangle corner.
    """
    try:
        from ..solver.scene import ROLES, Lights, SolverScene
    except ImportError:  # `scenes` imported top-level (repo root on sys.path, as in tests/)
        from solver.scene import ROLES, Lights, SolverScene
    for light in desc.lights:
        extra = set(light) - set(LIGHT_KEYS)
        if extra:
            raise ValueError(f"unknown light keys {sorted(extra)}")
    corners = [o.triangles() for o in desc.objects]
    tris = [o.vertices[c] for o, c in zip(desc.objects, corners)]
    counts = np.array([len(c) for c in corners], dtype=np.int64)
    oid = np.repeat(np.arange(len(desc.objects), dtype=np.int32), counts)
    rho = np.array([o.rho for o in desc.objects]).reshape(-1, 3)[oid]
    emi = np.array([o.emission for o in desc.objects]).reshape(-1, 3)[oid]
    role = np.array([ROLES[o.role] for o in desc.objects], dtype=np.int8).reshape(-1)[oid]
    cat = lambda a, shape: np.concatenate(a) if a else np.zeros(shape)  # noqa: E731
    scene = SolverScene.build(cat(tris, (0, 3, 3)), rho=rho, emission=emi,
                              emission_two_sided=True, object_id=oid,
                              lights=Lights.from_list(desc.lights), role=role)
    return scene, cat(corners, (0, 3)).astype(np.int64)


def reference_corners(desc: SceneDescription, ref) -> np.ndarray:
    """A per-corner reference bake of ``desc`` -- ``ref`` the arrays of
    ``scripts/cycles_reference.py`` for :func:`split_corners` of it (``value/<name>``,
    ``position/<name>`` per split vertex) -- as (n_tri, 3, 3) values at the corners of
    :func:`to_solver_scene`'s triangles, the layout of ``Solution.corner_values``."""
    split = split_corners(desc)
    scene, corners = to_solver_scene(split)
    out = np.zeros(corners.shape + (3,))
    for k, o in enumerate(split.objects):
        if not np.allclose(ref[f"position/{o.name}"], o.vertices, atol=1e-6):
            raise ValueError(f"{o.name}: the reference was baked on other geometry")
        m = scene.object_id == k
        out[m] = ref[f"value/{o.name}"][corners[m]]
    return out


def per_vertex(desc: SceneDescription, corners: np.ndarray, corner_values,
               object_id: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Average per-corner values onto each object's vertices.

    Parameters
    ----------
    corners : (n_tri, 3) i8, from :func:`to_solver_scene`.
    corner_values : (n_tri, 3, C) or (n_tri*3, C) f8, values at triangle corners.
    object_id : (n_tri,) i4, optional; by default the contiguous per-object order of
        :func:`to_solver_scene`.

    Returns
    -------
    dict name -> (V, C) f8 (vertices touched by no triangle get 0).
    """
    corners = np.asarray(corners, dtype=np.int64)
    vals = np.asarray(corner_values, dtype=float).reshape(corners.size, -1)
    if object_id is None:
        counts = [len(o.faces) * (o.faces.shape[1] - 2) for o in desc.objects]
        object_id = np.repeat(np.arange(len(desc.objects)), counts)
    oid = np.repeat(np.asarray(object_id), 3)
    flat = corners.reshape(-1)
    out = {}
    for i, o in enumerate(desc.objects):
        m = oid == i
        nv, c = len(o.vertices), vals.shape[1]
        s = np.zeros((nv, c))
        np.add.at(s, flat[m], vals[m])
        n = np.bincount(flat[m], minlength=nv)
        out[o.name] = s / np.maximum(n, 1)[:, None]
    return out


def corner_rms(values: np.ndarray, ref: np.ndarray, leave_out: np.ndarray) -> float:
    """RMS of the relative difference of two bakes' corner values (``corner_values``
    arrays, brightest channel) against ``ref``, over the corners not in ``leave_out``
    (:func:`contact_corners`) and not darker than 1 % of ref's brightest (where a
    relative difference means nothing)."""
    a, b = values.max(-1).ravel(), ref.max(-1).ravel()
    keep = (b > 1e-2 * b.max()) & ~leave_out
    return float(np.sqrt(np.mean(((a - b)[keep] / b[keep]) ** 2)))


def contact_corners(scene, distance: float = 0.01) -> np.ndarray:
    """(n_tri * 3,) bool: triangle corners (in ``corner_values(...).reshape(-1, ...)``
    order) where parts touch: within ``distance`` (m) of another object's surface (wheels
    on the floor, a monitor on a desk), or buried in another part of the same object --
    within ``distance`` of its surface, on its back side (a leaf's base in its stem, a
    leg in the desk top; parts are the objects' connected pieces). Irradiance there is a
    limit along a contact line, different on each side of it, or the few shadow rays that
    leak out of the part a corner is buried in; per-vertex comparisons leave these
    corners out. One pass per part over the corners inside its box grown by
    ``distance``."""
    try:
        from ..solver.lod import closest_point
        from ..solver.surfaces import _row_ids, connected_components
    except ImportError:  # `scenes` imported top-level (as in tests/ and benchmarks/)
        from solver.lod import closest_point
        from solver.surfaces import _row_ids, connected_components
    tri = scene.triangles
    pts = tri.reshape(-1, 3)
    # parts: corners of one object at one position are one vertex; connected pieces
    vid = _row_ids(np.repeat(scene.object_id, 3), pts + 0.0).reshape(-1, 3)
    comp = connected_components(int(vid.max()) + 1 if vid.size else 0,
                                np.r_[vid[:, 0], vid[:, 1]], np.r_[vid[:, 1], vid[:, 2]])
    part = comp[vid[:, 0]]
    po, oo = np.repeat(part, 3), np.repeat(scene.object_id, 3)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    out = np.zeros(len(pts), bool)
    order = np.argsort(part, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(part))]
    for b in range(len(bounds) - 1):   # a loop over parts, not triangles
        rows = order[bounds[b]:bounds[b + 1]]
        T, obj = tri[rows], scene.object_id[rows[0]]
        lo, hi = T.reshape(-1, 3).min(0) - distance, T.reshape(-1, 3).max(0) + distance
        near = np.flatnonzero((po != b) & ~out & (pts >= lo).all(1) & (pts <= hi).all(1))
        step = max(1, (1 << 21) // len(T))
        for s in range(0, len(near), step):
            c = near[s:s + step]
            k, f = np.repeat(c, len(T)), np.tile(np.arange(len(T)), len(c))
            _, q = closest_point(pts[k], T[f])
            d2 = ((q - pts[k]) ** 2).sum(1).reshape(len(c), len(T))
            j = d2.argmin(1)
            close = d2[np.arange(len(c)), j] < distance ** 2
            qj = q.reshape(len(c), len(T), 3)[np.arange(len(c)), j]
            behind = ((pts[c] - qj) * nrm[rows[j]]).sum(1) < 0
            out[c[close & ((oo[c] != obj) | behind)]] = True
    return out
