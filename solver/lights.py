"""Blender's lights as radiometric sources (DESIGN.md, "Physical conventions").

With P = energy, c = colour and the exposure factor 2**exposure:

- POINT / SPOT: intensity I = c P / (4 pi) W/sr; E = I cos / (r^2 + R^2) with soft falloff
  (Blender's default), I cos / r^2 without; a spot multiplies by
  smoothstep((cos a - cos(size/2)) / ((1 - cos(size/2)) blend)) (a hard cut when blend = 0).
- SUN: E = strength cos.
- AREA: a one-sided Lambertian emitter of radiance L = c P / (pi A) (normalize on) or
  c P / pi (off); it becomes emitting root triangles (see :func:`area_emitters`) that do not
  block light, as in Cycles. Disks and ellipses are 16-gons of the same area.

Point, spot and sun lights stay analytic: :func:`irradiance` gives the unshadowed E at
receiver points and the points (or directions) the shadow rays go to.
"""
from __future__ import annotations

import numpy as np

from .geometry import orthonormal
from .scene import AREA, DISK, ELLIPSE, POINT, RECTANGLE, SPOT, SUN, Lights

POLYGON_SIDES = 16


def _scale(L: Lights) -> np.ndarray:
    return L.color * (L.energy * 2.0 ** L.exposure)[:, None]


def shape_area(L: Lights) -> np.ndarray:
    """(m,) area of area lights by their shape (0 for other kinds)."""
    sy = np.where((L.shape == RECTANGLE) | (L.shape == ELLIPSE), L.size_y, L.size)
    a = L.size * sy
    a = np.where((L.shape == DISK) | (L.shape == ELLIPSE), np.pi * a / 4.0, a)
    return np.where(L.kind == AREA, a, 0.0)


def radiance(L: Lights) -> np.ndarray:
    """(m,3) area lights' emitted radiance L_e (zero for other kinds)."""
    area = np.where(L.kind == AREA, np.maximum(shape_area(L), 1e-300), 1.0)
    div = np.where(L.normalize, np.pi * area, np.pi)
    return np.where((L.kind == AREA)[:, None], _scale(L) / div[:, None], 0.0)


def intensity(L: Lights) -> np.ndarray:
    """(m,3) point and spot intensity in W/sr (zero for other kinds)."""
    pt = (L.kind == POINT) | (L.kind == SPOT)
    return np.where(pt[:, None], _scale(L) / (4.0 * np.pi), 0.0)


def sun_irradiance(L: Lights) -> np.ndarray:
    return np.where((L.kind == SUN)[:, None], _scale(L), 0.0)


def power(L: Lights, receiving_area: float) -> np.ndarray:
    """(m,3) a power scale per light, for thresholds: emitted W (a sun: its strength over
    half the receiving area)."""
    return (4.0 * np.pi * intensity(L) + radiance(L) * np.pi * shape_area(L)[:, None]
            + sun_irradiance(L) * 0.5 * receiving_area)


def area_emitters(L: Lights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area lights as triangles: (k,3,3) corners with the front face along the light's
    direction, (k,3) emitted radiance, (k,) light index."""
    idx = np.flatnonzero(L.kind == AREA)
    tris, rad, owner = [], [], []
    Le = radiance(L)
    for i in idx:  # one Python step per light, not per element
        u, v, n = L.axis_u[i], L.axis_v[i], L.direction[i]
        hx = 0.5 * L.size[i]
        hy = 0.5 * (L.size_y[i] if L.shape[i] in (RECTANGLE, ELLIPSE) else L.size[i])
        c = L.position[i]
        if L.shape[i] in (DISK, ELLIPSE):
            k = POLYGON_SIDES
            # radius scaled so the polygon has the ellipse's area
            s = np.sqrt(np.pi / (0.5 * k * np.sin(2 * np.pi / k)))
            t = 2 * np.pi * np.arange(k) / k
            ring = c + s * (np.cos(t)[:, None] * hx * u + np.sin(t)[:, None] * hy * v)
            t_ = np.stack([np.broadcast_to(c, ring.shape), ring, np.roll(ring, -1, 0)], 1)
        else:
            q = [c - hx * u - hy * v, c + hx * u - hy * v, c + hx * u + hy * v,
                 c - hx * u + hy * v]
            t_ = np.array([[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        nrm = np.cross(t_[:, 1] - t_[:, 0], t_[:, 2] - t_[:, 0])
        flip = (nrm @ n) < 0
        t_[flip] = t_[flip][:, [0, 2, 1]]
        tris.append(t_)
        rad.append(np.repeat(Le[i][None], len(t_), 0))
        owner.append(np.full(len(t_), i))
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.concatenate(tris), np.concatenate(rad), np.concatenate(owner)


def irradiance(L: Lights, li: np.ndarray, x: np.ndarray, n: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unshadowed irradiance at points x (N,3) with normals n (N,3) from lights li (N,).

    Returns (E (N,3), target (N,3), is_dir (N,) bool): shadow rays go from x to the jittered
    point ``target`` on the light, or along the direction ``target`` where is_dir (suns).
    """
    N = len(li)
    E = np.zeros((N, 3))
    target = np.zeros((N, 3))
    kind = L.kind[li]
    is_dir = kind == SUN
    pt = ~is_dir
    if pt.any():
        j = li[pt]
        d = L.position[j] - x[pt]
        r2 = (d * d).sum(1)
        r = np.sqrt(np.maximum(r2, 1e-300))
        w = d / r[:, None]
        cos = np.maximum((w * n[pt]).sum(1), 0.0)
        R = L.radius[j]
        denom = np.where(L.soft_falloff[j], r2 + R * R, r2)
        e = intensity(L)[j] * (cos / np.maximum(denom, 1e-300))[:, None]
        spot = L.kind[j] == SPOT
        if spot.any():
            ca = (-w[spot] * L.direction[j[spot]]).sum(1)
            half = np.cos(0.5 * L.spot_size[j[spot]])
            smooth = (1.0 - half) * L.spot_blend[j[spot]]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(smooth > 0, (ca - half) / np.where(smooth > 0, smooth, 1.0),
                             np.where(ca > half, 1.0, 0.0))
            t = np.clip(t, 0.0, 1.0)
            e[spot] *= (t * t * (3.0 - 2.0 * t))[:, None]
        E[pt] = e
        # jittered point on the light's disk facing the receiver (soft shadows)
        a, b = orthonormal(w)
        rad = R * np.sqrt(rng.random(len(j)))
        phi = 2 * np.pi * rng.random(len(j))
        target[pt] = L.position[j] + (rad * np.cos(phi))[:, None] * a + \
            (rad * np.sin(phi))[:, None] * b
    if is_dir.any():
        j = li[is_dir]
        to_sun = -L.direction[j]
        cos = np.maximum((to_sun * n[is_dir]).sum(1), 0.0)
        E[is_dir] = sun_irradiance(L)[j] * cos[:, None]
        # jitter within the sun's cone of angular diameter `angle`
        a, b = orthonormal(to_sun)
        half = 0.5 * L.angle[j]
        ct = 1.0 - rng.random(len(j)) * (1.0 - np.cos(half))
        st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
        phi = 2 * np.pi * rng.random(len(j))
        dirs = ct[:, None] * to_sun + (st * np.cos(phi))[:, None] * a + \
            (st * np.sin(phi))[:, None] * b
        target[is_dir] = dirs
    return E, target, is_dir


def shadowed_irradiance(L: Lights, li: np.ndarray, x: np.ndarray, n: np.ndarray, occ,
                        rng: np.random.Generator) -> np.ndarray:
    """Irradiance (N,3) at points x with normals n from lights li (N,), one jittered shadow
    ray each through ``occ`` (a visibility.Occluders)."""
    E, target, is_dir = irradiance(L, li, x, n, rng)
    vis = np.zeros(len(x))
    lit = E.max(1) > 0
    seg = lit & ~is_dir
    vis[seg] = occ.segments_visible(x[seg], target[seg], n[seg])
    ray = lit & is_dir
    vis[ray] = occ.rays_visible(x[ray], target[ray], n[ray])
    return E * vis[:, None]
