"""Smooth evaluation of a solved hierarchy anywhere on its roots (thesis §4.4).

The leaves hold constant irradiance. :class:`Field` turns them into a continuous,
piecewise-linear function on each planar region:

1. leaf corners are identified exactly within a region (children's corners are midpoints
   computed identically on both sides of an edge, and neighbouring roots share their
   vertices bit for bit), giving vertex ids ``vid`` (leaves, 3);
2. each vertex takes the area-weighted mean of the leaves around it;
3. T-vertices — a vertex in the middle of a larger neighbour's edge — are set to the
   linear interpolation along that edge, coarse levels first, recursively, so the function
   is continuous across every element boundary (no T-vertex seams);
4. a query (root, barycentric) descends the quadtree to its leaf and interpolates the leaf's
   three vertex values.

Values are irradiance H (W/m^2); :meth:`Field.at` applies the output convention.
"""
from __future__ import annotations

import numpy as np

from .geometry import child_bary
from .hierarchy import Hierarchy


MEAN_MATCHING_STEPS = 4


def _keys(region: np.ndarray, pts: np.ndarray) -> np.ndarray:
    rows = np.ascontiguousarray(np.concatenate([region[:, None].astype(np.float64), pts], 1))
    return rows.view(np.dtype((np.void, 32))).ravel()


class Field:
    def __init__(self, H: Hierarchy, Ht: np.ndarray, root_region: np.ndarray):
        self.H = H
        self.Ht = Ht
        leaves = H.leaves
        self.leaf_of = np.full(H.n, -1)
        self.leaf_of[leaves] = np.arange(len(leaves))
        reg = np.repeat(root_region[H.root[leaves]], 3)
        pts = H.tri[leaves].reshape(-1, 3)
        keys = _keys(reg, pts)
        ukeys, vid = np.unique(keys, return_inverse=True)
        self.vid = vid.reshape(-1, 3)
        nv = len(ukeys)
        w = np.repeat(H.area[leaves], 3)
        val = np.zeros((nv, 3))
        for c in range(3):
            val[:, c] = np.bincount(vid, w * np.repeat(Ht[leaves, c], 3), minlength=nv)
        wsum = np.bincount(vid, w, minlength=nv)
        val /= wsum[:, None]
        vpos = np.zeros((nv, 3))
        vpos[vid] = pts
        vreg = np.zeros(nv)
        vreg[vid] = reg
        level = H.level[leaves]
        self._fix_t_vertices(val, vpos, vreg, ukeys, level)
        # mean matching: move the vertex values until each leaf's interpolant has the leaf's
        # mean. Plain averaging flattens peaks and biases boundary vertices towards the
        # interior; a linear field is a fixed point of this correction, so it is reproduced
        # exactly, boundaries included.
        target = Ht[leaves]
        for _ in range(MEAN_MATCHING_STEPS):
            r = target - val[self.vid].mean(1)
            for c in range(3):
                val[:, c] += np.bincount(vid, w * np.repeat(r[:, c], 3), minlength=nv) / wsum
            self._fix_t_vertices(val, vpos, vreg, ukeys, level)
        np.maximum(val, 0.0, out=val)
        self.values = val

    def _fix_t_vertices(self, val, vpos, vreg, ukeys, leaf_level) -> None:
        vid = self.vid
        for lev in np.unique(leaf_level):
            rows = vid[leaf_level == lev]
            a = rows[:, [0, 1, 2]].ravel()
            b = rows[:, [1, 2, 0]].ravel()
            while len(a):
                mid = (vpos[a] + vpos[b]) * 0.5
                k = _keys(vreg[a], mid)
                pos = np.searchsorted(ukeys, k)
                pos = np.minimum(pos, len(ukeys) - 1)
                found = ukeys[pos] == k
                a, b, m = a[found], b[found], pos[found]
                val[m] = 0.5 * (val[a] + val[b])
                a, b = np.concatenate([a, m]), np.concatenate([m, b])

    def irradiance(self, root: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Irradiance H (k,3) at points given by root rows (k,) and barycentrics (k,3)."""
        H = self.H
        e = root.astype(np.int64).copy()
        b = bary.astype(float).copy()
        active = np.flatnonzero(H.first_child[e] >= 0)
        while len(active):
            slot, nb = child_bary(b[active])
            e[active] = H.first_child[e[active]] + slot
            b[active] = nb
            active = active[H.first_child[e[active]] >= 0]
        v = self.values[self.vid[self.leaf_of[e]]]  # (k, 3 corners, 3 rgb)
        return np.einsum("kc,kcx->kx", b, v)
