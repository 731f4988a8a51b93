"""Surface preparation (thesis §5.2): merge coplanar triangles into planar regions and
re-triangulate them into few, well-shaped root triangles.

Input triangles of one object, one material (and equal optical attributes) that share an
edge and lie in one plane form a *region*. Each region is re-triangulated from its boundary
with Blender's constrained Delaunay triangulation (``mathutils.geometry.delaunay_2d_cdt``),
with Steiner points added where the region is long or large so the roots stay well shaped.
A 32x32-grid wall (2,048 triangles) becomes 4 roots.

Output, :class:`Roots`:

=============  ===========  ==============================================================
field          shape/dtype  meaning
=============  ===========  ==============================================================
tri            (r,3,3) f8   root triangles, winding as the input's front face
source         (r,) i8      an input triangle of the root's region (attributes come from it)
region         (r,) i8      planar region id (smooth interpolation never crosses regions)
corner_root    (n,3) i8     for every input corner: the root that holds it (-1: degenerate)
corner_bary    (n,3,3) f8   ... and its barycentric coordinates in that root
degenerate     (n,) bool    zero-area (or non-finite-normal) input triangles, skipped
=============  ===========  ==============================================================
"""
from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass
from itertools import chain

import numpy as np

from .geometry import barycentric, normals_areas

COPLANAR_COS = 1.0 - 1e-6      # normals of merged neighbours differ by < 0.08 degrees
DEGENERATE_REL_AREA = 1e-14   # relative to the scene extent squared
_CHUNK = 1 << 21
GRID_LOCATE_MIN = 16           # roots above which _locate_corners finds candidates by a grid,
GRID_LOCATE_CELLS = 16         # ... unless its roots cover more than this many cells each


def is_degenerate(area: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(k,) bool: areas (k,) too small for their scene, the extent of ``triangles``
    (m,3,3) (DEGENERATE_REL_AREA of its square): the one rule for zero-area triangles."""
    ext = float(np.ptp(triangles.reshape(-1, 3), axis=0).max()) if len(triangles) else 1.0
    return area <= DEGENERATE_REL_AREA * max(ext, 1e-300) ** 2


@dataclass(frozen=True)
class Roots:
    tri: np.ndarray
    source: np.ndarray
    region: np.ndarray
    corner_root: np.ndarray
    corner_bary: np.ndarray
    degenerate: np.ndarray

    @property
    def n_regions(self) -> int:
        return int(self.region.max()) + 1 if len(self.region) else 0


def _row_ids(*cols: np.ndarray) -> np.ndarray:
    """Dense ids of equal rows across the given (n, k) or (n,) columns."""
    stacked = np.concatenate([np.asarray(c, dtype=np.float64).reshape(len(c), -1) for c in cols], 1)
    stacked = np.ascontiguousarray(stacked)
    view = stacked.view(np.dtype((np.void, stacked.dtype.itemsize * stacked.shape[1])))
    return np.unique(view.ravel(), return_inverse=True)[1].astype(np.int64)


def connected_components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Component label (0..k-1) of n nodes joined by edges a[i]-b[i]: min-label propagation
    with pointer jumping, vectorised."""
    lab = np.arange(n)
    while True:
        m = np.minimum(lab[a], lab[b])
        new = lab.copy()
        np.minimum.at(new, a, m)
        np.minimum.at(new, b, m)
        new = new[new]
        while True:  # pointer jumping to the root label
            nxt = new[new]
            if np.array_equal(nxt, new):
                break
            new = nxt
        if np.array_equal(new, lab):
            break
        lab = new
    return np.unique(lab, return_inverse=True)[1]


@dataclass(frozen=True)
class Regions:
    """Planar regions of a triangle soup (the first step of :func:`prepare`).

    ``good`` (g,) i8 are the non-degenerate input triangles, ``region`` (g,) i8 the region
    of each; ``members(r)`` lists region r's input triangles. Boundary edges (b, 2) i8 are
    oriented pairs of vertex ids (vertices welded exactly within a group, positions
    ``vpos`` (v, 3) f8), grouped by region: ``boundary(r)`` gives region r's.
    """
    normal: np.ndarray          # (n, 3) f8 unit normals of the input triangles
    area: np.ndarray            # (n,) f8
    degenerate: np.ndarray      # (n,) bool
    good: np.ndarray            # (g,) i8
    region: np.ndarray          # (g,) i8
    vpos: np.ndarray            # (v, 3) f8
    edges: np.ndarray           # (b, 2) i8 boundary edges, sorted by region (stable)
    edge_start: np.ndarray      # (k+1,) i8 region r's edges: edges[edge_start[r]:edge_start[r+1]]
    member_order: np.ndarray    # (g,) i8 indices into good, sorted by region (stable)
    member_start: np.ndarray    # (k+1,) i8

    @property
    def n_regions(self) -> int:
        return len(self.member_start) - 1

    def members(self, r: int) -> np.ndarray:
        """Input triangle indices of region r, in input order."""
        return self.good[self.member_order[self.member_start[r]:self.member_start[r + 1]]]

    def boundary(self, r: int) -> np.ndarray:
        """Region r's oriented boundary edges (b, 2) as vertex ids into ``vpos``."""
        return self.edges[self.edge_start[r]:self.edge_start[r + 1]]


def find_regions(triangles: np.ndarray, group: np.ndarray) -> Regions:
    """Coplanar, edge-adjacent triangles of one ``group`` joined into planar regions.

    triangles: (n, 3, 3) world positions; group: (n,) ids — only triangles of one group
    are merged (object, material and optical attributes equal).
    """
    n = len(triangles)
    normal, area = normals_areas(triangles)
    dead = is_degenerate(area, triangles)
    good = np.flatnonzero(~dead)

    # vertices identified exactly within a group, edges keyed by sorted vertex pairs
    pos = triangles[good].reshape(-1, 3)
    vid = _row_ids(np.repeat(group[good], 3), pos).reshape(-1, 3)
    e0 = vid[:, [0, 1, 2]].ravel()
    e1 = vid[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(e0, e1), np.maximum(e0, e1)
    ekey = lo * (vid.max() + 1 if vid.size else 1) + hi
    vpos = np.zeros((vid.max() + 1 if vid.size else 0, 3))
    vpos[vid.ravel()] = pos
    order = np.argsort(ekey, kind="stable")
    sk = ekey[order]
    tri_of = np.repeat(np.arange(len(good)), 3)[order]
    # an edge used exactly twice: a manifold interior edge candidate for merging
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    counts = np.diff(np.r_[starts, len(sk)])
    pair = starts[counts == 2]
    ta, tb = tri_of[pair], tri_of[pair + 1]
    ga, gb = good[ta], good[tb]
    same = (group[ga] == group[gb]) & ((normal[ga] * normal[gb]).sum(1) > COPLANAR_COS)
    # ... by two triangles on either side of it: facing the same way, they run along it
    # in opposite directions. Two on the same side (a duplicated face) overlap: joined,
    # their region had no boundary to triangulate
    forward = (e0 < e1)[order]
    same &= forward[pair] != forward[pair + 1]
    region_of_good = connected_components(len(good), ta[same], tb[same])

    # interior edges of a region: used twice within it; boundary = the others
    edge_region = region_of_good[tri_of]
    interior = np.zeros(len(sk), bool)
    interior[np.r_[pair[same], pair[same] + 1]] = True

    n_reg = int(region_of_good.max()) + 1 if len(good) else 0
    e_by_region = np.argsort(edge_region, kind="stable")
    e_by_region = e_by_region[~interior[e_by_region]]
    slots = order[e_by_region]
    edge_start = np.r_[0, np.cumsum(np.bincount(edge_region[e_by_region], minlength=n_reg))]
    member_start = np.r_[0, np.cumsum(np.bincount(region_of_good, minlength=n_reg))]
    return Regions(normal=normal, area=area, degenerate=dead, good=good,
                   region=region_of_good, vpos=vpos,
                   edges=np.stack([e0[slots], e1[slots]], 1).reshape(-1, 2),
                   edge_start=edge_start.astype(np.int64),
                   member_order=np.argsort(region_of_good, kind="stable"),
                   member_start=member_start.astype(np.int64))


def prepare(triangles: np.ndarray, group: np.ndarray) -> Roots:
    """Merge coplanar neighbours of one ``group`` and re-triangulate each region.

    triangles: (n, 3, 3) world positions; group: (n,) ids — only triangles of one group
    are merged (object, material and optical attributes equal).
    """
    n = len(triangles)
    R = find_regions(triangles, group)
    normal, area, good, region_of_good = R.normal, R.area, R.good, R.region
    reg_sizes = np.diff(R.member_start)

    roots_tri, roots_src, roots_reg = [], [], []
    corner_root = np.full((n, 3), -1, np.int64)
    corner_bary = np.zeros((n, 3, 3))

    # single-triangle regions are their own root (the common case on curved meshes)
    single = reg_sizes[region_of_good] == 1
    s_idx = good[single]
    base = 0
    roots_tri.append(triangles[s_idx])
    roots_src.append(s_idx)
    roots_reg.append(region_of_good[single])
    corner_root[s_idx] = (np.arange(len(s_idx)) + base)[:, None]
    corner_bary[s_idx] = np.eye(3)
    base += len(s_idx)

    multi = reg_sizes > 1
    if multi.any():
        # every region's boundary at once (a loop over regions was most of a cluster's
        # preparation: an office is 98 % quads of two triangles), vertex ids made per region
        k = R.n_regions
        e_reg = np.repeat(np.arange(k), np.diff(R.edge_start))
        on = multi[e_reg]
        edges_v, e_reg = _drop_straight_vertices(R.edges[on], R.vpos, e_reg[on])
        e_start = np.r_[0, np.cumsum(np.bincount(e_reg, minlength=k))]
        # a triangulation of a polygon with b corners has at least b - 2 triangles:
        # when the input has no more, the CDT cannot do better (on an office scene
        # 98 % of the regions, quads of two triangles, and 3.5 s of 3.6 s of CDTs)
        nv = len(R.vpos)
        keyed = np.unique(np.r_[e_reg, e_reg] * nv + edges_v.T.ravel())
        corners = np.bincount(keyed // nv, minlength=k)
        as_input = multi & (corners - 2 >= reg_sizes)
        m_reg = np.where(multi, reg_sizes, 0)
        tri_of = {}
        if (multi & ~as_input).any():
            from mathutils.geometry import delaunay_2d_cdt  # Blender's CDT, lazily (see DESIGN)
            located = {}
            for r in np.flatnonzero(multi & ~as_input):   # the few regions worth a CDT
                members = R.members(r)
                edges = edges_v[e_start[r]:e_start[r + 1]]
                key = _region_key(triangles[members], R.vpos[edges])
                hit = _REGION_CACHE.get(key)
                if hit is None:
                    rt = _triangulate_region(triangles[members], normal[members],
                                             area[members], edges, R.vpos, delaunay_2d_cdt)
                    hit = (rt, None if len(rt) >= len(members)
                           else _locate_corners(rt, triangles[members]))
                    _remember(key, hit)
                rt, located[r] = hit
                if len(rt) >= len(members):
                    # a small or thin region (a chair's rounded seat band): the
                    # well-shaped triangulation would only add roots, and every root
                    # costs links; the region keeps its input triangles (still one
                    # region: smooth across)
                    as_input[r] = True
                else:
                    tri_of[r] = rt
                    m_reg[r] = len(rt)
        # roots region by region, in region order: input triangles where kept as they
        # are, the CDT's elsewhere
        start = base + np.r_[0, np.cumsum(m_reg)[:-1]]
        total = int(m_reg.sum())
        out_tri = np.zeros((total, 3, 3))
        out_reg = np.repeat(np.arange(k), m_reg)
        first = good[R.member_order[R.member_start[:-1]]]          # (k,) a member each
        out_src = first[out_reg]
        ordered = good[R.member_order]                           # members, region-major
        m_of = np.repeat(np.arange(k), reg_sizes)
        kept = as_input[m_of]
        slot = start[m_of[kept]] + (np.flatnonzero(kept) - R.member_start[m_of[kept]])
        out_tri[slot - base] = triangles[ordered[kept]]
        corner_root[ordered[kept]] = slot[:, None]
        corner_bary[ordered[kept]] = np.eye(3)
        for r, rt in tri_of.items():
            members = R.members(r)
            cr, cb = located[r]
            out_tri[start[r] - base:start[r] - base + len(rt)] = rt
            corner_root[members] = cr + start[r]
            corner_bary[members] = cb
        roots_tri.append(out_tri)
        roots_src.append(out_src)
        roots_reg.append(out_reg)

    return Roots(tri=np.concatenate(roots_tri), source=np.concatenate(roots_src).astype(np.int64),
                 region=np.concatenate(roots_reg).astype(np.int64), corner_root=corner_root,
                 corner_bary=corner_bary, degenerate=R.degenerate)


# The re-triangulated regions seen so far in this process, by content: a localised bake
# prepares the same surfaces again and again -- an environment in its coupling rounds'
# solves, a nested level's parts in theirs -- and a region's roots (and where its input
# corners lie in them) depend only on its triangles and its boundary.
_REGION_CACHE: dict = {}
REGION_CACHE_SIZE = 4096       # regions kept (the oldest dropped first)
_REGION_LOCK = threading.Lock()


def _region_key(tri: np.ndarray, boundary: np.ndarray) -> bytes:
    """A region's identity: its member triangles (m,3,3) and boundary edges' end points
    (b,2,3), in order (the CDT's input)."""
    h = hashlib.blake2b(np.ascontiguousarray(tri).tobytes(), digest_size=20)
    h.update(np.ascontiguousarray(boundary).tobytes())
    return h.digest()


def _remember(key: bytes, value) -> None:
    with _REGION_LOCK:        # solves on threads (where the platform cannot fork)
        while len(_REGION_CACHE) >= max(REGION_CACHE_SIZE, 1):
            _REGION_CACHE.pop(next(iter(_REGION_CACHE)))
        _REGION_CACHE[key] = value


def _plane_basis(nrm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right-handed (u, v) with u x v = nrm."""
    helper = np.array([1.0, 0, 0]) if abs(nrm[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(helper, nrm)
    u /= np.linalg.norm(u)
    return u, np.cross(nrm, u)


def _inside(pts: np.ndarray, tris2: np.ndarray, tol: float) -> np.ndarray:
    """Is each 2-D point inside any of the (m, 3, 2) triangles (within tol in bary)?"""
    out = np.zeros(len(pts), bool)
    step = max(1, _CHUNK // max(len(tris2), 1))
    for s in range(0, len(pts), step):
        b = barycentric(pts[s:s + step, None, :], tris2[None, :, 0], tris2[None, :, 1],
                           tris2[None, :, 2])
        out[s:s + step] = (b.min(-1) >= -tol).any(1)
    return out


def _seg_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of 2-D points (k, 2) to the nearest segment a-b (m, 2)."""
    out = np.full(len(pts), np.inf)
    d = b - a
    dd = np.maximum((d * d).sum(1), 1e-300)
    step = max(1, _CHUNK // max(len(a), 1))
    for s in range(0, len(pts), step):
        p = pts[s:s + step, None, :]
        t = np.clip(((p - a) * d).sum(-1) / dd, 0, 1)
        q = a + t[..., None] * d
        out[s:s + step] = np.sqrt(((p - q) ** 2).sum(-1)).min(1)
    return out


def cdt_arrays(cdt, pts: np.ndarray, segs: np.ndarray, scale: float, eps: float):
    """``mathutils.geometry.delaunay_2d_cdt`` (output type 0: the convex hull
    triangulated) of 2-D points (p, 2) and constraint segments (s, 2), the points divided
    by ``scale`` for it, as arrays: output points (q, 2) f8 times ``scale`` (mathutils
    computes in float32), edges (e, 2) i8, faces (f, 3) i8, per edge its list of input
    segments, and per output point its lowest input point (-1: a new crossing point)."""
    ov, oe, of, o_orig_v, o_orig_e, _ = cdt((pts / scale).tolist(), segs.tolist(), [], 0,
                                            eps, True)
    src = np.fromiter((min(o) if o else -1 for o in o_orig_v), np.int64, len(o_orig_v))
    return (_flat(ov, np.float64, 2) * scale, _flat(oe, np.int64, 2), _flat(of, np.int64, 3),
            o_orig_e, src)


def _flat(rows, dtype, width: int) -> np.ndarray:
    """(k, width) array of k sequences of ``width`` numbers (the CDT's vectors, faces)."""
    return np.fromiter(chain.from_iterable(rows), dtype, width * len(rows)).reshape(-1, width)


def _triangulate_region(rtri, rnormal, rarea, edges_v, vpos, cdt):
    """CDT of one region's boundary plus Steiner points; returns (m, 3, 3) roots.

    edges_v: (b, 2) boundary edges as global vertex ids (straight vertices dropped, see
    :func:`_drop_straight_vertices`); vpos: positions by vertex id.
    """
    nrm = (rnormal * rarea[:, None]).sum(0)
    nrm /= np.linalg.norm(nrm)
    u, v = _plane_basis(nrm)
    origin = rtri[0, 0]
    offset = float(origin @ nrm)

    def to2(p):
        d = p - origin
        return np.stack([(d * u).sum(-1), (d * v).sum(-1)], -1)

    bv, local = np.unique(edges_v, return_inverse=True)
    local = local.reshape(-1, 2)
    bpts = to2(vpos[bv])
    a2, b2 = bpts[local[:, 0]], bpts[local[:, 1]]
    tris2 = to2(rtri.reshape(-1, 3)).reshape(-1, 3, 2)
    area = rarea.sum()
    elen = np.sqrt(((b2 - a2) ** 2).sum(1))
    spacing = 4.0 * area / elen.sum()  # twice the "inradius" 2A/P: the region's thickness
    lo, hi = tris2.reshape(-1, 2).min(0), tris2.reshape(-1, 2).max(0)
    while np.prod(np.ceil((hi - lo) / spacing) + 1) > 4096:
        spacing *= 1.5
    # split long boundary edges so that boundary triangles are not slivers
    nseg = np.maximum(1, np.ceil(elen / spacing - 1e-9).astype(np.int64))
    verts = [bpts]
    edges = []
    nxt_id = len(bpts)
    long_e = np.flatnonzero(nseg > 1)
    edges.append(local[nseg == 1])
    if len(long_e):
        k = nseg[long_e]
        e_rep = np.repeat(long_e, k - 1)
        j = np.concatenate([np.arange(1, kk) for kk in k])
        t = j / np.repeat(k, k - 1)
        mids = a2[e_rep] + t[:, None] * (b2[e_rep] - a2[e_rep])
        mid_id = nxt_id + np.arange(len(mids))
        verts.append(mids)
        # chain a -> mids -> b per edge
        firsts = np.r_[0, np.cumsum(k - 1)[:-1]]
        chain_s = np.concatenate([np.r_[local[e, 0], mid_id[f:f + kk - 1]]
                                  for e, f, kk in zip(long_e, firsts, k)])
        chain_e = np.concatenate([np.r_[mid_id[f:f + kk - 1], local[e, 1]]
                                  for e, f, kk in zip(long_e, firsts, k)])
        edges.append(np.stack([chain_s, chain_e], 1))
        nxt_id += len(mids)
    # interior Steiner points on a grid, kept well away from the boundary
    gx = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    gy = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    if len(gx) and len(gy):
        g = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
        g = g[_inside(g, tris2, 0.0)]
        if len(g):
            g = g[_seg_distance(g, a2, b2) >= 0.45 * spacing]
        verts.append(g)
    vcoords = np.concatenate(verts)
    edges = np.concatenate(edges)
    scale = max(np.abs(vcoords).max(), 1e-300)
    ov2, _, of, _, src = cdt_arrays(cdt, vcoords, edges, scale, 1e-12)
    # lift to 3-D on the region's plane; boundary input vertices keep their exact positions
    # so that neighbouring regions still share them bit for bit
    ov3 = origin + ov2[:, 0:1] * u + ov2[:, 1:2] * v
    ov3 += (offset - (ov3 * nrm).sum(-1))[:, None] * nrm
    exact = (src >= 0) & (src < len(bpts))
    ov3[exact] = vpos[bv[src[exact]]]
    keep = _inside(ov2[of].mean(1), tris2, 1e-9)
    t3 = ov3[of[keep]]
    cr = (np.cross(t3[:, 1] - t3[:, 0], t3[:, 2] - t3[:, 0]) * nrm).sum(-1)
    flip = cr < 0
    t3[flip] = t3[flip][:, [0, 2, 1]]
    return t3[np.abs(cr) > 1e-12 * area]


def _drop_straight_vertices(edges: np.ndarray, vpos: np.ndarray,
                            region: np.ndarray | None = None):
    """Contract oriented boundary edges (b, 2) through vertices where the boundary runs
    straight on (one edge in, one out, collinear), so a grid's boundary keeps its corners
    only. ``region`` (b,): the edges of many regions at once (a vertex is then one per
    region); returns the kept edges and, with ``region``, their regions (in input order)."""
    nv = len(vpos)
    reg = np.zeros(len(edges), np.int64) if region is None else np.asarray(region, np.int64)
    ids, loc = np.unique(edges + (reg * nv)[:, None], return_inverse=True)
    loc = loc.reshape(-1, 2)
    k = len(ids)
    outdeg = np.bincount(loc[:, 0], minlength=k)
    indeg = np.bincount(loc[:, 1], minlength=k)
    nxt = np.full(k, -1)
    prv = np.full(k, -1)
    simple = (outdeg == 1) & (indeg == 1)
    nxt[loc[:, 0]] = loc[:, 1]
    prv[loc[:, 1]] = loc[:, 0]
    p = vpos[ids % nv]
    d_in = p - p[np.where(prv >= 0, prv, np.arange(k))]
    d_out = p[np.where(nxt >= 0, nxt, np.arange(k))] - p
    li, lo = np.linalg.norm(d_in, axis=1), np.linalg.norm(d_out, axis=1)
    cross = np.linalg.norm(np.cross(d_in, d_out), axis=1)
    straight = simple & (cross <= 1e-9 * li * lo) & ((d_in * d_out).sum(1) > 0)
    # a degenerate region (no corner at all) keeps everything
    id_reg = ids // nv
    corner_regions = np.unique(id_reg[~straight])
    straight &= np.isin(id_reg, corner_regions)
    keep = ~straight
    if not keep.all():
        jump = nxt.copy()  # pointer doubling: each vertex's next kept vertex along the loop
        while True:
            pending = (jump >= 0) & ~keep[np.maximum(jump, 0)]
            if not pending.any():
                break
            jump[pending] = jump[jump[pending]]
        starts = loc[:, 0]
        sel = keep[starts]
        edges = np.stack([ids[starts[sel]], ids[jump[starts[sel]]]], 1) % nv
        reg = reg[sel]
    return edges if region is None else (edges, reg)


def _grid_candidates(r2: np.ndarray, p2: np.ndarray, live: np.ndarray):
    """(point, root) candidate pairs (j,) each, point-major and in root order within a
    point: the roots (of ``r2`` (m,3,2), in-plane corners; ``live`` (m,) bool) whose
    bounding rectangle, a hair larger, holds each point of ``p2`` (k,2) -- through a
    uniform grid of about m square cells, each root entered in the cells its rectangle
    meets. None where that would not pay (roots that each meet many cells: slivers)."""
    m = len(r2)
    lo, hi = r2.min(1), r2.max(1)
    g0 = np.minimum(lo.min(0), p2.min(0))
    ext = np.maximum(hi.max(0), p2.max(0)) - g0
    pad = 1e-9 * float(max(ext.max(), 1e-300))
    cell = max(float(np.sqrt(max(ext[0], pad) * max(ext[1], pad) / m)), pad)
    dims = np.minimum(np.ceil(ext / cell).astype(np.int64) + 1, m)
    c_lo = np.clip(((lo - pad - g0) / cell).astype(np.int64), 0, dims - 1)
    c_hi = np.clip(((hi + pad - g0) / cell).astype(np.int64), 0, dims - 1)
    nx, ny = c_hi[:, 0] - c_lo[:, 0] + 1, c_hi[:, 1] - c_lo[:, 1] + 1
    per = np.where(live, nx * ny, 0)
    if per.sum() > GRID_LOCATE_CELLS * m:
        return None
    root_of = np.repeat(np.arange(m), per)                       # (root, cell) entries
    j = np.arange(len(root_of)) - np.repeat(np.cumsum(per) - per, per)
    key = (c_lo[root_of, 0] + j % nx[root_of]) * dims[1] + c_lo[root_of, 1] + j // nx[root_of]
    order = np.lexsort((root_of, key))                           # by cell, then root
    key, root_of = key[order], root_of[order]
    cells = np.arange(dims[0] * dims[1])
    start = np.searchsorted(key, cells)
    count = np.searchsorted(key, cells, side="right") - start
    pc = np.clip(((p2 - g0) / cell).astype(np.int64), 0, dims - 1)
    pk = pc[:, 0] * dims[1] + pc[:, 1]
    if count[pk].sum() > GRID_LOCATE_CELLS * (len(p2) + m):
        return None
    pt_of = np.repeat(np.arange(len(p2)), count[pk])
    k = np.arange(len(pt_of)) - np.repeat(np.cumsum(count[pk]) - count[pk], count[pk])
    return pt_of, root_of[start[pk][pt_of] + k]


def _locate_corners(roots: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each corner of the (k, 3, 3) input triangles: the root of (m, 3, 3) roots that
    holds it and its barycentric coordinates there (3-D, both on one plane).

    The root with the best score (the smallest signed-area coordinate; the lowest root on a
    tie) over all roots. Above GRID_LOCATE_MIN roots each point is first scored against
    the roots whose bounding rectangle holds it (:func:`_grid_candidates`): a root within
    1e-10 of holding the point is among them, so where the best candidate is that close,
    it is the best of all roots; the other points are scored against every root. Time
    about linear in k + m instead of k x m (a cut floor: thousands of pieces)."""
    pts = tris.reshape(-1, 3)
    m = len(roots)
    # barycentric coordinates as signed areas about the roots' common plane normal: the
    # plane of a sliver root is numerically arbitrary, and projecting a far point onto it
    # (as a per-triangle 3-D projection does) can land inside the sliver
    cr = np.cross(roots[:, 1] - roots[:, 0], roots[:, 2] - roots[:, 0])
    n = cr.sum(0)
    n /= max(np.linalg.norm(n), 1e-300)
    full = cr @ n
    edge2 = ((roots - np.roll(roots, 1, axis=1)) ** 2).sum(-1).max(1)
    dead = np.abs(full) <= 1e-12 * edge2          # degenerate roots never hold a point
    inv = np.where(dead, 0.0, 1.0 / np.where(dead, 1.0, full))

    def signed(d):   # (..., 3) signed areas about n of the corners' differences d (..., 3, 3)
        return np.stack([np.cross(d[..., (i + 1) % 3, :], d[..., (i + 2) % 3, :]) @ n
                         for i in range(3)], -1)

    best = np.zeros(len(pts), np.int64)
    bary = np.zeros((len(pts), 3))
    found = np.zeros(len(pts), bool)
    pairs = None
    if m > GRID_LOCATE_MIN:
        u, v = _plane_basis(n)
        pairs = _grid_candidates(np.stack([roots @ u, roots @ v], -1),
                                 np.stack([pts @ u, pts @ v], -1), ~dead)
    if pairs is not None:
        pt_of, cand = pairs
        lam = signed(roots[cand] - pts[pt_of][:, None, :]) * inv[cand, None]  # (j, 3)
        score = lam.min(1)
        # per point its first best pair: pairs are point-major, roots ascending
        o = np.lexsort((cand, -score, pt_of))
        w = o[np.r_[True, pt_of[o][1:] != pt_of[o][:-1]]]
        w = w[score[w] >= -1e-10]
        best[pt_of[w]], bary[pt_of[w]], found[pt_of[w]] = cand[w], lam[w], True
    rest = np.flatnonzero(~found)
    step = max(1, (_CHUNK >> 3) // max(m, 1))   # (point, root) pairs x 9 floats
    for s in range(0, len(rest), step):
        idx = rest[s:s + step]
        lam = signed(roots[None] - pts[idx, None, None, :]) * inv[None, :, None]  # (k, m, 3)
        score = np.where(dead[None, :], -np.inf, lam.min(-1))
        kk = score.argmax(1)
        best[idx] = kk
        bary[idx] = lam[np.arange(len(kk)), kk]
    bary = np.clip(bary, 0, 1)
    bary /= bary.sum(1, keepdims=True)
    return best.reshape(-1, 3), bary.reshape(-1, 3, 3)
