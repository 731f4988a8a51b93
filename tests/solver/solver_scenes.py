"""Small procedural scenes and closed forms shared by the solver tests (numpy only)."""
from __future__ import annotations

import numpy as np


def grid(n: int, origin, du, dv) -> np.ndarray:
    """An n x n quad grid over origin + [0,1] du + [0,1] dv as (2 n^2, 3, 3) triangles whose
    front face is du x dv."""
    origin, du, dv = (np.asarray(a, float) for a in (origin, du, dv))
    g = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(g, g)
    P = origin + X[..., None] * du + Y[..., None] * dv
    a, b = P[:-1, :-1].reshape(-1, 3), P[:-1, 1:].reshape(-1, 3)
    c, d = P[1:, 1:].reshape(-1, 3), P[1:, :-1].reshape(-1, 3)
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def parallel_rectangles(X: float, Y: float) -> float:
    """Coaxial parallel rectangles a x b at distance c, X = a/c, Y = b/c (Howell C-11)."""
    s = np.sqrt
    return 2 / (np.pi * X * Y) * (
        np.log(s((1 + X * X) * (1 + Y * Y) / (1 + X * X + Y * Y)))
        + X * s(1 + Y * Y) * np.arctan(X / s(1 + Y * Y)) + Y * s(1 + X * X) * np.arctan(Y / s(1 + X * X))
        - X * np.arctan(X) - Y * np.arctan(Y))


def offset_parallel_rectangles(r1, r2, h: float) -> float:
    """A_1 F_12 between parallel rectangles r1 = (x0, x1, y0, y1) and r2 at distance h,
    any offset: the corner function summed with alternating signs (Ehlert & Smith 1993),
    G = x s_y atan(x / s_y) + y s_x atan(y / s_x) - h^2 / 2 ln(x^2 + y^2 + h^2), with
    s_y = sqrt(y^2 + h^2), s_x = sqrt(x^2 + h^2)."""
    def G(x, y):
        sy, sx = np.sqrt(y * y + h * h), np.sqrt(x * x + h * h)
        return (x * sy * np.arctan(x / sy) + y * sx * np.arctan(y / sx)
                - 0.5 * h * h * np.log(x * x + y * y + h * h))
    total = 0.0
    for i, x in enumerate(r1[:2]):
        for j, y in enumerate(r1[2:]):
            for k, u in enumerate(r2[:2]):
                for m, v in enumerate(r2[2:]):
                    total += (-1) ** (i + j + k + m) * G(x - u, y - v)
    return total / (2 * np.pi)


def perpendicular_rectangles(W: float, H: float) -> float:
    """Perpendicular rectangles sharing an edge of length l, W = w/l, H = h/l (Howell C-14)."""
    A = W * np.arctan(1 / W) + H * np.arctan(1 / H) - np.sqrt(H * H + W * W) * np.arctan(
        1 / np.sqrt(H * H + W * W))
    t1 = (1 + W * W) * (1 + H * H) / (1 + W * W + H * H)
    t2 = (W * W * (1 + W * W + H * H) / ((1 + W * W) * (W * W + H * H))) ** (W * W)
    t3 = (H * H * (1 + H * H + W * W) / ((1 + H * H) * (H * H + W * W))) ** (H * H)
    return (A + 0.25 * np.log(t1 * t2 * t3)) / (np.pi * W)


def point_to_parallel_rectangle(px, py, h, x0, x1, y0, y1):
    """Differential area facing a parallel rectangle [x0,x1] x [y0,y1] at height h, from
    the point (px, py): sums of the corner-rectangle formula (Howell B-3), vectorised."""
    def corner(a, b):
        A, B = a / h, b / h
        return np.sign(A) * np.sign(B) / (2 * np.pi) * (
            np.abs(A) / np.sqrt(1 + A * A) * np.arctan(np.abs(B) / np.sqrt(1 + A * A))
            + np.abs(B) / np.sqrt(1 + B * B) * np.arctan(np.abs(A) / np.sqrt(1 + B * B)))
    return (corner(x1 - px, y1 - py) - corner(x0 - px, y1 - py)
            - corner(x1 - px, y0 - py) + corner(x0 - px, y0 - py))


def point_to_polygon(p, n, poly) -> float:
    """Unoccluded form factor from a differential area at p with unit normal n to a planar
    convex polygon (m,3) lying wholly in front of it (Lambert's contour formula):
    F = 1/(2 pi) sum_i angle(R_i, R_i+1) n . unit(R_i x R_i+1), R_i = poly_i - p,
    with the polygon wound so that the sum is positive."""
    R = np.asarray(poly, float) - np.asarray(p, float)
    total = 0.0
    for a, b in zip(R, np.roll(R, -1, 0)):
        c = np.cross(a, b)
        ang = np.arctan2(np.linalg.norm(c), a @ b)
        total += ang * (np.asarray(n, float) @ c) / np.linalg.norm(c)
    return abs(total) / (2 * np.pi)


def open_box(lo, hi, n: int = 2) -> np.ndarray:
    """The four sides and the top of the box [lo, hi] (no bottom: it stands on something),
    n x n quads per face, outward front faces, as (10 n^2, 3, 3)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    dx, dy, dz = (x1 - x0, 0, 0), (0, y1 - y0, 0), (0, 0, z1 - z0)
    return np.concatenate([
        grid(n, (x0, y0, z0), dx, dz),            # y = y0, front -y
        grid(n, (x1, y1, z0), (x0 - x1, 0, 0), dz),   # y = y1, front +y
        grid(n, (x0, y1, z0), (0, y0 - y1, 0), dz),   # x = x0, front -x
        grid(n, (x1, y0, z0), dy, dz),            # x = x1, front +x
        grid(n, (x0, y0, z1), dx, dy),            # top, front +z
    ])
