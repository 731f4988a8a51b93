"""Form factors between elements, vectorised over pairs (receiver p, source q).

Conventions: ``F_pq`` is the form factor from receiver p to source q (the fraction of the
energy leaving p that reaches q), so that p gathers irradiance ``H_p = sum_q F_pq B_q``.

- :func:`facing` classifies pairs by the signed distances of each triangle's corners to the
  other's plane: NONE (no transfer possible), FULL, or PARTIAL (one straddles the other's
  plane — thesis §3.3 and Figure 3.6, where the centre-to-centre estimate goes wrong);
  :func:`facing_grid` does it for every pair of two sets (a refinement's first wavefront).
- :func:`point_to_triangle` is the exact unoccluded form factor from a differential area to a
  triangle wholly in front of it (Lambert's contour integral). It replaces the thesis's
  point-to-disk estimate (Eq. 2.34, ``A cos1 cos2 / (pi r^2 + A)``) everywhere — in the
  oracle and in the links — because the disk estimate is far off for large, near sources:
  measured here, 17 % low for two perpendicular unit squares sharing an edge at 4 samples,
  and 25-30 % off for links from a room's corner to a nearby wall root.
- :func:`point_to_clipped_triangle` does the same for PARTIAL pairs, clipping the source to
  the receiver point's hemisphere: the sampling fix of §3.3 (the thesis's ``RaycastFF``)
  without the bias of its disk-per-sample estimate, which underestimates near pairs.
- :func:`point_to_triangle_bound` bounds either from above with a few dot products.
"""
from __future__ import annotations

import numpy as np

NONE, FULL, PARTIAL = 0, 1, 2


def facing(tri_p, n_p, c_p, tri_q, n_q, c_q, tol) -> np.ndarray:
    """(k,) codes NONE / FULL / PARTIAL for pairs of triangles (k,3,3) with unit normals
    (k,3) and centres (k,3); tol is the plane thickness (scale-aware)."""
    return _classify(_heights(tri_q, n_p, c_p),   # source corners vs p's plane
                     _heights(tri_p, n_q, c_q),   # receiver corners vs q's plane
                     tol)


def facing_grid(tri_p, n_p, c_p, tri_q, n_q, c_q, tol, block: int = 1 << 20
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`facing` for every pair of a set of receivers (a,3,3) and of sources (b,3,3):
    (i, j, code) of the pairs that are not NONE, receiver-major (as
    ``np.repeat(range(a), b), np.tile(range(b), a)``).

    The corner heights of a block of receivers against all sources are one matrix
    product, so the pairs facing away (80 % of an office cluster's root pairs) cost no
    per-pair gathers: on a 4-office floor's solves 9.7 M root pairs, of which 1.9 M face."""
    a, b = len(tri_p), len(tri_q)
    off_p, off_q = (c_p * n_p).sum(1), (c_q * n_q).sum(1)
    flat_q = tri_q.reshape(-1, 3)
    rows = max(1, block // max(3 * b, 1))
    out_i, out_j, out_c = [], [], []
    for s in range(0, a, rows):
        e = min(a, s + rows)
        dq = (n_p[s:e] @ flat_q.T).reshape(e - s, b, 3) - off_p[s:e, None, None]
        dp = (tri_p[s:e].reshape(-1, 3) @ n_q.T).reshape(e - s, 3, b).transpose(0, 2, 1)
        dp = dp - off_q[None, :, None]
        code = _classify(dq.reshape(-1, 3), dp.reshape(-1, 3), tol)
        k = np.flatnonzero(code != NONE)
        out_i.append(s + k // b)
        out_j.append(k % b)
        out_c.append(code[k])
    if not out_i:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_c)


def _classify(dq: np.ndarray, dp: np.ndarray, tol: float) -> np.ndarray:
    """Codes from the (k,3) heights of the source's corners over the receiver's plane
    (dq) and of the receiver's over the source's (dp)."""
    # column by column: max / min over an axis of length 3 are 5x slower
    q_front = (dq[:, 0] > tol) | (dq[:, 1] > tol) | (dq[:, 2] > tol)
    p_front = (dp[:, 0] > tol) | (dp[:, 1] > tol) | (dp[:, 2] > tol)
    q_behind = (dq[:, 0] < -tol) | (dq[:, 1] < -tol) | (dq[:, 2] < -tol)
    p_behind = (dp[:, 0] < -tol) | (dp[:, 1] < -tol) | (dp[:, 2] < -tol)
    code = np.where(q_front & p_front, FULL, NONE)
    code[(code == FULL) & (q_behind | p_behind)] = PARTIAL
    return code


def _heights(tri: np.ndarray, n: np.ndarray, o: np.ndarray) -> np.ndarray:
    """(k,3) heights of the corners of triangles tri (k,3,3) over the planes through o
    (k,3) with normals n (k,3) (the offset subtracted after the product: 2x faster)."""
    return np.einsum("kcx,kx->kc", tri, n) - np.einsum("kx,kx->k", o, n)[:, None]


def _contour(P: np.ndarray, x: np.ndarray, nx: np.ndarray) -> np.ndarray:
    """Lambert's contour integral: form factor from differential areas at x (k,K,3) with
    normals nx (k,3) to the polygons with corners P (k,K,m,3), |sum_i gamma_i g_i . n| / 2 pi
    (gamma_i the angle an edge subtends, g_i the unit normal of the plane through x and the
    edge). This is the solver's innermost loop: the corner directions are laid out
    component-major, (m, 3, k, K), so that every step below is a contiguous array
    operation, and the sum runs over the m edges (3.8x faster than the same arithmetic on
    (k, K, m, 3) views, measured on 262k point-triangle pairs). The directions are not
    normalised: an edge's angle (atan2 of |a x b| and a . b) and its plane's normal
    ((a x b) / |a x b|) do not depend on their lengths. Written in one pass, unnormalised,
    without a masked divide: 22 % faster on the calls of an office's bake (captured)."""
    k, K, m = P.shape[:3]
    R = np.empty((m, 3, k, K))
    np.subtract(np.transpose(P, (2, 3, 0, 1)), np.transpose(x, (2, 0, 1)), out=R)
    n0, n1, n2 = nx[:, 0, None], nx[:, 1, None], nx[:, 2, None]
    total = np.zeros((k, K))
    for i in range(m):
        a, b = R[i], R[(i + 1) % m]
        cx = a[1] * b[2] - a[2] * b[1]
        cy = a[2] * b[0] - a[0] * b[2]
        cz = a[0] * b[1] - a[1] * b[0]
        s = np.sqrt(cx * cx + cy * cy + cz * cz)
        gamma = np.arctan2(s, a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        # s = 0 only where the cross product is 0 (cn too): the term is 0
        total += gamma * (cx * n0 + cy * n1 + cz * n2) / np.maximum(s, 1e-300)
    return np.abs(total) / (2.0 * np.pi)


def point_to_triangle(x, nx, tri) -> np.ndarray:
    """Exact form factor from differential areas at x (k,K,3) with normals nx (k,3) to the
    triangles tri (k,3,3), assumed wholly in front of x's plane; (k,K)."""
    P = np.broadcast_to(tri[:, None], x.shape[:2] + (3, 3))
    return np.clip(np.nan_to_num(_contour(P, x, nx)), 0.0, 1.0)


def point_to_triangle_bound(x, nx, c, r, area, nq, rx=0.0) -> np.ndarray:
    """(m,) upper bounds of the form factor from differential areas at x (m,3), normals
    nx (m,3), to triangles of centre c (m,3), radius r (m,) (its farthest corner), area
    (m,) and normal nq (m,3), clipped or not: the integrand ``cos_x cos_y / (pi d^2)`` at
    its largest over the triangle's bounding sphere (seen from x within delta = asin(r /
    |c - x|) of its centre's direction, so both cosines are at most cos(angle - delta),
    and d >= |c - x| - r), times the area; 1 where x is within the sphere. ``rx`` (m,):
    the same for every point of x's plane within rx of x (a receiving element: r + rx
    in place of r). A few dot products, for deciding before the contour integral that a
    pair is negligible."""
    r = r + rx
    v = c - x
    D = np.sqrt(np.einsum("ij,ij->i", v, v))     # a sum over an axis of 3 is 3x slower
    inv = 1.0 / np.maximum(D, 1e-300)
    s = np.minimum(r * inv, 1.0)                             # sin delta
    cd = np.sqrt(1.0 - s * s)                                # cos delta

    def cos_bound(ca):          # cos(max(0, angle - delta)) from cos(angle)
        sa = np.sqrt(np.maximum(1.0 - ca * ca, 0.0))
        return np.where(ca >= cd, 1.0, np.maximum(ca * cd + sa * s, 0.0))

    d = np.maximum(D - r, 0.0)
    # the cosines of v's direction, without normalising v row by row
    cx, cq = np.einsum("ij,ij->i", v, nx) * inv, -np.einsum("ij,ij->i", v, nq) * inv
    f = area * cos_bound(cx) * cos_bound(cq) / (np.pi * np.maximum(d * d, 1e-300))
    # a hair over: the exact form factor is computed in another order of operations
    return np.where(d > 0, np.minimum(f * (1.0 + 1e-9) + 1e-300, 1.0), 1.0)


def point_to_clipped_triangle(x, nx, tri, nq) -> np.ndarray:
    """Exact form factor from differential areas at x (k,K,3), normals nx (k,3), to the part
    of each triangle tri (k,3,3) (front normal nq (k,3)) in front of x's plane: the §3.3
    configuration where one element straddles the other's plane. The triangle is clipped
    (Sutherland-Hodgman, one plane) to a polygon of at most 4 corners, held in 4 slots
    where unused slots repeat the last corner (zero-length edges add nothing to
    Lambert's contour integral); points behind the source's plane get 0. Points that see
    the whole triangle take the 3-corner path. (k,K)."""
    # corner heights over each point's plane, (k,K,3); the points' heights over the source's
    d = (np.einsum("kcx,kx->kc", tri, nx)[:, None, :]
         - np.einsum("kjx,kx->kj", x, nx)[:, :, None])                 # (k,K,3)
    front_of_q = (np.einsum("kjx,kx->kj", x, nq)
                  > np.einsum("kx,kx->k", tri[:, 0], nq)[:, None])    # (k,K)
    whole = (d[..., 0] >= 0) & (d[..., 1] >= 0) & (d[..., 2] >= 0) & front_of_q
    rows = whole.all(1)
    if rows.all():
        return point_to_triangle(x, nx, tri)
    f = np.zeros(x.shape[:2])
    if rows.any():
        f[rows] = point_to_triangle(x[rows], nx[rows], tri[rows])
    # the other rows point by point: those that see the whole source take the 3-corner
    # path too, those that see part of it (a corner in front of their plane) are clipped
    some = ((d[..., 0] > 0) | (d[..., 1] > 0) | (d[..., 2] > 0)) & front_of_q
    if x.shape[1] > 1:        # (with one point per row, its row is whole or it is not)
        r, c = np.nonzero(whole & ~rows[:, None])
        if len(r):
            f[r, c] = point_to_triangle(x[r, c][:, None], nx[r], tri[r])[:, 0]
    r, c = np.nonzero(some & ~whole)
    if len(r) == 0:
        return f
    V, d = tri[r], d[r, c]                                        # (n,3,3), (n,3)
    Vn, dn = np.roll(V, -1, axis=1), np.roll(d, -1, axis=1)
    cross = (d > 0) & (dn < 0) | (d < 0) & (dn > 0)
    t = np.divide(d, d - dn, out=np.zeros_like(d), where=cross)
    P = np.stack([V, V + t[..., None] * (Vn - V)], 2).reshape(-1, 6, 3)
    ok = np.stack([d >= 0, cross], 2).reshape(-1, 6)
    # the used slots in order, at most 4 (one plane clips a triangle to 3 or 4 corners),
    # padded by repeating the last one used: the contour integral over 4 corners, not 6
    count = ok.sum(1)
    rank = np.cumsum(ok, 1) - 1
    slot = np.zeros((len(P), 4), np.int64)
    i, j = np.nonzero(ok)
    slot[i, rank[i, j]] = j
    for s in range(1, 4):
        slot[:, s] = np.where(s < count, slot[:, s], slot[:, s - 1])
    P = P[np.arange(len(P))[:, None], slot]
    g = _contour(P[:, None], x[r, c][:, None], nx[r])[:, 0]
    f[r, c] = np.where(count > 0, np.nan_to_num(g), 0.0)
    return np.clip(f, 0.0, 1.0)
