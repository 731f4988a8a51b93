"""The hierarchical radiosity solve of one scene: prepare, link, solve, re-refine.

Roots are the prepared surfaces of the scene's receivers and emitters (see
:mod:`solver.surfaces`) followed by virtual emitters that do not block light and are not
baked: the area lights and the back faces of two-sided emissive triangles. Triangles that
only block light (no reflectance, not baked, no emission: a localised sub-scene's occluder
copies) are embree occluders and nothing else — no root, no element, corner_root -1, zero
when evaluated. Pass 0 links every receiver root with every emitter (lazy linking: only
bright sources are linked, thesis §3.4) and refines the analytic lights; each multigrid
pass (§3.6) re-refines the links against the solved B and links the roots that have become
bright sources since.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .errors import SolverError
from .final_gather import FinalGather
from .geometry import (distinct_points, normals_areas, point_keys, points_at, sample_bary,
                       triangle_bary)
from .gather import solve_system
from .hierarchy import Hierarchy
from .lights import area_emitters, power
from .refine import Cancellation, Links, Refiner
from .scene import AREA, SolverScene
from .settings import SolverSettings
from .surfaces import _row_ids, is_degenerate, prepare
from .visibility import Occluders

PLANE_TOL = 1e-9  # of the scene's extent
PARTLY_ENCLOSED_POINTS = 16  # gather points of a leaf partly inside a closed object
LEAF_DESCEND = 4.0    # the leaves' gather descends to near sources' children above 4x eps
DIM_FLOOR = 0.2       # receivers darker than this fraction of B_ref refine as if this bright
LAZY_LINK_PASSES = 6  # extra passes that only link newly bright sources


@dataclass
class Report:
    phases: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


class _Clock:
    def __init__(self, report: Report):
        self.report, self.t = report, time.perf_counter()

    def lap(self, phase: str) -> None:
        now = time.perf_counter()
        self.report.phases[phase] = self.report.phases.get(phase, 0.0) + now - self.t
        self.t = now


@dataclass
class Solution:
    """A solved scene: evaluate it on the input triangles."""

    scene: SolverScene
    hierarchy: Hierarchy
    Ht: np.ndarray          # (n,3) total irradiance per element (valid on leaves)
    gather: FinalGather
    links: Links             # the solve's links (receiver, source, F with visibility)
    corner_root: np.ndarray  # (n,3) root of every input corner (-1: the row has no root)
    corner_bary: np.ndarray  # (n,3,3) its barycentric coordinates there
    degenerate: np.ndarray   # (n,) zero-area input triangles (they have no root)
    root_rho: np.ndarray
    root_Le: np.ndarray
    root_region: np.ndarray
    root_source: np.ndarray  # (r,) input triangle a root was made from (-1: virtual emitter)
    report: dict

    def head(self, m: int) -> "Solution":
        """The solution for evaluation on its first ``m`` input rows only: what a
        localised sub-solve hands back, whose caller evaluates its own rows, the first,
        and not the occluder copies and fixed emitters after them (a 16-office floor's
        cluster result: ~40,000 rows, ~3,000 its own). Every root and element is kept,
        and the links in the final gather (sorted by receiver); ``links``, the solve's
        own list, is empty."""
        return replace(self, scene=self.scene.head(m), corner_root=self.corner_root[:m],
                       corner_bary=self.corner_bary[:m], degenerate=self.degenerate[:m],
                       links=Links())

    def _convert(self, root: np.ndarray, H: np.ndarray, output: str) -> np.ndarray:
        if output == "IRRADIANCE":
            return H / np.pi
        if output == "RADIANCE":
            return self.root_rho[root] * H / np.pi + self.root_Le[root]
        raise SolverError(f"unknown output {output!r}; use 'IRRADIANCE' or 'RADIANCE'")

    def corner_values(self, output: str = "IRRADIANCE",
                      triangles: np.ndarray | None = None) -> np.ndarray:
        """(k, 3, 3): E/pi ('IRRADIANCE') or rho E/pi + L_e ('RADIANCE') at every corner of
        the given input triangles (indices; all when None), zero on the triangles without a
        root (degenerate, or only occluding: see :func:`solve`)."""
        tri = (np.arange(self.scene.n_triangles) if triangles is None
               else np.asarray(triangles, dtype=np.int64))
        ok = self.corner_root[tri, 0] >= 0
        out = np.zeros((len(tri), 3, 3))
        root = self.corner_root[tri[ok]].ravel()
        H = self.irradiance(root, self.corner_bary[tri[ok]].reshape(-1, 3))
        out[ok] = self._convert(root, H, output).reshape(-1, 3, 3)
        return out

    def irradiance(self, root: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Irradiance H (k,3) at (root, barycentric) points by the final gather, computed
        once per distinct point of a region (corners shared by several triangles)."""
        t0 = time.perf_counter()
        rays0 = self.gather.occ.rays
        x = np.einsum("kc,kcx->kx", bary, self.hierarchy.tri[root])
        sel, back = distinct_points(point_keys(self.root_region[root], x))
        H = self.gather.irradiance(root[sel], bary[sel])[back]
        phases, counts = self.report["phases"], self.report["counts"]
        phases["evaluate"] = phases.get("evaluate", 0.0) + time.perf_counter() - t0
        counts["evaluated_points"] = counts.get("evaluated_points", 0) + len(sel)
        counts["rays"] += self.gather.occ.rays - rays0
        return H

    def root_irradiance(self) -> np.ndarray:
        """(r,3) each root's mean irradiance over its leaves (W/m^2): no final gather."""
        H = self.hierarchy
        leaves = H.leaves
        root, a = H.root[leaves], H.area[leaves]
        area = np.maximum(np.bincount(root, a, minlength=len(self.root_rho)), 1e-300)
        return np.stack([np.bincount(root, self.Ht[leaves, ch] * a, minlength=len(area))
                         for ch in range(3)], 1) / area[:, None]

    def flux(self, triangles: np.ndarray | None = None) -> dict:
        """Power (W, per channel) on the roots of the given input triangles (a bool mask;
        all when None), integrated exactly over the leaves: 'incident' = integral of H dA,
        'absorbed' = integral of (1 - rho) H dA, 'reflected' = integral of rho H dA,
        'emitted' = integral of pi L_e dA."""
        H = self.hierarchy
        leaves = H.leaves
        root_sel = np.ones(len(self.root_rho), bool)
        if triangles is not None:
            sel = np.asarray(triangles) & (self.corner_root[:, 0] >= 0)
            regions = np.unique(self.root_region[self.corner_root[sel]])
            root_sel = np.isin(self.root_region, regions)
        leaves = leaves[root_sel[H.root[leaves]]]
        a = H.area[leaves][:, None]
        Ht = self.Ht[leaves]
        rho = self.root_rho[H.root[leaves]]
        return {"incident": (Ht * a).sum(0), "absorbed": ((1 - rho) * Ht * a).sum(0),
                "reflected": (rho * Ht * a).sum(0),
                "emitted": (np.pi * self.root_Le[H.root[leaves]] * a).sum(0)}

    def evaluate(self, tri_index: np.ndarray, bary: np.ndarray,
                 output: str = "IRRADIANCE") -> np.ndarray:
        """Values (k,3) at points of input triangles: tri_index (k,), barycentric (k,3)
        in the input triangle. Each point is mapped to its root through the corner map
        (an input triangle lies in one planar region; the point is located in its roots);
        zero on the triangles without a root."""
        tri_index = np.asarray(tri_index, dtype=np.int64)
        bary = np.asarray(bary, dtype=float)
        out = np.zeros((len(tri_index), 3))
        ok = self.corner_root[tri_index, 0] >= 0
        t, b = tri_index[ok], bary[ok]
        pts = np.einsum("kc,kcx->kx", b, self.scene.triangles[t])
        # candidate roots: those holding the triangle's corners; choose the best-containing
        cand = self.corner_root[t]  # (k, 3)
        H = self.hierarchy
        best_b = np.full((len(t), 3), np.nan)
        best_r = cand[:, 0].copy()
        best_s = np.full(len(t), -np.inf)
        for j in range(3):
            r = cand[:, j]
            bb = triangle_bary(pts, H.tri[r])
            s = bb.min(1)
            better = s > best_s
            best_s[better], best_r[better], best_b[better] = s[better], r[better], bb[better]
        miss = best_s < -1e-6
        if miss.any():  # the point lies in a root none of the corners is in
            reg = self.root_region[best_r[miss]]
            # candidates: every root of the point's region, as CSR over regions
            by_region = np.argsort(self.root_region, kind="stable")
            starts = np.searchsorted(self.root_region[by_region], reg, side="left")
            stops = np.searchsorted(self.root_region[by_region], reg, side="right")
            best_r[miss], best_b[miss] = _locate_csr(pts[miss], H.tri, by_region, starts,
                                                     stops - starts)
        best_b = np.clip(best_b, 0, 1)
        best_b /= best_b.sum(1, keepdims=True)
        out[ok] = self._convert(best_r, self.irradiance(best_r, best_b), output)
        return out


def _locate_any(pts, root_tri, candidates):
    """Fallback point location over candidate root lists (one list per point): the root of
    each point's list that contains it best (largest minimum barycentric coordinate; the
    first such in list order), and the point's barycentric coordinates in it."""
    counts = np.array([len(c) for c in candidates], np.int64)
    flat = (np.concatenate([np.asarray(c, np.int64) for c in candidates]) if len(candidates)
            else np.zeros(0, np.int64))
    return _locate_csr(pts, root_tri, flat, np.cumsum(counts) - counts, counts)


LOCATE_BATCH = 1 << 20  # (point, candidate root) pairs per array step


def _locate_csr(pts, root_tri, flat, start, count):
    """:func:`_locate_any` with the candidates of point i given as
    ``flat[start[i]:start[i] + count[i]]`` (every count >= 1); vectorised in batches of
    (point, candidate) pairs."""
    n = len(pts)
    rr = np.zeros(n, np.int64)
    bb = np.zeros((n, 3))
    ends = np.cumsum(count)
    i0 = 0
    while i0 < n:
        base = ends[i0] - count[i0]
        i1 = max(int(np.searchsorted(ends, base + LOCATE_BATCH, side="right")), i0 + 1)
        c = count[i0:i1]
        who = np.repeat(np.arange(i0, i1), c)
        off = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        cand = flat[np.repeat(start[i0:i1], c) + off]
        b = triangle_bary(pts[who], root_tri[cand])
        s = np.nan_to_num(b.min(1), nan=-np.inf)
        seg = np.r_[0, np.cumsum(c)[:-1]]
        best = np.maximum.reduceat(s, seg)
        hit = np.flatnonzero(s == np.repeat(best, c))
        _, first = np.unique(who[hit], return_index=True)   # first maximum in list order
        k = hit[first]
        rr[i0:i1], bb[i0:i1] = cand[k], b[k]
        i0 = i1
    return rr, bb


def _mean_irradiance(H: Hierarchy, Ht: np.ndarray) -> np.ndarray:
    """(n,) each element's mean total irradiance (brightest channel) over its leaves."""
    E = np.where(H.first_child < 0, Ht.max(1), 0.0)
    for lev in H.levels()[::-1]:
        par = lev[H.first_child[lev] >= 0]
        if len(par):
            kids = H.children(par)
            E[par] = (E[kids] * H.area[kids]).sum(1) / H.area[par]
    return E


@dataclass(frozen=True)
class Reference:
    """The scales the thresholds are relative to (see :mod:`solver.settings`): ``b_ref``
    the scene's mean emitted radiosity over its receivers (W/m^2) and ``area`` its receiving
    area (m^2). A sub-scene of a localised solve refines against its whole scene's."""

    b_ref: float
    area: float


def scene_reference(scene: SolverScene) -> Reference:
    """The :class:`Reference` of a whole scene, from its input triangles and lights (the
    same figures :func:`solve` derives from its prepared roots)."""
    _, area = normals_areas(scene.triangles)
    receiver = (scene.rho.max(1) > 0) | scene.baked
    a_recv = float(area[receiver].sum())
    L = scene.lights
    ones = np.where(scene.emission_two_sided, 2.0, 1.0)[:, None]
    phi = (np.pi * scene.emission * area[:, None] * ones).sum(0)
    analytic = np.flatnonzero(L.kind != AREA)
    a_tri, a_Le, _ = area_emitters(L)
    _, a_area = normals_areas(a_tri)
    phi = phi + (np.pi * a_Le * a_area[:, None]).sum(0) + power(L, a_recv)[analytic].sum(0)
    return Reference(b_ref=float(phi.max()) / max(a_recv, 1e-300), area=a_recv)


def check_scene(scene: SolverScene) -> None:
    """The domain errors every solve method raises before doing any work."""
    if not scene.baked.any():
        raise SolverError("nothing to bake: no object is set to bake")
    if len(scene.lights) == 0 and not (scene.emission.max(1) > 0).any():
        raise SolverError("no lights and no emitters: add a light or an emissive material")


def _leaf_gather(H: Hierarchy, gather: FinalGather, settings: SolverSettings, tick,
                 Hd: np.ndarray):
    """Solve once more with every leaf gathering at its centre through the links of its
    whole ancestor path, each re-evaluated there (the final gather's exact point form
    factor; shadow rays where the link's own rays found its source partly hidden) instead
    of at the ancestor that holds the link.

    A link accepted at a parent states the parent's average form factor; its children, the
    leaves that carry the radiosity, see the source under other angles -- up to 4 % apart
    in a closed cube's corners. From a point the links of its path partition everything
    it sees, so their exact form factors sum to what the point sees (1 in a closed room)
    and the leaves' radiosity balances. The weights are computed once (they do not depend
    on B); the iteration is :func:`gather.solve_system` with one link per (leaf, source)
    pair received at the leaf.

    Every leaf is probed for its exposure first (:meth:`Hierarchy.probe_exposure`). A leaf
    wholly inside a closed object gathers nothing; one partly inside (a floor leaf under
    a box's edge) probes :data:`PARTLY_ENCLOSED_POINTS` stratified points, takes the
    fraction found outside as its exposure e, and gathers, with weight e, at the point
    outside nearest to their mean: its radiosity is then e times the exposed part's, and
    B / e -- what the part others see radiates -- the exposed part's, both from one set
    of points. Its centre alone would be wholly inside (no light) or outside (the exposed
    light over the whole leaf), and separate estimates of B and of e divide one's noise
    by the other: the contact lines' flicker. The parents' exposures are then pulled up
    from their children's (:meth:`Hierarchy.pull_exposure`).

    The analytic lights' light is ``Hd`` (n,3), the refinement's, stored on the elements
    where its variation was under the threshold, or at the minimum area: each one's
    mean over its exposed part, where the leaf's centre is one point of it -- a leaf
    at the minimum area across a box's shadow edge, its centre in the shadow, radiated
    nothing, and the box's corner on the floor beside it lost the floor's light. The
    light of emitting elements (area lights, emissive triangles) is the leaf's mean in
    the same way: the shadow rays of its pairs with them start all over the leaf
    (:meth:`FinalGather.transfer`'s ``spread``).
    Returns (Ht, iterations, residual)."""
    leaves = H.leaves
    rng = np.random.default_rng((settings.seed, 7933))
    H.probe_exposure(leaves, gather.occ, rng)
    inside = H.rays_inside[leaves]
    part = (inside > 0) & (inside < H.rays_cast[leaves])
    M = PARTLY_ENCLOSED_POINTS
    x = H.centre[leaves].copy()
    if part.any():
        pl = leaves[part]
        y = points_at(H.tri[pl], sample_bary(len(pl), M, rng))           # (p, M, 3)
        out, n_out, sliver, corner = H.count_outside(pl, y, gather.occ, rng)
        mean = (y * out[..., None]).sum(1) / np.maximum(n_out, 1)[:, None]
        d2 = np.where(out, ((y - mean[:, None]) ** 2).sum(-1), np.inf)
        x[part] = y[np.arange(len(pl)), d2.argmin(1)]
        # none of its points outside: a sliver along an edge gathers at its corner
        # outside, with a sliver's exposure; without one it is inside
        x[np.flatnonzero(part)[sliver]] = corner[sliver]
        H.set_exposure(pl, n_out, M)
        H.pull_exposure()
    # the leaves that gather: not wholly inside (their exposure e, n_out / M for the
    # partly enclosed ones, is the weight solve_system gives their gather)
    owner = np.flatnonzero(H.exposed_fraction(leaves) > 0)
    x = x[owner]
    root = H.root[leaves][owner]
    t = H.tri[root]
    bary = triangle_bary(x, t)
    parts = []
    # A leaf's shadow rays to emitters start all over it (spread): it radiates its mean
    # direct light, not its centre's (a wheel facet at the minimum area across its caster
    # stem's shadow, centre in the shadow, was black, and the stem's underside above it
    # 40 % too dark against Cycles). Its bounced light is gathered at the centre (spread
    # too: the chairs about the same, the Cornell box 1 % worse). A partly enclosed leaf
    # gathers all of it at its point outside, and its links' visibility, traced from
    # points mostly inside, says nothing there.
    gather.transfer(root, bary, lambda pp, q, fv: parts.append((pp, q, fv)),
                    link_visibility=~part[owner], descend=LEAF_DESCEND, analytic=False,
                    spread=np.where(part[owner], -1, leaves[owner]), phase="solve")
    pp, q, fv = (np.concatenate([p[i] for p in parts]) if parts else np.zeros(0, np.int64)
                 for i in range(3))
    keep = fv > 0
    links = Links(recv=leaves[owner[pp[keep]]], src=q[keep].astype(np.int64),
                  F=fv[keep], kernel=np.zeros(int(keep.sum())))
    return solve_system(H, links, Hd, settings.residual_tolerance, settings.max_iterations,
                        tick.within("solve", 1.0, "after the leaves' gather: "))


def level_occluders(scene: SolverScene) -> Occluders:
    """The embree occluders of every occluding, non-degenerate triangle of ``scene``: one
    BVH that a localised level's sub-solves share (:func:`solve`'s ``occluders``). Each of
    them carries the level's occluders as copies, so this is the same geometry, plus the
    level's other clusters, which block light there too (a 16-office floor at depth 1:
    129 sub-solves of ~36,000 occluding triangles each, 5.6 s of BVH builds in 85 s)."""
    tri = scene.triangles[scene.occluder]
    return Occluders(tri[~is_degenerate(normals_areas(tri)[1], tri)])


def solve(scene: SolverScene, settings: SolverSettings | None = None, progress=None,
          cancel=None, reference: Reference | None = None, checks: bool = True,
          lit: np.ndarray | None = None, occluders: Occluders | None = None) -> Solution:
    """Solve ``scene``; see :mod:`solver` for the callbacks. Raises SolverError or Cancelled.

    ``reference`` overrides the scales of the thresholds (a localised sub-scene passes its
    whole scene's, so that every part is refined to the same absolute accuracy, and
    ``checks=False``: a part may have nothing to bake, or only fixed emitters).
    ``lit`` (n,): the irradiance (W/m^2, brightest channel) each input row already has
    from other solves that this one's light adds to (a localised coupling round's dim
    re-solve): the dim floor's boost counts it, so that a receiver is refined for its
    accuracy relative to its whole light, not to the coupling's alone.
    ``occluders``: shadow rays against these (:func:`level_occluders` of a scene whose
    geometry holds every occluding triangle of ``scene``: a localised level's, shared by
    its sub-solves) instead of an embree scene of ``scene``'s own occluding triangles."""
    settings = settings or SolverSettings()
    settings.validate()
    scene.validate()
    report = Report()
    clock = _Clock(report)
    tick = Cancellation(progress, cancel)
    tick("prepare", 0.0, "merging coplanar triangles")
    L = scene.lights
    n_in = scene.n_triangles
    if checks:
        check_scene(scene)

    # rows that take part in the radiosity exchange: receivers and emitters. The others
    # only block light (a localised solve's occluder copies of its neighbours, often far
    # finer than its own surfaces) and go to the embree occluders only: they get no root
    # (corner_root -1), so they are never prepared, linked or evaluated
    active = (scene.rho.max(1) > 0) | scene.baked | (scene.emission.max(1) > 0)
    rows = np.flatnonzero(active)
    group = _row_ids(scene.object_id[rows], scene.material_id[rows], scene.rho[rows],
                     scene.emission[rows], scene.emission_two_sided[rows], scene.baked[rows],
                     scene.occluder[rows])
    roots = prepare(scene.triangles[rows], group)
    src = rows[roots.source]
    corner_root = np.full((n_in, 3), -1, np.int64)
    corner_root[rows] = roots.corner_root
    corner_bary = np.zeros((n_in, 3, 3))
    corner_bary[rows] = roots.corner_bary
    degenerate = np.zeros(n_in, bool)
    degenerate[rows] = roots.degenerate
    if len(rows) < n_in:  # the rule of solver.surfaces, relative to the whole scene
        _, occ_area = normals_areas(scene.triangles[~active])
        degenerate[~active] = is_degenerate(occ_area, scene.triangles)
    # virtual emitters: area lights and back faces of two-sided emitters
    a_tri, a_Le, _ = area_emitters(L)
    back = np.flatnonzero((scene.emission[src].max(1) > 0) & scene.emission_two_sided[src])
    v_tri = np.concatenate([a_tri, roots.tri[back][:, [0, 2, 1]]])
    v_Le = np.concatenate([a_Le, scene.emission[src[back]]])
    root_tri = np.concatenate([roots.tri, v_tri])
    nr = len(root_tri)
    root_rho = np.concatenate([scene.rho[src], np.zeros((len(v_tri), 3))])
    root_Le = np.concatenate([scene.emission[src], v_Le])
    root_baked = np.concatenate([scene.baked[src], np.zeros(len(v_tri), bool)])
    root_region = np.concatenate([roots.region, roots.n_regions + np.arange(len(v_tri))])
    _, root_area = normals_areas(root_tri)
    receiver = (root_rho.max(1) > 0) | root_baked
    weight = np.where(root_baked, 1.0, root_rho.max(1))
    clock.lap("prepare")

    # a localised sub-scene's fixed emitters (SolverScene.fixed_emitters) need no exposure
    # probes: their radiance is already their surface's exposed part's, the objects that
    # could enclose them block their rays as occluders, and a non-reflecting leaf radiates
    # Be from its exposed part whatever that is. The probes took 16 rays per element, and
    # most of a nested cluster's elements are fixed emitters. The area lights keep theirs:
    # a light's probe rays that first meet a back face (an open mesh below it) lower its
    # exposure, and so raise the refinement oracle's estimate of its light before the solve
    # (B / e); without that, a chair's wheel underside 1.5 cm above the floor came out 25 %
    # brighter in the localised bake (3 seeds), farther from HIERARCHICAL's
    exposed = np.concatenate([scene.fixed_emitters()[src], np.zeros(len(v_tri), bool)])
    H = Hierarchy(root_tri, root_rho, np.pi * root_Le, weight, exposed)
    occ_tri = scene.triangles[scene.occluder & ~degenerate]
    occ = Occluders(occ_tri) if occluders is None else occluders
    rays0 = occ.rays
    extent = 1.0 / Occluders.unit_box(occ_tri)[1]   # the scene's own, shared occluders or not
    a_recv = float(root_area[receiver].sum())
    if a_recv <= 0:
        raise SolverError("nothing to bake: the baked objects have no area")
    analytic = np.flatnonzero(L.kind != AREA)
    # the scene's light (W, max channel): emitting roots plus the analytic lights
    phi = float(((np.pi * root_Le * root_area[:, None]).sum(0)
                 + power(L, a_recv)[analytic].sum(0)).max())
    b_ref = phi / a_recv
    a_ref = a_recv
    if reference is not None:
        b_ref, a_ref = reference.b_ref, reference.area
    if not b_ref > 0:
        raise SolverError("the lights and emitters of the scene emit no light")
    eps = settings.bf_epsilon * b_ref
    ref = Refiner(H=H, occ=occ, rng=np.random.default_rng(settings.seed), eps=eps,
                  min_area=settings.min_area * a_ref, plane_tol=PLANE_TOL * extent,
                  shadow_rays=settings.shadow_rays, light_samples=settings.light_samples,
                  tick=tick, memory_budget=settings.memory_budget_mb * 2 ** 20,
                  threads=max(1, int(settings.threads)))

    recv_roots = np.flatnonzero(receiver)
    emit_roots = np.flatnonzero(root_Le.max(1) > 0)
    linked_src = np.zeros(nr, bool)
    linked_src[emit_roots] = True
    tick("link", 0.0, "linking emitters")
    ref.refine_pairs(*ref.root_pairs(recv_roots, emit_roots))
    Hd_elems = np.zeros((H.n, 3))
    if len(analytic):
        pl = np.repeat(recv_roots, len(analytic))
        ll = np.tile(analytic, len(recv_roots))
        Hd_elems = ref.refine_lights(L, pl, ll)
    clock.lap("link")

    def pad(a):
        return np.concatenate([a, np.zeros((H.n - len(a), 3))])

    # the solves between refinement passes are part of the refinement (its progress)
    n_passes = settings.multigrid_passes + LAZY_LINK_PASSES
    Ht, iters, resid = solve_system(H, ref.links, pad(Hd_elems), settings.residual_tolerance,
                                    settings.max_iterations,
                                    tick.within("link", 0.5 / (n_passes + 1), "gathering: "))
    total_iters = iters
    clock.lap("solve")
    # Multigrid passes re-refine the links against the solved B (§3.6); lazy linking (§3.4)
    # goes on until no root has newly become a bright source — a ceiling lit only by
    # bounced light is dark after pass 0 and becomes bright one bounce later.
    root_src = np.concatenate([src, np.full(len(v_tri), -1, np.int64)])
    root_lit = np.zeros(nr)
    if lit is not None:
        root_lit[root_src >= 0] = np.asarray(lit, float)[root_src[root_src >= 0]]
    for it in range(n_passes):
        # relative accuracy where it is dark: a dim receiver's errors weigh up to
        # 1 / DIM_FLOOR times more (the eye, and a per-vertex comparison, see ratios)
        E = _mean_irradiance(H, Ht) + root_lit[H.root]
        H.boost = 1.0 / np.clip(E / b_ref, DIM_FLOOR, 1.0)
        tick("link", (it + 1) / (n_passes + 1), f"re-refining, pass {it + 1}")
        if it < settings.multigrid_passes:
            p, q = ref.rerefine(eps)
        else:
            p = q = np.zeros(0, np.int64)
        new_src = np.flatnonzero((H.B[:nr].max(1) > settings.link_eps * b_ref) & ~linked_src)
        if len(p) == 0 and len(new_src) == 0:
            break
        linked_src[new_src] = True
        p2, q2, code2 = ref.root_pairs(recv_roots, new_src)
        ref.refine_pairs(np.concatenate([p, p2]), np.concatenate([q, q2]),
                         np.concatenate([ref.facing(p, q), code2]))
        clock.lap("link")
        Ht, iters, resid = solve_system(
            H, ref.links, pad(Hd_elems), settings.residual_tolerance, settings.max_iterations,
            tick.within("link", (it + 1.5) / (n_passes + 1), f"pass {it + 1}, gathering: "))
        total_iters += iters
        clock.lap("solve")

    gather = FinalGather(H, ref.links, L, occ, settings.shadow_rays, settings.light_samples,
                         settings.seed, tick, threads=max(1, int(settings.threads)),
                         bright=eps)
    if settings.leaf_gather:
        tick("solve", 0.0, "gathering at the leaves")
        Ht, iters, resid = _leaf_gather(H, gather, settings, tick, pad(Hd_elems))
        total_iters += iters
        clock.lap("solve")

    report.counts.update(input_triangles=n_in, degenerate_triangles=int(degenerate.sum()),
                         roots=nr, regions=int(roots.n_regions), elements=int(H.n),
                         leaves=int((H.first_child < 0).sum()), links=len(ref.links),
                         rays=int(occ.rays - rays0), iterations=int(total_iters),
                         residual=float(resid), max_level=int(H.level.max()))
    if ref.capped:
        report.notes.append("refinement capped by the memory budget")
    report.counts["refinement_capped"] = bool(ref.capped)
    return Solution(scene=scene, hierarchy=H, Ht=Ht, gather=gather, links=ref.links,
                    corner_root=corner_root, corner_bary=corner_bary, degenerate=degenerate,
                    root_rho=root_rho, root_Le=root_Le,
                    root_region=root_region,
                    root_source=root_src, report=report.as_dict())
