"""Sources partly inside a closed object (the floor under a box's edge), sources much
nearer an output point than the receiver element holding their link, a leaf across a
shadow edge (it radiates its mean direct light) and a point at a contact line (it sees
the floor's radiosity at its foot): the pieces of the solver that keep a contact line
right, each against a closed form."""
import numpy as np

from solver import Lights
from solver.final_gather import FinalGather
from solver.gather import solve_system
from solver.hierarchy import CORNER_INSET, PROBE_RAYS, SLIVER, Hierarchy
from solver.refine import Links
from solver.visibility import Occluders

from solver_scenes import open_box, point_to_polygon


def _one_root(tri, rho=0.5, Be=0.0):
    tri = np.asarray(tri, float)[None]
    return Hierarchy(tri, np.full((1, 3), rho), np.full((1, 3), Be), np.ones(1))


def test_parent_exposure_is_the_unclamped_mean_of_its_childrens():
    H = _one_root([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    H.ensure_children(np.array([0]))
    kids = H.children(np.array([0]))[0]
    # one child a quarter outside, three wholly inside (clamped to MIN_EXPOSURE as
    # divisors, but 0 in the mean)
    H.set_exposure(kids, np.array([4, 0, 0, 0]), 16)
    H.pull_exposure()
    assert H.exposed_fraction()[0] == 0.25 / 4
    assert H.exposure[kids[1]] == Hierarchy.MIN_EXPOSURE


def test_an_element_reaching_out_of_a_box_by_a_sliver_is_not_taken_for_enclosed():
    """Floor triangles under a box standing on the floor: one whose corner reaches out
    past the box's side by 2 % of its height (0.04 % of its area, missed by its 16
    stratified probe points) is partly exposed; one wholly under the box is enclosed.
    Taken for enclosed, the first radiated nothing and was never split, and the box
    side's corners on the floor lost the floor's half of their light."""
    box = open_box((0, 0, 0), (1, 1, 1), n=1)
    floor = np.array([[(0.02, 0.02, 0), (0.98, 0.02, 0), (0.02, 1.02, 0)],
                      [(0.04, 0.04, 0), (0.96, 0.04, 0), (0.04, 0.96, 0)]], float)
    occ = Occluders(np.concatenate([box, floor]))
    H = Hierarchy(floor, np.full((2, 3), 0.5), np.zeros((2, 3)), np.ones(2))
    H.probe_exposure(np.arange(2), occ, np.random.default_rng(1))
    e = H.exposed_fraction()
    assert e[0] == SLIVER / PROBE_RAYS
    assert e[1] == 0.0
    has, corner = H.outside_corner(np.arange(2), occ, np.random.default_rng(2))
    np.testing.assert_array_equal(has, [True, False])      # the third corner, and none
    np.testing.assert_allclose(corner[0], floor[0, 2] + CORNER_INSET * (floor[0].mean(0)
                                                                        - floor[0, 2]))


def test_a_partly_enclosed_emitter_emits_from_its_exposed_part_only():
    """B / exposure -- what others see -- is the emitted radiosity, not 1/e of it."""
    H = _one_root([(0, 0, 0), (1, 0, 0), (0, 1, 0)], rho=0.0, Be=2.0)
    H.set_exposure(np.array([0]), np.array([3]), 12)
    solve_system(H, Links(), np.zeros((1, 3)), 1e-9, 10)
    np.testing.assert_allclose(H.B[0] / H.exposure[0], 2.0)


def test_a_partly_enclosed_leaf_reflects_from_its_exposed_part_only():
    """A leaf a quarter outside a closed object (the floor under a box's edge) gathers
    with the weight of its exposed fraction, in every solve: B / exposure -- what a
    source radiates to others -- is then rho H, the exposed part's reflected light, and
    not 4 rho H (the main solve's unweighted gather had made such a floor element a
    source 1 / e times too bright, which the refinement then subdivided around)."""
    tri = np.array([[(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 0, 1), (0, 1, 1), (1, 0, 1)]],
                   float)
    H = Hierarchy(tri, np.array([[0.5] * 3, [0.0] * 3]), np.array([[0.0] * 3, [3.0] * 3]),
                  np.ones(2))
    H.set_exposure(np.array([0]), np.array([4]), 16)      # row 0 a quarter exposed
    links = Links(recv=np.array([0]), src=np.array([1]), F=np.array([0.2]),
                  kernel=np.zeros(1))
    solve_system(H, links, np.zeros((2, 3)), 1e-12, 10)
    np.testing.assert_allclose(H.B[0] / H.exposure[0], 0.5 * 0.2 * 3.0)
    np.testing.assert_allclose(H.B[0], 0.25 * 0.5 * 0.2 * 3.0)


def test_a_wholly_enclosed_leaf_gathers_nothing_and_the_iteration_converges():
    """A leaf wholly inside a closed object has B = 0 even where a refinement link reaches
    it: others divide its B by its exposure (at least MIN_EXPOSURE), so an unweighted
    gather there would radiate rho H / 0.01, and links both ways with gain rho F / e of
    45 would never converge (an office's sub-solve stopped at the iteration cap with a
    residual of 0.2)."""
    tri = np.array([[(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 0, 1), (0, 1, 1), (1, 0, 1)],
                    [(2, 0, 0), (3, 0, 0), (2, 1, 0)]], float)
    H = Hierarchy(tri, np.full((3, 3), 0.9), np.array([[0.0] * 3, [0.0] * 3, [1.0] * 3]),
                  np.ones(3))
    H.set_exposure(np.array([1]), np.array([0]), 16)      # row 1 wholly inside
    links = Links(recv=np.array([0, 1, 0]), src=np.array([1, 0, 2]),
                  F=np.array([0.5, 0.5, 0.2]), kernel=np.zeros(3))
    _, iterations, residual = solve_system(H, links, np.zeros((3, 3)), 1e-9, 50)
    assert residual < 1e-9 and iterations < 10
    np.testing.assert_array_equal(H.B[1], 0.0)
    np.testing.assert_allclose(H.B[0], 0.9 * 0.2 * 1.0)   # the emitter's light alone


def test_a_near_point_gathers_from_the_source_elements_children():
    """A link accepted at a receiver element states the source's light on average; a point
    of that element can be much nearer one part of the source (a box's foot beside the
    floor element it stands on). The point's gather descends to the source's children
    where their light is large, and sums their exact form factors times their own
    radiosities: sum_c F(x -> c) B_c / pi against Lambert's formula per child."""
    # source: a floor triangle; receiver: a wall triangle standing on its edge
    src = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
    wall = [(0, 0, 0), (0, 1, 0), (0, 0, 1)]             # x = 0, front +x
    tri = np.array([src, wall], float)
    H = Hierarchy(tri, np.full((2, 3), 0.5), np.zeros((2, 3)), np.ones(2))
    H.ensure_children(np.array([0]))
    kids = H.children(np.array([0]))[0]
    Bk = np.array([1.0, 4.0, 2.0, 8.0])
    H.B[kids] = Bk[:, None]
    H.B[0] = Bk.mean()                                    # the parent is their mean
    links = Links(recv=np.array([1]), src=np.array([0]), F=np.array([0.1]),
                  kernel=np.zeros(1), V=np.ones(1))
    occ = Occluders(np.zeros((0, 3, 3)))
    x = np.array([0.0, 0.3, 0.02])                       # 2 cm above the floor
    bary = np.array([[0.68, 0.3, 0.02]])                  # (wall corners) -> x
    assert np.allclose(bary @ tri[1], x)
    n = np.array([1.0, 0, 0])
    xi = x + 1e-4 * (H.centre[1] - x)       # the gather's point moves a hair to its centre
    got = {}
    g = FinalGather(H, links, Lights.empty(), occ, rays=4, light_samples=1, seed=0, bright=1e-6)
    for descend in (1.0, np.inf):          # descend where F B exceeds bright, or never
        out = []
        g.transfer(np.array([1]), bary, lambda pp, q, fv: out.append(fv @ H.exposed_B(q)[:, 0]),
                   descend=descend)
        got[descend] = sum(out) / np.pi
    by_child = sum(point_to_polygon(xi, n, H.tri[c]) * b for c, b in zip(kids, Bk)) / np.pi
    by_mean = point_to_polygon(xi, n, H.tri[0]) * Bk.mean() / np.pi
    np.testing.assert_allclose(got[1.0], by_child, rtol=1e-6)
    np.testing.assert_allclose(got[np.inf], by_mean, rtol=1e-6)
    # the child at the point's foot is not the mean: the parent's average is far off
    assert abs(by_child / by_mean - 1) > 0.1


def test_a_fixed_emitter_is_never_probed():
    """A localised sub-scene's fixed emitter -- a square that emits, neither reflects nor
    blocks light, nor is baked -- with a box standing on its right half: its elements
    cast no exposure probes (what it sends does not depend on its exposure), and the
    receiver above its left half gets the light of that half only, the box blocking the
    rays to the other: E/pi = L F, F the closed form to the half square. The box's and
    the receiver's elements are probed as before."""
    from solver import SolverScene, SolverSettings, solve
    from solver_scenes import grid, point_to_parallel_rectangle

    emitter = grid(4, (0, 0, 0), (1, 0, 0), (0, 1, 0))              # front +z
    box = open_box((0.5, 0, 0), (1, 1, 0.2), n=2)
    h, c = 0.1, (0.25, 0.5)
    recv = grid(1, (c[0] - 0.01, c[1] - 0.01, h), (0, 0.02, 0), (0.02, 0, 0))  # front -z
    tri = np.concatenate([emitter, box, recv])
    kind = np.repeat([0, 1, 2], [len(emitter), len(box), len(recv)])
    L = 1.0
    # the box is baked but black: it receives (so the scene's light has a sensible
    # reference area, and its elements are probed) and reflects nothing
    scene = SolverScene.build(
        tri, rho=np.where(kind == 2, 0.5, 0.0)[:, None], baked=kind != 0,
        emission=np.where(kind == 0, L, 0.0)[:, None], emission_two_sided=False,
        occluder=kind != 0, object_id=kind)
    sol = solve(scene, SolverSettings.preset("MEDIUM"))
    H = sol.hierarchy
    row = sol.root_source[H.root]
    of = np.where(row >= 0, kind[np.maximum(row, 0)], -1)
    assert (of == 0).any() and not H.probed[of == 0].any()
    assert H.probed[of == 1].any() and H.probed[of == 2].any()
    x = recv.reshape(-1, 3)
    want = L * np.array([point_to_parallel_rectangle(p[0], p[1], h, 0.0, 0.5, 0.0, 1.0)
                         for p in x])
    got = sol.corner_values("IRRADIANCE", np.flatnonzero(kind == 2)).reshape(-1, 3).max(1)
    np.testing.assert_allclose(got, want, rtol=0.02)


def test_a_leaf_across_a_shadow_edge_radiates_its_mean_direct_light():
    """A right triangle of 10 cm legs, one leaf at the minimum element area, under an
    emitting square, with a plate 2 mm above it covering its part at x < 0 (its centre
    too): it reflects rho E A / 4, E the closed form without the plate, A / 4 its part
    at x > 0. Gathered from its centre, as before, it reflected nothing of the direct
    light (a chair's caster stem then saw the wheel facet below it black, 40 % too dark
    against Cycles). 32 shadow rays per link: a link whose few rays all agree lends the
    leaf's gather its verdict (a quarter lit: all of 8 rays dark one time in ten)."""
    from solver import SolverScene, SolverSettings, solve
    from solver_scenes import grid, point_to_parallel_rectangle

    emitter = grid(2, (-0.5, -0.5, 1.0), (0, 1, 0), (1, 0, 0))           # front -z
    leaf = np.array([[(-0.05, -0.05, 0.0), (0.05, -0.05, 0.0), (-0.05, 0.05, 0.0)]])
    # the plate faces the leaf (its probes then find it outside, not enclosed)
    plate = grid(1, (-0.06, -0.06, 0.002), (0, 0.12, 0), (0.06, 0, 0))   # x < 0
    # a black floor far below, baked: the scene's light gets a sensible reference area
    floor = grid(1, (-1, -1, -0.5), (2, 0, 0), (0, 2, 0))
    tri = np.concatenate([emitter, leaf, plate, floor])
    kind = np.repeat([0, 1, 2, 3], [len(emitter), len(leaf), len(plate), len(floor)])
    L, rho = 1.0, 0.5
    scene = SolverScene.build(
        tri, rho=np.where(kind == 1, rho, 0.0)[:, None], baked=kind % 2 == 1,
        emission=np.where(kind == 0, L, 0.0)[:, None], emission_two_sided=False,
        occluder=kind == 2, object_id=kind)
    E = np.pi * L * point_to_parallel_rectangle(0.0, 0.0, 1.0, -0.5, 0.5, -0.5, 0.5)
    want = rho * E * 0.005 / 4
    for seed in range(3):
        sol = solve(scene, SolverSettings.preset("MEDIUM", min_area=0.01, shadow_rays=32,
                                                 seed=seed))
        H = sol.hierarchy
        of = kind[np.maximum(sol.root_source[H.root], 0)]
        assert ((of[H.leaves] == 1) & (H.level[H.leaves] == 0)).sum() == 1  # not split
        got = sol.flux(kind == 1)["reflected"].max()
        assert abs(got / want - 1) < 0.05, (seed, got / want)


def test_a_point_at_a_contact_line_sees_the_floors_radiosity_at_its_foot():
    """A black plate standing on a floor (rho 0.5) under a point light in the plate's plane,
    above it: at each of the plate's bottom vertices (a 0+ limit, as a vertex a hair above
    the floor sees it) the floor is half the hemisphere and all of its weight lies at the
    vertex's foot, so E/pi = rho E_floor(foot) / (2 pi), E_floor the light's closed form
    there. Measured 0.9999-1.0001 of it at the three vertices (2 seeds); with the floor
    leaf's mean radiosity, as before (FinalGather.irradiance(near=False)), 0.91-0.95 at
    the middle vertex and 0.92-1.63 at the corners (a large leaf; the light peaks at the
    foot)."""
    from solver import SolverScene, SolverSettings, solve
    from solver.lights import irradiance
    from solver_scenes import grid

    floor = grid(1, (-1.93, -2.11, 0.0), (4.1, 0, 0), (0, 3.9, 0))   # front +z
    plate = grid(2, (0.0, -0.5, 0.0), (0, 1, 0), (0, 0, 0.15))      # front +x
    tri = np.concatenate([floor, plate])
    kind = np.repeat([0, 1], [len(floor), len(plate)])
    rho = 0.5
    L = Lights.from_list([dict(kind="POINT", position=(0, 0, 0.25), energy=100.0)])
    scene = SolverScene.build(tri, rho=np.where(kind == 0, rho, 0.0)[:, None],
                              baked=np.ones(len(tri), bool), emission=0.0,
                              emission_two_sided=False, lights=L, object_id=kind)
    feet = np.array([(0.0, y, 0.0) for y in (-0.5, 0.0, 0.5)])
    E_foot = irradiance(L, np.zeros(3, np.int64), feet, np.tile([0.0, 0.0, 1.0], (3, 1)),
                        np.random.default_rng(0))[0][:, 0]
    want = rho * E_foot / (2 * np.pi)
    rows = np.flatnonzero(kind == 1)
    at = [np.linalg.norm(tri[rows] - f, axis=2) < 1e-9 for f in feet]   # (plate rows, 3)
    for seed in range(2):
        sol = solve(scene, SolverSettings.preset("DRAFT", min_area=0.01, seed=seed))
        v = sol.corner_values("IRRADIANCE", rows)[..., 0]
        got = np.array([v[m].mean() for m in at])
        np.testing.assert_allclose(got, want, rtol=0.02, err_msg=f"seed {seed}")
