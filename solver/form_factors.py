"""Form factors between elements, vectorised over pairs (receiver p, source q).

Conventions: ``F_pq`` is the form factor from receiver p to source q (the fraction of the
energy leaving p that reaches q), so that p gathers irradiance ``H_p = sum_q F_pq B_q``.

- :func:`facing` classifies pairs by the signed distances of each triangle's corners to the
  other's plane: NONE (no transfer possible), FULL, or PARTIAL (one straddles the other's
  plane — thesis §3.3 and Figure 3.6, where the centre-to-centre estimate goes wrong).
- :func:`point_to_disk` is the differential-area to disk estimate (thesis Eq. 2.34):
  ``F = A_q cos1 cos2 / (pi r^2 + A_q)``.
- :func:`point_to_triangle` is the exact unoccluded form factor from a differential area to a
  triangle wholly in front of it (Lambert's contour integral); links between FULL-facing
  elements average it over jittered receiver points, times each point's shadow ray, so
  touching elements (the corners of a room) are not underestimated as disk estimates are.
- :func:`sampled` is the ray-cast form factor of §3.3 (``RaycastFF``): K point pairs, each a
  disk of area A_q/K, optionally weighted by visibility; it serves PARTIAL pairs in the
  oracle and every accepted link (with the shadow rays' visibility).
"""
from __future__ import annotations

import numpy as np

NONE, FULL, PARTIAL = 0, 1, 2


def facing(tri_p, n_p, c_p, tri_q, n_q, c_q, tol) -> np.ndarray:
    """(k,) codes NONE / FULL / PARTIAL for pairs of triangles (k,3,3) with unit normals
    (k,3) and centres (k,3); tol is the plane thickness (scale-aware)."""
    dq = np.einsum("kcx,kx->kc", tri_q - c_p[:, None, :], n_p)  # source corners vs p's plane
    dp = np.einsum("kcx,kx->kc", tri_p - c_q[:, None, :], n_q)  # receiver corners vs q's plane
    q_front = (dq > tol).any(1)
    p_front = (dp > tol).any(1)
    q_behind = (dq < -tol).any(1)
    p_behind = (dp < -tol).any(1)
    code = np.where(q_front & p_front, FULL, NONE)
    code[(code == FULL) & (q_behind | p_behind)] = PARTIAL
    return code


def point_to_disk(x, nx, y, ny, area_y) -> np.ndarray:
    """Differential area at x (normal nx) to a disk of area_y at y (normal ny); (...,)."""
    d = y - x
    r2 = (d * d).sum(-1)
    inv = 1.0 / np.sqrt(np.maximum(r2, 1e-300))
    c1 = np.maximum((d * nx).sum(-1) * inv, 0.0)
    c2 = np.maximum(-(d * ny).sum(-1) * inv, 0.0)
    return area_y * c1 * c2 / (np.pi * r2 + area_y)


def sampled(x, nx, y, ny, area_y, vis=None) -> np.ndarray:
    """Ray-cast form factor from K point pairs per row: x, y (k,K,3) on receiver and source,
    nx, ny (k,3) normals, area_y (k,), vis (k,K) in {0,1} or None. Returns (k,)."""
    K = x.shape[1]
    a = (area_y / K)[:, None]
    f = point_to_disk(x, nx[:, None, :], y, ny[:, None, :], a)
    if vis is not None:
        f = f * vis
    return f.sum(1)


def point_to_triangle(x, nx, tri) -> np.ndarray:
    """Exact form factor from differential areas at x (k,K,3) with normals nx (k,3) to the
    triangles tri (k,3,3), assumed wholly in front of x's plane; (k,K)."""
    R = tri[:, None, :, :] - x[:, :, None, :]                      # (k,K,3 corners,3)
    R = R / np.maximum(np.linalg.norm(R, axis=-1, keepdims=True), 1e-300)
    Rn = np.roll(R, -1, axis=2)
    c = np.cross(R, Rn)
    s = np.linalg.norm(c, axis=-1)
    gamma = np.arctan2(s, (R * Rn).sum(-1))
    g = np.divide(c, s[..., None], out=np.zeros_like(c), where=s[..., None] > 0)
    f = (gamma * (g * nx[:, None, None, :]).sum(-1)).sum(-1) / (2.0 * np.pi)
    return np.clip(np.abs(np.nan_to_num(f)), 0.0, 1.0)
