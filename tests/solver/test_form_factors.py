"""Form factors against closed forms, through the whole solver (refined links)."""
import numpy as np
import pytest

from solver import Lights, SolverScene, SolverSettings, solve
from solver.visibility import Occluders

from solver_scenes import (grid, offset_parallel_rectangles, open_box, parallel_rectangles,
                           perpendicular_rectangles)


def _transfer(receiver, emitter, preset="MEDIUM"):
    """Mean irradiance on `receiver` from an emitter of radiosity 1: the form factor."""
    T = np.concatenate([receiver, emitter])
    n = len(receiver)
    sc = SolverScene.build(T, rho=0.0, emission=np.r_[np.zeros(n), np.ones(len(emitter))][:, None] / np.pi * np.ones(3),
                           emission_two_sided=False, object_id=np.r_[np.zeros(n), np.ones(len(emitter))],
                           baked=np.r_[np.ones(n), np.zeros(len(emitter))].astype(bool))
    sol = solve(sc, SolverSettings.preset(preset))
    sel = np.zeros(len(T), bool)
    sel[:n] = True
    return sol.flux(sel)["incident"][0] / (np.abs(np.cross(receiver[:, 1] - receiver[:, 0], receiver[:, 2] - receiver[:, 0])).sum() / 2)


def test_coaxial_parallel_squares():
    recv = grid(1, (0, 0, 0), (1, 0, 0), (0, 1, 0))
    emit = grid(1, (0, 0, 1), (0, 1, 0), (1, 0, 0))  # facing down
    F = _transfer(recv, emit)
    assert F == pytest.approx(parallel_rectangles(1.0, 1.0), rel=0.01)


@pytest.mark.parametrize("gap", [0.0128, 0.03, 0.2])
def test_a_large_emitter_just_above_a_floor_root(gap):
    """A 1.02 m emitter a centimetre over a 1.2 m floor of two roots: the floor must be
    split under the emitter's edge although the oracle's points on a root, far from the
    emitter's quarters, see them faintly (it received 13.8 W of the 10 W emitted)."""
    recv = grid(1, (-0.6, -0.6, 0), (1.2, 0, 0), (0, 1.2, 0))
    emit = grid(1, (-0.51, -0.51, gap), (0, 1.02, 0), (1.02, 0, 0))  # facing down
    F = _transfer(recv, emit, "DRAFT")
    exact = offset_parallel_rectangles((-0.6, 0.6, -0.6, 0.6), (-0.51, 0.51, -0.51, 0.51),
                                       gap) / 1.2 ** 2
    assert F == pytest.approx(exact, rel=0.01)


def test_perpendicular_rectangles_sharing_an_edge():
    recv = grid(1, (0, 0, 0), (1, 0, 0), (0, 2, 0))          # 1 x 2 floor, edge along y
    emit = grid(1, (0, 0, 0), (0, 2, 0), (0, 0, 0.5))        # 2 x 0.5 wall facing +x
    F = _transfer(recv, emit)
    # receiver width w = 1 (x), emitter height h = 0.5, common edge l = 2
    assert F == pytest.approx(perpendicular_rectangles(1.0 / 2.0, 0.5 / 2.0), rel=0.01)


def test_differential_area_to_coaxial_disk():
    R, h, P = 0.4, 1.0, 30.0
    plane = grid(24, (-1, -1, 0), (2, 0, 0), (0, 2, 0))
    L = Lights.from_list([dict(kind="AREA", shape="DISK", size=2 * R, energy=P,
                               position=(0, 0, h), direction=(0, 0, -1))])
    sol = solve(SolverScene.build(plane, rho=0.0, lights=L), SolverSettings.preset("MEDIUM"))
    v = sol.corner_values("IRRADIANCE").reshape(-1, 3)
    p = plane.reshape(-1, 3)
    centre = np.flatnonzero((p ** 2).sum(1) < 1e-12)
    radiance = P / (np.pi * np.pi * R * R)
    expect = radiance * R * R / (h * h + R * R)  # E/pi = L F
    np.testing.assert_allclose(v[centre], expect, rtol=0.01)


def test_reciprocity_of_the_link_form_factors():
    a = grid(1, (0, 0, 0), (1, 0, 0), (0, 1, 0))
    b = grid(1, (1.2, 0, 0.1), (0, 0, 1), (0, 1, 0))  # facing -x, towards a's side
    Fab = _transfer(a, b)
    Fba = _transfer(b, a)
    area_a, area_b = 1.0, 1.0
    assert area_a * Fab == pytest.approx(area_b * Fba, rel=0.01)
    assert Fab > 0.01


def test_clipped_point_to_triangle_against_brute_force():
    """A source straddling the receiver point's plane (thesis Figure 3.7): the exact clipped
    form factor matches a fine midpoint quadrature of the visible half."""
    from solver.form_factors import point_to_clipped_triangle
    from solver.geometry import subdivide

    x = np.array([[[0.0, 0.0, 0.0], [0.3, -0.2, 0.0]]])
    nx = np.array([[0.0, 0.0, 1.0]])
    tri = np.array([[[0.5, -1.0, -0.8], [0.5, 1.0, -0.8], [0.5, 0.0, 1.2]]])  # plane x = 0.5
    nq = np.array([[-1.0, 0.0, 0.0]])
    if np.cross(tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0]) @ nq[0] < 0:
        tri = tri[:, [0, 2, 1]]
    got = point_to_clipped_triangle(x, nx, tri, nq)[0]
    t = tri
    for _ in range(8):
        t = subdivide(t).reshape(-1, 3, 3)
    c = t.mean(1)
    a = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    for j, p in enumerate(x[0]):
        d = c - p
        r2 = (d * d).sum(1)
        cos1 = np.maximum(d[:, 2], 0) / np.sqrt(r2)
        cos2 = np.maximum(-(d @ nq[0]), 0) / np.sqrt(r2)
        assert got[j] == pytest.approx((a * cos1 * cos2 / (np.pi * r2)).sum(), rel=2e-3)
    # a point behind the source's plane receives nothing
    assert point_to_clipped_triangle(np.array([[[0.8, 0, 0.1]]]), nx, tri, nq)[0, 0] == 0.0


def test_the_facing_grid_classifies_every_pair_as_facing_does():
    """facing_grid (every receiver against every source, by matrix products) returns the
    pairs that facing, pair by pair, does not call NONE, with the same codes and in
    receiver-major order; with a small block, so the grid is cut into many."""
    from solver.form_factors import FULL, NONE, PARTIAL, facing, facing_grid

    rng = np.random.default_rng(3)

    def tris(n):
        t = rng.uniform(-1, 1, (n, 3, 3))
        t[: n // 3, :, 2] = rng.choice([-0.5, 0.0, 0.5], n // 3)[:, None]  # coplanar rows
        c = t.mean(1)
        nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        return t, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), c

    (tp, np_, cp), (tq, nq, cq) = tris(37), tris(53)
    i, j, code = facing_grid(tp, np_, cp, tq, nq, cq, 1e-6, block=300)
    ii, jj = np.repeat(np.arange(37), 53), np.tile(np.arange(53), 37)
    want = facing(tp[ii], np_[ii], cp[ii], tq[jj], nq[jj], cq[jj], 1e-6)
    keep = want != NONE
    np.testing.assert_array_equal(i, ii[keep])
    np.testing.assert_array_equal(j, jj[keep])
    np.testing.assert_array_equal(code, want[keep])
    # the case mix is not trivial
    assert 0.2 < (want == NONE).mean() < 0.9 and (code == FULL).any() and (code == PARTIAL).any()


def test_the_form_factor_bound_is_never_below_the_exact_form_factor():
    """point_to_triangle_bound, which lets the final gather's roulette drop a pair before
    its contour integral, is an upper bound of the (clipped) exact form factor for points
    anywhere around triangles of any size and orientation (and, with rx, for every point
    of the receiver's plane within rx), and is not vacuous: it is
    within 50 % of the exact value for a far point."""
    from solver.form_factors import point_to_clipped_triangle, point_to_triangle_bound
    from solver.geometry import radii

    rng = np.random.default_rng(1)
    m = 50000
    tri = rng.uniform(-1, 1, (m, 3, 3)) * rng.uniform(0.01, 1, (m, 1, 1))
    c = tri.mean(1)
    nq = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(nq, axis=1)
    nq /= 2 * area[:, None]
    x = rng.normal(size=(m, 3)) * rng.uniform(0.01, 3, (m, 1))
    nx = rng.normal(size=(m, 3))
    nx /= np.linalg.norm(nx, axis=1, keepdims=True)
    f = point_to_clipped_triangle(x[:, None], nx, tri, nq)[:, 0]
    b = point_to_triangle_bound(x, nx, c, radii(tri, c), area, nq)
    assert (f <= b).all()
    assert (f > 0).mean() > 0.2 and (b < 1.0).mean() > 0.5
    # with rx: for every point of x's plane within rx of x (a receiving element)
    rx = rng.uniform(0, 0.5, m)
    t = rng.normal(size=(m, 3))
    t -= (t * nx).sum(1, keepdims=True) * nx
    t *= (rx * rng.uniform(0, 1, m) / np.linalg.norm(t, axis=1))[:, None]
    f2 = point_to_clipped_triangle((x + t)[:, None], nx, tri, nq)[:, 0]
    b2 = point_to_triangle_bound(x, nx, c, radii(tri, c), area, nq, rx=rx)
    assert (f2 <= b2).all() and (b2 >= b).all() and (b2 < 1.0).mean() > 0.3
    # a unit square's half, 10 m away, facing the point: F = A / (pi r^2) nearly
    t = np.array([[[10.0, -0.5, -0.5], [10.0, 0.5, -0.5], [10.0, 0.5, 0.5]]])
    x0, n0, nq0 = np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[-1.0, 0, 0]])
    f0 = point_to_clipped_triangle(x0[:, None], n0, t, nq0)[0, 0]
    b0 = point_to_triangle_bound(x0, n0, t.mean(1), radii(t, t.mean(1)), np.array([0.5]),
                                 nq0)[0]
    assert f0 <= b0 < 1.5 * f0


def test_dim_links_take_fewer_samples():
    """A link bringing its receiver a small part of the BF threshold gets samples in
    proportion (at least one), a bright one all of them. A partly enclosed receiver
    changes nothing; a partly enclosed source radiates B / e, so its light is what its
    probe found (the oracle may have seen it before the probe, as wholly exposed). The
    refinement marks a dim link's visibility unknown (NaN: one ray cannot say its source
    is wholly visible), so the leaves' gather traces it instead of trusting that ray."""
    from solver.hierarchy import Hierarchy
    from solver.refine import FULL, NEAR_FACTOR, Refiner, ray_counts
    from solver.visibility import Occluders

    recv = grid(1, (0, 0, 0), (1, 0, 0), (0, 1, 0))
    emit = grid(1, (0, 0, 1), (0, 1, 0), (1, 0, 0))     # facing down
    tri = np.concatenate([recv, emit])
    n = len(tri)
    p, q = np.array([0, 0, 0, 1]), np.array([2, 3, 2, 3])
    light = np.array([1e-3, 0.25, 1.0, 5.0])      # x eps
    full = 8 * NEAR_FACTOR                         # the squares are near each other

    def refiner(occ):
        H = Hierarchy(tri, np.full((n, 3), 0.5), np.zeros((n, 3)), np.ones(n))
        return H, Refiner(H, occ, np.random.default_rng(0), eps=1.0, min_area=1e-6,
                          plane_tol=1e-9, shadow_rays=8, light_samples=4,
                          tick=lambda *a: None)

    far = np.array([[[50.0, 50, 50], [51, 50, 50], [50, 51, 50]]])   # traced, never hit
    occ = Occluders(far)
    H, ref = refiner(occ)
    H.set_exposure(np.r_[p, q], np.full(8, 16), 16)   # wholly exposed
    F, Fu, K = ref.link_form_factors(p, q, np.full(4, FULL), light)
    assert K.tolist() == [1, full // 4, full, full]
    assert occ.rays == K.sum()                     # one ray per sample
    assert np.allclose(F, Fu) and (Fu > 0).all()   # nothing occludes: V = 1
    # both ends half inside a closed object, as probed before the oracle took the light
    H.set_exposure(np.r_[p, q], np.full(8, 8), 16)
    _, _, K = ref.link_form_factors(p, q, np.full(4, FULL), light)
    assert K.tolist() == [1, full // 4, full, full]
    # the source probed here: a closed box holds the part of it beyond x = 0.4
    x0, x1, y0, y1, z0, z1 = 0.4, 1.5, -0.5, 1.5, 0.9, 1.1
    shell = np.concatenate([open_box((x0, y0, z0), (x1, y1, z1), 1),
                            grid(1, (x0, y1, z0), (x1 - x0, 0, 0), (0, y0 - y1, 0))])
    H, ref = refiner(Occluders(shell))
    _, _, K = ref.link_form_factors(p, q, np.full(4, FULL), light)
    e = H.exposed_fraction(q)
    assert (e > 0).all() and (e < 1).all()
    want = ray_counts(full * np.minimum(1.0, light / e))
    assert K.tolist() == want.tolist()
    assert want[1] > full // 4                     # the correction changed the count


def test_negligible_links_play_roulette_and_keep_their_light(monkeypatch):
    """Pairs bringing their receiver less than ROULETTE x eps survive with a probability
    in proportion to their light and carry its inverse: far fewer links, the same light
    in expectation (against the same refinement without the roulette). Those accepted on
    their bound play it on the bound first: most never reach the exact oracle. A dim
    source that would pass on a large part of its radiosity (gain rho F above MAX_GAIN)
    is always linked, with weight 1, so no survivor can make the iteration feed back."""
    import solver.refine as refine
    from solver.hierarchy import Hierarchy
    from solver.visibility import Occluders

    recv = grid(1, (0, 0, 0), (1, 0, 0), (0, 1, 0))                 # faces +z
    dim = grid(45, (-1.5, -1.5, 5), (0, 4, 0), (4, 0, 0))          # 4,050 far, facing -z
    close = grid(1, (0.2, 0.2, 1.2), (0, 0.6, 0), (0.6, 0, 0))     # F ~ 0.04 from recv
    tri = np.concatenate([recv, dim, close])
    n = len(tri)
    Le = np.zeros((n, 3))
    Le[2:2 + len(dim)] = 62.0 / np.pi      # B 62: each far pair brings ~0.1 x ROULETTE x eps
    Le[2 + len(dim):] = 1e-3 / np.pi       # dim, but its gain 0.9 F is over MAX_GAIN
    rho = np.full((n, 3), 0.5)
    rho[:2] = 0.9
    p = np.repeat([0, 1], n - 2)
    q = np.tile(np.arange(2, n), 2)

    oracle = []

    def links(roulette):
        monkeypatch.setattr(refine, "ROULETTE", roulette)
        H = Hierarchy(tri, rho, np.pi * Le, np.ones(n))
        ref = refine.Refiner(H, Occluders(tri[:1] + 100.0), np.random.default_rng(3), eps=1.0,
                             min_area=1e-6, plane_tol=1e-9, shadow_rays=8, light_samples=4,
                             tick=lambda *a: None)
        exact = ref._oracle
        oracle.append(0)

        def counted(pp, *a, **kw):
            oracle[-1] += len(pp)
            return exact(pp, *a, **kw)

        ref._oracle = counted
        ref.refine_pairs(p, q)
        return ref.links

    every, some = links(0.0), links(1.0 / 32)
    assert len(every) == len(p) and (every.W == 1).all()
    assert oracle[0] >= len(p) and oracle[1] < 0.3 * len(p), oracle
    assert len(some) < 0.2 * len(p) and (some.W >= 1).all()
    far = lambda L: L.src < 2 + len(dim)
    for r in (0, 1):   # each receiver's light from the far sources, within 3 sigma (~4 %)
        a = every.F[(every.recv == r) & far(every)].sum()
        b = some.F[(some.recv == r) & far(some)].sum()
        assert abs(b / a - 1) < 0.12, (r, b / a)
    near = some.src >= 2 + len(dim)
    assert near.sum() == 4 and (some.W[near] == 1).all()


def test_a_source_point_inside_a_closed_object_radiates_nothing():
    """Two squares facing each other inside a closed cube see each other unblocked; once
    the source is known to lie partly inside a closed object (its exposure probe), its
    points that are inside count as hidden, so the link carries nothing: light inside a
    closed object does not exist (the source's radiosity is its exposed part's)."""
    from solver.hierarchy import Hierarchy
    from solver.refine import FULL, Refiner
    from solver.visibility import Occluders

    cube = np.concatenate([
        grid(1, (-1, -1, 1), (2, 0, 0), (0, 2, 0)), grid(1, (-1, -1, -1), (0, 2, 0), (2, 0, 0)),
        grid(1, (1, -1, -1), (0, 2, 0), (0, 0, 2)), grid(1, (-1, -1, -1), (0, 0, 2), (0, 2, 0)),
        grid(1, (-1, 1, -1), (0, 0, 2), (2, 0, 0)), grid(1, (-1, -1, -1), (2, 0, 0), (0, 0, 2))])
    recv = grid(1, (-0.25, -0.25, -0.5), (0.5, 0, 0), (0, 0.5, 0))    # faces +z
    emit = grid(1, (-0.25, -0.25, 0.5), (0, 0.5, 0), (0.5, 0, 0))     # faces -z
    tri = np.concatenate([recv, emit])
    H = Hierarchy(tri, np.full((4, 3), 0.5), np.zeros((4, 3)), np.ones(4))
    ref = Refiner(H, Occluders(cube), np.random.default_rng(0), eps=1.0, min_area=1e-6,
                  plane_tol=1e-9, shadow_rays=8, light_samples=4, tick=lambda *a: None)
    p, q = np.array([0, 1]), np.array([2, 3])
    H.set_exposure(np.r_[p, q], np.full(4, 16), 16)     # taken for wholly exposed
    F, Fu, _ = ref.link_form_factors(p, q, np.full(2, FULL))
    assert (Fu > 0.02).all() and np.allclose(F, Fu)
    H.set_exposure(q, np.full(2, 8), 16)                 # the source half inside
    F, Fu, _ = ref.link_form_factors(p, q, np.full(2, FULL))
    assert (Fu > 0.02).all() and (F == 0).all()


def test_the_final_gathers_negligible_pairs_play_roulette_and_keep_their_light():
    """A point that sees 4,050 far sources, each bringing it a small part of the BF
    threshold: most pairs are dropped before their shadow rays, the survivors carry the
    inverse of their probability, and the point's irradiance is the sum of the exact form
    factors times the radiosities within the roulette's noise (1.9 % here; 3 sigma).
    The draws are a function of (point, link) only, so two calls agree."""
    from solver.final_gather import FinalGather
    from solver.form_factors import point_to_clipped_triangle
    from solver.hierarchy import Hierarchy
    from solver.refine import Links

    recv = grid(1, (0, 0, 0), (1, 0, 0), (0, 1, 0))                 # faces +z
    dim = grid(45, (-1.5, -1.5, 5), (0, 4, 0), (4, 0, 0))          # facing -z
    tri = np.concatenate([recv, dim])
    n = len(tri)
    H = Hierarchy(tri, np.full((n, 3), 0.5), np.zeros((n, 3)), np.ones(n))
    H.B[2:] = 300.0
    m = len(dim)
    links = Links(recv=np.zeros(m, np.int64), src=np.arange(2, n), F=np.zeros(m),
                  kernel=np.zeros(m), V=np.ones(m))
    occ = Occluders(tri[:1] + 100.0)                          # traced, never hit
    bary = np.array([[0.6, 0.2, 0.2]])
    g = FinalGather(H, links, Lights.empty(), occ, rays=4, light_samples=1, seed=0,
                    bright=1.0)
    traced = []
    E = lambda: g.transfer(np.array([0]), bary, lambda pp, q, fv: traced.append(  # noqa: E731
        (len(q), float(fv @ H.B[q, 0]))))
    E()
    x = (bary @ tri[0])[0]
    x = (x + 1e-4 * (H.centre[0] - x))[None, None]    # the gather's point, a hair inwards
    f = point_to_clipped_triangle(np.repeat(x, m, 0), np.tile([[0, 0, 1.0]], (m, 1)),
                                  tri[2:], H.normal[2:])[:, 0]
    exact = float(f @ H.B[2:, 0])
    assert (f * 300.0 < 1.0 / 32).all()                      # every pair plays
    kept, got = traced[0]
    assert kept < 0.6 * m
    assert abs(got / exact - 1) < 0.06, got / exact
    E()
    assert traced[1] == traced[0]


def test_a_source_straddling_the_receivers_plane_keeps_its_mean_form_factor():
    """A wall that reaches below a floor's plane (PARTIAL): the samples whose wall point
    lies below the floor take the visibility of those above, so with nothing in the way
    the link's form factor is its unoccluded one (counting only the samples above made
    it the mean of their few receiver points', up to K times off)."""
    from solver.form_factors import PARTIAL
    from solver.hierarchy import Hierarchy
    from solver.refine import Refiner

    floor = grid(1, (0, 0, 0), (0.4, 0, 0), (0, 1, 0))                # faces +z
    wall = grid(1, (0.5, 0, -0.5), (0, 0, 1), (0, 1, 0))             # x = 0.5, faces -x
    assert (np.cross(wall[:, 1] - wall[:, 0], wall[:, 2] - wall[:, 0])[:, 0] < 0).all()
    tri = np.concatenate([floor, wall])
    H = Hierarchy(tri, np.full((4, 3), 0.5), np.zeros((4, 3)), np.ones(4))
    ref = Refiner(H, Occluders(tri[:1] + 100.0), np.random.default_rng(0), eps=1.0,
                  min_area=1e-6, plane_tol=1e-9, shadow_rays=8, light_samples=4,
                  tick=lambda *a: None)
    p, q = np.array([0, 0, 1, 1]), np.array([2, 3, 2, 3])
    F, Fu, K = ref.link_form_factors(p, q, np.full(4, PARTIAL))
    assert (Fu > 0).all() and (K >= 8).all()
    np.testing.assert_allclose(F, Fu, rtol=1e-12)


def _refiner(tri, Le, rho=0.5, seed=3):
    from solver.hierarchy import Hierarchy
    from solver.refine import Refiner
    n = len(tri)
    H = Hierarchy(tri, np.full((n, 3), rho), np.pi * Le, np.ones(n))
    return Refiner(H, Occluders(tri[:1] + 100.0), np.random.default_rng(seed), eps=1.0,
                   min_area=1e-6, plane_tol=1e-9, shadow_rays=8, light_samples=4,
                   tick=lambda *a: None)


def test_pairs_accepted_on_the_form_factor_bound_are_the_ones_the_oracle_accepts(monkeypatch):
    """A pair whose error is under eps with the bound of its form factor is accepted
    without the exact oracle: the links, the elements and, once the sources brighten,
    the links re-refinement sends back are the same as with the oracle everywhere (no
    occlusion and no roulette here, so nothing random decides)."""
    import solver.refine as refine
    recv = grid(2, (0, 0, 0), (1, 0, 0), (0, 1, 0))                  # faces +z
    near = grid(2, (0.1, 0.1, 0.4), (0, 0.8, 0), (0.8, 0, 0))        # faces -z, close
    far = grid(6, (-2, -2, 4), (0, 5, 0), (5, 0, 0))                 # faces -z, far
    tilt = np.array([[[1.2, 0, 0.1], [1.2, 1, 0.1], [1.5, 0.5, 0.6]]])  # straddles z = 0.1
    tri = np.concatenate([recv, near, far, tilt])
    n, nr = len(tri), len(recv)
    Le = np.full((n, 3), 2.0)
    Le[:nr] = 0.0
    monkeypatch.setattr(refine, "ROULETTE", 0.0)
    p = np.repeat(np.arange(nr), n - nr)
    q = np.tile(np.arange(nr, n), nr)

    def run(use_bound):
        ref = _refiner(tri, Le)
        if not use_bound:
            ref._bound = lambda a, b: np.full(len(a), np.inf)
        with np.errstate(invalid="ignore"):   # an inf bound x 0: NaN, never "sure"
            ref.refine_pairs(p, q)
        L = ref.links
        linked = sorted(zip(L.recv.tolist(), L.src.tolist()))
        bound = int(L.bound.sum())
        ref.H.B *= 40.0                         # brighter sources: some links too coarse
        back = sorted(zip(*(a.tolist() for a in ref.rerefine(ref.eps))))
        return linked, ref.H.n, bound, back, int(L.bound.sum())

    linked, n_el, bound, back, still = run(True)
    linked0, n_el0, bound0, back0, _ = run(False)
    assert bound > len(linked) // 4 and bound0 == 0     # the bound did accept pairs
    assert linked == linked0 and n_el == n_el0
    assert back and back == back0
    assert still < bound - len([b for b in back if b])  # some went to the exact oracle


def test_near_negligible_pairs_play_roulette_on_the_bound_of_their_light(monkeypatch):
    """Pairs too near for the oracle's estimate (closer than ROULETTE_FAR times their
    radii) play the roulette when even the bound of their form factor over the receiver
    makes their light negligible: fewer links, the same light in expectation, and no
    survivor brings any point of its receiver more than ROULETTE x eps."""
    import solver.refine as refine
    recv = grid(3, (0, 0, 0), (1, 0, 0), (0, 1, 0))                  # 18, faces +z
    dim = grid(12, (-0.1, -0.1, 0.6), (0, 1.2, 0), (1.2, 0, 0))      # 288 small, facing -z
    tri = np.concatenate([recv, dim])
    n, nr = len(tri), len(recv)
    Le = np.zeros((n, 3))
    Le[nr:] = 0.8 / np.pi        # B 0.8: light about half ROULETTE x eps by the bound
    p = np.repeat(np.arange(nr), n - nr)
    q = np.tile(np.arange(nr, n), nr)

    def links(roulette):
        monkeypatch.setattr(refine, "ROULETTE", roulette)
        ref = _refiner(tri, Le, rho=0.05)   # gains rho F under MAX_GAIN
        ref.refine_pairs(p, q)
        return ref, ref.links

    _, every = links(0.0)
    ref, some = links(1.0 / 32)
    H = ref.H

    def near(a, b):
        r = np.linalg.norm(H.centre[a] - H.centre[b], axis=1)
        return r < refine.ROULETTE_FAR * (H.radius[a] + H.radius[b])

    assert near(p, q).mean() > 0.6                  # most pairs are near
    assert len(every) == len(p) and (every.W == 1).all()
    played = near(some.recv, some.src)
    assert played.sum() < 0.4 * near(p, q).sum() and (some.W[played] > 1).all()
    # the receivers' light, within 3 sigma (a survivor's variance f^2 (W - 1))
    sigma = np.sqrt(((some.W - 1) * (some.F / some.W) ** 2).sum()) / every.F.sum()
    assert sigma < 0.03
    assert some.F.sum() / every.F.sum() == pytest.approx(1.0, abs=3 * sigma)
    # a near survivor's weighted light at any point of its receiver, by the bound
    a, b = some.recv[played], some.src[played]
    peak = some.W[played] * H.B[b].max(1) * ref._bound(a, b)   # weight 1, boost 1
    assert peak.max() <= refine.ROULETTE * ref.eps * (1 + 1e-9)
