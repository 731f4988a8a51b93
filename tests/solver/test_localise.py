"""Scene localisation against the plain hierarchical solve of the same scene
(:mod:`solver.localise`): energy, coupling, the report's cluster hierarchy."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scenes.description import contact_corners, corner_rms, reference_corners, to_solver_scene
from scenes.office import chairs_scene, office_scene
from solver import SolverSettings, solve, solve_localised


@pytest.fixture(scope="module")
def one_chair():
    scene, _ = to_solver_scene(chairs_scene(1, seed=1))
    st = SolverSettings.preset("DRAFT", threads=2)
    hier = solve(scene, st)
    loc = solve_localised(scene, st)
    bare = solve_localised(scene, SolverSettings.preset("DRAFT", coupling=False))
    return scene, hier, loc, bare


def test_chair_on_a_floor_is_one_detached_cluster(one_chair):
    scene, _, loc, _ = one_chair
    node = loc.report["hierarchy"]
    assert node["kind"] == "localised" and len(node["clusters"]) == 1
    chair = node["clusters"][0]
    assert chair["surfaces"] >= int((scene.object_id == 1).sum())  # the chair + its floor pieces
    assert chair["footprints"] >= 1 and chair["pieces"] > 0
    assert loc.report["counts"]["clusters"] == 1


def test_localised_keeps_the_reflected_light(one_chair):
    """Total reflected flux within 2 % of the hierarchical solve; the thesis's uncoupled
    localisation loses more (its second drawback)."""
    _, hier, loc, bare = one_chair
    ref = hier.flux()["reflected"].max()
    coupled = loc.flux()["reflected"].max()
    uncoupled = bare.flux()["reflected"].max()
    assert abs(coupled / ref - 1) < 0.02
    assert uncoupled < coupled
    assert loc.report["hierarchy"]["clusters"][0]["escaped_W"][0] > 0


def test_localised_values_are_finite_and_non_negative(one_chair):
    _, _, loc, _ = one_chair
    v = loc.corner_values("RADIANCE")
    assert np.isfinite(v).all() and (v >= 0).all()


CHAIRS_CYCLES = Path(__file__).resolve().parents[2] / "benchmarks" / "data" / "chairs2_cycles.npz"


@pytest.mark.skipif(not CHAIRS_CYCLES.exists(), reason="no cached Cycles reference")
def test_localised_chairs_against_cycles_per_corner():
    """Two chairs on a floor against a Cycles bake per corner (65536 samples, its noise
    ~0.5 %; scripts/cycles_reference.py --scene chairs2), the corners where parts touch
    left out: at DRAFT the seats, backs and gas cylinders (above 15 cm) within 4 % for
    both methods (2.4 and 2.6 % measured), and LOCALISED over all the corners no further from
    Cycles than HIERARCHICAL is, within a tenth of it (0.176 both; the error of both is
    in the five-star bases, whose wheels are finer than DRAFT's minimum element area)."""
    desc = chairs_scene(2, seed=2)
    scene, _ = to_solver_scene(desc)
    ref = reference_corners(desc, np.load(CHAIRS_CYCLES))
    touch = contact_corners(scene)
    low = (scene.triangles[..., 2] <= 0.15).reshape(-1)        # the bases
    st = SolverSettings.preset("DRAFT", threads=2)
    err = {}
    for name, fn in (("HIERARCHICAL", solve), ("LOCALISED", solve_localised)):
        v = fn(scene, st).corner_values("IRRADIANCE")
        err[name] = corner_rms(v, ref, touch)
        err[name, "above 15 cm"] = corner_rms(v, ref, touch | low)
        assert err[name, "above 15 cm"] < 0.04, err
    assert err["LOCALISED"] < 1.1 * err["HIERARCHICAL"], err


def _rms_above_contact(scene, a, b):
    """Per-corner RMS relative difference of E/pi (brightest channel) on the chair, above
    its wheels' contact points with the floor."""
    m = scene.object_id == 1
    p = scene.triangles[m].reshape(-1, 3)
    a, b = a[m].reshape(-1, 3).max(1), b[m].reshape(-1, 3).max(1)
    rel = (a - b) / np.maximum(b, 1e-2 * b.max())
    keep = p[:, 2] > 0.01
    return float(np.sqrt(np.mean(rel[keep] ** 2)))


@pytest.mark.xfail(strict=True, reason="issue 4: at DRAFT the per-vertex RMS vs HIERARCHICAL "
                   "above the contact points is 13 % (HIERARCHICAL's own seed-to-seed noise: "
                   "7 %; the wheels' lowest 4 cm: 23 %, where each solve's floor leaves, "
                   "triangulated differently around the cut footprint, are several cm wide); "
                   "target 5 %, met at MEDIUM (the test below)")
def test_localised_per_vertex_within_5_percent_of_hierarchical_at_draft(one_chair):
    scene, hier, loc, _ = one_chair
    assert _rms_above_contact(scene, loc.corner_values(), hier.corner_values()) < 0.05


def test_localised_per_vertex_within_5_percent_of_hierarchical():
    """At the default quality (MEDIUM): 3.6 % (HIERARCHICAL with another seed: 2.9 %; with
    fixed emitters twice as coarse, FIXED_EMITTER_ANGLE 2: 4.5 %). Total reflected flux
    as at DRAFT."""
    scene, _ = to_solver_scene(chairs_scene(1, seed=1))
    st = SolverSettings.preset("MEDIUM", threads=2)
    hier, loc = solve(scene, st), solve_localised(scene, st)
    assert _rms_above_contact(scene, loc.corner_values(), hier.corner_values()) < 0.05
    assert abs(loc.flux()["reflected"].max() / hier.flux()["reflected"].max() - 1) < 0.02


def test_chairs_apart_are_one_cluster_each():
    """Three chairs on a floor (their shadows may meet): one top-level cluster per chair,
    each box exactly its chair's box, every chair triangle in its own chair's cluster."""
    from solver.localise import preview
    desc = chairs_scene(3, seed=2)
    scene, _ = to_solver_scene(desc)
    clusters = preview(scene, SolverSettings.preset("DRAFT"))
    top = [c for c in clusters if c["depth"] == 0]
    assert len(top) == 3
    for c in top:
        assert len(c["object_ids"]) == 1
        oid = int(c["object_ids"][0])
        assert desc.objects[oid].name.startswith("chair")
        rows = np.flatnonzero(scene.object_id == oid)
        np.testing.assert_array_equal(np.sort(c["triangles"]), rows)
        pts = scene.triangles[rows].reshape(-1, 3)
        np.testing.assert_allclose(c["box_min"], pts.min(0))
        np.testing.assert_allclose(c["box_max"], pts.max(0))
        assert c["footprints"] and (c["grown_max"] - c["grown_min"] > pts.ptp(0) - 1e-9).all()


def test_recursive_localisation_splits_the_objects_on_a_desk():
    """An office group (desk, chair, monitor, keyboard, plant) is one cluster; one level
    down the objects on the desk are sub-clusters and the desk, with the chair beside it,
    their environment (thesis Figure 4.18: the table's cluster holds the plant, monitor and
    keyboard; the chair is not stacked on anything)."""
    from solver.localise import preview
    desc = office_scene(1, seed=1)
    scene, _ = to_solver_scene(desc)
    clusters = preview(scene, SolverSettings.preset("DRAFT", recursion_depth=1))
    names = lambda c: sorted(desc.objects[i].name.split(".")[-1] for i in c["object_ids"])  # noqa: E731
    top = [c for c in clusters if c["depth"] == 0]
    assert len(top) == 1 and names(top[0]) == ["chair", "desk", "keyboard", "monitor", "plant"]
    subs = [c for c in clusters if c["depth"] == 1]
    assert sorted(n for c in subs for n in names(c)) == ["keyboard", "monitor", "plant"]
    assert len(subs) == 3 and all(c["parent"] == top[0]["id"] for c in subs)
    # their footprints lie on the desk's top (z = 0.75 m), nowhere else
    assert all(abs(f[:, 2] - 0.75).max() < 1e-6 for c in subs for f in c["footprints"])
    assert all(c["depth"] == 0 for c in preview(scene, SolverSettings.preset(
        "DRAFT", recursion_depth=0)))


def test_a_small_sub_cluster_is_solved_with_its_large_neighbour(monkeypatch):
    """On the office's desk the monitor (10 triangles), whose shadows meet the plant's
    (705), stays a sub-cluster of its own in the preview but joins the plant's solve
    (solved_with); the keyboard (6), whose shadows meet no other's, keeps a solve of its
    own. The bake's nested level then has two cluster solves, one of them holding both
    (its report's ``packed``); without packing (PACK_RATIO 0) it has three."""
    import solver.localise as loc_mod
    from solver.localise import preview
    desc = office_scene(1, seed=1)
    scene, _ = to_solver_scene(desc)
    st = SolverSettings.preset("DRAFT", recursion_depth=1, threads=1)
    clusters = preview(scene, st)
    by_name = {desc.objects[int(c["object_ids"][0])].name.split(".")[-1]: c
               for c in clusters if c["depth"] == 1}
    plant, monitor, keyboard = by_name["plant"], by_name["monitor"], by_name["keyboard"]
    assert monitor["solved_with"] == plant["id"] and plant["solved_with"] == plant["id"]
    assert keyboard["solved_with"] == keyboard["id"] and not keyboard["neighbours"]
    sol = solve_localised(scene, st)
    nested = sol.report["hierarchy"]["clusters"][0]
    assert [sorted(c.get("packed", [])) for c in nested["clusters"]] == [[], [10, 705]]
    assert np.isfinite(sol.corner_values()).all()
    monkeypatch.setattr(loc_mod, "PACK_RATIO", 0.0)
    apart = solve_localised(scene, st).report["hierarchy"]["clusters"][0]
    assert len(apart["clusters"]) == 3 and not any("packed" in c for c in apart["clusters"])


def test_a_small_cluster_beside_a_chair_is_solved_with_it(monkeypatch):
    """Packing at the top level too: a bin (12 triangles) beside a chair (548) on the
    floor is a cluster of its own in the preview, detached from the floor, but joins the
    chair's solve (solved_with); the bake has one cluster solve holding both (``packed``)
    and keeps the hierarchical solve's reflected light within 1 %. Without packing
    (PACK_RATIO 0) it has two."""
    import solver.localise as loc_mod
    from scenes.description import MeshObject, SceneDescription
    from scenes.office import area_light, box, floor, office_chair
    from solver.localise import preview
    objects = [floor("floor", -4, -4, 8, 8), office_chair("chair", (0.0, 0.0), 0.3),
               MeshObject("bin", *box(0.55, 0.8, -0.12, 0.12, 0.0, 0.35), rho=np.full(3, 0.7))]
    light = area_light((0.0, 0.0, 2.5), (1.0, 0.0, 0.0), 2.0, 1.0, 400.0)
    scene, _ = to_solver_scene(SceneDescription(objects=objects, lights=[light]))
    st = SolverSettings.preset("DRAFT", recursion_depth=1, threads=1)
    clusters = {objects[int(c["object_ids"][0])].name: c for c in preview(scene, st)}
    chair, bin_ = clusters["chair"], clusters["bin"]
    assert chair["depth"] == bin_["depth"] == 0 and len(clusters) == 2
    assert bin_["solved_with"] == chair["id"] == chair["solved_with"]
    loc = solve_localised(scene, st)
    top = loc.report["hierarchy"]["clusters"]
    assert len(top) == 1 and sorted(top[0]["packed"]) == [12, 548]
    ratio = loc.flux()["reflected"].max() / solve(scene, st).flux()["reflected"].max()
    assert abs(ratio - 1) < 0.01
    monkeypatch.setattr(loc_mod, "PACK_RATIO", 0.0)
    apart = solve_localised(scene, st).report["hierarchy"]["clusters"]
    assert len(apart) == 2 and not any("packed" in c for c in apart)


def test_a_nested_level_gathers_only_the_corners_its_caller_reads(monkeypatch):
    """An office's nested environment solve receives on the floor pieces under the office
    (its parent's footprint pieces) but gathers no values at their corners: the parent
    reads its members' corners only (before, a quarter of a nested environment's final
    gather was spent there)."""
    import solver.localise as loc_mod
    from solver.scene import ENVIRONMENT
    seen = {}
    plain = loc_mod._plain

    def spy(scene, ctx, own, objects, name, corners=None, **kw):
        seen[name] = (scene.role, own, own if corners is None else corners)
        return plain(scene, ctx, own, objects, name, corners, **kw)

    monkeypatch.setattr(loc_mod, "_plain", spy)
    scene, _ = to_solver_scene(office_scene(1, seed=1))
    sol = solve_localised(scene, SolverSettings.preset("DRAFT", recursion_depth=1, threads=1))
    nested = [n for n in seen if n.startswith("scene/0/") and "environment" in n]
    assert "scene/0/environment" in nested and len(nested) >= 2   # and its coupling round's
    for n in nested:
        role, own, corners = seen[n]
        floor = own & (role == ENVIRONMENT)
        assert floor.sum() > 100 and not (corners & floor).any()
        assert (corners & own).sum() > 500                         # the desk's, the chair's
    assert np.isfinite(sol.corner_values()).all()


def test_a_nested_levels_sub_solves_share_one_bvh(monkeypatch):
    """Every solve inside a recursed cluster (its environment, its sub-clusters, their
    coupling rounds) traces against one embree scene of the cluster's sub-scene, built
    once; the top level's solves build their own (in their worker processes)."""
    import solver.localise as loc_mod
    seen = []
    plain = loc_mod._plain

    def spy(scene, ctx, *args, occluders=None, **kw):
        seen.append((args[2] if len(args) > 2 else kw.get("name"), occluders))
        return plain(scene, ctx, *args, occluders=occluders, **kw)

    monkeypatch.setattr(loc_mod, "_plain", spy)
    scene, _ = to_solver_scene(office_scene(1, seed=1))
    sol = solve_localised(scene, SolverSettings.preset("DRAFT", recursion_depth=1, threads=1))
    nested = [o for name, o in seen if name.count("/") >= 2 and name.startswith("scene/0/")]
    top = [o for name, o in seen if not name.startswith("scene/0/")]
    assert len(nested) >= 4 and nested[0] is not None
    assert all(o is nested[0] for o in nested)
    assert top and all(o is None for o in top)
    # the shared scene holds the cluster's sub-scene's occluders: the desk group's own
    # triangles and the floor pieces under it
    assert nested[0].count >= int((scene.object_id > 0).sum())
    assert np.isfinite(sol.corner_values()).all()


def test_coupling_rounds_keep_a_closed_rooms_light(monkeypatch):
    """A Cornell box (closed on five sides: the light goes back and forth between the
    walls and the boxes, whose light is half the ceiling's), localised although a bake
    solves it in one piece (one_piece; the next test): the coupled localised solve
    keeps the reflected light within 2 % of the hierarchical one (0.6 %), and the light
    on every wall and box within 3 % (1.5 % at most); the thesis's uncoupled detachment
    loses over 20 %. With a shell proxy of the boxes -- their box's faces emitting
    their light -- instead of their own surfaces, 3.9 % of the reflected light was
    lost, and the ceiling was 10-19 % darker."""
    import solver.localise as L
    from scenes.cornell import cornell_box
    from solver.geometry import normals_areas
    monkeypatch.setattr(L, "ONE_PIECE_SHARE", np.inf)   # the forked workers inherit it
    desc = cornell_box(8)
    scene, _ = to_solver_scene(desc)
    st = SolverSettings.preset("DRAFT", recursion_depth=0)
    hier = solve(scene, st)
    ref = hier.flux()["reflected"].max()
    loc = solve_localised(scene, st)
    assert loc.report["counts"]["clusters"] == 1
    assert len(loc.report["hierarchy"]["coupling"]) >= 2
    # the walls' answer to the boxes is bright: their cluster is solved again; the walls'
    # answer to the boxes' light, a large part of the walls' own, is refined to the first
    # solve's threshold (round_settings)
    first = loc.report["hierarchy"]["coupling"][0]
    assert first["clusters_skipped"] == 0
    assert first["environment"]["light_share"] > L.ROUND_NOISE ** 2
    assert first["environment"]["bf_epsilon"] == st.bf_epsilon
    coupled = loc.flux()["reflected"].max() / ref - 1
    bare = solve_localised(scene, SolverSettings.preset("DRAFT", recursion_depth=0,
                                                        coupling=False))
    uncoupled = bare.flux()["reflected"].max() / ref - 1
    assert abs(coupled) < 0.02 and uncoupled < -0.2
    _, area = normals_areas(scene.triangles)
    for i, ob in enumerate(desc.objects):     # a loop over the scene's 7 objects
        rows = scene.object_id == i
        light = [(s.corner_values()[rows].mean(1) * area[rows, None]).sum(0)
                 for s in (hier, loc)]
        assert np.abs(light[1] / light[0] - 1).max() < 0.03, ob.name


def test_a_scene_of_one_bright_cluster_is_solved_in_one_piece():
    """The Cornell box's two boxes are its only cluster and reflect about a quarter of
    its light (BFA): their coupling rounds would each cost about what the first solves
    did (9.4 s localised against 4.5 s in one piece at DRAFT), so the localised bake
    solves the scene in one piece -- the hierarchical solve -- and says
    why, and the preview shows the cluster as not detached; without coupling (the
    thesis's method, asked for to compare) it is localised. A chair on a floor (0.4 %
    of the light) is detached."""
    import solver.localise as L
    from scenes.cornell import cornell_box
    scene, _ = to_solver_scene(cornell_box(4))
    st = SolverSettings.preset("DRAFT")
    ref = L.scene_reference(scene)
    sp = L.split(scene, L.environment_mask(scene.triangles, scene.object_id, scene.role),
                 st, ref.b_ref * ref.area, None)
    assert sp.n_clusters == 1
    loc = solve_localised(scene, st)
    top = loc.report["hierarchy"]
    why = top["one_piece"]
    assert top["kind"] == "solve" and "only cluster" in why and "24 %" in why
    assert loc.report["notes"] == [f"solved in one piece: {why}"]
    assert loc.report["counts"]["clusters"] == 0 and loc.report["counts"]["solves"] == 1
    # (the localised result holds H = pi E/pi: equal to the last bits)
    np.testing.assert_allclose(loc.corner_values(), solve(scene, st).corner_values(),
                               rtol=1e-12, atol=1e-15)
    (c,) = L.preview(scene, st)
    assert c["status"] == "one piece" and c["why"] == why
    # the thesis's uncoupled method has no rounds to save: asked for, it is localised
    bare = replace(st, coupling=False)
    assert solve_localised(scene, bare).report["counts"]["clusters"] == 1
    assert L.preview(scene, bare)[0]["status"] == "detached"
    chair, _ = to_solver_scene(chairs_scene(1, seed=1))
    (c,) = L.preview(chair, st)
    assert c["status"] == "detached"
    assert solve_localised(chair, st).report["counts"]["clusters"] == 1


@pytest.mark.parametrize("seed", [0, 3])
def test_coupling_carries_the_light_one_cluster_sends_another(seed):
    """Two white boxes 0.6 m apart, a small light between them above: two clusters, their
    facing sides lighting each other. Each coupling round lights a cluster again with the
    other clusters' proxies as well as the environment's answer: the localised solve keeps
    the reflected light and the light on either box within 2 % of the hierarchical one
    (carried only by way of the floor, the box-to-box light was lost: 9.6 % of the scene's
    reflected light, 10 % of a box's). Neither box is left out of a round: the third
    brings each about 1 % of its light, and when one box was left out on that (seeds 0
    and 3, counting that round's light only), it lost the fourth round's too and came
    out 2.4 % darker."""
    from scenes.description import MeshObject, SceneDescription
    from scenes.office import area_light, box, floor
    from solver.geometry import normals_areas
    objects = [floor("floor", -4, -4, 8, 8),
               MeshObject("a", *box(-0.9, -0.3, -0.3, 0.3, 0.0, 1.2), rho=np.full(3, 0.9)),
               MeshObject("b", *box(0.3, 0.9, -0.3, 0.3, 0.0, 1.2), rho=np.full(3, 0.9))]
    light = area_light((0.0, 0.0, 1.6), (1.0, 0.0, 0.0), 0.3, 0.3, 300.0)
    scene, _ = to_solver_scene(SceneDescription(objects=objects, lights=[light]))
    st = SolverSettings.preset("DRAFT", recursion_depth=0, seed=seed)
    hier, loc = solve(scene, st), solve_localised(scene, st)
    assert loc.report["counts"]["clusters"] == 2
    assert all(r.get("clusters_skipped", 0) == 0 for r in loc.report["hierarchy"]["coupling"])
    ratio = loc.flux()["reflected"].max() / hier.flux()["reflected"].max()
    assert abs(ratio - 1) < 0.02
    for oid in (1, 2):
        rows = scene.object_id == oid
        _, area = normals_areas(scene.triangles[rows])
        on_box = [(s.corner_values()[rows].mean(1).max(1) * area).sum() for s in (hier, loc)]
        assert abs(on_box[1] / on_box[0] - 1) < 0.02


def test_an_open_floors_dim_coupling_round_leaves_out_what_it_hardly_reaches():
    """Four chairs on an open floor: the floor's answer to their proxies hardly reaches
    them, so the round leaves clusters out, their bounds summing to at most COUPLING_TOL
    of the reflected light, and the bake still keeps the hierarchical solve's light."""
    from solver.localise import COUPLING_TOL
    scene, _ = to_solver_scene(chairs_scene(4, seed=4))
    st = SolverSettings.preset("DRAFT", recursion_depth=0)
    loc = solve_localised(scene, st)
    reflected = loc.flux()["reflected"].max()
    rounds = loc.report["hierarchy"]["coupling"]
    assert rounds and rounds[0]["clusters_skipped"] >= 1
    assert 0 < rounds[0]["skipped_W"] <= COUPLING_TOL * reflected
    assert len(rounds[0]["clusters"]) == 4 - rounds[0]["clusters_skipped"]
    ref = solve(scene, st).flux()["reflected"].max()
    assert abs(reflected / ref - 1) < 0.02

    # every sub-solve converged (dim links' single rays once made two of a 16-office
    # floor's cluster solves run to the iteration cap at a 3 % residual)
    def solves(node):
        if node.get("kind") == "solve":
            yield node
        kids = [node.get("environment")] + node.get("clusters", [])
        for r in node.get("coupling", []):
            kids += [r.get("environment")] + r.get("clusters", [])
        for k in kids:
            if k:
                yield from solves(k)

    found = list(solves(loc.report["hierarchy"]))
    assert len(found) >= 5
    assert all(n["counts"]["residual"] < st.residual_tolerance for n in found if "counts" in n)


def test_a_dim_coupling_round_is_refined_to_its_share_of_the_light(monkeypatch):
    """round_settings: a round that brings its receivers a small part of their light is
    refined to a BF threshold in proportion (ROUND_NOISE^2 / share, at most ROUND_EPS_MAX
    times the solve's). On eight chairs on an open floor the round brings the floor a few
    per cent of its light and the two chairs it solves again about 1 % of theirs: those
    re-solves run at coarser thresholds, and the bake differs from the one whose rounds are
    refined as the first solves were by at most ROUND_NOISE of its seed-to-seed
    difference per corner (measured: 1.7 % RMS against 6.4 %), reflected light within
    0.2 % (0.05 %)."""
    import solver.localise as L
    st = SolverSettings.preset("DRAFT", recursion_depth=0)
    assert L.round_settings(st, 1.0) == st and L.round_settings(st, 0.2) == st
    assert L.round_settings(st, 0.05).bf_epsilon == pytest.approx(st.bf_epsilon / 9 / 0.05)
    assert L.round_settings(st, 1e-6).bf_epsilon == pytest.approx(L.ROUND_EPS_MAX * st.bf_epsilon)
    scene, _ = to_solver_scene(chairs_scene(8, seed=8))
    loc = solve_localised(scene, st)
    first = loc.report["hierarchy"]["coupling"][0]
    resolved = [first["environment"]] + first["clusters"]
    assert len(resolved) >= 2
    for n in resolved:
        assert n["light_share"] < L.ROUND_NOISE ** 2
        assert n["bf_epsilon"] == L.round_settings(st, n["light_share"]).bf_epsilon > st.bf_epsilon
    monkeypatch.setattr(L, "ROUND_EPS_MAX", 1.0)
    full = solve_localised(scene, st)
    f = full.report["hierarchy"]["coupling"][0]
    assert all(n["bf_epsilon"] == st.bf_epsilon for n in [f["environment"]] + f["clusters"])
    other_seed = solve_localised(scene, replace(st, seed=1))
    a, b = (s.flux()["reflected"].max() for s in (loc, full))
    assert abs(a / b - 1) < 0.002
    every = np.zeros(scene.n_triangles * 3, bool)
    v = full.corner_values()
    change = corner_rms(loc.corner_values(), v, every)
    noise = corner_rms(other_seed.corner_values(), v, every)
    assert change <= L.ROUND_NOISE * noise, (change, noise)


def test_each_cluster_keeps_the_lights_that_matter_to_it():
    """relevant_lights: the brightest first, until the ones left out bring at most the
    tail; a cluster with a lamp of its own leaves a far, dim lamp out, of its solve and of
    its footprint (the far lamp's shadow falls in the environment's solve)."""
    from solver.localise import relevant_lights, split
    from solver.cluster import environment_mask
    from solver.solve import scene_reference
    R = np.array([[10.0, 0.0], [0.05, 0.0], [0.04, 0.0], [2.0, 0.0]])
    keep = relevant_lights(R, 0.01)
    # cluster 0: 10 + 2 kept (0.09 left out <= 0.01 * 12.09); cluster 1: no light reaches it
    np.testing.assert_array_equal(keep[:, 0], [True, False, False, True])
    assert keep[:, 1].all()
    # every left-out light is dimmer than every kept one, and the kept ones are needed
    R = np.random.default_rng(3).random((12, 5)) ** 4
    keep = relevant_lights(R, 0.05)
    for k in range(5):
        assert R[~keep[:, k], k].sum() <= 0.05 * R[:, k].sum() + 1e-12
        assert R[~keep[:, k], k].max(initial=0) <= R[keep[:, k], k].min()
        smallest_kept = R[keep[:, k], k].min()
        assert R[~keep[:, k], k].sum() + smallest_kept > 0.05 * R[:, k].sum()

    desc = chairs_scene(1, seed=1)
    desc.lights.append(dict(kind="AREA", shape="SQUARE", size=0.2, energy=5.0,
                            position=(60.0, 0.0, 2.5), direction=(0.0, 0.0, -1.0)))
    scene, _ = to_solver_scene(desc)
    ref = scene_reference(scene)
    env = environment_mask(scene.triangles, scene.object_id, scene.role)
    sp = split(scene, env, SolverSettings.preset("DRAFT"), ref.b_ref * ref.area)
    assert sp.n_clusters == 1
    np.testing.assert_array_equal(sp.lights[:, 0], [True, False])
    assert sp.per_light[1, 0] > 0   # it does reach the chair, a little


def test_incident_estimate_sees_what_occludes_the_light():
    """:func:`solver.localise.incident_estimate`, by which a coupling round leaves out
    the clusters it hardly reaches: a unit square 1 m below a unit square emitter
    facing it, a plate just under the emitter hiding its half x < 0.5. The estimate
    (256 points, 4 rays each) is within 4 standard errors of the exact flux (each
    receiver point's visible part of the emitter is a rectangle, its form factor
    Lambert's integral; averaged over a 60 x 60 grid), its error under 5 % of it, and
    the estimate without the plate near the closed form pi L A F (F = 0.19982)."""
    from solver.form_factors import point_to_triangle
    from solver.localise import incident_estimate
    from solver.visibility import Occluders

    def rect(x0, x1, y0, y1, z, up):    # two triangles facing +z (up) or -z
        a, b, c, d = [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)]
        t = np.array([[a, b, c], [a, c, d]], float)
        return t if up else t[:, ::-1]

    recv, emit = rect(0, 1, 0, 1, 0.0, True), rect(0, 1, 0, 1, 1.0, False)
    L = np.array([[1.0, 0.5, 0.25]] * 2)
    h = 0.99                                    # the plate's height
    plate = rect(-1, 0.5, -1, 2, h, True)
    g = (np.arange(60) + 0.5) / 60
    px, py = [a.ravel() for a in np.meshgrid(g, g)]
    # a point at x sees the emitter where x_e - (1 - h)(x_e - x) >= 0.5
    xs = (0.5 - (1 - h) * px) / h
    F = sum(point_to_triangle(np.stack([px, py, np.zeros_like(px)], 1)[:, None],
                              np.tile([0.0, 0.0, 1.0], (len(px), 1)),
                              np.stack([np.array([[x0, 0, 1], [1, 0, 1], [1, 1, 1]])
                                        if i == 0 else np.array([[x0, 0, 1], [1, 1, 1], [x0, 1, 1]])
                                        for x0 in xs]))[:, 0]
            for i in (0, 1)).mean()
    exact = np.pi * L[0] * F                    # the receiver's area is 1
    est, err = incident_estimate(recv, emit, L, Occluders(plate), np.random.default_rng(5))
    assert (np.abs(est - exact) <= 4 * err).all() and (err < 0.05 * exact).all()
    free, err_free = incident_estimate(recv, emit, L, Occluders(np.zeros((0, 3, 3))),
                                       np.random.default_rng(5))
    closed = np.pi * L[0] * 0.19982
    assert (np.abs(free - closed) <= 4 * err_free).all() and (err_free < 0.05 * closed).all()
    assert (exact < 0.6 * closed).all()         # the plate hides more than the half's share


def test_incident_bound_holds_and_is_tight_for_far_emitters():
    """A coupling round leaves out clusters by :func:`solver.localise.incident_bound`: it
    must never be below the flux the emitters really send into the box (here, each
    emitter's power times its form factor to the box, integrated over 400 points of the
    emitter: the box is convex, so a point sees exactly the faces that face it), and
    should not be far above it where the emitters are small for their distance (radius
    under 5 % of it: within 2x)."""
    from solver.form_factors import point_to_clipped_triangle
    from solver.geometry import normals_areas, points_at, sample_bary
    from solver.localise import _box_triangles, incident_bound

    rng = np.random.default_rng(3)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.6, 0.8])
    faces = _box_triangles(lo, hi)
    face_n, _ = normals_areas(faces)
    exact, bound, far = [], [], []
    for _ in range(60):
        dist = rng.uniform(0.2, 6.0)
        d = rng.standard_normal(3)
        centre = 0.5 * (lo + hi) + d / np.linalg.norm(d) * (dist + 0.6)
        size = rng.uniform(0.02, 0.9) * min(dist, 1.0)          # the triangle's radius
        u, v = np.linalg.qr(rng.standard_normal((3, 3)))[0][:, :2].T
        phi = np.array([0.0, 2.0, 4.0]) * np.pi / 3
        tri = (centre + size * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))[None]
        L = rng.uniform(0.1, 2.0, (1, 3))
        n, A = normals_areas(tri)
        x = points_at(tri, sample_bary(1, 400, rng))[0]            # (400,3)
        k = len(x)
        f = point_to_clipped_triangle(np.repeat(x, 12, 0)[:, None], np.repeat(n, 12 * k, 0),
                                      np.tile(faces, (k, 1, 1)), np.tile(face_n, (k, 1)))
        F = f.reshape(k, 12).sum(1).mean()
        exact.append(np.pi * L[0] * A[0] * F)
        bound.append(incident_bound(tri, L, lo, hi))
        far.append(size < 0.05 * dist)
    exact, bound, far = np.array(exact), np.array(bound), np.array(far)
    assert (bound >= exact * (1 - 0.02)).all()          # 0.02: the 400 points' noise
    assert exact.max() > 0
    lit = far & (exact.max(1) > 0)
    assert lit.sum() >= 5
    assert (bound[lit] <= 2.0 * exact[lit]).all()


def test_a_coupling_round_keeps_the_fixed_emitters_that_light_its_cluster():
    """relevant_emitters, per triangle on incident_bound: an emitter facing away from the
    box, or far and dim, is left out; those left out bound together at most ``tail`` of
    all; the per-triangle bounds add up to the whole set's."""
    from solver.localise import _box_triangles, incident_bound, relevant_emitters

    lo, hi = np.zeros(3), np.ones(3)
    near = _box_triangles(lo - 0.5, hi + 0.5)[[8, 9]]     # the grown box's top, facing up
    below = near.copy()
    below[..., 2] = 2.0
    below = below[:, ::-1]                                 # above the box, facing down
    far = below + [0.0, 0.0, 40.0]                         # the same, 40 m higher
    tri = np.concatenate([near, below, far])
    L = np.ones((len(tri), 3))
    per = incident_bound(tri, L, lo, hi, per_triangle=True)
    np.testing.assert_allclose(per.sum(0), incident_bound(tri, L, lo, hi), rtol=1e-12)
    assert (per[:2] == 0).all() and (per[2:4] > 0).all()   # facing away: nothing
    t, L_, b = relevant_emitters(tri, L, lo, hi, tail=0.01)
    kept = [int(np.flatnonzero((tri == x).all((1, 2)))[0]) for x in t]
    assert kept == [2, 3]                                  # the far pair brings < 1 %
    assert per[4:].max(1).sum() <= 0.01 * per.max(1).sum()
    np.testing.assert_array_equal(b, per[kept])



def test_the_localised_report_counts_degenerate_triangles():
    """Zero-area triangles (a collapsed face of the box) are skipped and counted by the
    localised solve as by the hierarchical one (the Blender side reports the count)."""
    from scenes.description import MeshObject, SceneDescription
    from scenes.office import area_light, box, floor
    v, f = box(-0.3, 0.3, -0.3, 0.3, 0.0, 0.6)
    v = np.concatenate([v, [[0.3, 0.3, 0.6], [0.3, 0.3, 0.6], [0.3, 0.3, 0.6]]])
    f = np.concatenate([f, [[len(v) - 3, len(v) - 2, len(v) - 1]]])
    objects = [floor("floor", -3, -3, 6, 6), MeshObject("box", v, f)]
    light = area_light((0.0, 0.0, 2.0), (1.0, 0.0, 0.0), 0.5, 0.5, 100.0)
    scene, _ = to_solver_scene(SceneDescription(objects=objects, lights=[light]))
    st = SolverSettings.preset("DRAFT")
    hier, loc = solve(scene, st), solve_localised(scene, st)
    assert loc.report["counts"]["clusters"] == 1
    assert loc.report["counts"]["degenerate_triangles"] == \
        hier.report["counts"]["degenerate_triangles"] == 1
    assert np.isfinite(loc.corner_values()).all()


def test_a_lamps_cluster_lights_the_wall_in_its_footprint_as_one_solve_does():
    """A two-sided emitting panel above a floor beside a wall (the Cycles test's
    emissive-mesh scene): the panel is a cluster whose footprint from its own corners
    takes the whole wall, so the wall is solved in the panel's solve, lit by the
    floor's light as fixed emitters. Those must be fine near the wall, not only near
    the panel: every 30 cm band of the wall within 2.5 % of the hierarchical solve
    (0.8 % at most; with the emitters cut for the panel's box alone, the lowest band
    was 14 % too bright and the one at the panel's height 4 % too dark)."""
    from scenes.cornell import grid_quad
    from scenes.description import MeshObject, SceneDescription
    objects = [
        MeshObject("floor", *grid_quad((-1.5, -1.5, 0), (3, 0, 0), (0, 3, 0), 12), rho=0.6),
        MeshObject("wall", *grid_quad((-1.5, 1.5, 0), (3, 0, 0), (0, 0, 2), 12),
                   rho=(0.7, 0.5, 0.3)),
        MeshObject("panel", *grid_quad((-0.3, -0.6, 1.5), (0, 0.6, 0), (0.6, 0, 0), 1),
                   rho=0.0, emission=(12.0, 12.0, 12.0))]
    scene, _ = to_solver_scene(SceneDescription(objects=objects, lights=[]))
    st = SolverSettings.preset("DRAFT")
    hier, loc = solve(scene, st), solve_localised(scene, st)
    assert loc.report["counts"]["clusters"] == 1
    _wall_bands_agree(scene, hier, loc)


def _wall_bands_agree(scene, hier, loc):
    wall = scene.object_id == 1
    z = scene.triangles[wall][:, :, 2].ravel()
    h, g = (s.corner_values()[wall].reshape(-1, 3) for s in (hier, loc))
    for lo in np.arange(0.0, 2.0, 0.3):
        band = (z >= lo) & (z < lo + 0.3)
        assert abs(g[band].mean() / h[band].mean() - 1) < 0.025, lo


def test_a_lamps_cluster_lights_another_cluster_directly():
    """The panel of the test above and a white box on the floor beside it: two
    clusters. The panel's light reaches the box's solve as an emitter of its own (its
    surface emitters carry reflected light only, and it has none): the box's light
    within 2 % of the hierarchical solve (0.6 %; without it, 83 % less)."""
    from scenes.cornell import grid_quad
    from scenes.description import MeshObject, SceneDescription
    from scenes.office import box
    from solver.geometry import normals_areas
    objects = [
        MeshObject("floor", *grid_quad((-1.5, -1.5, 0), (3, 0, 0), (0, 3, 0), 12), rho=0.6),
        MeshObject("wall", *grid_quad((-1.5, 1.5, 0), (3, 0, 0), (0, 0, 2), 12),
                   rho=(0.7, 0.5, 0.3)),
        MeshObject("panel", *grid_quad((-0.3, -0.6, 1.5), (0, 0.6, 0), (0.6, 0, 0), 1),
                   rho=0.0, emission=(12.0, 12.0, 12.0)),
        MeshObject("box", *box(-0.5, 0.0, 0.2, 0.6, 0.0, 0.8), rho=np.full(3, 0.8))]
    scene, _ = to_solver_scene(SceneDescription(objects=objects, lights=[]))
    st = SolverSettings.preset("DRAFT")
    hier, loc = solve(scene, st), solve_localised(scene, st)
    assert loc.report["counts"]["clusters"] == 2
    rows = scene.object_id == 3
    _, area = normals_areas(scene.triangles[rows])
    light = [(s.corner_values()[rows].mean(1) * area[:, None]).sum(0) for s in (hier, loc)]
    assert np.abs(light[1] / light[0] - 1).max() < 0.02
