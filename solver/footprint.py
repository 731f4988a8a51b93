"""Extremal shadow footprints of clusters (thesis §3.9, §4.3 "Locating the Extremal Shadow
Boundary").

The footprint of a cluster on a planar receiver is a convex polygon that contains every
receiver point the cluster's axis-aligned bounding box could shadow from any point of any
light (the maximal penumbra boundary of the box, projected from every light vertex), clipped
to the receiver's convex hull (grown a hair, :data:`CLIP_MARGIN`, so that the footprint's
edges cross the receiver's rim instead of lying on it). Conservative, and tight: for a box
under a small light it is little more than the box's shadow.

Geometry, in homogeneous coordinates so point lights and suns (vertices at infinity) share
one code path. With H(X) = n.x - (n.o) w the height of X = (x, w) above the receiver plane,
the central projection of a box point V from a light point L onto the plane is

    P(L, V) = H(L) V - H(V) L        (bilinear in L and V)

so every shadow point is a positive combination of the projections P_ij of light vertices
L_i and the vertices V_j of the box clipped to the front half-space. Pairs with weight
w_ij > 0 (light above the box point) are finite points x_ij; pairs with w_ij <= 0 (the
ray from the light through the box point never reaches the plane) and finite points too far
away to represent make the shadow unbounded: the region lies in conv(F) + cone(D) with F
the finite projections and D the in-plane directions y_k - w_k f (f in F). The cone is
truncated just beyond the receiver, so the clipped result stays conservative.

Layout
------
points        (p,3) f8   light vertices at finite positions (area corners, point/spot
                         bounding-cube corners, emissive triangle vertices)
directions    (d,3) f8   sun travel directions (unit; the light is at infinity opposite)
point_owner   (p,) i8    which light each point belongs to (lights first, then emissive
                         triangles numbered len(lights) + t); a light wholly behind a
                         receiver is ignored there
direction_owner (d,) i8  the same for directions
box_min/max   (3,) f8    the cluster's bounding box
origin/normal (3,) f8    a point of the receiver plane and its unit front normal
outline       (k,3) f8   points of the receiver (boundary or triangle corners); their
                         convex hull, grown by CLIP_MARGIN, clips the footprint
polygon       (h,3) f8   the footprint, convex, counter-clockwise seen from the front
"""
from __future__ import annotations

import numpy as np

from .geometry import orthonormal
from .scene import AREA, ELLIPSE, POINT, RECTANGLE, SPOT, SUN, Lights
from .surfaces import _plane_basis

PLANE_TOL = 1e-9          # of the scene extent: a point this close to a plane lies on it
SUN_RIM_DIRECTIONS = 8    # the sun's cone of directions as a circumscribed 8-sided cone
FAR_REACH = 1e3           # of the receiver radius: finite projections beyond are unbounded
MAX_SPAN = np.pi - 1e-3   # a recession cone wider than this (radians) covers the receiver
TRUNCATION_MARGIN = 1.01  # the truncated cone reaches a little beyond the receiver
MIN_AREA = 1e-14          # of the receiver radius squared: smaller footprints are empty
CLIP_MARGIN = 1e-3        # the receiver's hull is grown by this (scaled about its centre)
                          # before it clips: a footprint edge lying on the receiver's rim
                          # made the CDT's refinement fill a desk top's rounded corner with
                          # slivers (3,126 pieces instead of 57 for an office plant's shadow)


def light_vertices(lights: Lights | None, emitter_triangles: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices whose convex hull contains every light: (points (p,3), directions (d,3),
    point_owner (p,), direction_owner (d,)); see the module docstring."""
    pts, pown, dirs, down = [np.zeros((0, 3))], [np.zeros(0, np.int64)], \
        [np.zeros((0, 3))], [np.zeros(0, np.int64)]
    m = len(lights) if lights is not None else 0
    if m:
        L = lights
        sign = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
        area = np.flatnonzero(L.kind == AREA)
        if len(area):
            # disks and ellipses by their bounding rectangle (conservative)
            hx = 0.5 * L.size[area]
            hy = 0.5 * np.where(np.isin(L.shape[area], (RECTANGLE, ELLIPSE)), L.size_y[area],
                                L.size[area])
            c = (L.position[area, None] + (sign[None, :, :1] * hx[:, None, None]) *
                 L.axis_u[area, None] + (sign[None, :, 1:] * hy[:, None, None]) *
                 L.axis_v[area, None])
            pts.append(c.reshape(-1, 3))
            pown.append(np.repeat(area, 4))
        pl = np.flatnonzero((L.kind == POINT) | (L.kind == SPOT))
        if len(pl):
            # a sphere of radius R by its bounding cube (one vertex when R = 0)
            cube = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij"),
                            float).reshape(3, -1).T
            R = L.radius[pl]
            k = np.where(R > 0, 8, 1)
            owner = np.repeat(pl, k)
            offs = np.concatenate([cube if r > 0 else np.zeros((1, 3)) for r in R])
            pts.append(L.position[owner] + offs * L.radius[owner][:, None])
            pown.append(owner)
        sun = np.flatnonzero(L.kind == SUN)
        if len(sun):
            d = L.direction[sun]
            soft = L.angle[sun] > 0
            if (~soft).any():
                dirs.append(d[~soft])
                down.append(sun[~soft])
            if soft.any():
                s = sun[soft]
                a, b = orthonormal(d[soft])
                # rim of the cone of half-angle angle/2, pushed out so that the polygonal
                # cone circumscribes the circular one
                t = np.tan(0.5 * L.angle[s]) / np.cos(np.pi / SUN_RIM_DIRECTIONS)
                phi = 2 * np.pi * np.arange(SUN_RIM_DIRECTIONS) / SUN_RIM_DIRECTIONS
                rim = (d[soft, None] + t[:, None, None] * (
                    np.cos(phi)[None, :, None] * a[:, None] +
                    np.sin(phi)[None, :, None] * b[:, None]))
                rim /= np.linalg.norm(rim, axis=-1, keepdims=True)
                dirs.append(rim.reshape(-1, 3))
                down.append(np.repeat(s, SUN_RIM_DIRECTIONS))
    if emitter_triangles is not None and len(emitter_triangles):
        tri = np.asarray(emitter_triangles, float).reshape(-1, 3, 3)
        pts.append(tri.reshape(-1, 3))
        pown.append(np.repeat(m + np.arange(len(tri)), 3))
    return (np.concatenate(pts), np.concatenate(dirs), np.concatenate(pown),
            np.concatenate(down))


def convex_hull_2d(p: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (h,2) of points (n,2), collinear points dropped.

    Andrew's monotone chain with the stack replaced by passes that drop, all at once,
    every chain point that does not make a strict left turn with its current neighbours
    (such a point lies on or above the segment joining two points, so is never a vertex)."""
    p = np.unique(np.asarray(p, float).reshape(-1, 2), axis=0)  # sorted by x, then y
    if len(p) < 3:
        return p

    def lower(q):
        keep = np.arange(len(q))
        while len(keep) > 2:
            a, b, c = q[keep[:-2]], q[keep[1:-1]], q[keep[2:]]
            turn = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - \
                (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
            bad = turn <= 0
            if not bad.any():
                break
            keep = np.concatenate([keep[:1], keep[1:-1][~bad], keep[-1:]])
        return q[keep]

    lo, hi = lower(p), lower(p[::-1])
    return np.concatenate([lo[:-1], hi[:-1]])


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of a 2-D polygon (h,2), positive when counter-clockwise."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())


def clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: a convex polygon (s,2) cut by a counter-clockwise convex polygon
    (k,2); one vectorised pass per clip edge. Returns (h,2), possibly empty."""
    out = subject
    for a, b in zip(clip, np.roll(clip, -1, 0)):
        if len(out) == 0:
            break
        e = b - a
        d = e[0] * (out[:, 1] - a[1]) - e[1] * (out[:, 0] - a[0])   # > 0: inside
        nxt, dn = np.roll(out, -1, 0), np.roll(d, -1)
        inside = d >= 0
        cross = inside != (dn >= 0)
        t = np.divide(d, d - dn, out=np.zeros_like(d), where=cross)
        x = out + t[:, None] * (nxt - out)
        # per subject edge: its start if inside, then the crossing if it crosses
        pts = np.stack([out, x], 1)
        out = pts[np.stack([inside, cross], 1)]
    return out


def _box_front_vertices(box_min, box_max, origin, normal, tol):
    """Vertices (q,3) of the box clipped to the plane's front half-space and their heights
    (q,) >= 0; corners within tol of the plane are moved onto it."""
    bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1
    corners = np.where(bits == 1, box_max, box_min)
    h = (corners - origin) @ normal
    on = np.abs(h) <= tol
    corners = corners - np.where(on, h, 0.0)[:, None] * normal
    h = np.where(on, 0.0, h)
    # the 12 edges: corner k to corner k with one more bit set
    k, axis = np.nonzero(bits == 0)
    j = k | (1 << axis)
    ha, hb = h[k], h[j]
    crosses = ((ha > 0) & (hb < 0)) | ((ha < 0) & (hb > 0))
    s = ha[crosses] / (ha[crosses] - hb[crosses])
    xs = corners[k[crosses]] + s[:, None] * (corners[j[crosses]] - corners[k[crosses]])
    keep = h >= 0
    return np.concatenate([corners[keep], xs]), np.concatenate([h[keep], np.zeros(len(xs))])


def footprint_on_plane(box_min, box_max, points, directions, origin, normal,
                       clip_polygon=None, point_owner=None, direction_owner=None):
    """The box's extremal shadow footprint on one plane: a convex (h,3) polygon,
    counter-clockwise seen from the front, or None when the box casts no shadow there.

    points (p,3), directions (d,3): light vertices (:func:`light_vertices`); all of them
    span one convex light unless point_owner / direction_owner group them into lights,
    and then a light wholly behind the plane is left out.
    clip_polygon: points (k,3) of the receiver; the result is cut to their convex hull. It
    is required when the shadow is unbounded (a light not above the whole box): ValueError
    otherwise."""
    box_min, box_max = np.asarray(box_min, float), np.asarray(box_max, float)
    points = np.asarray(points, float).reshape(-1, 3)
    directions = np.asarray(directions, float).reshape(-1, 3)
    o, n = np.asarray(origin, float), np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    u, v = _plane_basis(n)
    basis = np.stack([u, v], 1)                          # (3,2): world offset -> plane 2-D
    extent = np.concatenate([[box_min, box_max], points] +
                            ([np.asarray(clip_polygon, float).reshape(-1, 3)]
                             if clip_polygon is not None else []))
    tol = PLANE_TOL * max(float(np.ptp(extent, axis=0).max()), 1e-300)

    V, hv = _box_front_vertices(box_min, box_max, o, n, tol)
    if len(V) == 0:
        return None
    # light vertices as homogeneous (l, s): s = 1 a point, s = 0 a direction towards the sun
    Lx = np.concatenate([points, -directions])
    Ls = np.concatenate([np.ones(len(points)), np.zeros(len(directions))])
    HL = Lx @ n - Ls * (o @ n)
    if point_owner is None and direction_owner is None:
        owner = np.zeros(len(Lx), np.int64)              # unknown grouping: one light
    else:
        po = (np.asarray(point_owner, np.int64) if point_owner is not None
              else np.full(len(points), -1))
        do = (np.asarray(direction_owner, np.int64) if direction_owner is not None
              else np.full(len(directions), -1))
        owner = np.concatenate([po, do]) + 1             # -1 (not given): one group
    # a light wholly behind (or in) the plane does not reach its front side; H of a
    # direction is a cosine, of a point a length
    front = HL > np.where(Ls > 0, tol, PLANE_TOL)
    lit = np.zeros(owner.max() + 1 if len(owner) else 0, bool)
    lit[owner[front]] = True
    lit = lit[owner]
    Lx, Ls, HL = Lx[lit], Ls[lit], HL[lit]
    if len(Lx) == 0:
        return None

    # all pairs (light i, box vertex j): plane 2-D homogeneous Y (i,j,2), weight w (i,j)
    v2 = (V - o) @ basis
    l2 = (Lx - Ls[:, None] * o) @ basis
    Y = HL[:, None, None] * v2[None] - hv[None, :, None] * l2[:, None]
    w = HL[:, None] - hv[None, :] * Ls[:, None]
    Y, w = Y.reshape(-1, 2), w.ravel()
    if not (w > 0).any():
        return None

    clip = None
    if clip_polygon is not None:
        clip = convex_hull_2d((np.asarray(clip_polygon, float).reshape(-1, 3) - o) @ basis)
        if len(clip) < 3:
            return None
        centre = clip.mean(0)
        clip = centre + (1.0 + CLIP_MARGIN) * (clip - centre)
        radius = float(np.linalg.norm(clip - centre, axis=1).max())
        reach = FAR_REACH * radius
    else:
        centre, reach = np.zeros(2), np.inf
        radius = float(np.ptp(extent, axis=0).max())
    base = (w > 0) & (np.linalg.norm(Y - w[:, None] * centre, axis=1) <= reach * w)
    F = Y[base] / w[base, None]
    rest_Y, rest_w = Y[~base], w[~base]
    if len(rest_w) and clip is None:
        raise ValueError("the shadow is unbounded here: pass the receiver as clip_polygon")
    far = rest_w > 0
    if far.any():
        # every shadow point could come from far pairs alone: add a base point beyond the
        # receiver towards one of them (any finite point keeps conv(F) + cone(D) conservative)
        x = rest_Y[far][0] / rest_w[far][0]
        F = np.concatenate([F, [centre + reach * (x - centre) / np.linalg.norm(x - centre)]])
    F = convex_hull_2d(F)

    poly = F
    if len(rest_w):
        D = (rest_Y[None] - rest_w[None, :, None] * F[:, None]).reshape(-1, 2)
        size = np.linalg.norm(D, axis=1)
        scale = np.linalg.norm(rest_Y, axis=1).max() + np.abs(rest_w).max() * \
            np.linalg.norm(F, axis=1).max()
        D = D[size > PLANE_TOL * scale]
        if len(D):
            ang = np.sort(np.arctan2(D[:, 1], D[:, 0]))
            gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
            g = int(np.argmax(gaps))
            span = 2 * np.pi - gaps[g]
            if span > MAX_SPAN:
                poly = clip                              # the shadow may cover it all
            else:
                a1, a0 = ang[(g + 1) % len(ang)], ang[g]  # the cone's two bounding rays
                e = np.array([[np.cos(a1), np.sin(a1)], [np.cos(a0), np.sin(a0)]])
                # a point of the cone within r of its apex is a combination of e with
                # coefficients summing to at most r / cos(span / 2)
                r = np.linalg.norm(F[:, None] - clip[None], axis=2).max()
                T = TRUNCATION_MARGIN * r / np.cos(0.5 * span)
                poly = convex_hull_2d(np.concatenate([F, F + T * e[0], F + T * e[1]]))
    if clip is not None:
        # the cut can leave a vertex on (within rounding of) a clip edge: the hull drops it
        # (on one machine's numpy a -1e-16 turn made the footprint not strictly convex)
        poly = convex_hull_2d(clip_convex(poly, clip))
    if len(poly) < 3 or polygon_area(poly) <= MIN_AREA * radius * radius:
        return None
    return o + poly @ basis.T


def footprints(box_min, box_max, points, directions, origins, normals, outlines,
               point_owner=None, direction_owner=None) -> list[tuple[int, np.ndarray]]:
    """Footprints on many receivers: [(receiver index, polygon (h,3))] for those that get
    one. origins, normals (r,3); outlines: r point sets (k_i,3) (boundary or triangle
    corners) of the planar receivers."""
    out = []
    for i, (o, nrm, outline) in enumerate(zip(origins, normals, outlines)):  # few receivers
        poly = footprint_on_plane(box_min, box_max, points, directions, o, nrm, outline,
                                  point_owner, direction_owner)
        if poly is not None:
            out.append((i, poly))
    return out
