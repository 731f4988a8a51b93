"""Triangle geometry on stacked arrays.

Triangles are ``(n, 3, 3)`` float64 arrays (triangle, corner, xyz); barycentric coordinates
are ``(..., 3)`` weights of the three corners. Everything here is vectorised over ``n``.
"""
from __future__ import annotations

import numpy as np

# The R2 low-discrepancy sequence (Roberts 2018): well stratified for any sample count.
_PHI2 = 1.32471795724474602596
_R2 = np.array([1.0 / _PHI2, 1.0 / _PHI2 ** 2])


def orthonormal(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (k,3) completing each unit d (k,3) to an orthonormal frame."""
    helper = np.where(np.abs(d[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    a = np.cross(helper, d)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return a, np.cross(d, a)


def cosine_directions(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One cosine-distributed unit direction (k,3) about each unit normal n (k,3)."""
    u1, u2 = rng.random(len(n)), 2.0 * np.pi * rng.random(len(n))
    r = np.sqrt(u1)
    a, b = orthonormal(n)
    return ((r * np.cos(u2))[:, None] * a + (r * np.sin(u2))[:, None] * b
            + np.sqrt(1.0 - u1)[:, None] * n)


def cross_normals(tri: np.ndarray) -> np.ndarray:
    """Unnormalised normals (v1 - v0) x (v2 - v0), shape (n, 3); |n| = 2 * area."""
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def normals_areas(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (n, 3) (zero for degenerate triangles) and areas (n,)."""
    c = cross_normals(tri)
    two_a = np.linalg.norm(c, axis=1)
    n = np.divide(c, two_a[:, None], out=np.zeros_like(c), where=two_a[:, None] > 0)
    return n, 0.5 * two_a


def radii(tri: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(m,) distance from each centre (m,3) to the farthest corner of its triangle (m,3,3)."""
    return np.linalg.norm(tri - centre[:, None], axis=2).max(1)


def box_distance(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(m,) distances of points x (m,3) from the box [lo, hi] (0 inside)."""
    return np.linalg.norm(np.maximum(np.maximum(lo - x, x - hi), 0.0), axis=1)


def subdivide(tri: np.ndarray) -> np.ndarray:
    """4-way midpoint subdivision (thesis Figure 3.4), keeping the winding.

    Returns (n, 4, 3, 3): children 0, 1, 2 at corners 0, 1, 2 and child 3 in the middle
    (corners: midpoints of edges 12, 20, 01). :func:`child_bary` maps coordinates.
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = (a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5
    return np.stack([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                     np.stack([ca, bc, c], 1), np.stack([bc, ca, ab], 1)], 1)


def child_bary(bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which child of :func:`subdivide` holds each point, and its coordinates there.

    bary: (k, 3). Returns (slot (k,) int, child_bary (k, 3)).
    """
    u, v, w = bary[:, 0], bary[:, 1], bary[:, 2]
    slot = np.full(len(bary), 3, dtype=np.int64)
    slot[w >= 0.5] = 2
    slot[v >= 0.5] = 1
    slot[u >= 0.5] = 0
    out = np.stack([1 - 2 * u, 1 - 2 * v, 1 - 2 * w], 1)  # middle child
    for s in range(3):
        m = slot == s
        b2 = 2 * bary[m]
        b2[:, s] -= 1
        out[m] = b2
    return slot, np.clip(out, 0.0, 1.0)


def sample_bary(count: int, samples: int, rng: np.random.Generator) -> np.ndarray:
    """Stratified points in triangles: (count, samples, 3) barycentric coordinates.

    A Cranley-Patterson-rotated R2 sequence folded into the triangle, one random rotation
    per row, so each row's points are evenly spread and rows are independent.
    """
    k = np.arange(1, samples + 1)[:, None] * _R2[None, :]
    uv = k[None, :, :] + rng.random((count, 1, 2))
    uv -= np.floor(uv)                # mod 1 (np.mod is 2x slower)
    u, v = uv[..., 0], uv[..., 1]
    flip = u + v > 1.0                # fold the unit square onto the triangle
    out = np.empty(uv.shape[:-1] + (3,))
    out[..., 1] = np.where(flip, 1.0 - u, u)
    out[..., 2] = np.where(flip, 1.0 - v, v)
    out[..., 0] = 1.0 - out[..., 1] - out[..., 2]
    return out


def sample_bary_pairs(count: int, samples: int, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Stratified point pairs on two triangles: two (count, samples, 3) barycentric arrays,
    each a rotated R2 set; the second is shuffled per row so that the pairs cover the
    product of the two triangles (the same sequence on both sides would pair
    correlated points)."""
    bp = sample_bary(count, samples, rng)
    bq = sample_bary(count, samples, rng)
    perm = rng.permuted(np.tile(np.arange(samples), (count, 1)), axis=1)
    return bp, bq[np.arange(count)[:, None], perm]


def sample_in_front(x: np.ndarray, nx: np.ndarray, tri: np.ndarray, samples: int,
                    rng: np.random.Generator) -> np.ndarray:
    """Points (k, samples, 3) uniform on the part of each triangle tri (k,3,3) in front of
    the plane through x (k,3) with normal nx (k,3); the whole triangle where no part is.

    The part in front is a triangle or a quad (one plane clips a triangle,
    Sutherland-Hodgman), held as two triangles (the second of zero area for a triangle);
    each sample picks one in proportion to its area. Shadow rays towards a source that
    lies mostly behind a point's plane (the floor beside a box seen from the box's foot)
    then all count, instead of most of them falling behind and leaving none."""
    k = len(tri)
    d = np.einsum("kcx,kx->kc", tri - x[:, None, :], nx)
    pos = d > 0
    npos = pos[:, 0].astype(np.int64) + pos[:, 1] + pos[:, 2]   # a sum over 3 is slower
    pick = rng.random((k, samples))
    b = sample_bary(k, samples, rng)
    split = (npos == 1) | (npos == 2)
    part = np.flatnonzero(split)
    if len(part) == 0:
        return points_at(tri, b)      # every row wholly in front (or behind): the triangle
    out = np.empty((k, samples, 3))
    whole = np.flatnonzero(~split)
    out[whole] = points_at(tri[whole], b[whole])
    tri, d, npos, pick, b, pos = tri[part], d[part], npos[part], pick[part], b[part], pos[part]
    # roll each triangle so that its odd corner comes first: the one in front when one
    # is, the one behind when two are
    odd = np.where(npos == 1, np.argmax(pos, 1), np.argmin(pos, 1))
    idx = (odd[:, None] + np.arange(3)) % 3
    v = np.take_along_axis(tri, idx[:, :, None], 1)
    dv = np.take_along_axis(d, idx, 1)
    v0, v1, v2 = v[:, 0], v[:, 1], v[:, 2]

    def cut(a, b, da, db):  # where edge a-b crosses the plane
        t = np.divide(da, da - db, out=np.zeros_like(da), where=da != db)
        return a + t[:, None] * (b - a)

    p01 = cut(v0, v1, dv[:, 0], dv[:, 1])
    p02 = cut(v0, v2, dv[:, 0], dv[:, 2])
    one = (npos == 1)[:, None, None]
    T1 = np.where(one, np.stack([v0, p01, p02], 1), np.stack([p01, v1, v2], 1))
    T2 = np.where(one, np.repeat(v0[:, None], 3, 1), np.stack([p01, v2, p02], 1))
    a1 = np.linalg.norm(cross_normals(T1), axis=1)
    a2 = np.linalg.norm(cross_normals(T2), axis=1)
    second = pick * np.maximum(a1 + a2, 1e-300)[:, None] >= a1[:, None]
    # a row with one corner in front has no second triangle (a2 = 0: never picked)
    pts = points_at(T1, b)
    two = np.flatnonzero(second.any(1))
    pts[two] = np.where(second[two][..., None], points_at(T2[two], b[two]), pts[two])
    out[part] = pts
    return out


def points_at(tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Points of (n, 3, 3) triangles at (n, k, 3) coordinates: (n, k, 3)."""
    return np.matmul(bary, tri)  # a batched (k,3) x (3,3) product; einsum is 6x slower


def barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (..., 3) of points p (..., d) in triangles a, b, c (..., d),
    2-D or 3-D (points off a 3-D triangle's plane are projected onto it); a degenerate
    triangle gives coordinates (1, 0, 0)."""
    v0, v1, v2 = b - a, c - a, p - a
    d00 = (v0 * v0).sum(-1)
    d01 = (v0 * v1).sum(-1)
    d11 = (v1 * v1).sum(-1)
    d20 = (v2 * v0).sum(-1)
    d21 = (v2 * v1).sum(-1)
    den = d00 * d11 - d01 * d01
    den = np.where(den == 0, np.inf, den)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - v - w, v, w], -1)


def triangle_bary(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(k,3) barycentric coordinates of points p (k,3) in triangles tri (k,3,3)
    (:func:`barycentric`, one triangle per point)."""
    return barycentric(p, tri[:, 0], tri[:, 1], tri[:, 2])


def point_keys(region: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Exact identity of points (k,3) within regions (k,) -- or (k,m): several columns
    that together name the surface --: a void view of their bytes, for np.unique (a
    corner shared by several triangles of one region is one point)."""
    region = np.asarray(region, np.float64)
    region = region[:, None] if region.ndim == 1 else region
    rows = np.ascontiguousarray(np.concatenate([region, pts], 1))
    return rows.view(np.dtype((np.void, 8 * rows.shape[1]))).ravel()


def distinct_points(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct points among ``keys`` (:func:`point_keys`): (rows (d,) of their first
    occurrences, in input order; back (k,) each point's place among them), so that
    ``values(rows)[back]`` evaluates each distinct point once. Input order, not the keys'
    byte order: a gather's sampling then does not depend on the coordinates' bit
    patterns (the same bake at every scene scale)."""
    _, first, inv = np.unique(keys, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return first[order], rank[inv.ravel()]
