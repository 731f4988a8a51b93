"""Shadow rays through Embree (``embreex``), batched, at any scene scale.

Embree works in float32. Coordinates are shifted to the scene's centre and scaled to a unit
box before conversion, so a 1 mm and a 10 km scene keep the same relative precision; rays
start and stop ``RAY_EPSILON`` (in unit-box units) short of their end points so that a
ray does not hit the surface it leaves or the one it reaches.

Queries may come from several threads at once (:mod:`solver.parallel`): the scene is
committed (built) by a first query, under a lock, and the ray count is kept under it too.
An ``Occluders`` pickles as its float32 triangles and is built again at its first query
after it is unpickled (a cluster solved in a worker process comes back with its solution,
which the caller seldom traces again: five BVH builds were 0.30 s of the 0.35 s of
unpickling an office cluster's result on a 16-office floor).
"""
from __future__ import annotations

import threading

import numpy as np

RAY_EPSILON = 2e-6   # of the scene's extent
BATCH = 1 << 20      # rays per Embree call
ENCLOSURE_MIN_DISTANCE = 1e-4  # of the scene's extent: see segments_visible


def _dot_t(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N,) row dot products of component-major vectors (3,N)."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


class Occluders:
    """The triangles that block light (both sides), ready for segment queries."""

    def __init__(self, tri: np.ndarray):
        self.centre, self.scale = self.unit_box(tri)
        self.count = len(tri)
        self.rays = 0
        self._verts = ((tri - self.centre) * self.scale).astype(np.float32) if len(tri) else None
        self._lock = threading.Lock()
        self._scene = None
        self._embree()

    @staticmethod
    def unit_box(tri: np.ndarray) -> tuple[np.ndarray, float]:
        """The centre (3,) and scale of triangles (k,3,3): what maps them into a unit box."""
        pts = tri.reshape(-1, 3) if len(tri) else np.zeros((1, 3))
        lo, hi = pts.min(0), pts.max(0)
        return 0.5 * (lo + hi), 1.0 / max(float((hi - lo).max()), 1e-300)

    def _embree(self):
        """The embree scene, built at the first call (None without triangles)."""
        if self._scene is None and self._verts is not None:
            with self._lock:
                if self._scene is None:
                    self._build()
        return self._scene

    def _build(self) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        scene = rtcore_scene.EmbreeScene()
        self._mesh = TriangleMesh(scene, self._verts)
        # the first query builds the BVH: here, under the lock, before another thread
        # can see the scene
        scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32),
                  query="OCCLUDED")
        self._scene = scene

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_lock", "_scene", "_mesh")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
        self._scene = None

    def count_rays(self, n: int) -> None:
        with self._lock:
            self.rays += n

    def _to_unit(self, p: np.ndarray) -> np.ndarray:
        return (p - self.centre) * self.scale

    def _to_unit_t(self, p: np.ndarray) -> np.ndarray:
        """:meth:`_to_unit` of points (N,3), component-major (3,N)."""
        # a new array (p.T of one row would be p's own memory, shifted in place)
        u = np.subtract(p.T, self.centre[:, None], order="C")
        u *= self.scale
        return u

    def segments_visible(self, a: np.ndarray, b: np.ndarray, na: np.ndarray | None = None,
                         nb: np.ndarray | None = None) -> np.ndarray:
        """(N,) float 1.0 where the open segment a-b (N,3) world points is unblocked.

        na, nb: the surface normals at a and b (N,3); the end points are lifted off their
        surfaces along them (towards the other end) so grazing rays do not hit the very
        surfaces they join after float32 rounding."""
        n = len(a)
        out = np.ones(n)
        scene = self._embree()
        if scene is None or n == 0:
            return out
        self.count_rays(n)
        # component-major (3, N): numpy's arithmetic on (N, 3) rows broadcast against (3,)
        # or (N, 1) is several times slower per element, and the arithmetic around the
        # rays cost 5x the rays themselves (200k segments on an office: 78-93 ms, embree's
        # part 14 ms; this way 53-66 ms, the same answers)
        ua, ub = self._to_unit_t(a), self._to_unit_t(b)
        if na is not None:
            na = na.T
            ua += na * (RAY_EPSILON * np.sign(_dot_t(ub - ua, na)))
        if nb is not None:
            nb = nb.T
            ub += nb * (RAY_EPSILON * np.sign(_dot_t(ua - ub, nb)))
        d = ub - ua
        length = np.sqrt(_dot_t(d, d))
        ok = length > 3 * RAY_EPSILON
        np.divide(d, length, out=d, where=length > 0)
        d[:, ~(length > 0)] = 0.0
        org = ua + d * RAY_EPSILON       # the ray starts a hair off its end point ...
        dist = length - 2 * RAY_EPSILON  # ... and stops as short of the other
        idx = np.flatnonzero(ok)
        every = len(idx) == n       # (nearly always): slices, not index copies
        for s in range(0, len(idx), BATCH):
            j = slice(s, s + BATCH) if every else idx[s:s + BATCH]
            o32 = np.ascontiguousarray(org[:, j].T, dtype=np.float32)
            d32 = np.ascontiguousarray(d[:, j].T, dtype=np.float32)
            hit = scene.run(o32, d32, dists=dist[j].astype(np.float32), query="OCCLUDED")
            out[j] = (np.asarray(hit) < 0).astype(float)
        return out

    def inside(self, a: np.ndarray, direction: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """(N,) bool: the ray from a (N,3) -- lifted off its surface along its unit normal
        (N,3) -- along the unit direction (N,3) first hits a back face: a lies inside a
        closed object (the floor under a box standing on it)."""
        n = len(a)
        out = np.zeros(n, bool)
        scene = self._embree()
        if scene is None or n == 0:
            return out
        self.count_rays(n)
        org = self._to_unit(a) + (normal + direction) * RAY_EPSILON
        for s in range(0, n, BATCH):
            d = direction[s:s + BATCH]
            res = scene.run(org[s:s + BATCH].astype(np.float32), d.astype(np.float32),
                            output=1)
            hit = np.asarray(res["primID"]) >= 0
            # a back face hit right at the start is float32 noise at a crease, not an
            # enclosure (whose walls are a macroscopic distance away)
            out[s:s + BATCH] = hit & ((np.asarray(res["Ng"], dtype=float) * d).sum(1) > 0) & (
                np.asarray(res["tfar"], dtype=float) > ENCLOSURE_MIN_DISTANCE)
        return out

    def rays_visible(self, a: np.ndarray, direction: np.ndarray,
                     normal: np.ndarray | None = None) -> np.ndarray:
        """(N,) float 1.0 where the ray from a (N,3) along unit direction escapes."""
        n = len(a)
        out = np.ones(n)
        scene = self._embree()
        if scene is None or n == 0:
            return out
        self.count_rays(n)
        org = self._to_unit(a) + direction * RAY_EPSILON
        if normal is not None:
            org = org + normal * RAY_EPSILON
        for s in range(0, n, BATCH):
            hit = scene.run(org[s:s + BATCH].astype(np.float32),
                            direction[s:s + BATCH].astype(np.float32), query="OCCLUDED")
            out[s:s + BATCH] = (np.asarray(hit) < 0).astype(float)
        return out
