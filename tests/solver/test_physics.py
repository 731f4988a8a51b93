"""Closed-form physics of the solver: furnace, energy balance, every light type."""
import numpy as np
import pytest

from solver import Lights, SolverScene, SolverSettings, solve
from solver.geometry import barycentric
from solver.visibility import Occluders

from solver_scenes import grid, open_box, point_to_parallel_rectangle, point_to_polygon


def _cube(n=2):
    """Closed unit cube, faces pointing inwards, as (12 n^2, 3, 3)."""
    faces = [grid(n, (0, 0, 0), (0, 1, 0), (1, 0, 0)),
             grid(n, (0, 0, 1), (1, 0, 0), (0, 1, 0)),
             grid(n, (0, 0, 0), (1, 0, 0), (0, 0, 1)),
             grid(n, (0, 1, 0), (0, 0, 1), (1, 0, 0)),
             grid(n, (0, 0, 0), (0, 0, 1), (0, 1, 0)),
             grid(n, (1, 0, 0), (0, 1, 0), (0, 0, 1))]  # all outwards: flipped below
    return np.concatenate(faces)[:, [0, 2, 1]], np.repeat(np.arange(6), len(faces[0]))


def test_cube_faces_point_inwards():
    T, _ = _cube()
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    towards_centre = ((0.5 - T.mean(1)) * n).sum(1)
    assert (towards_centre > 0).all()


def test_furnace_closed_cube():
    """B = E / (1 - rho) on every leaf. Without the leaves' own gather (settings.leaf_gather)
    the links accepted at parent elements misstate their children's form factors and the
    leaves are 4 % low to 10 % high at the cube's corners (DRAFT: 0.960-1.099)."""
    T, obj = _cube()
    Le, rho = 1.0 / np.pi, 0.5
    sc = SolverScene.build(T, rho=rho, emission=Le, emission_two_sided=False, object_id=obj)
    sol = solve(sc, SolverSettings.preset("MEDIUM", residual_tolerance=1e-7, max_iterations=400))
    B = sol.hierarchy.B[sol.hierarchy.leaves]  # radiosity of every element
    np.testing.assert_allclose(B, np.pi * Le / (1 - rho), rtol=0.005)
    L = sol.corner_values("RADIANCE")
    np.testing.assert_allclose(L, Le / (1 - rho), rtol=0.005)


def _escaped(sol, occ, rays=1 << 21, seed=1):
    """Power (per channel) leaving the leaves that escapes the scene, by Monte Carlo: rays
    start on leaves chosen in proportion to their power B A (so the few leaves of a lamp
    get their share), uniformly on the leaf, cosine-distributed about its normal."""
    H = sol.hierarchy
    leaves = H.leaves
    rng = np.random.default_rng(seed)
    power = H.B[leaves] * H.area[leaves][:, None]           # (k, 3)
    out = np.zeros(3)
    for c in range(3):
        if power[:, c].sum() <= 0:
            continue
        pick = rng.choice(len(leaves), size=rays, p=power[:, c] / power[:, c].sum())
        e = leaves[pick]
        uv = rng.random((rays, 2))
        f = uv.sum(1) > 1
        uv[f] = 1 - uv[f]
        t = H.tri[e]
        x = t[:, 0] + uv[:, :1] * (t[:, 1] - t[:, 0]) + uv[:, 1:] * (t[:, 2] - t[:, 0])
        n = H.normal[e]
        helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        a = np.cross(helper, n)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        b = np.cross(n, a)
        r = np.sqrt(rng.random(rays))
        phi = 2 * np.pi * rng.random(rays)
        d = (r * np.cos(phi))[:, None] * a + (r * np.sin(phi))[:, None] * b + \
            np.sqrt(1 - r * r)[:, None] * n
        out[c] = power[:, c].sum() * occ.rays_visible(x, d, n).mean()
    return out


def test_energy_balance_open_scene():
    floor = grid(4, (-1, -1, 0), (2, 0, 0), (0, 2, 0))
    wall = grid(4, (-1, 1, 0), (2, 0, 0), (0, 0, 1.5))          # y = 1, facing -y
    lamp = grid(1, (-0.3, -0.3, 1.2), (0, 0.6, 0), (0.6, 0, 0))  # facing down
    T = np.concatenate([floor, wall, lamp])
    nf, nw = len(floor), len(wall)
    rho = np.r_[np.full(nf, 0.6), np.full(nw, 0.4), np.zeros(len(lamp))][:, None] * np.ones(3)
    Le = np.r_[np.zeros(nf + nw), np.full(len(lamp), 5.0)][:, None] * np.ones(3)
    # the lamp neither blocks nor receives (light through it escapes): light reaching a
    # back face would be lost to both sides of the balance (receivers are one-sided), so
    # the scene has no reachable back faces
    occluder = np.r_[np.ones(nf + nw), np.zeros(len(lamp))].astype(bool)
    sc = SolverScene.build(T, rho=rho, emission=Le, emission_two_sided=False, occluder=occluder,
                           baked=occluder,
                           object_id=np.r_[np.zeros(nf), np.ones(nw), np.full(len(lamp), 2)])
    sol = solve(sc, SolverSettings.preset("MEDIUM", residual_tolerance=1e-7))
    flux = sol.flux()
    escaped = _escaped(sol, Occluders(T[occluder]))
    emitted = flux["emitted"]
    assert emitted[0] == pytest.approx(np.pi * 5.0 * 0.36)
    np.testing.assert_allclose(flux["absorbed"] + escaped, emitted, rtol=0.01)
    assert (flux["reflected"] > 0.05 * emitted).all()


def _plane(n=24, half=1.0):
    return grid(n, (-half, -half, 0), (2 * half, 0, 0), (0, 2 * half, 0))


def _bake_plane(light: dict, preset="MEDIUM", extra=None):
    T = _plane()
    scene = SolverScene.build(T, rho=0.0, lights=Lights.from_list([light]))
    sol = solve(scene, SolverSettings.preset(preset))
    return T.reshape(-1, 3), sol.corner_values("IRRADIANCE").reshape(-1, 3)


def _interior(p, margin=0.1):
    return (np.abs(p[:, 0]) < 1 - margin) & (np.abs(p[:, 1]) < 1 - margin)


@pytest.mark.parametrize("radius", [0.0, 0.2])
def test_point_light(radius):
    P, h = 100.0, 1.0
    p, v = _bake_plane(dict(kind="POINT", position=(0, 0, h), energy=P, radius=radius,
                            color=(1.0, 0.5, 0.25)))
    r2 = (p[:, :2] ** 2).sum(1) + h * h
    E = P / (4 * np.pi) * (h / np.sqrt(r2)) / (r2 + radius ** 2)
    ok = _interior(p)
    np.testing.assert_allclose(v[ok], (E / np.pi)[ok, None] * [1.0, 0.5, 0.25], rtol=0.01)


def test_spot_light_with_blend():
    P, h, size, blend = 200.0, 1.0, np.radians(70), 0.4
    p, v = _bake_plane(dict(kind="SPOT", position=(0, 0, h), direction=(0, 0, -1), energy=P,
                            spot_size=size, spot_blend=blend))
    r2 = (p[:, :2] ** 2).sum(1) + h * h
    cos = h / np.sqrt(r2)
    half = np.cos(size / 2)
    x = np.clip((cos - half) / ((1 - half) * blend), 0, 1)
    E = P / (4 * np.pi) * cos / r2 * x * x * (3 - 2 * x)
    ok = _interior(p) & ((x > 0.15) | (cos < half - 0.05))  # away from the cone's edge
    assert (E[ok] > 0).sum() > 100 and (E[ok] == 0).sum() > 100
    np.testing.assert_allclose(v[ok, 0], E[ok] / np.pi, rtol=0.01, atol=1e-3 * E.max() / np.pi)


def test_sun_light_and_its_shadow():
    S = 3.0
    d = np.array([0.3, 0.0, -1.0])
    d /= np.linalg.norm(d)
    plane = _plane()
    blocker = grid(1, (-0.2, -0.2, 0.5), (0, 0.4, 0), (0.4, 0, 0))  # 0.4 m square, facing down
    T = np.concatenate([plane, blocker])
    baked = np.r_[np.ones(len(plane)), np.zeros(len(blocker))].astype(bool)
    sc = SolverScene.build(T, rho=0.0, baked=baked, object_id=np.r_[np.zeros(len(plane)), np.ones(len(blocker))],
                           lights=Lights.from_list([dict(kind="SUN", direction=d, energy=S)]))
    v = solve(sc, SolverSettings.preset("MEDIUM")).corner_values("IRRADIANCE")[:len(plane)]
    p = plane.reshape(-1, 3)
    v = v.reshape(-1, 3)[:, 0]
    E = S * (-d[2])
    # the blocker's shadow is the square shifted by 0.5 * tan(theta) along +x
    shift = 0.5 * (-d[0] / d[2])
    dx, dy = np.abs(p[:, 0] - shift), np.abs(p[:, 1])
    inside = (dx < 0.15) & (dy < 0.15)
    outside = ((dx > 0.3) | (dy > 0.3)) & _interior(p)
    np.testing.assert_allclose(v[outside], E / np.pi, rtol=0.01)
    assert np.abs(v[inside]).max() < 0.01 * E / np.pi


def test_area_light_on_a_plane():
    P, h, size = 50.0, 0.8, 0.6
    p, v = _bake_plane(dict(kind="AREA", shape="SQUARE", size=size, energy=P,
                            position=(0, 0, h), direction=(0, 0, -1)))
    L = P / (np.pi * size * size)
    F = point_to_parallel_rectangle(p[:, 0], p[:, 1], h, -size / 2, size / 2, -size / 2, size / 2)
    ok = _interior(p)
    np.testing.assert_allclose(v[ok, 0], (L * F)[ok], rtol=0.01)


def test_rectangle_light_normalize_off_and_exposure():
    P, h = 5.0, 1.0
    light = dict(kind="AREA", shape="RECTANGLE", size=0.8, size_y=0.4, energy=P, exposure=1.0,
                 normalize=False, position=(0, 0, h), direction=(0, 0, -1))
    p, v = _bake_plane(light)
    L = P * 2.0 / np.pi
    F = point_to_parallel_rectangle(p[:, 0], p[:, 1], h, -0.4, 0.4, -0.2, 0.2)
    ok = _interior(p)
    np.testing.assert_allclose(v[ok, 0], (L * F)[ok], rtol=0.01)


@pytest.mark.parametrize("preset", ["DRAFT", "MEDIUM"])
def test_box_side_at_its_foot_on_a_sunlit_floor(preset):
    """A black box standing on a grey floor (rho 0.5) under a sun that lights the floor,
    and the box's side y = -0.5 at a grazing angle, and casts the box's shadow behind it:
    the floor in front of the side radiates rho E_floor / pi uniformly, so the side's E/pi
    is (E_side + rho E_floor F) / pi, F the form factor to that floor rectangle -- down to
    the contact line, where the floor element the box stands on is mostly inside the box.
    Its light comes from its exposed sliver only (sources divided by their exposed
    fraction, parents' fractions the unclamped mean of their children's), and a point far
    nearer that element than its own element's centre gathers from the element's
    children."""
    d = np.array([0.2, 0.1, -1.0])
    d /= np.linalg.norm(d)
    S, rho = 3.0, 0.5
    floor = grid(7, (-2, -2, 0), (4, 0, 0), (0, 4, 0))
    box = open_box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), n=4)
    T = np.concatenate([floor, box])
    nf = len(floor)
    sc = SolverScene.build(T, rho=np.r_[np.full(nf, rho), np.zeros(len(box))][:, None]
                           * np.ones(3), object_id=np.r_[np.zeros(nf), np.ones(len(box))],
                           lights=Lights.from_list([dict(kind="SUN", direction=d, energy=S)]))
    sol = solve(sc, SolverSettings.preset(preset))
    # points on the side y = -0.5 (front -y): the triangles of the box's first face
    side = nf + np.arange(2 * 16)
    hs = np.array([0.003, 0.01, 0.03, 0.1, 0.4])
    P = np.array([(x, -0.5, h) for x in (-0.37, 0.13, 0.29) for h in hs])
    t = T[side]
    tri_of, bary = [], []
    for p in P:
        b = barycentric(np.repeat(p[None], len(t), 0), t[:, 0], t[:, 1], t[:, 2])
        j = int(np.argmax(b.min(1)))
        tri_of.append(side[j])
        bary.append(b[j])
    got = sol.evaluate(np.array(tri_of), np.array(bary))[:, 0]
    front = [(-2, -2, 0), (2, -2, 0), (2, -0.5, 0), (-2, -0.5, 0)]
    F = np.array([point_to_polygon(p, (0, -1, 0), front) for p in P])
    want = S * (d[1] + rho * -d[2] * F) / np.pi
    np.testing.assert_allclose(got, want, rtol=0.03)


@pytest.mark.parametrize("angle", [5.0, 17.0])
def test_a_rotated_box_sides_corners_on_a_sunlit_floor(angle):
    """The box above turned about z (its sides across the floor's elements), DRAFT: at
    every corner of its sunlit side that stands on the floor, E/pi is the closed form's
    limit, the sun's grazing light plus half the lower hemisphere of lit floor in front
    of the side. Three faults each took the floor's light from some of those corners:
    a floor element under the side whose sun samples all fell under the box (dark, and
    the roulette dropped its pairs), one reaching out by a sliver its exposure probes
    missed (taken for enclosed), and one across the shadow edge at the box's corner
    whose centre lay in the shadow (it radiated its centre's light, none)."""
    d = np.array([0.2, 0.1, -1.0])
    d /= np.linalg.norm(d)
    S, rho = 3.0, 0.5
    a = np.radians(angle)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    floor = grid(7, (-2, -2, 0), (4, 0, 0), (0, 4, 0))
    box = open_box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), n=4) @ R.T
    T = np.concatenate([floor, box])
    nf = len(floor)
    sc = SolverScene.build(T, rho=np.r_[np.full(nf, rho), np.zeros(len(box))][:, None]
                           * np.ones(3), object_id=np.r_[np.zeros(nf), np.ones(len(box))],
                           lights=Lights.from_list([dict(kind="SUN", direction=d, energy=S)]))
    sol = solve(sc, SolverSettings.preset("DRAFT"))
    side = nf + np.arange(2 * 16)        # the face y = -0.5 before turning, front n
    n, p0 = R @ np.array([0.0, -1.0, 0.0]), R @ np.array([0.0, -0.5, 0.0])
    assert -d @ n > 0.0                  # sunlit; its shadow falls behind the box
    # the floor in front of the side: the floor square clipped to the side's half-space
    sq = np.array([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], float)
    h = (sq - p0) @ n
    front = []
    for i in range(4):
        j = (i + 1) % 4
        if h[i] >= 0:
            front.append(sq[i])
        if (h[i] > 0) != (h[j] > 0):
            front.append(sq[i] + h[i] / (h[i] - h[j]) * (sq[j] - sq[i]))
    P = T[side].reshape(-1, 3)
    got = sol.corner_values("IRRADIANCE", side)[..., 0].reshape(-1)
    foot = P[:, 2] == 0.0
    F = np.array([point_to_polygon(p + (0, 0, 1e-7), n, front) for p in P[foot]])
    want = S * (-d @ n + rho * -d[2] * F) / np.pi
    np.testing.assert_allclose(got[foot], want, rtol=0.03)


def test_a_shadow_ray_query_leaves_its_points_as_they_were():
    """Occluders work in a shifted, scaled frame; a query of one segment (whose transposed
    (3, 1) view is contiguous) shifted the caller's own point array in place."""
    occ = Occluders(np.array([[(-5, -5, 1), (5, -5, 1), (0, 5, 1)]], float))
    for n in (1, 2):
        a = np.tile([0.0, 0.0, 0.0], (n, 1))
        b = np.tile([0.0, 0.0, 2.0], (n, 1))
        a0, b0 = a.copy(), b.copy()
        assert (occ.segments_visible(a, b, np.tile([0, 0, 1.0], (n, 1))) == 0).all()
        np.testing.assert_array_equal(a, a0)
        np.testing.assert_array_equal(b, b0)
