"""Extremal shadow footprints (solver.footprint): conservative against real Embree shadow
rays, convex, clipped to the receiver (its hull grown by CLIP_MARGIN), tight, and absent
where no shadow can fall."""
from __future__ import annotations

import numpy as np
import pytest

from solver.footprint import (CLIP_MARGIN, clip_convex, convex_hull_2d, footprint_on_plane,
                              footprints, light_vertices, polygon_area)
from solver.scene import Lights
from solver.visibility import Occluders

HALF = 2.0                                   # the floor is [-HALF, HALF]^2 at z = 0
RIM = HALF * (1 + CLIP_MARGIN)               # ... and footprints are clipped this far out
FLOOR = np.array([[-HALF, -HALF, 0], [HALF, -HALF, 0], [HALF, HALF, 0], [-HALF, HALF, 0.0]])
UP = np.array([0, 0, 1.0])
INSIDE_TOL = 1e-4                            # m: grid points on the boundary, float32 rays


def box_triangles(lo, hi):
    bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1
    c = np.where(bits == 1, np.asarray(hi, float), np.asarray(lo, float))
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return np.array([[c[a], c[b], c[d]] for a, b, _, d in quads] +
                    [[c[b], c[e], c[d]] for _, b, e, d in quads])


def floor_grid(n=161):
    # offset so grid points do not sit exactly on the box's or the shadow's edges
    g = np.linspace(-HALF, HALF, n) * 0.9993 + 0.00071
    X, Y = np.meshgrid(g, g)
    return np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)


def shadowed(lo, hi, targets=None, sun_dirs=None):
    """Floor grid points (k,3) from which some segment to a target point (or a ray towards
    a sun direction) is blocked by the box, traced with Embree."""
    occ = Occluders(box_triangles(lo, hi))
    pts = floor_grid()
    blocked = np.zeros(len(pts), bool)
    nrm = np.broadcast_to(UP, pts.shape)
    for t in (targets if targets is not None else []):
        blocked |= occ.segments_visible(pts, np.broadcast_to(t, pts.shape), nrm) < 1
    for d in (sun_dirs if sun_dirs is not None else []):
        blocked |= occ.rays_visible(pts, np.ascontiguousarray(np.broadcast_to(d, pts.shape)),
                                    nrm) < 1
    return pts[blocked]


def inside(poly, p, tol=INSIDE_TOL):
    """Points p (k,2) within tol of the counter-clockwise convex polygon (h,2)."""
    a, b = poly, np.roll(poly, -1, 0)
    e = b - a
    cross = e[None, :, 0] * (p[:, None, 1] - a[None, :, 1]) - \
        e[None, :, 1] * (p[:, None, 0] - a[None, :, 0])
    return (cross / np.linalg.norm(e, axis=1)[None] >= -tol).all(1)


def assert_valid(poly):
    """Strictly convex, counter-clockwise seen from above, on and within the floor."""
    assert poly is not None and len(poly) >= 3
    np.testing.assert_allclose(poly[:, 2], 0.0, atol=1e-12)
    assert np.abs(poly[:, :2]).max() <= RIM + 1e-9
    e = np.roll(poly, -1, 0) - poly
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    assert (cross > 0).all()


def check_conservative(lo, hi, lights, targets=None, sun_dirs=None, emitters=None,
                       min_shadow=20):
    p, d, po, do = light_vertices(lights, emitters)
    poly = footprint_on_plane(lo, hi, p, d, (0, 0, 0), UP, FLOOR, po, do)
    assert_valid(poly)
    hit = shadowed(lo, hi, targets, sun_dirs)
    assert len(hit) >= min_shadow              # the test scene does cast a shadow
    ok = inside(poly[:, :2], hit[:, :2])
    assert ok.all(), f"{(~ok).sum()} shadowed points outside, e.g. {hit[~ok][:3]}"
    return poly


def square_light_samples(c, size, rng, k=12):
    h = 0.5 * size
    corners = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]])
    interior = np.c_[rng.uniform(-h, h, (k, 2)), np.zeros(k)]
    return np.asarray(c) + np.concatenate([corners, interior])


STANDING = ([-0.3, -0.2, 0.0], [0.3, 0.2, 0.5])
FLOATING = ([-0.3, -0.2, 0.4], [0.3, 0.2, 0.8])


@pytest.mark.parametrize("box", [STANDING, FLOATING], ids=["standing", "floating"])
def test_square_area_light(box):
    rng = np.random.default_rng(1)
    L = Lights.from_list([dict(kind="AREA", position=(0.2, 0.1, 2.0), size=1.0)])
    poly = check_conservative(*box, L, square_light_samples((0.2, 0.1, 2.0), 1.0, rng))
    # bounded: well inside the floor
    assert np.abs(poly[:, :2]).max() < 1.5


def test_point_light_overhead_is_the_projected_top():
    lo, hi = STANDING
    poly = footprint_on_plane(lo, hi, [[0, 0, 2.0]], np.zeros((0, 3)), (0, 0, 0), UP, FLOOR)
    t = 2.0 / 1.5                                   # similar triangles: 2 / (2 - 0.5)
    expect = {(sx * 0.3 * t, sy * 0.2 * t) for sx in (-1, 1) for sy in (-1, 1)}
    got = {tuple(np.round(q[:2], 12)) for q in poly}
    assert got == {tuple(np.round(e, 12)) for e in expect}
    # and without a clip polygon the bounded answer is the same
    free = footprint_on_plane(lo, hi, [[0, 0, 2.0]], np.zeros((0, 3)), (0, 0, 0), UP)
    np.testing.assert_allclose(np.sort(free, 0), np.sort(poly, 0), atol=1e-12)


def test_point_light_with_radius():
    rng = np.random.default_rng(2)
    c, R = np.array([0.6, -0.4, 1.6]), 0.25
    L = Lights.from_list([dict(kind="POINT", position=tuple(c), radius=R)])
    s = rng.normal(size=(40, 3))
    check_conservative(*FLOATING, L, c + R * s / np.linalg.norm(s, axis=1, keepdims=True))


def test_spot():
    L = Lights.from_list([dict(kind="SPOT", position=(-0.7, 0.3, 1.8),
                               direction=(0.3, -0.1, -1.0))])
    check_conservative(*STANDING, L, [[-0.7, 0.3, 1.8]])


def test_sun_with_angle():
    travel = np.array([0.5, 0.2, -1.0])
    travel /= np.linalg.norm(travel)
    angle = np.radians(20.0)
    L = Lights.from_list([dict(kind="SUN", direction=tuple(travel), angle=angle)])
    # shadow rays towards the sun along the axis and the true cone's rim
    a = np.cross(travel, [1.0, 0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(travel, a)
    phi = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    half = 0.5 * angle
    rim = np.cos(half) * travel + np.sin(half) * (np.cos(phi)[:, None] * a +
                                                  np.sin(phi)[:, None] * b)
    check_conservative(*FLOATING, L, sun_dirs=-np.concatenate([[travel], rim]))


def test_emissive_triangle():
    rng = np.random.default_rng(3)
    tri = np.array([[[-0.9, -0.6, 1.4], [0.8, -0.2, 1.9], [0.1, 0.9, 1.2]]])
    w = rng.dirichlet(np.ones(3), 20)
    targets = np.concatenate([tri[0], w @ tri[0]])
    check_conservative(*FLOATING, None, targets, emitters=tri)


def test_light_low_beside_the_box_reaches_the_floor_edge():
    lo, hi = [-0.3, -0.3, 0.0], [0.3, 0.3, 0.5]
    # a point light below the box top and one exactly level with it
    for z in (0.3, 0.5):
        L = Lights.from_list([dict(kind="POINT", position=(1.2, 0.1, z))])
        poly = check_conservative(lo, hi, L, [[1.2, 0.1, z]])
        assert poly[:, 0].min() == pytest.approx(-RIM, abs=1e-9)  # unbounded, clipped


def test_vertical_area_light_straddling_the_box_top():
    rng = np.random.default_rng(4)
    lo, hi = [-0.3, -0.3, 0.0], [0.3, 0.3, 0.5]
    c = np.array([1.1, 0.0, 0.45])                  # spans z 0.15 .. 0.75, faces -x
    L = Lights.from_list([dict(kind="AREA", position=tuple(c), direction=(-1, 0, 0),
                               axis_u=(0, 1, 0), axis_v=(0, 0, 1), size=0.6)])
    s = rng.uniform(-0.3, 0.3, (30, 2))
    targets = c + np.concatenate([[[0, -0.3, -0.3], [0, 0.3, -0.3], [0, 0.3, 0.3],
                                   [0, -0.3, 0.3]], np.c_[np.zeros(30), s]])
    poly = check_conservative(lo, hi, L, targets)
    assert poly[:, 0].min() == pytest.approx(-RIM, abs=1e-9)
    assert poly[:, 0].max() < 0.3 + 1e-9             # nothing on the light's side of the box


def test_unbounded_shadow_needs_a_clip_polygon():
    with pytest.raises(ValueError, match="unbounded"):
        footprint_on_plane([-0.3, -0.3, 0], [0.3, 0.3, 0.5], [[1.2, 0, 0.3]],
                           np.zeros((0, 3)), (0, 0, 0), UP)


def test_no_footprint_behind_or_facing_away():
    light = [[0, 0, 2.0]]
    none = np.zeros((0, 3))
    # the box is under the floor
    assert footprint_on_plane([-0.3, -0.3, -1], [0.3, 0.3, -0.5], light, none,
                              (0, 0, 0), UP, FLOOR) is None
    # the floor faces away from the light (a ceiling seen from above)
    assert footprint_on_plane(*STANDING, light, none, (0, 0, 0), -UP, FLOOR) is None
    # the box is above the light
    assert footprint_on_plane([-0.3, -0.3, 2.5], [0.3, 0.3, 3], light, none,
                              (0, 0, 0), UP, FLOOR) is None
    # a sun shining from below
    assert footprint_on_plane(*STANDING, none, [[0, 0, 1.0]], (0, 0, 0), UP, FLOOR) is None
    # the box is beside the floor: its shadow misses it
    assert footprint_on_plane([5, 5, 0], [5.5, 5.5, 0.5], light, none,
                              (0, 0, 0), UP, FLOOR) is None


def test_a_light_wholly_behind_the_receiver_is_ignored_by_owner():
    L = Lights.from_list([dict(kind="POINT", position=(0, 0, 2.0)),
                          dict(kind="AREA", position=(0, 0, -1.0), direction=(0, 0, 1))])
    p, d, po, do = light_vertices(L)
    with_owner = footprint_on_plane(*STANDING, p, d, (0, 0, 0), UP, FLOOR, po, do)
    alone = footprint_on_plane(*STANDING, p[po == 0], d, (0, 0, 0), UP, FLOOR)
    np.testing.assert_allclose(with_owner, alone, atol=1e-12)
    # as one light of unknown extent it would reach under the floor: the whole floor
    merged = footprint_on_plane(*STANDING, p, d, (0, 0, 0), UP, FLOOR)
    assert polygon_area(merged[:, :2]) == pytest.approx((2 * RIM) ** 2)


def test_tight_under_a_small_light():
    big = 5.0
    floor = big * FLOOR / HALF
    size, H, top, half_box = 0.1, 3.0, 0.2, 0.1
    L = Lights.from_list([dict(kind="AREA", position=(0, 0, H), size=size)])
    p, d, po, do = light_vertices(L)
    poly = footprint_on_plane([-half_box, -half_box, 0], [half_box, half_box, top], p, d,
                              (0, 0, 0), UP, floor, po, do)
    # similar triangles: a top corner seen from the opposite light corner
    t = H / (H - top)
    a = t * half_box + (t - 1) * 0.5 * size
    assert np.abs(poly[:, :2]).max() == pytest.approx(a, rel=1e-12)
    area = polygon_area(poly[:, :2])
    assert (2 * half_box) ** 2 < area <= (2 * a) ** 2 * (1 + 1e-12)
    assert area < 1e-3 * (2 * big) ** 2


def test_footprints_on_many_receivers():
    # floor, a wall at x = 1 facing -x, and a ceiling at z = 3 facing down
    L = Lights.from_list([dict(kind="AREA", position=(0, 0, 2.0), size=0.5)])
    p, d, po, do = light_vertices(L)
    wall = np.array([[1, -2, 0], [1, 2, 0], [1, 2, 3], [1, -2, 3.0]])
    ceiling = FLOOR + [0, 0, 3.0]
    res = footprints([0.4, -0.2, 0.2], [0.8, 0.2, 1.2], p, d,
                     np.array([[0, 0, 0], [1, 0, 0], [0, 0, 3.0]]),
                     np.array([UP, [-1, 0, 0], -UP]), [FLOOR, wall, ceiling], po, do)
    assert [i for i, _ in res] == [0, 1]
    wall_poly = res[1][1]
    np.testing.assert_allclose(wall_poly[:, 0], 1.0, atol=1e-12)
    # counter-clockwise seen from the front (-x)
    e = np.roll(wall_poly, -1, 0) - wall_poly
    assert (np.cross(e, np.roll(e, -1, 0)) @ [-1, 0, 0] > 0).all()


def test_light_vertices():
    L = Lights.from_list([
        dict(kind="AREA", shape="RECTANGLE", position=(1, 2, 3), size=2.0, size_y=1.0),
        dict(kind="AREA", shape="DISK", position=(0, 0, 1), size=1.0),
        dict(kind="POINT", position=(5, 0, 0), radius=0.5),
        dict(kind="SPOT", position=(0, 5, 0)),
        dict(kind="SUN", direction=(0, 0, -1)),
        dict(kind="SUN", direction=(0, 0, -1), angle=np.radians(10))])
    tri = np.arange(18, dtype=float).reshape(2, 3, 3)
    p, d, po, do = light_vertices(L, tri)
    np.testing.assert_allclose(p[po == 0], [[0, 1.5, 3], [2, 1.5, 3], [2, 2.5, 3],
                                            [0, 2.5, 3]])
    np.testing.assert_allclose(np.abs(p[po == 1][:, :2]), 0.5)  # the disk's square
    np.testing.assert_allclose(np.abs(p[po == 2] - [5, 0, 0]), 0.5)
    assert (po == 2).sum() == 8
    np.testing.assert_allclose(p[po == 3], [[0, 5, 0]])
    np.testing.assert_allclose(p[po >= 6], tri.reshape(-1, 3))
    np.testing.assert_array_equal(po[po >= 6], [6, 6, 6, 7, 7, 7])
    np.testing.assert_allclose(d[do == 4], [[0, 0, -1]])
    rim = d[do == 5]
    assert len(rim) == 8
    np.testing.assert_allclose(np.linalg.norm(rim, axis=1), 1.0)
    # the rim's cone contains the sun's true cone: at unit distance along the axis, the
    # true rim circle lies inside the octagon, which is no more than cos(pi/8) bigger
    r = np.tan(np.radians(5.0))
    octagon = convex_hull_2d(rim[:, :2] / -rim[:, 2:])
    phi = np.linspace(0, 2 * np.pi, 100)
    assert inside(octagon, r * np.c_[np.cos(phi), np.sin(phi)], tol=0).all()
    np.testing.assert_allclose(np.linalg.norm(octagon, axis=1), r / np.cos(np.pi / 8))


def test_convex_hull_2d():
    rng = np.random.default_rng(5)
    p = rng.normal(size=(500, 2))
    h = convex_hull_2d(np.concatenate([p, [[0, 0], [0, 0]]]))
    assert inside(h, p, tol=1e-12).all()
    # its vertices are input points, strictly convex and counter-clockwise
    assert all((np.abs(p - q).sum(1) == 0).any() for q in h)
    e = np.roll(h, -1, 0) - h
    assert (e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1) > 0).all()
    # a square with collinear and interior points
    g = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0)), -1).reshape(-1, 2)
    np.testing.assert_array_equal(convex_hull_2d(g), [[0, 0], [3, 0], [3, 3], [0, 3]])


def test_clip_convex():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2.0]])
    out = clip_convex(sq + 1, sq)
    assert polygon_area(out) == pytest.approx(1.0)
    np.testing.assert_allclose(out.min(0), [1, 1])
    np.testing.assert_allclose(out.max(0), [2, 2])
    assert len(clip_convex(sq + 5, sq)) == 0
    tri = np.array([[-1, -1], [5, -1], [-1, 5.0]])
    np.testing.assert_allclose(polygon_area(clip_convex(tri, sq)), 4.0)


def test_random_boxes_and_lights():
    """Random boxes (some through the floor) against random convex lights of points, some
    low or below the floor, and suns, some near the horizon: never a shadowed point
    outside, never a missed shadow."""
    rng = np.random.default_rng(8)
    cases = 0
    for _ in range(30):
        lo = np.r_[rng.uniform(-1.0, 0.5, 2), rng.uniform(-0.3, 0.8)]
        hi = lo + rng.uniform(0.05, 0.8, 3)
        k = rng.integers(1, 4)
        lp = np.c_[rng.uniform(-2.5, 2.5, (k, 2)), rng.uniform(-0.5, 2.5, k)]
        samples = np.concatenate([lp, rng.dirichlet(np.ones(k), 10) @ lp])
        poly = footprint_on_plane(lo, hi, lp, np.zeros((0, 3)), (0, 0, 0), UP, FLOOR)
        hit = shadowed(lo, hi, samples[samples[:, 2] > 1e-3])
        travel = np.r_[rng.normal(size=2), -rng.uniform(0.05, 1.0)]
        travel /= np.linalg.norm(travel)
        sun = footprint_on_plane(lo, hi, np.zeros((0, 3)), [travel], (0, 0, 0), UP, FLOOR)
        sun_hit = shadowed(lo, hi, sun_dirs=[-travel])
        for pol, h in ((poly, hit), (sun, sun_hit)):
            if pol is None:
                assert len(h) == 0
                continue
            cases += 1
            assert_valid(pol)
            assert inside(pol[:, :2], h[:, :2]).all()
    assert cases >= 30
