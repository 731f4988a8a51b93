"""Final gather: the solved radiosity evaluated exactly at output points.

A point on a leaf receives light through the links of its leaf and of every ancestor (the
hierarchy's form factor matrix, §3.2). Instead of the leaf's average, the final gather
re-evaluates those links *at the point*: the exact point-to-triangle form factor (the source
clipped to the point's hemisphere), times the visibility of shadow rays from the point,
times the source's solved radiosity — plus the analytic lights evaluated at the point. A
source that brings the point more than the BF threshold is replaced by its children, down
to the leaves (the link was judged from the receiver element as a whole; the point may lie
at the source's very edge, as a box's foot beside the floor element it stands on). The result
is a function of position only, so vertex colours and texels have no seams at element
boundaries and shadow edges are as sharp as the output points are dense. A point on a crease
takes the limit from inside its own surface (as Cycles' vertex bake does); a point at a
contact line (a box's side at the floor) takes the nearby source's radiosity at its foot,
where all of that source's weight for it lies, rather than the source element's mean.

Layout: the links are kept sorted by receiver (CSR: ``start``, ``count`` per element); a batch
of ``k`` points expands to ``(point, link)`` pairs through the points' ancestor paths.
"""
from __future__ import annotations

import numpy as np

from .form_factors import point_to_clipped_triangle, point_to_triangle_bound
from .geometry import child_bary, points_at, sample_bary, sample_in_front, triangle_bary
from .hierarchy import Hierarchy
from .lights import shadowed_irradiance
from .parallel import batch_rng, keyed_uniform, ordered_map
from .refine import ROULETTE, Links, ray_counts, sample_visibility
from .scene import AREA, Lights
from .visibility import Occluders

BATCH_PAIRS = 1 << 16   # (point, link) pairs per array step
EMITTER_RAYS = 4        # times the shadow rays, per point and bright emitting source
DIM_PAIR = 1.0          # pairs bringing less than this x the BF threshold get fewer rays
INSET = 1e-4            # of the way from an output point to its leaf's centre
NEAR_POINT = 0.05       # a point this close to a source (height over radius) takes the
                        # source's radiosity at its foot (FinalGather.irradiance)
NEAR_NUDGE = 1e-3       # the foot moved this much of the source's radius off a contact line
NEAR_COS = 0.5          # ... for normals this far from parallel (a wall at the floor, not a
                        # thin gap: FinalGather._near)


class FinalGather:
    def __init__(self, H: Hierarchy, links: Links, lights: Lights, occ: Occluders,
                 rays: int, light_samples: int, seed: int, tick=None, threads: int = 1,
                 *, bright: float):
        """``bright``: the solve's BF threshold (W/m^2): a pair bringing a point more gets
        more rays (an emitter) or descends to the source's children (``transfer``)."""
        self.H, self.lights, self.occ, self.tick, self.threads = H, lights, occ, tick, threads
        self.bright = bright
        self.rays, self.light_samples, self.seed = rays, light_samples, seed
        order = np.argsort(links.recv, kind="stable")
        self.src = links.src[order]
        self.V = links.V[order]
        self.W = links.W[order]    # a roulette survivor's weight (refine.Refiner.roulette)
        self.count = np.bincount(links.recv, minlength=H.n)
        self.start = np.r_[0, np.cumsum(self.count)[:-1]]
        self.analytic = np.flatnonzero(lights.kind != AREA)

    def __getstate__(self) -> dict:
        # the solve's progress callback stays where it was made (a worker process's
        # solution is evaluated again in the caller's)
        return dict(self.__dict__, tick=None)

    def leaf_of(self, root: np.ndarray, bary: np.ndarray) -> np.ndarray:
        H = self.H
        e = root.astype(np.int64).copy()
        b = bary.astype(float).copy()
        active = np.flatnonzero(H.first_child[e] >= 0)
        while len(active):
            slot, nb = child_bary(b[active])
            e[active] = H.first_child[e[active]] + slot
            b[active] = nb
            active = active[H.first_child[e[active]] >= 0]
        return e

    def points(self, root: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The gather points (k,3) of (root rows (k,), barycentrics (k,3)) and their leaves
        (k,): each point moved a hair (INSET of the way) towards its leaf's centre, so that
        a point on a crease takes the limit from inside its surface, as Cycles' vertex
        bake does, rather than seeing the adjoining wall edge-on."""
        e = self.leaf_of(root, bary)
        x = np.einsum("kc,kcx->kx", bary, self.H.tri[root])
        x += INSET * (self.H.centre[e] - x)
        return x, e

    def irradiance(self, root: np.ndarray, bary: np.ndarray, near: bool = True) -> np.ndarray:
        """Irradiance H (k,3) at points (root rows (k,), barycentrics (k,3)).

        ``near``: a point closer to a source than :data:`NEAR_POINT` times the source's
        radius (its height over the source's plane, its foot on the source: a box's side
        at the floor it stands on, the floor at the box's foot) takes that source's
        radiosity at its foot instead of the source's mean: the form factor's weight is
        then all within a few heights of the foot, and the source's radiosity varies
        over the source -- the floor under a box's dark side darkens towards the foot.
        The radiosity at the foot is its own gather there (without this rule, so one
        level deep), times the source's reflectance, plus its emission. With the
        source's mean, the DRAFT Cornell box's contact-line vertices on the boxes' dark
        sides came out up to 2x too bright against Cycles (a 3 cm floor leaf, a quarter
        of it outside the box, radiating its mean B / e of the exposed part's brighter
        end)."""
        H = self.H
        out = np.zeros((len(root), 3))
        x = self.points(root, bary)[0] if near else None
        n = H.normal[root]
        close = []

        def add(pp, q, fv):
            contrib = fv[:, None] * H.exposed_B(q)
            if near:
                hit, y = self._near(x[pp], n[pp], q)
                close.append((pp[hit], q[hit], fv[hit], y))
                contrib[hit] = 0.0
            for ch in range(3):
                out[:, ch] += np.bincount(pp, contrib[:, ch], minlength=len(root))

        direct = self.transfer(root, bary, add)
        if close:
            pp, q, fv, y = (np.concatenate(a) for a in zip(*close))
            if len(pp):
                r = H.root[q]
                E = self.irradiance(r, triangle_bary(y, H.tri[r]), near=False)
                B = H.rho[q] * E + H.Be[q]
                for ch in range(3):
                    out[:, ch] += np.bincount(pp, fv * B[:, ch], minlength=len(root))
        return out + direct

    def _near(self, x: np.ndarray, n: np.ndarray, q: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """Which (point, source) pairs are near (see :meth:`irradiance`): (m,) bool, and
        for those the foot points (h,3) on the sources, moved NEAR_NUDGE of the source's
        radius along the point's normal within the source's plane (off a contact line,
        where the foot would lie on the point's own surface's edge, half inside the
        object standing there). Reflecting sources only (an emitter's light is uniform),
        and only where the normals are at least acos(NEAR_COS) from parallel: in a thin
        gap (a chair wheel's down-facing facet at the floor) the light changes within
        the gap's height, finer than any foot a few shadow-ray offsets out can sample
        (such a foot, 1 mm out, came out lit: the facet's corner 2.62 where Cycles has
        0.05-0.15, and the floor leaf's mean gave 0.69). Smaller nudges were better on
        both measured scenes: Cornell DRAFT contact vertices 0.196 RMS at 1e-3 of the
        radius, 0.244 at 64 ray offsets; chairs x2 MEDIUM median |error| at contact
        corners 0.071 against 0.075 at 8 offsets and 0.091 at 64 (before: 0.154)."""
        H = self.H
        nq = H.normal[q]
        h = np.einsum("kx,kx->k", x - H.centre[q], nq)
        hit = ((h > 0) & (h < NEAR_POINT * H.radius[q]) & (H.rho[q].max(1) > 0)
               & (np.abs(np.einsum("kx,kx->k", n, nq)) <= NEAR_COS))
        i = np.flatnonzero(hit)
        if len(i) == 0:
            return hit, np.zeros((0, 3))
        y = x[i] - h[i, None] * nq[i]
        b = triangle_bary(y, H.tri[q[i]])
        inside = b.min(1) >= 0.0
        i, y = i[inside], y[inside]
        hit[:] = False
        hit[i] = True
        t = n[i] - np.einsum("kx,kx->k", n[i], nq[i])[:, None] * nq[i]
        tl = np.linalg.norm(t, axis=1)
        y += (NEAR_NUDGE * H.radius[q[i]] / tl)[:, None] * t   # |t| >= sin(acos(NEAR_COS))
        return hit, y

    def transfer(self, root: np.ndarray, bary: np.ndarray, sink,
                 link_visibility=False, descend=1.0, analytic=True,
                 spread: np.ndarray | None = None, phase: str = "evaluate") -> np.ndarray:
        """The final gather as weights, independent of the radiosities. For points (root
        rows (k,), barycentrics (k,3)) calls ``sink(point (m,), source element (m,), F V
        (m,))`` batch by batch -- F the exact form factor from the point times the link's
        roulette weight (:meth:`refine.Refiner.roulette`), V the visibility its shadow rays
        found; the irradiance is ``sum F V B[source] / exposure[source]`` per point -- and
        returns the direct irradiance (k,3) from the analytic lights.
        ``link_visibility``: where a link's own rays found its source wholly visible or
        wholly hidden, take that instead of tracing (for the leaves' gather inside the
        solve, not for output points, whose shadows must be sharp); a bool, or one per
        point. ``descend``: pairs that bring a point more than ``descend`` times
        ``bright`` descend to the source's children (:meth:`_descend`); inf: none.
        ``analytic``: False leaves out the analytic lights (zeros returned).
        ``spread`` (k,): an element per point (-1: none) over which the shadow rays of the
        point's pairs with an emitting source start, stratified, instead of at the point:
        the direct light's visibility is then the element's mean, as a link's own rays
        measure it (the leaves' gather: a leaf at the minimum area across a shadow edge
        must radiate its mean direct light, as the analytic lights' is, not its centre's;
        the bounced light varies slowly enough for the centre to stand for the leaf).
        ``phase``: the solve's phase its progress reports (the leaves' gather is part of
        'solve')."""
        H = self.H
        k = len(root)
        out = np.zeros((k, 3))
        if k == 0:
            return out
        reuse = np.broadcast_to(np.asarray(link_visibility, bool), (k,))
        n = H.normal[root]
        x, e = self.points(root, bary)
        # ancestor paths: (point, element) pairs, leaf first
        pt_idx, el_idx = [], []
        cur, who = e, np.arange(k)
        while len(cur):
            pt_idx.append(who)
            el_idx.append(cur)
            up = H.parent[cur]
            keep = up >= 0
            cur, who = up[keep], who[keep]
        pt_idx, el_idx = np.concatenate(pt_idx), np.concatenate(el_idx)
        c = self.count[el_idx]
        m = c > 0
        pt_idx, el_idx, c = pt_idx[m], el_idx[m], c[m]
        # expand each (point, element) to the element's links
        total = int(c.sum())
        pair_pt = np.repeat(pt_idx, c)
        offs = np.arange(total) - np.repeat(np.cumsum(c) - c, c)
        pair_link = np.repeat(self.start[el_idx], c) + offs
        K = self.rays
        # per element, once (a max over 3 columns per pair was 3 % of a cluster's solve):
        # what its exposed part radiates and its mean radiosity (brightest channel), and
        # whether it emits
        exposed_max = H.exposed_B(np.arange(H.n)).max(1)
        B_max = H.B.max(1)
        emits = H.Be.max(1) > 0
        rad = H.radius
        recv = np.repeat(np.arange(H.n), self.count)      # the links' receivers, in order
        link_odds = point_to_triangle_bound(
            H.centre[recv], H.normal[recv], H.centre[self.src], rad[self.src],
            H.area[self.src], H.normal[self.src], rx=rad[recv]
        ) * exposed_max[self.src] * self.W / (ROULETTE * self.bright)

        def batch(s):
            rng = batch_rng(self.seed, 7919, s // BATCH_PAIRS)
            pl = pair_link[s:s + BATCH_PAIRS]
            pp, q = pair_pt[s:s + BATCH_PAIRS], self.src[pl]
            # the roulette below, first on upper bounds of the form factor (the link's for
            # its whole receiver, then the point's): a pair that loses with a bound loses
            # with the exact value too, and needs no contour integral (on a 4-office
            # floor 77 % of the pairs lose, the bounds find most of them)
            u = keyed_uniform(pp * len(self.src) + pl, self.seed)
            go = np.flatnonzero(u < link_odds[pl])
            pp, q, pl, u = pp[go], q[go], pl[go], u[go]
            W = self.W[pl]
            ub = point_to_triangle_bound(x[pp], n[pp], H.centre[q], rad[q], H.area[q],
                                         H.normal[q])
            go = np.flatnonzero(u < ub * exposed_max[q] * W / (ROULETTE * self.bright))
            pp, q, pl, u, W = pp[go], q[go], pl[go], u[go], W[go]
            f = point_to_clipped_triangle(x[pp][:, None, :], n[pp], H.tri[q], H.normal[q])[:, 0]
            # shadow rays from the point itself; direct light gets more (its penumbrae are
            # what a viewer sees first) where it is bright: an emitter sending the point
            # more than ``bright`` (the refinement's BF threshold) -- a lamp three rooms
            # away gets the rays of any other source. Reusing a link's own visibility where
            # it was all or nothing was tried: 2.6 s instead of 4.4 s on the DRAFT Cornell
            # box, but the MEDIUM bake's per-vertex error rose from 6.9 % to 9.4 %
            # The other pairs get rays in proportion to what they bring, down to one, at
            # most K: a pair's shadow noise is (its light)^2 V (1 - V) / rays, so this keeps
            # every dim pair's share of the noise under the bright ones' (DRAFT Cornell:
            # 5.9 -> 3.5 M rays, the same 5.5 % RMS; MEDIUM the same 3.5 %)
            # A pair bringing the point less than ROULETTE x bright plays the links'
            # Russian roulette: it survives in proportion to its light, and its form
            # factor carries the inverse (such pairs never descend: descend >= 1). A
            # survivor -- of either roulette -- gets the rays of the light it stands for,
            # but descends as the pair would without them: on its own light (descending
            # changes the estimate near a contact; the pairs it stands for would not)
            light = f * exposed_max[q]
            prob = np.minimum(1.0, light * W / (ROULETTE * self.bright))
            live = np.flatnonzero((prob >= 1.0) | (u < prob))
            pp, q, f, pl, light, W = pp[live], q[live], f[live], pl[live], light[live], W[live]
            f = f / prob[live]
            emitter = emits[q] & (f * W * B_max[q] > self.bright)
            budget = np.where(emitter, float(K * EMITTER_RAYS),
                              K * np.minimum(1.0, f * W * exposed_max[q]
                                             / (DIM_PAIR * self.bright)))
            if np.isfinite(descend):
                pp, q, f, pl, budget = self._descend(x, n, pp, q, f, pl, budget, light,
                                                     descend * self.bright, exposed_max)
            rays = ray_counts(budget)
            # the element each pair's shadow rays start over (-1: at the point itself)
            over = None if spread is None else np.where(emits[q], spread[pp], -1)
            vis = np.zeros(len(pp))
            trace = np.ones(len(pp), bool)
            if reuse.any():
                vl = self.V[pl]
                known = ((vl == 0.0) | (vl == 1.0)) & reuse[pp]
                vis[known], trace = vl[known], ~known
            trace &= f > 0
            for r in np.flatnonzero(np.bincount(rays)):   # np.unique sorts, 30x slower
                lit = np.flatnonzero(trace & (rays == r))
                if len(lit) == 0:
                    continue
                xl, nl = x[pp[lit]], n[pp[lit]]
                y = sample_in_front(xl, nl, H.tri[q[lit]], int(r), rng)
                xa = xl[:, None]          # the point itself, for each of its r rays
                if over is not None:
                    o = over[lit]
                    s_ = np.flatnonzero(o >= 0)
                    xa = np.repeat(xa, r, 1)
                    xa[s_] = points_at(H.tri[o[s_]], sample_bary(len(s_), int(r), rng))
                v, ahead = sample_visibility(H, self.occ, q[lit], xa, nl, y,
                                             np.ones(y.shape[:2], bool))
                vis[lit] = v.sum(1) / np.maximum(ahead.sum(1), 1)
            return pp, q, f * vis * self.W[pl]

        def poll(i):
            if self.tick is not None:  # progress, and the caller's cancel check
                self.tick(phase, i * BATCH_PAIRS / max(total, 1),
                          "final gather" if phase == "evaluate" else "gathering at the leaves")

        for pp, q, fv in ordered_map(batch, range(0, total, BATCH_PAIRS), self.threads, poll,
                                     self.occ):
            sink(pp, q, fv)
        if analytic and len(self.analytic):
            out += self.direct(x, n)
        return out

    def _descend(self, x, n, pp, q, f, pl, budget, light, threshold, exposed_max):
        """Replace (point, source) pairs that bring the point more than ``threshold`` (a
        multiple of the refinement's BF threshold) by the source's children, level by
        level down to the leaves (``light`` (m,): what each pair brings, f B / e in its
        brightest channel): the link was accepted for the receiver's element, but a
        point can be much nearer the source than the element's centre (a box's foot
        beside the floor element it stands on: that element's mean radiosity is not the
        floor's at the foot; ``exposed_max`` (n,): what each element's exposed part
        radiates, brightest channel). A pair's shadow-ray ``budget`` is shared among its
        children in proportion to what each brings (so descending costs no more rays).
        Descended pairs keep their link's row in ``pl``: where its rays found the whole
        parent visible (or hidden) so are its children."""
        H = self.H
        out = []
        while True:
            big = (H.first_child[q] >= 0) & (light > threshold)
            if not big.any():
                break
            out.append((pp[~big], q[~big], f[~big], pl[~big], budget[~big]))
            pp, pl = np.repeat(pp[big], 4), np.repeat(pl[big], 4)
            parent_budget = np.repeat(budget[big], 4)
            q = (H.first_child[q[big]][:, None] + np.arange(4)).ravel()
            f = point_to_clipped_triangle(x[pp][:, None, :], n[pp], H.tri[q], H.normal[q])[:, 0]
            light = f * exposed_max[q]
            share = light.reshape(-1, 4)
            tot = share.sum(1, keepdims=True)
            share = np.where(tot > 0, share / np.where(tot > 0, tot, 1.0), 0.25).ravel()
            budget = parent_budget * share
        if not out:
            return pp, q, f, pl, budget
        out.append((pp, q, f, pl, budget))
        return tuple(np.concatenate(a) for a in zip(*out))

    def direct(self, x: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Irradiance (k,3) from the analytic lights at points x with normals n."""
        S, A = self.light_samples, self.analytic
        step = max(1, BATCH_PAIRS // (S * len(A)))

        def batch(s):
            xs, ns = x[s:s + step], n[s:s + step]
            li = np.tile(np.repeat(A, S), len(xs))
            xa = np.repeat(xs, S * len(A), 0)
            na = np.repeat(ns, S * len(A), 0)
            E = shadowed_irradiance(self.lights, li, xa, na, self.occ,
                                    batch_rng(self.seed, 7927, s // step))
            return E.reshape(len(xs), S * len(A), 3).sum(1) / S

        def poll(i):
            if self.tick is not None:
                self.tick("evaluate", i * step / max(len(x), 1), "direct light")

        parts = list(ordered_map(batch, range(0, len(x), step), self.threads, poll, self.occ))
        return np.concatenate(parts) if parts else np.zeros((0, 3))
