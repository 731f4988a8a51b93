"""The element hierarchy: root triangles and their 4-way midpoint subdivisions, as arrays.

Layout (``n`` elements, grown in batches; children of one element are 4 consecutive rows
created after their parent, so row order is a valid top-down order):

===========  ============  ================================================================
field        shape/dtype   meaning
===========  ============  ================================================================
tri          (n,3,3) f8    corners (winding = front face)
normal       (n,3) f8      unit front normal
centre       (n,3) f8      centroid
radius       (n,) f8       distance from the centroid to the farthest corner
area         (n,) f8       area
root         (n,) i8       root triangle the element descends from
parent       (n,) i8       parent row, -1 for roots
first_child  (n,) i8       row of child 0 (children are first_child + 0..3), -1 for leaves
level        (n,) i8       0 for roots
slot         (n,) i8       which child of its parent (0..3, see geometry.subdivide)
B            (n,3) f8      radiosity estimate (W/m^2), per channel
Brange       (n,) f8       spread of the leaf radiosities below the element (after a solve)
boost        (n,) f8       oracle weight for dim receivers (1 until a solve; see solve.py)
rays_cast    (n,) f8       exposure probe rays cast from the element's points ...
rays_inside  (n,) f8       ... and how many of them started inside a closed object
probed       (n,) bool     the element's own probe rays were cast (else: its parent's
                           estimate, as one pseudo-ray)
===========  ============  ================================================================

Per-root attributes (``rho``, emitted radiosity ``Be`` = pi L_e, ``weight`` of the
refinement oracle) are looked up through ``root`` and cached per element.
"""
from __future__ import annotations

import numpy as np

from .geometry import (cosine_directions, normals_areas, points_at, radii, sample_bary,
                       subdivide)

PROBE_RAYS = 16   # exposure probe rays per element
CORNER_INSET = 1e-3  # corner probes: the corners moved this much of the way to the centroid
SLIVER = 0.5      # exposed points counted for an element whose probes all started inside
                  # but one of whose corners lies outside (see probe_exposure)


class Hierarchy:
    _FIELDS = ("tri", "normal", "centre", "radius", "area", "root", "parent", "first_child",
               "level", "slot", "B", "Brange", "rho", "Be", "weight", "boost", "rays_cast",
               "rays_inside", "probed")

    def __init__(self, root_tri: np.ndarray, rho: np.ndarray, Be: np.ndarray,
                 weight: np.ndarray, exposed: np.ndarray | None = None):
        """``exposed`` (r,) bool: roots wholly exposed by definition, whose elements are
        never probed (light that is not the scene's geometry: a localised sub-scene's
        fixed emitters, see :func:`solver.solve.solve`)."""
        r = len(root_tri)
        self.root_exposed = np.zeros(r, bool) if exposed is None else np.asarray(exposed, bool)
        normal, area = normals_areas(root_tri)
        self.n = r
        self.root_rho, self.root_Be, self.root_weight = rho, Be, weight
        self.tri = root_tri.copy()
        self.normal = normal
        self.centre = root_tri.mean(1)
        self.radius = radii(root_tri, self.centre)
        self.area = area
        self.root = np.arange(r)
        self.parent = np.full(r, -1)
        self.first_child = np.full(r, -1)
        self.level = np.zeros(r, np.int64)
        self.slot = np.zeros(r, np.int64)
        self.B = Be.copy()
        self.Brange = np.zeros(r)
        self.rays_cast = np.zeros(r)
        self.rays_inside = np.zeros(r)
        self.probed = np.zeros(r, bool)
        self.rho = rho.copy()
        self.Be = Be.copy()
        self.weight = weight.copy()
        self.boost = np.ones(r)

    @property
    def leaves(self) -> np.ndarray:
        return np.flatnonzero(self.first_child < 0)

    def children(self, idx: np.ndarray) -> np.ndarray:
        """(k, 4) child rows of elements that have children."""
        return self.first_child[idx][:, None] + np.arange(4)

    def ensure_children(self, idx: np.ndarray) -> None:
        """Create the four children of every element in idx that has none (one batch)."""
        idx = np.unique(idx)
        idx = idx[self.first_child[idx] < 0]
        k = len(idx)
        if k == 0:
            return
        kids = subdivide(self.tri[idx]).reshape(-1, 3, 3)
        centre = kids.mean(1)
        start = self.n
        rep = np.repeat(idx, 4)
        new = {
            "tri": kids,
            "normal": self.normal[rep],  # planar: children keep the parent's exact normal
            "centre": centre,
            "radius": radii(kids, centre),
            "area": self.area[rep] * 0.25,
            "root": self.root[rep],
            "parent": rep,
            "first_child": np.full(4 * k, -1),
            "level": self.level[rep] + 1,
            "slot": np.tile(np.arange(4), k),
            "B": self.B[rep],
            "Brange": np.zeros(4 * k),
            # children start from their parent's estimate, as one pseudo-ray
            "rays_cast": np.ones(4 * k),
            "rays_inside": 1.0 - self.exposed_fraction()[rep],
            "probed": np.zeros(4 * k, bool),
            "rho": self.rho[rep],
            "Be": self.Be[rep],
            "weight": self.weight[rep],
            "boost": self.boost[rep],
        }
        for f in self._FIELDS:
            setattr(self, f, np.concatenate([getattr(self, f), new[f]]))
        self.first_child[idx] = start + 4 * np.arange(k)
        self.n = start + 4 * k

    MIN_EXPOSURE = 0.01

    def exposed_fraction(self, rows=slice(None)) -> np.ndarray:
        """The fraction of each element (all, or ``rows``) not inside a closed object (the
        floor under a box standing on it), estimated by :meth:`probe_exposure`; 1 before
        any probe."""
        cast, inside = self.rays_cast[rows], self.rays_inside[rows]
        return 1.0 - np.divide(inside, cast, out=np.zeros(np.shape(cast)), where=cast > 0)

    @property
    def exposure(self) -> np.ndarray:
        """(n,) :meth:`exposed_fraction`, at least :data:`MIN_EXPOSURE`: what a source's
        radiosity is divided by (a wholly enclosed element has B = 0 anyway)."""
        return np.maximum(self.exposed_fraction(), self.MIN_EXPOSURE)

    def exposed_B(self, rows: np.ndarray, emitted: bool = True) -> np.ndarray:
        """(k,3) what the exposed part of each element row radiates: B / exposure;
        ``emitted`` False: its reflected light only, (B - Be) / exposure."""
        e = np.maximum(self.exposed_fraction(rows), self.MIN_EXPOSURE)
        B = self.B[rows] if emitted else self.B[rows] - self.Be[rows]
        return B / e[:, None]

    def probe_exposure(self, rows: np.ndarray, occ, rng: np.random.Generator) -> None:
        """Estimate the exposure of the element rows not probed yet: :data:`PROBE_RAYS`
        stratified points on each, a cosine-distributed ray from each; a point whose ray
        first hits a back face is inside a closed object. (The shadow rays of the links
        cannot tell: a ray from a box's side towards the floor under the box never leaves
        the box, and the floor seen from there looked fully exposed.)"""
        rows = np.unique(rows[~self.probed[rows] & ~self.root_exposed[self.root[rows]]])
        if len(rows) == 0:
            return
        K = PROBE_RAYS
        pts = points_at(self.tri[rows], sample_bary(len(rows), K, rng))
        self.set_exposure(rows, self.count_outside(rows, pts, occ, rng)[1], K)

    def count_outside(self, rows: np.ndarray, pts: np.ndarray, occ,
                      rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """The points pts (k,K,3) on element rows (k,) outside every closed object
        (:meth:`outside`, (k,K) bool) and how many count as exposed (k,): an element
        whose points all start inside may still reach out of the object by a sliver
        along its edge (a floor element under a box's side), and with a corner outside
        (:meth:`outside_corner`) counts :data:`SLIVER` points. Also which rows are such
        slivers (k,) and their corner outside (k,3; NaN on the other rows)."""
        out = self.outside(rows, pts, occ, rng)
        exposed = out.sum(1).astype(float)
        sliver = np.zeros(len(rows), bool)
        corner = np.full((len(rows), 3), np.nan)
        none = np.flatnonzero(exposed == 0)
        if len(none):
            has, c = self.outside_corner(rows[none], occ, rng)
            exposed[none[has]] = SLIVER
            sliver[none[has]], corner[none[has]] = True, c[has]
        return out, exposed, sliver, corner

    def outside(self, rows: np.ndarray, pts: np.ndarray, occ, rng: np.random.Generator
                ) -> np.ndarray:
        """(k,K) which of the points pts (k,K,3) on element rows (k,) lie outside every
        closed object: a cosine-distributed ray from each, lifted off the element along
        its normal, does not first hit a back face (:meth:`Occluders.inside`)."""
        K = pts.shape[1]
        nrm = np.repeat(self.normal[rows], K, 0)
        return ~occ.inside(pts.reshape(-1, 3), cosine_directions(nrm, rng),
                           nrm).reshape(-1, K)

    def outside_corner(self, rows: np.ndarray, occ, rng: np.random.Generator
                       ) -> tuple[np.ndarray, np.ndarray]:
        """For element rows (k,): whether one of their corners, moved
        :data:`CORNER_INSET` of the way to the centroid, lies outside every closed
        object (k,) bool, and the first such corner (k,3) (rows without one: their
        first corner, unused).

        Against convex closed objects this tells an element wholly inside (every corner
        inside) from one reaching out by a sliver that its stratified points missed: the
        part of a triangle outside a convex set holds one of its corners. A floor
        element under a box's side, 9 cm across with its 16 points under the box, was
        taken for wholly enclosed, radiated nothing, and was never split: the box side's
        corners on the floor, which see the floor within a hair of the box's foot, lost
        the floor's half of their light (E/pi 0.117 where Cycles finds 0.235)."""
        c = self.centre[rows][:, None]
        pts = c + (1.0 - CORNER_INSET) * (self.tri[rows] - c)
        out = self.outside(rows, pts, occ, rng)
        return out.any(1), pts[np.arange(len(rows)), out.argmax(1)]

    def set_exposure(self, rows: np.ndarray, exposed: np.ndarray, samples: int) -> None:
        """The exposure of element rows from ``exposed`` (per row) of ``samples`` points
        found outside every closed object, replacing their probes."""
        self.rays_cast[rows] = samples
        self.rays_inside[rows] = samples - exposed
        self.probed[rows] = True

    def pull_exposure(self) -> None:
        """Every parent's exposure becomes the mean of its children's (equal areas), bottom
        up: a source's radiosity is the area mean of its children's, so B / exposure --
        what its exposed part radiates -- is then the same whether a link reaches the
        parent or its children. The children's fractions are averaged unclamped: a
        parent with one quarter exposed is 1/4 exposed, not 1/4 + 3/4 of the clamp
        (that made the floor at a box's foot radiate half what it does)."""
        e = self.exposed_fraction()
        for lev in self.levels()[::-1]:
            par = lev[self.first_child[lev] >= 0]
            if len(par):
                e[par] = e[self.children(par)].mean(1)
        inner = self.first_child >= 0
        self.rays_cast[inner] = 1.0
        self.rays_inside[inner] = 1.0 - e[inner]

    def levels(self) -> list[np.ndarray]:
        """Rows per level, level 0 first."""
        order = np.argsort(self.level, kind="stable")
        counts = np.bincount(self.level)
        return np.split(order, np.cumsum(counts)[:-1])

    def nbytes(self) -> int:
        return sum(getattr(self, f).nbytes for f in self._FIELDS)
