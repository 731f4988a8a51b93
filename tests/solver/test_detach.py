"""Detachment (thesis §4.3.2): footprints cut out of receiver regions with the CDT."""
from __future__ import annotations

import numpy as np
import pytest

from solver.detach import MIN_ANGLE_DEG, detach
from solver.geometry import normals_areas

from solver_scenes import grid

FLOOR = grid(32, (0, 0, 0), (2, 0, 0), (0, 2, 0))        # z = 0, front +z, 2 m x 2 m
_A = np.linspace(0.0, 2 * np.pi, 7)[:-1]
HEXAGON = np.stack([0.7 + 0.3 * np.cos(_A), 0.8 + 0.3 * np.sin(_A), 0 * _A], 1)
QUAD = np.array([[1.5, 1.2, 0], [2.4, 1.1, 0], [2.5, 1.7, 0], [1.6, 1.8, 0]])  # over x = 2


def shoelace(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))


def clip_box(poly: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a 2-D polygon to the square [lo, hi]^2."""
    out = [tuple(p) for p in poly[:, :2]]
    for axis in (0, 1):
        for bound, keep in ((lo, lambda q: q >= lo), (hi, lambda q: q <= hi)):
            pts, out = out, []
            for i, cur in enumerate(pts):
                prev = pts[i - 1]
                if keep(cur[axis]):
                    if not keep(prev[axis]):
                        out.append(_cross(prev, cur, axis, bound))
                    out.append(cur)
                elif keep(prev[axis]):
                    out.append(_cross(prev, cur, axis, bound))
    return np.array(out)


def _cross(p, q, axis, bound):
    t = (bound - p[axis]) / (q[axis] - p[axis])
    return tuple(p[i] + t * (q[i] - p[i]) for i in (0, 1))


def min_angles(tri: np.ndarray) -> np.ndarray:
    e1 = np.roll(tri, -1, 1) - tri
    e2 = np.roll(tri, 1, 1) - tri
    cos = (e1 * e2).sum(-1) / (np.linalg.norm(e1, axis=-1) * np.linalg.norm(e2, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1))).min(1)


def on_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray, tol=1e-9) -> np.ndarray:
    """(k,) is 2-D point p[i] on segment a-b within tol."""
    d = b - a
    t = np.clip(((p - a) @ d) / (d @ d), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1) <= tol


def test_floor_cut_by_two_footprints():
    P = detach(FLOOR, np.zeros(len(FLOOR), np.int64), [(HEXAGON, 0), (QUAD, 5)])
    m = len(P.tri)
    assert P.tri.shape == (m, 3, 3) and P.source.shape == P.label.shape == P.region.shape == (m,)
    assert set(np.unique(P.label)) == {-1, 0, 5}
    assert (P.region == 0).all() and ((P.source >= 0) & (P.source < len(FLOOR))).all()
    normal, area = normals_areas(P.tri)
    # every piece faces like the floor and lies on it
    np.testing.assert_allclose(normal, np.tile([0, 0, 1.0], (m, 1)), atol=1e-12)
    assert np.abs(P.tri[..., 2]).max() == 0.0
    assert abs(area.sum() - 4.0) <= 1e-9 * 4.0
    hex_area = shoelace(HEXAGON)
    quad_in = shoelace(clip_box(QUAD, 0.0, 2.0))
    assert 0 < quad_in < shoelace(QUAD) - 0.05
    assert abs(area[P.label == 0].sum() - hex_area) <= 1e-9 * hex_area
    assert abs(area[P.label == 5].sum() - quad_in) <= 1e-9 * quad_in
    assert min_angles(P.tri).min() >= MIN_ANGLE_DEG

    # weld vertices; every edge is used twice (opposite directions) or lies on the floor's rim
    pos, vid = np.unique(np.round(P.tri.reshape(-1, 3), 9), axis=0, return_inverse=True)
    vid = vid.reshape(-1, 3)
    assert (vid[:, [0, 1, 2]] != vid[:, [1, 2, 0]]).all()
    e = np.stack([vid, np.roll(vid, -1, 1)], -1).reshape(-1, 2)
    owner = np.repeat(np.arange(m), 3)
    key = np.minimum(e[:, 0], e[:, 1]) * len(pos) + np.maximum(e[:, 0], e[:, 1])
    uk, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    assert cnt.max() == 2
    single = cnt[inv] == 1
    a, b = pos[e[single, 0], :2], pos[e[single, 1], :2]
    rim = ((np.abs(a[:, 0] - b[:, 0]) < 1e-12) & np.isin(np.round(a[:, 0], 12), [0.0, 2.0])) | \
          ((np.abs(a[:, 1] - b[:, 1]) < 1e-12) & np.isin(np.round(a[:, 1], 12), [0.0, 2.0]))
    assert rim.all()
    assert abs(np.linalg.norm(a - b, axis=1).sum() - 8.0) < 1e-9     # the whole rim, once
    # shared edges run in opposite directions (consistent winding), and every edge between
    # pieces of different labels lies on a footprint's boundary
    order = np.argsort(inv, kind="stable")
    pair = order[np.isin(inv[order], np.flatnonzero(cnt == 2))].reshape(-1, 2)
    assert (e[pair[:, 0]] == e[pair[:, 1]][:, ::-1]).all()
    cut = pair[P.label[owner[pair[:, 0]]] != P.label[owner[pair[:, 1]]]]
    assert len(cut) >= 6 + 3
    ca, cb = pos[e[cut[:, 0], 0], :2], pos[e[cut[:, 0], 1], :2]
    on_fp = np.zeros(len(cut), bool)
    for poly in (HEXAGON, QUAD):
        for i in range(len(poly)):
            s0, s1 = poly[i, :2], poly[(i + 1) % len(poly), :2]
            on_fp |= on_segment(ca, s0, s1) & on_segment(cb, s0, s1)
    assert on_fp.all()
    # the cut's length is the footprints' perimeter inside the floor
    hex_perim = np.linalg.norm(np.roll(HEXAGON, -1, 0) - HEXAGON, axis=1).sum()
    qc = clip_box(QUAD, 0.0, 2.0)
    qe = np.roll(qc, -1, 0) - qc
    on_rim = np.isclose(qc[:, 0], 2) & np.isclose(np.roll(qc, -1, 0)[:, 0], 2)
    quad_cut = np.linalg.norm(qe[~on_rim], axis=1).sum()
    assert abs(np.linalg.norm(ca - cb, axis=1).sum() - hex_perim - quad_cut) < 1e-9


def test_overlapping_footprints_go_to_lower_label():
    sq = np.array([[0.5, 0.5, 0], [1.5, 0.5, 0], [1.5, 1.5, 0], [0.5, 1.5, 0]])
    P = detach(FLOOR, np.zeros(len(FLOOR), np.int64), [(sq + [0.4, 0, 0], 7), (sq, 2)])
    _, area = normals_areas(P.tri)
    assert abs(area[P.label == 2].sum() - 1.0) <= 1e-9
    assert abs(area[P.label == 7].sum() - 0.4) <= 1e-9
    assert abs(area.sum() - 4.0) <= 1e-9 * 4
    assert min_angles(P.tri).min() >= MIN_ANGLE_DEG


def test_with_boxes_a_piece_in_several_footprints_takes_the_nearest_box():
    """The localised solve gives the cut the clusters' boxes: a piece held by several
    footprints takes the label whose box is nearest its centroid (the floor under a chair
    standing in its desk's footprint is the chair's), the lowest on a tie; a piece in one
    footprint keeps it, one in none stays -1."""
    from solver.geometry import box_distance

    big = np.array([[0.1, 0.1, 0], [1.9, 0.1, 0], [1.9, 1.9, 0], [0.1, 1.9, 0]])
    small = np.array([[1.0, 1.0, 0], [1.8, 1.0, 0], [1.8, 1.8, 0], [1.0, 1.8, 0]])
    box_min = np.array([[0.2, 0.2, 0], [0.0, 0.0, 0], [1.4, 1.4, 0]])   # labels 0, 1 (unused), 2
    box_max = np.array([[1.1, 1.1, 1], [0.0, 0.0, 0], [1.6, 1.6, 1]])
    P = detach(FLOOR, np.zeros(len(FLOOR), np.int64), [(big, 0), (small, 2)],
               boxes=(box_min, box_max))
    c = P.tri.mean(1)
    in_big = (c[:, :2] > 0.1).all(1) & (c[:, :2] < 1.9).all(1)
    in_small = (c[:, :2] > 1.0).all(1) & (c[:, :2] < 1.8).all(1)
    nearer = box_distance(c, box_min[2], box_max[2]) < box_distance(c, box_min[0], box_max[0])
    want = np.where(in_big & in_small & nearer, 2, np.where(in_big, 0, np.where(in_small, 2, -1)))
    np.testing.assert_array_equal(P.label, want)
    assert (P.label == 2).sum() > 0 and ((P.label == 0) & in_small).sum() > 0  # both sides
    plain = detach(FLOOR, np.zeros(len(FLOOR), np.int64), [(big, 0), (small, 2)])
    assert not (plain.label == 2).any()                  # without boxes: the lowest label


def test_small_footprint_on_large_floor_is_graded():
    big = FLOOR * 50.0                                          # 100 m floor, 10 cm footprint
    hexa = (HEXAGON - [0.7, 0.8, 0]) / 3.0 + [31.0, 47.0, 0]
    P = detach(big, np.zeros(len(big), np.int64), [(hexa, 0)])
    _, area = normals_areas(P.tri)
    assert abs(area[P.label == 0].sum() - shoelace(hexa)) <= 1e-9 * shoelace(hexa)
    assert abs(area.sum() - 1e4) <= 1e-9 * 1e4
    assert min_angles(P.tri).min() >= MIN_ANGLE_DEG
    assert len(P.tri) < 300                                      # graded, not a uniform grid


def test_untouched_regions_pass_through():
    wall = grid(8, (0, 0, 0), (0, 0, 1), (2, 0, 0))             # y = 0, front +y
    T = np.concatenate([FLOOR, wall])
    g = np.r_[np.zeros(len(FLOOR)), np.ones(len(wall))].astype(np.int64)
    P0 = detach(T, g, [])
    np.testing.assert_array_equal(P0.tri, T)
    np.testing.assert_array_equal(P0.source, np.arange(len(T)))
    assert (P0.label == -1).all() and len(np.unique(P0.region)) == 2
    P = detach(T, g, [(HEXAGON, 0)])
    w = P.region == P.region[P.source == len(FLOOR)][0]
    np.testing.assert_array_equal(P.tri[w], wall)               # the wall is untouched
    np.testing.assert_array_equal(P.source[w], np.arange(len(FLOOR), len(T)))
    assert (P.label[w] == -1).all() and (P.label[~w] == 0).any()
    assert len(P.tri[~w]) < len(FLOOR)                           # the floor was re-cut


@pytest.mark.parametrize("where", ["wall", "table", "underside"])
def test_footprint_in_another_plane_does_not_cut_the_floor(where):
    wall = grid(8, (0, 0, 0), (0, 0, 1), (2, 0, 0))             # y = 0, front +y
    table = grid(4, (0.2, 0.2, 0.7), (1.0, 0, 0), (0, 1.0, 0))  # z = 0.7, front +z
    T = np.concatenate([FLOOR, wall, table])
    g = np.r_[np.zeros(len(FLOOR)), np.ones(len(wall)), np.full(len(table), 2)].astype(np.int64)
    if where == "wall":      # a square on the wall (CCW seen from +y), down to the floor
        fp = np.array([[0.5, 0, 0.0], [0.5, 0, 0.6], [1.0, 0, 0.6], [1.0, 0, 0.0]])
    elif where == "table":   # the hexagon lifted onto the table top
        fp = HEXAGON + [0, 0, 0.7]
    else:                    # in the floor's plane but facing down: a ceiling's footprint
        fp = HEXAGON[::-1]
    P = detach(T, g, [(fp, 3)])
    floor_rows = P.source < len(FLOOR)
    np.testing.assert_array_equal(P.tri[floor_rows], FLOOR)
    assert (P.label[floor_rows] == -1).all()
    _, area = normals_areas(P.tri)
    if where == "underside":
        assert (P.label == -1).all() and len(P.tri) == len(T)
    else:
        expect = abs(shoelace(fp[:, [0, 2]] if where == "wall" else fp))
        assert abs(area[P.label == 3].sum() - expect) <= 1e-9 * expect
        hit = P.source >= (len(FLOOR) + len(wall) if where == "table" else len(FLOOR))
        assert (P.label[~hit] == -1).all()


def test_refinement_stops_when_a_pass_changes_nothing(monkeypatch):
    """On the 4-office floor a footprint edge crosses another at a shallow angle: from pass
    17 the CDT merged away every point a pass inserted, and the old loop ran on to
    MAX_PASSES (201 CDTs, 20x the time) for the same pieces. It now stops there; the
    pieces still cover the floor exactly."""
    import solver.detach as det
    from scenes.description import to_solver_scene
    from scenes.office import office_scene
    from solver import SolverSettings
    from solver import localise as loc
    from solver.cluster import environment_mask
    from solver.solve import scene_reference

    scene, _ = to_solver_scene(office_scene(4, seed=4))
    env = environment_mask(scene.triangles, scene.object_id, scene.role)
    ref = scene_reference(scene)
    sp = loc.split(scene, env, SolverSettings.preset("DRAFT", method="LOCALISED"),
                   ref.b_ref * ref.area, None)
    er = np.flatnonzero(env & loc._receiver(scene))
    runs = []
    real = det._run_cdt
    monkeypatch.setattr(det, "_run_cdt", lambda *a: runs.append(1) or real(*a))
    pc = detach(scene.triangles[er], loc._groups(scene)[er],
                [(poly, k) for k in range(sp.n_clusters) for _, poly in sp.footprints[k]])
    assert sp.n_clusters >= 4 and (pc.label >= 0).any()
    assert len(runs) < det.MAX_PASSES // 2
    area = normals_areas(scene.triangles[er])[1].sum()
    assert normals_areas(pc.tri)[1].sum() == pytest.approx(area, rel=1e-9)
