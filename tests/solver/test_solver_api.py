"""Surface preparation, scale invariance, the §3.3 fallback, progress, cancel, report."""
import numpy as np
import pytest

from solver import Cancelled, Lights, SolverError, SolverScene, SolverSettings, solve
from solver.geometry import normals_areas
from solver.surfaces import _drop_straight_vertices, find_regions, prepare

from solver_scenes import grid


def test_a_32x32_wall_becomes_a_handful_of_roots_with_an_exact_corner_map():
    T = grid(32, (-1, 0, 0), (2, 0, 0), (0, 0, 2))
    roots = prepare(T, np.zeros(len(T), np.int64))
    assert len(roots.tri) <= 8
    _, area = normals_areas(roots.tri)
    assert area.sum() == pytest.approx(4.0, rel=1e-12)
    back = np.einsum("nkc,nkcx->nkx", roots.corner_bary, roots.tri[roots.corner_root])
    np.testing.assert_allclose(back, T, atol=1e-12)
    # well shaped: no root angle below 20 degrees
    e = [roots.tri[:, (i + 1) % 3] - roots.tri[:, i] for i in range(3)]
    for i in range(3):
        a, b = e[i], -e[i - 1]
        cos = (a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        assert np.degrees(np.arccos(cos)).min() > 20


def test_different_materials_and_bends_are_not_merged():
    floor = grid(4, (0, 0, 0), (1, 0, 0), (0, 1, 0))
    wall = grid(4, (0, 1, 0), (1, 0, 0), (0, 0, 1))
    T = np.concatenate([floor, floor + [1, 0, 0], wall])
    group = np.r_[np.zeros(len(floor)), np.ones(len(floor)), np.zeros(len(wall))].astype(int)
    roots = prepare(T, group)
    assert roots.n_regions == 3


def test_every_region_s_boundary_at_once_is_each_region_s_own():
    """prepare drops the straight boundary vertices of all regions in one pass; a vertex
    on the line between two regions (the 4x4 floors side by side share 5) runs straight
    in each region's loop, though globally two edges come in and two go out."""
    floor = grid(4, (0, 0, 0), (1, 0, 0), (0, 1, 0))
    wall = grid(4, (0, 1, 0), (1, 0, 0), (0, 0, 1))
    T = np.concatenate([floor, floor + [1, 0, 0], wall])
    group = np.r_[np.zeros(len(floor)), np.ones(len(floor)), np.zeros(len(wall))].astype(int)
    R = find_regions(T, group)
    region = np.repeat(np.arange(R.n_regions), np.diff(R.edge_start))
    edges, where = _drop_straight_vertices(R.edges, R.vpos, region)
    for r in range(R.n_regions):
        alone = _drop_straight_vertices(R.boundary(r), R.vpos)
        np.testing.assert_array_equal(edges[where == r], alone)
        assert len(alone) == 4            # each region is a square: its corners only
    roots = prepare(T, group)
    back = np.einsum("nkc,nkcx->nkx", roots.corner_bary, roots.tri[roots.corner_root])
    np.testing.assert_allclose(back, T, atol=1e-12)
    # the same roots, region by region, as each region prepared on its own (afresh: not
    # from the cache of regions prepared before)
    import solver.surfaces as su
    for r in range(R.n_regions):
        su._REGION_CACHE.clear()
        alone = prepare(T[R.members(r)], group[R.members(r)])
        np.testing.assert_array_equal(roots.tri[roots.region == r], alone.tri)


def test_a_region_prepared_again_is_not_triangulated_again(monkeypatch):
    """A localised bake prepares the same surfaces in several solves (an environment in
    its coupling rounds'): a region seen before takes its roots and corner map from the
    cache, the same bit for bit; a region that changed (moved by a micrometre) is
    triangulated anew; the cache keeps at most REGION_CACHE_SIZE regions."""
    import solver.surfaces as su
    monkeypatch.setattr(su, "_REGION_CACHE", {})
    wall = grid(32, (-1, 0, 0), (2, 0, 0), (0, 0, 2))
    T = np.concatenate([wall, wall + [0, 3, 0], grid(32, (0, 0, 0), (1, 0, 0), (0, 1, 0))])
    group = np.repeat([0, 1, 2], len(wall))
    calls = []
    cdt = su._triangulate_region
    monkeypatch.setattr(su, "_triangulate_region", lambda *a: calls.append(1) or cdt(*a))
    first = prepare(T, group)
    assert len(calls) == 3 and len(su._REGION_CACHE) == 3
    again = prepare(T, group)
    assert len(calls) == 3
    for f in ("tri", "source", "region", "corner_root", "corner_bary", "degenerate"):
        np.testing.assert_array_equal(getattr(first, f), getattr(again, f))
    moved = T.copy()
    moved[group == 2] += [0, 0, 1e-6]
    prepare(moved, group)
    assert len(calls) == 4
    monkeypatch.setattr(su, "REGION_CACHE_SIZE", 2)
    prepare(T + 1.0, group)
    assert len(calls) == 7 and len(su._REGION_CACHE) == 2


def _shadow_scene(s: float):
    floor = grid(16, (-1, -1, 0), (2, 0, 0), (0, 2, 0)) * s
    blocker = grid(1, (-0.3, -0.3, 0.4), (0, 0.6, 0), (0.6, 0, 0)) * s
    T = np.concatenate([floor, blocker])
    baked = np.r_[np.ones(len(floor)), np.zeros(len(blocker))].astype(bool)
    lights = Lights.from_list([dict(kind="POINT", position=(0.1 * s, 0.05 * s, 1.0 * s),
                                    energy=100.0 * s * s, radius=0.05 * s)])
    return SolverScene.build(T, rho=0.5, baked=baked, lights=lights,
                             object_id=np.r_[np.zeros(len(floor)), np.ones(len(blocker))])


@pytest.mark.parametrize("n_points", [40, 2000])
def test_locating_corners_by_the_grid_is_locating_them_against_every_root(monkeypatch,
                                                                           n_points):
    """The grid's candidates give the same root and barycentric coordinates, bit for bit,
    as scoring every point against every root: points at roots' corners, on their edges,
    inside them and off the whole region (the nearest root, clamped), on a tilted plane
    far from the origin; and a region of thousands of roots is located (the search over
    every root was k x m: 8,000 roots took 40 s)."""
    import solver.surfaces as su
    from mathutils import Vector
    from mathutils.geometry import delaunay_2d_cdt
    rng = np.random.default_rng(n_points)
    out = delaunay_2d_cdt([Vector(p) for p in rng.random((n_points, 2)) * [30.0, 2.0]],
                          [], [], 0, 1e-12)
    faces = np.array([f for f in out[2] if len(f) == 3])
    flat = np.array([[v.x, v.y] for v in out[0]])
    axis = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])
    u = np.cross(axis, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    roots = (flat[:, :1] * u + flat[:, 1:] * v + [120.0, -40.0, 7.0])[faces]
    pick = rng.integers(len(roots), size=600)
    pts = np.concatenate([
        roots[pick, 0],                                              # corners
        0.5 * (roots[pick, 0] + roots[pick, 1]),                     # edges
        np.einsum("kc,kcx->kx", rng.dirichlet([1, 1, 1], 600), roots[pick]),  # inside
        roots[pick[:6], 0] + 50.0 * rng.normal(size=(6, 3)),         # off the region
    ])
    tris = pts[: len(pts) // 3 * 3].reshape(-1, 3, 3)
    grid_root, grid_bary = su._locate_corners(roots, tris)
    monkeypatch.setattr(su, "GRID_LOCATE_MIN", 10 ** 9)              # every root scored
    all_root, all_bary = su._locate_corners(roots, tris)
    assert len(roots) > su.GRID_LOCATE_CELLS
    np.testing.assert_array_equal(grid_root, all_root)
    np.testing.assert_array_equal(grid_bary, all_bary)
    # and the located points are the input's
    back = np.einsum("kcr,kcrx->kcx", grid_bary, roots[grid_root])
    inside = slice(0, 1800 // 3)
    np.testing.assert_allclose(back[inside], tris[inside], atol=1e-9)


def test_distinct_points_are_gathered_once_in_input_order():
    """A point shared within its surface is one point (the final gather's unit: a corner of
    several triangles of a region, or of a LOD cluster's coplanar full-resolution
    triangles, keyed by their normal): the distinct ones come in the order they first
    occur, whatever their coordinates' bytes, and map back to every occurrence."""
    from solver.geometry import distinct_points, point_keys
    pts = np.array([[1.0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, -1], [0, 1, 0], [1, 0, 0]])
    region = np.array([3, 3, 3, 3, 3, 0])      # the last point lies on another surface
    sel, back = distinct_points(point_keys(region, pts))
    np.testing.assert_array_equal(sel, [0, 1, 3, 5])
    np.testing.assert_array_equal(back, [0, 1, 0, 2, 1, 3])
    # several key columns: the same position with another normal is another point
    normal = np.tile([0.0, 0, 1], (6, 1))
    normal[2] = [0.0, 1, 0]
    sel, back = distinct_points(point_keys(normal, pts))
    np.testing.assert_array_equal(sel, [0, 1, 2, 3])
    np.testing.assert_array_equal(back, [0, 1, 2, 3, 1, 0])
    assert distinct_points(point_keys(np.zeros(0), np.zeros((0, 3))))[0].shape == (0,)


def test_a_shadow_is_the_same_at_a_millimetre_and_ten_kilometres():
    ref = solve(_shadow_scene(1.0), SolverSettings.preset("DRAFT")).corner_values()
    centre = ref[..., 0].reshape(-1)[np.argmin((_shadow_scene(1.0).triangles.reshape(-1, 3)[:, :2] ** 2).sum(1))]
    assert centre < 0.2 * ref.max()  # the blocker really casts a shadow on the floor
    for s in (0.001, 10000.0):
        v = solve(_shadow_scene(s), SolverSettings.preset("DRAFT")).corner_values()
        # a float32 rounding may flip a shadow ray or two: 0.1 % of the peak at most
        np.testing.assert_allclose(v, ref, rtol=0, atol=1e-3 * ref.max())


def test_ray_cast_fallback_figure_3_6():
    """A small light close to a wall, straddling the plane of the wall's big roots: the
    light reaches the wall below its plane and the wall is refined there."""
    wall = grid(1, (-1.5, 0, 0), (3, 0, 0), (0, 0, 3))[:, [0, 2, 1]]   # y = 0, facing +y
    lamp = grid(1, (-0.15, 0.05, 1.5), (0, 0.3, 0), (0.3, 0, 0))        # z = 1.5, facing down
    T = np.concatenate([wall, lamp])
    assert (np.cross(wall[:, 1] - wall[:, 0], wall[:, 2] - wall[:, 0])[:, 1] > 0).all()
    sc = SolverScene.build(T, rho=0.0, emission=np.r_[np.zeros(2), np.full(2, 10.0)][:, None] * np.ones(3),
                           emission_two_sided=False, baked=[1, 1, 0, 0], object_id=[0, 0, 1, 1])
    sol = solve(sc, SolverSettings.preset("MEDIUM"))
    H = sol.hierarchy
    wall_leaves = H.leaves[(H.root[H.leaves] < len(H.root_rho)) & (np.abs(H.normal[H.leaves, 1] - 1) < 1e-9)]
    below = wall_leaves[(H.centre[wall_leaves, 2] < 1.5) & (np.abs(H.centre[wall_leaves, 0]) < 0.5)]
    above = wall_leaves[(H.centre[wall_leaves, 2] > 1.6)]
    assert H.level[below].max() >= 3          # refined where the light arrives
    assert sol.Ht[below, 0].max() > 1.0       # and lit there
    assert np.abs(sol.Ht[above]).max() == 0.0  # nothing reaches the wall above the light
    # the value under the lamp matches a fine quadrature of the lamp
    from solver.form_factors import point_to_clipped_triangle
    x = np.array([[[0.0, 0.0, 1.3]]])
    F = sum(point_to_clipped_triangle(x, np.array([[0, 1.0, 0]]), t[None], np.array([[0, 0, -1.0]]))[0, 0] for t in lamp)
    v = sol.evaluate(*_locate(wall, np.array([0.0, 0.0, 1.3])))[0, 0]
    assert v == pytest.approx(10.0 * F, rel=0.01)


def _locate(tris, p):
    """(tri_index, bary) of point p in the first of tris containing it."""
    for i, t in enumerate(tris):
        m = np.c_[t[1] - t[0], t[2] - t[0]]
        uv, *_ = np.linalg.lstsq(m, p - t[0], rcond=None)
        if uv.min() >= -1e-12 and uv.sum() <= 1 + 1e-12:
            return np.array([i]), np.array([[1 - uv.sum(), uv[0], uv[1]]])
    raise AssertionError("point not on the triangles")


def test_progress_cancel_and_report():
    sc = _shadow_scene(1.0)
    seen = []
    sol = solve(sc, SolverSettings.preset("DRAFT"), progress=lambda *a: seen.append(a))
    phases = {a[0] for a in seen}
    assert {"prepare", "link", "solve"} <= phases
    assert all(0.0 <= a[1] <= 1.0 and isinstance(a[2], str) for a in seen)
    sol.corner_values()
    r = sol.report
    assert set(r["phases"]) >= {"prepare", "link", "solve", "evaluate"}
    c = r["counts"]
    assert c["input_triangles"] == sc.n_triangles and c["roots"] >= 3
    assert c["elements"] > c["roots"] and c["links"] > 0 and c["rays"] > 0
    assert c["iterations"] >= 1 and 0 <= c["residual"] < 1e-3
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) > 3
    with pytest.raises(Cancelled):
        solve(sc, SolverSettings.preset("DRAFT"), cancel=cancel)


def test_domain_errors_say_what_to_fix():
    T = grid(2, (0, 0, 0), (1, 0, 0), (0, 1, 0))
    with pytest.raises(SolverError, match="no lights and no emitters"):
        solve(SolverScene.build(T))
    with pytest.raises(SolverError, match="nothing to bake"):
        solve(SolverScene.build(T, baked=False, lights=Lights.from_list([dict(kind="SUN")])))
    bad = T.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(SolverError, match="non-finite"):
        SolverScene.build(bad)


def test_a_dim_solve_is_refined_for_its_receivers_whole_light():
    """A localised coupling round solves a dim light alone (radiosity is linear in the
    emission) and adds it to what its receivers already have. Refined against its own
    light, every receiver is at the dim floor and weighs 1 / DIM_FLOOR times more; with
    ``lit`` (what the rows already receive) the weight is the whole light's, and the dim
    solve needs fewer elements for the same accuracy relative to it (its own light may
    then be off by more than the threshold's share of itself: 0.23 against 0.28 W here,
    0.29 W at HIGH -- a fifth of a percent of the receivers' whole light)."""
    from solver.solve import DIM_FLOOR, Reference
    floor = grid(4, (0, 0, 0), (4, 0, 0), (0, 4, 0))                    # faces +z
    wall = grid(4, (0, 4, 0), (4, 0, 0), (0, 0, 2))                     # faces -y
    lamp = grid(1, (1.5, 1.5, 1.0), (0, 1, 0), (1, 0, 0))                # faces -z
    T = np.concatenate([floor, wall, lamp])
    n_r = len(floor) + len(wall)
    Le = np.zeros((len(T), 3))
    Le[n_r:] = 0.3 / np.pi                                               # a dim light
    sc = SolverScene.build(T, rho=np.r_[np.full(n_r, 0.7), np.zeros(len(lamp))][:, None]
                           * np.ones(3), emission=Le, emission_two_sided=False,
                           object_id=np.r_[np.zeros(n_r), np.ones(len(lamp))],
                           baked=np.r_[np.ones(n_r), np.zeros(len(lamp))].astype(bool))
    ref = Reference(b_ref=2.0, area=24.0)      # the whole scene's: this light is dim in it
    st = SolverSettings.preset("DRAFT")
    alone = solve(sc, st, reference=ref, checks=False)
    lit = solve(sc, st, reference=ref, checks=False,
                lit=np.r_[np.full(n_r, ref.b_ref), np.zeros(len(lamp))])
    recv = alone.hierarchy.rho.max(1) > 0
    assert np.allclose(alone.hierarchy.boost[recv], 1.0 / DIM_FLOOR)
    assert np.allclose(lit.hierarchy.boost[lit.hierarchy.rho.max(1) > 0], 1.0)
    n_alone, n_lit = (s.report["counts"]["elements"] for s in (alone, lit))
    assert n_lit < n_alone
    # the same light within 1 % of the receivers' whole light (lit x area: 48 W)
    a, b = (s.flux()["incident"].max() for s in (alone, lit))
    assert abs(b - a) < 0.01 * ref.b_ref * 24.0
