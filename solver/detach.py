"""Cluster detachment (thesis §4.3.2, §4.4): cut shadow footprints out of the environment.

A footprint is a convex polygon lying in the plane of a receiving region (the planar regions
of :func:`solver.surfaces.find_regions`). Every region that a footprint touches is
re-triangulated with Blender's constrained Delaunay triangulation
(``mathutils.geometry.delaunay_2d_cdt``) with the region's boundary and the footprint's
edges as constraints; the CDT intersects the constraints, which clips the footprint to the
region. The pieces are then refined à la Ruppert (split encroached constraint segments,
insert circumcentres of skinny triangles; one CDT per pass, all insertions of a pass --
segment splits and circumcentres -- batched) until no triangle has an angle below
``MIN_ANGLE_DEG``. Exceptions, where no triangulation can do better or refinement would
not end: a triangle whose small angle lies between two constraint segments; triangles
near an *acute apex* (constraint segments meeting at under ``ACUTE_DEG``, e.g. a
footprint edge crossing the region's rim at a shallow angle), inside its protected disc
(``PROTECT`` x its shortest segment), where segments are split on power-of-two shells; and
no refinement below ``MIN_FEATURE_REL`` of the region's extent (the CDT computes in
float32). Each piece is labelled by the footprint
holding its centroid. Cut vertices are CDT vertices shared by the triangles on both sides,
so the pieces meet without cracks or T-vertices along the cut.

Input: ``triangles`` (n, 3, 3) f8, ``group`` (n,) i8 (as for ``prepare``), ``footprints``: a
sequence of ``(polygon (k, 3) f8 convex, counter-clockwise seen from the front, label int
>= 0)``.

Output, :class:`Pieces` (untouched regions first, their input triangles in input order;
then the cut regions' pieces, region by region):

=========  ===========  ======================================================================
field      shape/dtype  meaning
=========  ===========  ======================================================================
tri        (m,3,3) f8   piece triangles, winding as the input's front face
source     (m,) i8      an input triangle of the piece's region (attributes come from it)
label      (m,) i8      footprint label holding the piece (if several: the label whose box,
                        when ``boxes`` are given, is nearest, else the lowest); -1: none
region     (m,) i8      planar region id (as ``find_regions``/``prepare`` number them)
=========  ===========  ======================================================================

Degenerate input triangles belong to no region and are dropped.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .geometry import box_distance
from .surfaces import (COPLANAR_COS, _CHUNK, _drop_straight_vertices, _plane_basis,
                       cdt_arrays, find_regions)

MIN_ANGLE_DEG = 20.0        # Ruppert's provable bound is 20.7 degrees
PLANE_REL_TOL = 1e-6        # footprint vertex off a region's plane, relative to the scene size
CDT_EPS = 1e-12             # CDT merge distance, coordinates scaled to [-1, 1]
MAX_PASSES = 200            # refinement passes (each one CDT); ends ping-pong at tiny angles
MAX_BATCH = 1024            # circumcentres inserted per pass
CONFLICT = 0.5              # one pass's circumcentres lie >= this x the smaller radius apart
MIN_FEATURE_REL = 1e-4      # no segment split, no triangle refined below this x the region's
                            # extent: mathutils' CDT works in float32 (7 digits)
ACUTE_DEG = 60.0            # input angles below this get concentric-shell splitting
PROTECT = 0.5               # protected disc radius around an acute apex / its shortest segment
SHELL_TOL = 1e-6            # relative: two points lie on one shell around an apex
DEGENERATE_REL = 1e-14      # |cross| / longest edge^2 below this: a CDT sliver, dropped
_ANGLE_SLACK = 1e-9         # radians: a triangle exactly at the bound is not skinny


@dataclass(frozen=True)
class Pieces:
    tri: np.ndarray
    source: np.ndarray
    label: np.ndarray
    region: np.ndarray


def detach(triangles: np.ndarray, group: np.ndarray,
           footprints: Sequence[tuple[np.ndarray, int]],
           boxes: tuple[np.ndarray, np.ndarray] | None = None) -> Pieces:
    """Cut the footprints out of the regions of ``triangles`` whose plane they lie in.

    A footprint touches a region when its normal agrees with the region's (within
    ``COPLANAR_COS``), its vertices lie on the region's plane (within ``PLANE_REL_TOL`` of
    the scene size) and its box overlaps the region's box. ``boxes``: (box_min, box_max),
    (L,3) each, per label: a piece held by several footprints takes the label whose box
    is nearest its centroid (the lowest on a tie) instead of the lowest.
    """
    triangles = np.asarray(triangles, np.float64)
    group = np.asarray(group)
    R = find_regions(triangles, group)
    k = R.n_regions
    n_good = len(R.good)
    scene = np.ptp(triangles.reshape(-1, 3), axis=0).max() if len(triangles) else 1.0
    tol = PLANE_REL_TOL * max(scene, 1e-300)

    # region planes (area-weighted normal through the first member's first corner) and boxes
    order = R.good[R.member_order]
    w = R.normal[order] * R.area[order, None]
    starts = R.member_start[:-1]
    if k:
        rn = np.add.reduceat(w, starts, axis=0)
        rn /= np.linalg.norm(rn, axis=1, keepdims=True)
        corners = triangles[order]
        rlo = np.minimum.reduceat(corners.min(1), starts, axis=0)
        rhi = np.maximum.reduceat(corners.max(1), starts, axis=0)
        roff = (rn * triangles[order[starts], 0]).sum(1)
    cuts: list[list[int]] = [[] for _ in range(k)]
    polys = [np.asarray(p, np.float64).reshape(-1, 3) for p, _ in footprints]
    labels = np.array([int(l) for _, l in footprints], np.int64)
    for f, p in enumerate(polys):
        if k == 0 or len(p) < 3:
            continue
        c = p - p.mean(0)
        fn = np.cross(c, np.roll(c, -1, 0)).sum(0)  # Newell normal: CCW seen from the front
        fn /= max(np.linalg.norm(fn), 1e-300)
        off = np.abs(p @ rn.T - roff).max(0)
        hit = ((rn @ fn > COPLANAR_COS) & (off <= tol)
               & (p.min(0) <= rhi + tol).all(1) & (p.max(0) >= rlo - tol).all(1))
        for r in np.flatnonzero(hit):
            cuts[r].append(f)

    cut_regions = [r for r in range(k) if cuts[r]]
    touched = np.zeros(k, bool)
    touched[cut_regions] = True
    keep = ~touched[R.region] if n_good else np.zeros(0, bool)
    out_tri = [triangles[R.good[keep]]]
    out_src = [R.good[keep]]
    out_lab = [np.full(int(keep.sum()), -1, np.int64)]
    out_reg = [R.region[keep]]
    if cut_regions:
        from mathutils.geometry import delaunay_2d_cdt  # Blender's CDT, lazily (see DESIGN)
        for r in cut_regions:
            members = R.members(r)
            t3, lab = _cut_region(triangles[members[0], 0], rn[r], R.area[members].sum(),
                                  R.boundary(r), R.vpos, [polys[f] for f in cuts[r]],
                                  labels[cuts[r]], delaunay_2d_cdt, boxes)
            out_tri.append(t3)
            out_src.append(np.full(len(t3), members[0], np.int64))
            out_lab.append(lab)
            out_reg.append(np.full(len(t3), r, np.int64))
    return Pieces(tri=np.concatenate(out_tri).reshape(-1, 3, 3),
                  source=np.concatenate(out_src).astype(np.int64),
                  label=np.concatenate(out_lab).astype(np.int64),
                  region=np.concatenate(out_reg).astype(np.int64))


def _in_loops(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Even-odd test of 2-D points (p, 2) against closed boundary loops given as segments
    a-b (s, 2): holes and several loops need no orientation."""
    out = np.zeros(len(pts), bool)
    step = max(1, _CHUNK // max(len(a), 1))
    for s in range(0, len(pts), step):
        p = pts[s:s + step, None, :]
        straddle = (a[:, 1] > p[..., 1]) != (b[:, 1] > p[..., 1])
        dy = np.where(straddle, b[:, 1] - a[:, 1], 1.0)
        x = a[:, 0] + (p[..., 1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / dy
        out[s:s + step] = (straddle & (p[..., 0] < x)).sum(1) % 2 == 1
    return out


def _edge_keys(e: np.ndarray, n: int) -> np.ndarray:
    return np.minimum(e[..., 0], e[..., 1]) * n + np.maximum(e[..., 0], e[..., 1])


def _run_cdt(cdt, pts, segs, scale):
    """CDT of points and segments (:func:`solver.surfaces.cdt_arrays`); returns the output
    points (input points keep their float64 coordinates), faces, constraint segments, the
    input segments of each and, per output point, its lowest input point (-1: a new
    intersection point)."""
    ov, oe, of, o_orig_e, src = cdt_arrays(cdt, pts, segs, scale, CDT_EPS)
    ov[src >= 0] = pts[src[src >= 0]]
    is_seg = np.fromiter(map(bool, o_orig_e), bool, len(o_orig_e))
    seg_orig = [o for o in o_orig_e if o]
    return ov, of, oe[is_seg], seg_orig, src


def _exact_crossings(ov, src, oseg, seg_orig, pts, segs):
    """Recompute in float64 the CDT's new points (src -1), which lie where input segments
    cross: intersect the two least parallel input segments through each (few points, the
    crossings of footprint edges)."""
    new = np.flatnonzero(src < 0)
    if not len(new):
        return ov
    through = {int(i): set() for i in new}
    for (a, b), orig in zip(oseg, seg_orig):
        for end in (int(a), int(b)):
            if end in through:
                through[end].update(orig)
    a, d = pts[segs[:, 0]], pts[segs[:, 1]] - pts[segs[:, 0]]
    for i, ids in through.items():
        ids = np.array(sorted(ids), np.int64)
        if len(ids) < 2:
            continue
        dd = d[ids]
        cr = dd[:, None, 0] * dd[None, :, 1] - dd[:, None, 1] * dd[None, :, 0]
        j, k = np.unravel_index(np.abs(cr).argmax(), cr.shape)
        if cr[j, k] == 0.0:
            continue
        p, q = ids[j], ids[k]
        w = a[q] - a[p]
        t = (w[0] * d[q, 1] - w[1] * d[q, 0]) / cr[j, k]
        ov[i] = a[p] + t * d[p]
    return ov


def _angles(t: np.ndarray) -> np.ndarray:
    """Corner angles (m, 3) of 2-D triangles (m, 3, 2)."""
    e1 = np.roll(t, -1, 1) - t
    e2 = np.roll(t, 1, 1) - t
    cos = (e1 * e2).sum(-1) / np.maximum(np.linalg.norm(e1, axis=-1)
                                         * np.linalg.norm(e2, axis=-1), 1e-300)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _circumcentres(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = t[:, 0], t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    d = 2.0 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    bb, cc = (b * b).sum(1), (c * c).sum(1)
    ux = (c[:, 1] * bb - b[:, 1] * cc) / d
    uy = (b[:, 0] * cc - c[:, 0] * bb) / d
    u = np.stack([ux, uy], 1)
    return a + u, np.linalg.norm(u, axis=1)


def _near_in_x(pts: np.ndarray, centre: np.ndarray, reach: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs (point rows, centre rows): the points within ``reach`` (a little
    widened) of each centre in x -- the points sorted by x, a range per centre -- so that
    a test of the pairs costs what the close pairs do, not points x centres (1024
    circumcentres x thousands of segments per pass on a 16-office floor)."""
    order = np.argsort(pts[:, 0], kind="stable")
    xs = pts[order, 0]
    r = reach * (1.0 + 1e-6)
    lo = np.searchsorted(xs, centre[:, 0] - r, side="left")
    n = np.searchsorted(xs, centre[:, 0] + r, side="right") - lo
    which = np.repeat(np.arange(len(centre)), n)
    return order[np.repeat(lo - np.cumsum(n) + n, n) + np.arange(int(n.sum()))], which


def _encroached_by(pts: np.ndarray, p: np.ndarray, segs: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (point rows, segment rows): point q lies strictly inside segment s's
    diametral circle."""
    mid = 0.5 * (p[segs[:, 0]] + p[segs[:, 1]])
    r2 = 0.25 * ((p[segs[:, 1]] - p[segs[:, 0]]) ** 2).sum(1)
    q, seg = _near_in_x(pts, mid, np.sqrt(r2))
    inside = ((pts[q] - mid[seg]) ** 2).sum(-1) < r2[seg] * (1.0 - 1e-9)
    return q[inside], seg[inside]


def _acute_apex(pts: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """(s,) i8 per segment: its endpoint where two segments meet at under ACUTE_DEG, or -1.

    Such small input angles cannot be meshed above them; splitting their segments on shared
    power-of-two shells (Ruppert's concentric shells) keeps refinement there finite."""
    ends = np.r_[segs[:, 0], segs[:, 1]]
    other = np.r_[segs[:, 1], segs[:, 0]]
    d = pts[other] - pts[ends]
    th = np.arctan2(d[:, 1], d[:, 0])
    o = np.lexsort((th, ends))
    e_s, th_s = ends[o], th[o]
    first = np.r_[True, e_s[1:] != e_s[:-1]]
    last = np.r_[e_s[1:] != e_s[:-1], True]
    gap = np.r_[th_s[1:] - th_s[:-1], 0.0]                       # to the next incident segment
    start = np.maximum.accumulate(np.where(first, np.arange(len(o)), 0))
    gap[last] = th_s[start[last]] + 2 * np.pi - th_s[last]        # wrap around the vertex
    nxt = np.where(last, start, np.arange(len(o)) + 1)
    narrow = (gap < np.radians(ACUTE_DEG)) & (nxt != np.arange(len(o)))
    acute = np.zeros(len(pts), bool)
    acute[e_s[narrow]] = True
    return np.where(acute[segs[:, 0]], segs[:, 0], np.where(acute[segs[:, 1]], segs[:, 1], -1))


def _split_points(pts, a, b, apex, scale):
    """Split points of segments a-b (k,): midpoints, or for a segment of an acute apex the
    power-of-two distance from it (in units of ``scale``) nearest the middle, if that lies
    in the middle half."""
    mid = 0.5 * (pts[a] + pts[b])
    sel = np.flatnonzero(apex >= 0)
    if len(sel):
        A = pts[apex[sel]]
        da = np.linalg.norm(pts[a[sel]] - A, axis=1)
        db = np.linalg.norm(pts[b[sel]] - A, axis=1)
        near = np.where(da <= db, a[sel], b[sel])
        lo, hi = np.minimum(da, db), np.maximum(da, db)
        t = scale * 2.0 ** np.round(np.log2(0.5 * (lo + hi) / scale))
        ok = (t >= lo + 0.25 * (hi - lo)) & (t <= hi - 0.25 * (hi - lo))
        far = np.where(da <= db, b[sel], a[sel])
        frac = (t - lo) / np.maximum(hi - lo, 1e-300)
        p = pts[near] + frac[:, None] * (pts[far] - pts[near])
        mid[sel[ok]] = p[ok]
    return mid


def _cut_region(origin, nrm, area, edges_v, vpos, polys, labels, cdt, boxes=None):
    """Pieces of one region cut by its footprints: (m, 3, 3) triangles and (m,) labels
    (``boxes`` as for :func:`detach`).

    edges_v: (b, 2) the region's oriented boundary edges as vertex ids into vpos (d, 3).
    """
    u, v = _plane_basis(nrm)
    offset = float(origin @ nrm)

    def to2(x):
        d = x - origin
        return np.stack([d @ u, d @ v], -1)

    edges_v = _drop_straight_vertices(edges_v, vpos)
    bv, local = np.unique(edges_v, return_inverse=True)
    local = local.reshape(-1, 2)
    bpts = to2(vpos[bv])
    ba, bb = bpts[local[:, 0]], bpts[local[:, 1]]  # the region as 2-D loops (fixed)
    polys2 = [to2(p) for p in polys]
    nb, nbe = len(bpts), len(local)
    pts = np.concatenate([bpts] + polys2)
    segs = [local]
    base = nb
    for p in polys2:
        i = base + np.arange(len(p))
        segs.append(np.stack([i, np.roll(i, -1)], 1))
        base += len(p)
    segs = np.concatenate(segs)
    scale = max(np.abs(pts).max(), 1e-300)

    # pass 1: the CDT intersects the footprints with the boundary; keep the boundary and
    # the footprint pieces inside the region, and only the points they use
    p1, f1, s1, orig1, src1 = _run_cdt(cdt, pts, segs, scale)
    p1 = _exact_crossings(p1, src1, s1, orig1, pts, segs)
    on_bnd = np.array([min(o) < nbe for o in orig1], bool)
    inside = _in_loops(0.5 * (p1[s1[:, 0]] + p1[s1[:, 1]]), ba, bb)
    s1 = s1[on_bnd | inside]
    used = np.unique(s1)
    remap = np.full(len(p1), -1, np.int64)
    remap[used] = np.arange(len(used))
    pts, segs = p1[used], remap[s1]
    # exact 3-D positions for the region's own boundary vertices (shared with neighbours)
    exact = np.where((src1[used] >= 0) & (src1[used] < nb), src1[used], -1)
    seg_apex = _acute_apex(pts, segs)
    # each acute apex protects a disc (a fraction of its shortest segment) where skinny
    # triangles are left alone: the angle there comes from the input
    apex_id, inv = np.unique(seg_apex, return_inverse=True)
    slen = np.linalg.norm(pts[segs[:, 1]] - pts[segs[:, 0]], axis=1)
    rho = np.full(len(apex_id), np.inf)
    np.minimum.at(rho, inv, slen)
    apex_pos, apex_r = pts[apex_id[apex_id >= 0]], PROTECT * rho[apex_id >= 0]

    min_split = MIN_FEATURE_REL * scale
    bad_angle = np.radians(MIN_ANGLE_DEG) - _ANGLE_SLACK
    last = None   # the previous pass's CDT output (points, segments)
    for _ in range(MAX_PASSES):
        pp, ff, ss, so, src = _run_cdt(cdt, pts, segs, scale)
        exact = np.where(src >= 0, exact[np.maximum(src, 0)], -1)
        # the CDT renumbers (and may merge) points: apex ids must follow them
        old2new = np.full(len(pts), -1, np.int64)
        old2new[src[src >= 0]] = np.flatnonzero(src >= 0)
        seg_apex = seg_apex[[min(o) for o in so]]
        seg_apex = np.where(seg_apex >= 0, old2new[np.maximum(seg_apex, 0)], -1)
        pts, segs = pp, ss
        n = len(pts)
        # points on segments of an acute apex, and their shell radius around it
        pt_apex = np.full(n, -1, np.int64)
        for end in (0, 1):
            on = (seg_apex >= 0) & (segs[:, end] != seg_apex)
            pt_apex[segs[on, end]] = seg_apex[on]
        shell = np.linalg.norm(pts - pts[np.maximum(pt_apex, 0)], axis=1)
        tri = ff[_in_loops(pts[ff].mean(1), ba, bb)]
        # the CDT merged away every point the last pass inserted: the next passes would
        # insert the same points again (measured: 132 of 201 passes, 13 s, on the
        # 16-office floor), so the refinement is as good as it gets
        if last is not None and np.array_equal(pts, last[0]) and np.array_equal(segs, last[1]):
            break
        last = (pts, segs)
        t2 = pts[tri]
        seg_rows = np.argsort(_edge_keys(segs, n), kind="stable")
        seg_key = _edge_keys(segs, n)[seg_rows]                    # sorted; row seg_rows[i]
        edge = np.stack([tri, np.roll(tri, -1, 1)], -1)           # (m, 3, 2): edge i = (v_i, v_i+1)
        ek = _edge_keys(edge, n)
        pos = np.minimum(np.searchsorted(seg_key, ek), len(seg_key) - 1)
        constrained = seg_key[pos] == ek                           # (m, 3)
        seg_len = np.linalg.norm(pts[segs[:, 1]] - pts[segs[:, 0]], axis=1)
        splittable = seg_len > min_split
        if len(apex_pos):  # nor inside a protected disc, so refinement there stops
            sm = 0.5 * (pts[segs[:, 0]] + pts[segs[:, 1]])
            splittable &= (((sm[:, None] - apex_pos) ** 2).sum(-1) >= apex_r ** 2).all(1)

        # 1. segments encroached by the apex opposite them (the CDT's own test)
        ang = _angles(t2)
        opp = ang[:, [2, 0, 1]]                                    # angle opposite edge i
        enc = constrained & (opp > 0.5 * np.pi + 1e-12)
        split_rows = seg_rows[np.unique(pos[enc])]
        split_rows = split_rows[splittable[split_rows]]
        # 2. skinny triangles, unless their small angle lies between two segments, in the
        # same pass (one CDT for both: on the 16-office floor 73 -> 23 passes) but not
        # along a segment this pass splits (the split changes them anyway)
        amin = ang.argmin(1)
        skinny = (ang.min(1) < bad_angle) & ~enc.any(1)
        # a finite circumcentre needs a non-zero area
        skinny &= np.abs(np.cross(t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0])) > 0
        r = np.arange(len(tri))
        fixed = constrained[r, amin] & constrained[r, (amin + 2) % 3]
        # ... or their shortest edge joins two segments of one acute apex on one shell
        # (Shewchuk's rule: splitting it would only cascade into the apex)
        p_, q_ = tri[r, (amin + 1) % 3], tri[r, (amin + 2) % 3]
        fixed |= ((pt_apex[p_] >= 0) & (pt_apex[p_] == pt_apex[q_])
                  & (np.abs(shell[p_] - shell[q_]) <= SHELL_TOL * shell[p_]))
        short = np.sort(np.linalg.norm(t2 - np.roll(t2, -1, 1), axis=-1), 1)[:, 0]
        cand = np.flatnonzero(skinny & ~fixed & (short > min_split))
        c, rad = _circumcentres(t2[cand])
        if len(apex_pos):
            far = (((c[:, None] - apex_pos) ** 2).sum(-1) >= apex_r ** 2).all(1)
            cand, c, rad = cand[far], c[far], rad[far]
        ins = np.zeros((0, 2))
        if len(cand):
            pri = np.argsort(-rad, kind="stable")[:MAX_BATCH]
            c, rad = c[pri], rad[pri]
            # each within CONFLICT x the smaller radius of one of higher priority is left out
            j, i = _near_in_x(c, c, CONFLICT * rad)
            d = np.linalg.norm(c[i] - c[j], axis=-1)
            clash = (j < i) & (d < CONFLICT * np.minimum(rad[i], rad[j]))
            kept = np.ones(len(c), bool)
            kept[i[clash]] = False
            c = c[kept]
            # a circumcentre that encroaches a segment splits that segment instead
            hit_q, hit_s = _encroached_by(c, pts, segs)
            split_rows = np.union1d(split_rows, np.unique(hit_s[splittable[hit_s]]))
            free = np.ones(len(c), bool)
            free[hit_q] = False
            ins = c[free & _in_loops(c, ba, bb)]
        if not len(split_rows) and not len(ins):
            break
        # split segments at their midpoints, or on a power-of-two shell around their apex
        a_, b_ = segs[split_rows, 0], segs[split_rows, 1]
        mids = _split_points(pts, a_, b_, seg_apex[split_rows], scale)
        m_id = n + np.arange(len(mids))
        keep = np.ones(len(segs), bool)
        keep[split_rows] = False
        segs = np.concatenate([segs[keep], np.stack([a_, m_id], 1), np.stack([m_id, b_], 1)])
        seg_apex = np.concatenate([seg_apex[keep], seg_apex[split_rows], seg_apex[split_rows]])
        extra = np.concatenate([mids, ins])
        pts = np.concatenate([pts, extra])
        exact = np.concatenate([exact, np.full(len(extra), -1, np.int64)])

    # lift to 3-D on the region's plane; boundary input vertices keep their exact positions
    ov3 = origin + pts[:, 0:1] * u + pts[:, 1:2] * v
    ov3 += (offset - ov3 @ nrm)[:, None] * nrm
    ex = exact >= 0
    ov3[ex] = vpos[bv[exact[ex]]]
    t3 = ov3[tri]
    cr = np.cross(t3[:, 1] - t3[:, 0], t3[:, 2] - t3[:, 0]) @ nrm
    flip = cr < 0
    t3[flip] = t3[flip][:, [0, 2, 1]]
    longest = (np.linalg.norm(t3 - np.roll(t3, -1, 1), axis=-1) ** 2).max(1)
    good = np.abs(cr) > DEGENERATE_REL * longest
    t3 = t3[good]

    # label by the footprint holding the centroid: of several, the lowest label or, with
    # boxes, the label whose box is nearest (footprints in label order, strict < for ties)
    cen = pts[tri[good]].mean(1)
    lab = np.full(len(t3), -1, np.int64)
    best = np.full(len(t3), np.inf)
    c3 = t3.mean(1)
    for f in np.argsort(labels, kind="stable"):
        p = polys2[f]
        e = np.roll(p, -1, 0) - p
        side = e[:, 0] * (cen[:, None, 1] - p[:, 1]) - e[:, 1] * (cen[:, None, 0] - p[:, 0])
        key = (np.zeros(len(t3)) if boxes is None else
               box_distance(c3, boxes[0][labels[f]], boxes[1][labels[f]]))
        take = (side > 0).all(1) & (key < best)
        lab[take] = labels[f]
        best[take] = key[take]
    return t3, lab
