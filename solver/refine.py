"""Refinement as a wavefront of candidate pairs (thesis §3.3, §3.4, §3.6).

A wavefront is two index arrays: receivers ``p`` and sources ``q`` (element rows), or
receivers and analytic lights. One step evaluates the whole batch:

1. facing test (:func:`form_factors.facing`) — pairs that cannot exchange light are dropped;
2. the oracle, from exact unoccluded point-to-triangle form factors at the receiver's centre
   and (inset) corners — the source clipped to each point's hemisphere for PARTIAL pairs,
   the fix of §3.3 / Figure 3.6: their variation (how badly a constant link misrepresents
   the receiver) and the source's size relative to its distance (how much the source's own
   radiosity may vary), each times the source's radiosity and the receiver's weight:
   ``err = w_p B_q max(F_max - F_min, F_pq min(1, A_q / (pi r^2)))`` (BF refinement).
   A pair whose error is under eps with every form factor at its bound over the receiver
   (:func:`form_factors.point_to_triangle_bound`, a few dot products) is accepted
   first, with its centre's form factor only; its link is marked ``bound`` and
   :meth:`Refiner.rerefine` computes the exact variation once the bound no longer holds;
3. pairs under ``eps`` (or with both elements at the minimum area) get K jittered shadow
   rays -- a dim pair, bringing its receiver less than ``eps`` (:data:`DIM_LINK`), K
   times that fraction, at least one (on a 16-office floor's cluster solve: 2.7 -> 1.1 s
   of link form factors, and a 4-office floor's solves 5.5 -> 2.7 M samples once pairs
   with a partly enclosed end were let in); one bringing less than ROULETTE x
   eps first plays Russian roulette (:meth:`Refiner.roulette`: it survives with a
   probability in proportion to its light -- for a near pair, its light's bound -- and
   carries the inverse as its weight; a pair accepted on its bound whose bound is under
   ROULETTE x eps plays it on the bound first, before its exact form factor,
   :meth:`Refiner._pre_roulette`). A
   partly visible pair whose shadow error ``w_p B_q F 2 min(v, 1 - v)`` is over ``eps``
   is refined too (shadow edges), the others become links with the ray-cast form factor;
4. the rest split the element responsible (the receiver when its variation dominates, the
   source otherwise, the larger on shadow edges; never one at the minimum area) — all
   splits of a step in one batch — and their child pairs form the next wavefront.

Links are kept as arrays (:class:`Links`) whose ``kernel`` is the error per unit source
radiosity, so re-refinement after a solve (multigridding) can re-test them cheaply.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import Cancelled
from .form_factors import (FULL, NONE, PARTIAL, facing, facing_grid,
                           point_to_clipped_triangle, point_to_triangle,
                           point_to_triangle_bound)
from .geometry import points_at, sample_bary, sample_bary_pairs
from .hierarchy import Hierarchy
from .lights import shadowed_irradiance
from .parallel import ordered_map
from .scene import Lights
from .visibility import Occluders

ORACLE_INSET = 0.9    # oracle points: the receiver's corners moved 10 % towards its centre
RECIPROCITY_NEAR = 0.5  # receivers with radius > this x the distance: reciprocity checked
CHUNK = 1 << 17       # pairs evaluated per array step
PIECE = 1 << 13       # pairs per shadow-ray batch (the unit of work of a worker thread)
ORACLE_SPLIT = 1 << 12  # pairs per worker thread, at least, when the oracle is split
NEAR_RATIO = 0.05     # a link is "near" when A_q > NEAR_RATIO pi r^2 ...
NEAR_FACTOR = 4       # ... and gets this many times the shadow rays
DIM_LINK = 1.0        # links bringing less than this x eps get fewer samples (at least one)
KNOWN_RAYS = 4        # a link's V says "wholly visible / hidden" from this many rays (or K)
ROULETTE = 1.0 / 32   # links bringing less than this x eps survive with probability in
                      # proportion to their light (and carry 1 / that probability) ...
MAX_GAIN = 1.0 / 64   # ... at least their gain rho F / e over this, and only pairs at least
ROULETTE_FAR = 3.0    # this many times their radii's sum apart play
RAY_BYTES = 160       # working memory per shadow ray of a batch: 2 points (x, y), the form
                      # factor, visibility and embree's float32 ray/hit records
CONTACT_LEVELS = 2    # levels below the minimum area for elements along a contact line


def _survival(light: np.ndarray, gain: np.ndarray, e0: np.ndarray, e1: np.ndarray,
              lim: float) -> np.ndarray:
    """(k,) a roulette pair's survival probability (:meth:`Refiner.roulette`): its light
    (corrected from its source's exposure before the probe, e0, to after, e1) over
    ``lim``, at least its gain rho F / e1 over MAX_GAIN, at most 1."""
    return np.minimum(1.0, np.maximum(light * e0 / e1 / lim, gain / e1 / MAX_GAIN))


def bf_error(w: np.ndarray, wb: np.ndarray, e: np.ndarray, brange: np.ndarray,
             kernel: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(k,) the oracle's error of pairs or links from the source's side: ``w`` the
    receiver's weight (x boost), ``wb`` that times what the source's exposed part
    radiates (B / e), ``e`` the source's exposure, ``brange`` the spread of its solved
    radiosity, ``kernel`` the form factor's variation term, ``F`` the form factor:
    ``wb (kernel + 2 F min(e, 1 - e)) + w F brange`` -- its size or variation, the part
    of it inside a closed object being uncertain, and its own radiosity's spread."""
    return wb * (kernel + 2.0 * F * np.minimum(e, 1.0 - e)) + w * F * brange


def ray_counts(budget: np.ndarray) -> np.ndarray:
    """Shadow rays per pair from a (fractional) budget: the nearest power of two, at least
    one (few distinct counts, so the pairs trace in a few array batches)."""
    return np.exp2(np.round(np.log2(np.maximum(budget, 1.0)))).astype(np.int64)


@dataclass
class Links:
    """The links, one row each: receiver and source element rows, the form factor F (with
    visibility), the oracle's kernel error (per unit source radiosity), the visibility
    V in [0, 1] the link's shadow rays found (F = W V x the unoccluded form factor; NaN
    for a dim link, whose few rays cannot tell) and the weight W >= 1 of a link that
    survived the roulette of negligible links (1 / its survival probability; F includes
    it, the kernel does not, a gather that evaluates the link again multiplies by it).
    ``bound``: the link was accepted on the bound of its form factor, without the exact
    oracle; its kernel holds its shadow term only, and :meth:`Refiner.rerefine` adds the
    bound, or the exact variation where the bound no longer suffices."""

    FIELDS = ("recv", "src", "F", "kernel", "V", "W", "bound")
    recv: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    src: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    F: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kernel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    V: np.ndarray = field(default_factory=lambda: np.zeros(0))
    W: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bound: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    def __post_init__(self) -> None:
        if len(self.W) != len(self.recv):
            self.W = np.ones(len(self.recv))
        if len(self.bound) != len(self.recv):
            self.bound = np.zeros(len(self.recv), bool)

    def __len__(self) -> int:
        return len(self.recv)

    def extend(self, **rows) -> None:
        for f in self.FIELDS:
            setattr(self, f, np.concatenate([getattr(self, f), rows[f]]))

    def take(self, keep: np.ndarray) -> None:
        for f in self.FIELDS:
            setattr(self, f, getattr(self, f)[keep])

    def nbytes(self) -> int:
        return sum(getattr(self, f).nbytes for f in self.FIELDS)


@dataclass
class Refiner:
    H: Hierarchy
    occ: Occluders
    rng: np.random.Generator
    eps: float            # absolute BF threshold (W/m^2)
    min_area: float       # absolute minimum element area (m^2)
    plane_tol: float      # plane thickness for the facing test (m)
    shadow_rays: int
    light_samples: int
    tick: Callable[[str], None]
    memory_budget: float = np.inf   # bytes for elements + links + one batch of rays
    capped: bool = False            # set once the budget was reached: no more subdivision
    ray_bytes: int = 0              # the current batch's shadow-ray working memory
    links: Links = field(default_factory=Links)
    threads: int = 1                # worker threads for shadow-ray batches (solver.parallel)

    # -- patch to patch ------------------------------------------------------------------
    def refine_pairs(self, p: np.ndarray, q: np.ndarray, code: np.ndarray | None = None
                     ) -> None:
        """Refine candidate pairs to links (appended to self.links); ``code``: their
        :func:`facing` codes when known (:meth:`root_pairs`)."""
        while len(p):
            self.tick("link")
            nxt_p, nxt_q = [], []
            for s in range(0, len(p), CHUNK):
                a, b = self._step(p[s:s + CHUNK], q[s:s + CHUNK],
                                  None if code is None else code[s:s + CHUNK])
                nxt_p.append(a)
                nxt_q.append(b)
            p, q, code = np.concatenate(nxt_p), np.concatenate(nxt_q), None

    def facing(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(k,) :func:`facing` codes of the pairs."""
        H = self.H
        return facing(H.tri[p], H.normal[p], H.centre[p], H.tri[q], H.normal[q], H.centre[q],
                      self.plane_tol)

    def root_pairs(self, recv: np.ndarray, src: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairs (p, q, facing code) of every receiver row with every source row that
        face each other, receiver-major, for :meth:`refine_pairs`."""
        H = self.H
        i, j, code = facing_grid(H.tri[recv], H.normal[recv], H.centre[recv], H.tri[src],
                                 H.normal[src], H.centre[src], self.plane_tol)
        p, q = recv[i], src[j]
        keep = p != q
        return p[keep], q[keep], code[keep]

    def memory_estimate(self) -> int:
        """Bytes the refinement holds: elements, links and the current batch's rays."""
        return int(self.H.nbytes() + self.links.nbytes() + self.ray_bytes)

    def _over_budget(self) -> bool:
        """True once the memory estimate reached the budget. From then on no element is
        subdivided (every pair is treated as at the minimum area and becomes a link), so
        the solve finishes with what it has; ``capped`` tells the report."""
        if not self.capped and self.memory_estimate() > self.memory_budget:
            self.capped = True
        return self.capped

    def at_min_area(self, rows: np.ndarray) -> np.ndarray:
        """(k,) bool: the element rows may not be subdivided further. An element partly
        inside a closed object (the floor along a box's foot, probed) may go
        :data:`CONTACT_LEVELS` levels below the minimum area: its radiosity changes
        fastest there and sets the contact line's value, and such elements form lines,
        so their count grows only as 2^levels."""
        H = self.H
        e = H.exposed_fraction(rows)
        contact = H.probed[rows] & (e > 0.0) & (e < 1.0)
        return H.area[rows] <= self.min_area * np.where(contact, 0.25 ** CONTACT_LEVELS, 1.0)

    def _step(self, p: np.ndarray, q: np.ndarray, code: np.ndarray | None
              ) -> tuple[np.ndarray, np.ndarray]:
        H = self.H
        if code is None:
            code = self.facing(p, q)
        keep = (code != NONE) & (p != q)
        p, q, code = p[keep], q[keep], code[keep]
        if len(p) == 0:
            return p, q
        w = H.weight[p] * H.boost[p]
        # what the source's exposed part radiates (a floor element mostly under a box has
        # a small mean B, but its sliver at the box's foot is as bright as the floor)
        e_exp = H.exposure[q]
        wb = w * H.B[q].max(1) / e_exp
        # a pair whose error is under eps even with the bound of its form factor for
        # every term below is accepted without the exact oracle at 4 points (on an
        # office's solve 69 % of the pairs): its centre's form factor gives its light
        Fb = self._bound(p, q)
        sure = bf_error(w, wb, e_exp, H.Brange[q], Fb, Fb) <= self.eps
        # the Russian roulette (:meth:`roulette`) that a sure pair whose bound brings
        # its receiver less than ROULETTE x eps will play, first on that bound: one that
        # loses there loses on its estimate too, and needs no exact form factor (on an
        # office's solve ~40 % of the pairs; a coupling round's ~80 %)
        u, e_before = self._pre_roulette(p, q, wb, Fb, sure)
        stay = ~(u > 1.0)
        if not stay.all():
            p, q, code, w, wb, e_exp, Fb, sure, u, e_before = (
                a[stay] for a in (p, q, code, w, wb, e_exp, Fb, sure, u, e_before))
        F4 = np.empty((len(p), 4))
        F4[~sure] = self._oracle(p[~sure], q[~sure], code[~sure])
        F4[sure] = self._oracle(p[sure], q[sure], code[sure], 1)  # in all 4 columns: the
        # sure pairs' mean form factor (their light) is the centre's, their variation 0
        Fc = F4[:, 0]
        # (the sure pairs' are not needed: their errors are 0 and their kernels the
        # shadow's; a near one's reciprocity check was an oracle run the other way)
        var, src_term = np.zeros(len(p)), np.zeros(len(p))
        ns = np.flatnonzero(~sure)
        var[ns], src_term[ns] = self._variation(p[ns], q[ns], code[ns], F4[ns])
        # the receiver's variation (how badly a constant link misrepresents it); the
        # source's own (its size for its distance, the spread of its solved radiosity
        # once known) and, for a source partly inside a closed object (a floor element
        # under a box's edge), that it radiates from an uncertain part of itself
        e_recv = np.where(sure, 0.0, wb * var)
        e_src = np.where(sure, 0.0, bf_error(w, wb, e_exp, H.Brange[q], src_term, Fc))
        min_p, min_q = self.at_min_area(p), self.at_min_area(q)
        self.ray_bytes = len(p) * self.shadow_rays * NEAR_FACTOR * RAY_BYTES
        if self._over_budget():
            min_p = min_q = np.ones(len(p), bool)
        floor = min_p & min_q
        ok = (np.maximum(e_recv, e_src) <= self.eps) | floor

        # the pairs the oracle accepts, less the negligible ones the roulette drops
        oi = np.flatnonzero(ok)
        Fm = F4.mean(1)[oi]
        light = wb[oi] * Fm
        rho_p = H.rho[p[oi]].max(1)
        W = self.roulette(p[oi], q[oi], code[oi], light, rho_p * Fm, wb[oi] * Fb[oi],
                          rho_p * Fb[oi], u[oi], e_before[oi])
        dropped, live = oi[W == 0], W > 0
        oi, light, W = oi[live], light[live], W[live]
        # shadow rays for the others
        F, Fu, K = self.link_form_factors(p[oi], q[oi], code[oi], light * W)
        v = np.divide(F, Fu, out=np.zeros_like(F), where=Fu > 0)
        shadow = 2.0 * np.minimum(v, 1.0 - v) * Fu
        # a survivor's own error (not its weight's) decides: splitting or re-refining it
        # would roll its children again without the weight it already stands for
        redo = (wb[oi] * shadow > self.eps) & ~floor[oi]
        acc = oi[~redo]
        W = W[~redo]
        kernel = np.where(sure[acc], shadow[~redo],
                          np.maximum(np.maximum(var, src_term)[acc], shadow[~redo]))
        # a dim link's few rays cannot say that its source is wholly visible or hidden
        V = np.where(K >= min(KNOWN_RAYS, self.shadow_rays), v, np.nan)[~redo]
        self.links.extend(recv=p[acc], src=q[acc], F=F[~redo] * W, kernel=kernel, V=V, W=W,
                          bound=sure[acc])

        rest = np.ones(len(p), bool)
        rest[acc] = False
        rest[dropped] = False
        shadow_split = np.zeros(len(p), bool)
        shadow_split[oi[redo]] = True
        # who splits: receiver when its variation dominates, source otherwise, the larger
        # element on shadow edges; never an element at the minimum area
        split_p = np.where(shadow_split, H.area[p] >= H.area[q], e_recv >= e_src)
        split_p = np.where(min_p, False, np.where(min_q, True, split_p))
        sp = rest & split_p
        sq = rest & ~split_p
        H.ensure_children(np.concatenate([p[sp], q[sq]]))
        kp = H.children(p[sp])
        kq = H.children(q[sq])
        new_p = np.concatenate([kp.ravel(), np.repeat(p[sq], 4)])
        new_q = np.concatenate([np.repeat(q[sp], 4), kq.ravel()])
        return new_p, new_q

    def _bound(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(k,) a bound on the form factor from every point of receiver p to source q."""
        H = self.H
        return point_to_triangle_bound(H.centre[p], H.normal[p], H.centre[q], H.radius[q],
                                       H.area[q], H.normal[q], H.radius[p])

    def _oracle(self, p: np.ndarray, q: np.ndarray, code: np.ndarray, points: int = 4
                ) -> np.ndarray:
        """(k, points) exact unoccluded form factors from the receiver's centre and
        (slightly inset) corners to the source, the source clipped to the point's
        hemisphere for PARTIAL pairs (the disk estimate is far off for large, near
        sources); ``points``: the centre's only with 1. A large set is split over the
        worker threads (pure array work, no rays: numpy runs it without the GIL, and the
        result is the same however it is split)."""
        parts = min(self.threads, len(p) // ORACLE_SPLIT)
        if parts < 2:
            return self._oracle_part(p, q, code, points)
        cut = np.linspace(0, len(p), parts + 1).astype(np.int64)
        return np.concatenate(list(ordered_map(
            lambda s: self._oracle_part(p[s], q[s], code[s], points),
            [slice(a, b) for a, b in zip(cut[:-1], cut[1:])], parts, fork=False)))

    def _oracle_part(self, p: np.ndarray, q: np.ndarray, code: np.ndarray, points: int
                     ) -> np.ndarray:
        H = self.H
        cp = H.centre[p][:, None]
        pts = np.concatenate([cp, cp + ORACLE_INSET * (H.tri[p] - cp)], 1)[:, :points]
        F4 = np.empty((len(p), points))
        part = code == PARTIAL
        F4[~part] = point_to_triangle(pts[~part], H.normal[p[~part]], H.tri[q[~part]])
        F4[part] = point_to_clipped_triangle(pts[part], H.normal[p[part]], H.tri[q[part]],
                                             H.normal[q[part]])
        return F4

    def _variation(self, p: np.ndarray, q: np.ndarray, code: np.ndarray, F4: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """(k,) each, per unit source radiosity: the form factor's variation over the
        receiver, and the source's size term (its centre's form factor times its area
        over pi r^2).

        The variation is the oracle's spread over its points or, for a receiver large
        for its distance to the source (radius over RECIPROCITY_NEAR x that distance),
        the disagreement with reciprocity if larger: ``|F_qp A_q / A_p - F_pq|``, F_qp
        the oracle run from the source's points to the receiver, where the source is the
        smaller (sampling the smaller element and integrating the larger exactly is the
        better estimate; the other way the reverse one is the worse and would only split
        what needs no splitting). A source small and near for the receiver's size lies
        between its points, which all see it faintly or not at all: a 1 m emitter 1.3 cm above a 1.2 m floor root had its quarters linked at
        the root with a spread of 0.004 where F_pq is 0.17, the floor under its edge was
        never split and received 13.8 W of the 10 W emitted (exactly 9.985 W). From the
        source's side the receiver is a large, near triangle, which the contour integral
        takes exactly. Far pairs need not: their oracle points see the source alike."""
        H = self.H
        d = H.centre[q] - H.centre[p]
        r2 = (d * d).sum(1)
        src_term = F4[:, 0] * np.minimum(1.0, H.area[q] / (np.pi * np.maximum(r2, 1e-300)))
        var = F4.max(1) - F4.min(1)
        near = np.flatnonzero((H.radius[p] ** 2 > RECIPROCITY_NEAR ** 2 * r2)
                              & (H.area[q] < H.area[p]))
        if len(near) and F4.shape[1] > 1:
            pn, qn = p[near], q[near]
            Fqp = self._oracle(qn, pn, code[near]).mean(1)
            var[near] = np.maximum(var[near],
                                   np.abs(Fqp * H.area[qn] / H.area[pn] - F4[near].mean(1)))
        return var, src_term

    def _pre_roulette(self, p: np.ndarray, q: np.ndarray, wb: np.ndarray, Fb: np.ndarray,
                      sure: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The roulette's draws (k,) for the sure pairs whose bound light ``wb Fb`` is
        under ROULETTE x eps -- all of them play it, whatever their estimate --, and
        their sources' exposures before they were probed here (k,); NaN for the other
        pairs. A draw is > 1 where the pair loses with its bound's probability, which is
        at least its estimate's; the others' draws decide in :meth:`roulette`, so every
        pair survives with its estimate's probability, at either stage."""
        u, e_before = np.full(len(p), np.nan), np.full(len(p), np.nan)
        lim = ROULETTE * self.eps
        pre = np.flatnonzero(sure & (wb * Fb < lim))
        if len(pre) == 0:
            return u, e_before
        e0, e1 = self._probe_sources(q[pre])
        prob = _survival(wb[pre] * Fb[pre], self.H.rho[p[pre]].max(1) * Fb[pre], e0, e1, lim)
        up = self.rng.random(len(pre))
        u[pre] = np.where(up < prob, up, 2.0)
        e_before[pre] = e0
        return u, e_before

    def roulette(self, p: np.ndarray, q: np.ndarray, code: np.ndarray, light: np.ndarray,
                 gain: np.ndarray, light_max: np.ndarray, gain_max: np.ndarray,
                 u: np.ndarray | None = None, e_before: np.ndarray | None = None
                 ) -> np.ndarray:
        """Russian roulette on negligible links: (k,) weights, 0 for a pair dropped, 1 / its
        survival probability for a survivor, 1 for the others.

        A pair the oracle accepts whose light (``light``: its estimate, weighted as eps
        is) is under ROULETTE x eps survives with probability light / (ROULETTE x eps)
        and then carries 1 / that probability, so the light it stands for is kept in
        expectation (the thesis's lazy linking, §3.4, drops such pairs and their light).
        The noise this adds to a receiver is at most sqrt(ROULETTE x eps x the light of
        its roulette pairs). On a 16-office floor's cluster solve 83 % of the links
        brought less than 0.01 eps, 0.8 % of the light together, and each cost its
        shadow rays and a form factor in the leaves' gather and at every output point.

        - The probability is at least the gain rho_p F / e_q (``gain``: rho_p F; e_q the
          source's exposure, probed here) over MAX_GAIN: no survivor passes on more than
          MAX_GAIN of its source's mean radiosity, so none feeds back into the iteration.
        - Wholly facing pairs ROULETTE_FAR times their radii's sum apart play on the
          oracle's estimate; the others (near, or straddling a plane), whose estimate is
          not trustworthy, on their bound (``light_max``, ``gain_max``: light and gain
          with the form factor's bound over the receiver), and only while that is under
          ROULETTE x eps: the gathers evaluate a survivor again at every point of its
          receiver, times its weight, and no point may then receive more than ROULETTE
          x eps from it (a floor root reaching to a chair's wheel made single vertices
          spike when such pairs played on the estimate; at MEDIUM the chair's per-vertex
          RMS against the solve without roulette was 9.8 %, with the far rule alone
          2.7 %, below the 2.9 % between two seeds -- both measured before
          :func:`sample_visibility`'s rule for inside points).
        - The gathers do not descend to a survivor's source's children for its weighted
          light (:meth:`FinalGather.transfer`): the links it stands for would not.

        ``u``, ``e_before`` (k,): a pair's draw and its source's exposure before the
        probe, where :meth:`_pre_roulette` made them (NaN: not)."""
        H = self.H
        W = np.ones(len(p))
        lim = ROULETTE * self.eps
        c = np.flatnonzero(light < lim)
        if len(c) == 0:
            return W
        # far apart for both sizes: every receiver point then sees the source within a
        # factor (FAR / (FAR - 1))^2 of the mean, so a survivor's weight cannot make one
        # output point's value spike (a floor's root reaching to a chair's wheel)
        r = np.sqrt(((H.centre[q[c]] - H.centre[p[c]]) ** 2).sum(1))
        far = (code[c] == FULL) & (r >= ROULETTE_FAR * (H.radius[p[c]] + H.radius[q[c]]))
        light, gain = np.where(far, light[c], light_max[c]), np.where(far, gain[c], gain_max[c])
        keep = light < lim
        c, light, gain = c[keep], light[keep], gain[keep]
        e0, e1 = self._probe_sources(q[c])
        if e_before is not None:
            e0 = np.where(np.isnan(e_before[c]), e0, e_before[c])
        prob = _survival(light, gain, e0, e1, lim)
        draw = self.rng.random(len(c))
        if u is not None:
            draw = np.where(np.isnan(u[c]), draw, u[c])
        W[c] = np.where(draw < prob, 1.0 / np.maximum(prob, 1e-300), 0.0)
        return W

    def _probe_sources(self, q: np.ndarray, p: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Probe the exposure of the sources q (and receivers p) not probed yet, here on
        the calling thread (it writes H). Returns the sources' exposures (k,) before and
        after, at least :attr:`Hierarchy.MIN_EXPOSURE`: a light the oracle estimated
        before the probe (taking an unprobed source for wholly exposed, where a partly
        enclosed one radiates B / e) is that light x e_before / e_after."""
        H = self.H
        e0 = np.maximum(H.exposed_fraction(q), H.MIN_EXPOSURE)
        H.probe_exposure(q if p is None else np.concatenate([p, q]), self.occ, self.rng)
        e1 = np.maximum(H.exposed_fraction(q), H.MIN_EXPOSURE)
        return e0, e1

    def link_form_factors(self, p: np.ndarray, q: np.ndarray, code: np.ndarray,
                          light: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Form factors of pairs with and without visibility, and the samples each took,
        (k,) each.

        K jittered point pairs per link, one shadow ray each. The exact point-to-triangle
        form factor (the source clipped to the point's hemisphere for PARTIAL pairs) is
        averaged over the receiver points, each times its ray's visibility. Near pairs (the source
        large for its distance, e.g. elements touching at a room's corner) get NEAR_FACTOR
        times the samples, since the receiver integrand varies most there."""
        H = self.H
        F, Fu = np.zeros(len(p)), np.zeros(len(p))
        if len(p) == 0:
            return F, Fu, np.zeros(0, np.int64)
        r2 = ((H.centre[q] - H.centre[p]) ** 2).sum(1)
        near = H.area[q] > NEAR_RATIO * np.pi * r2
        K = np.where(near, self.shadow_rays * NEAR_FACTOR, self.shadow_rays)
        e0, e1 = self._probe_sources(q, p)
        if light is not None:
            # a link bringing its receiver less than the BF threshold (``light``: the
            # oracle's estimate, weighted as eps is) gets samples in proportion, at least
            # one: its visibility noise is (light)^2 V (1 - V) / samples, so no dim link's
            # share of the noise exceeds a bright one's (as the final gather's DIM_PAIR).
            # (a partly enclosed source's light as its probe found it)
            light = light * e0 / e1
            K = np.minimum(K, ray_counts(K * np.minimum(1.0, light / (DIM_LINK * self.eps))))
        # pieces of a fixed size, each with its own generator drawn here in order: the
        # result does not depend on how many threads evaluate them
        jobs = []
        for k in np.flatnonzero(np.bincount(K))[::-1]:   # np.unique sorts, 30x slower
            i = np.flatnonzero(K == k)
            jobs += [(i[s:s + PIECE], int(k)) for s in range(0, len(i), PIECE)]
        seeds = self.rng.integers(1 << 62, size=len(jobs))

        def piece(job):
            (i, K), seed = job
            pi_, qi = p[i], q[i]
            bp, bq = sample_bary_pairs(len(i), K, np.random.default_rng(seed))
            x, y = points_at(H.tri[pi_], bp), points_at(H.tri[qi], bq)
            f = np.zeros(x.shape[:2])
            full = code[i] == FULL
            f[full] = point_to_triangle(x[full], H.normal[pi_[full]], H.tri[qi[full]]) / K
            f[~full] = point_to_clipped_triangle(x[~full], H.normal[pi_[~full]],
                                                 H.tri[qi[~full]], H.normal[qi[~full]]) / K
            vis, ahead = sample_visibility(H, self.occ, qi, x, H.normal[pi_], y, f > 0)
            # a sample whose source point lies behind its receiver point's plane says
            # nothing of that point's visibility: it takes the mean of the samples ahead
            # (counting only those -- the point's form factor with the visibility of
            # the points ahead of it -- made a receiver straddling the source's plane
            # take the form factor of its few points ahead, up to K times its mean: gains
            # of 2 and an office cluster's solve at the iteration cap)
            v_ahead = vis.sum(1) / np.maximum(ahead.sum(1), 1)
            return i, (f * vis).sum(1) + (f * ~ahead).sum(1) * v_ahead, f.sum(1)

        for i, Fi, Fui in ordered_map(piece, zip(jobs, seeds), self.threads, occ=self.occ):
            F[i], Fu[i] = Fi, Fui
        return F, Fu, K

    def rerefine(self, eps: float) -> tuple[np.ndarray, np.ndarray]:
        """Multigridding (§3.6): links whose error under the current B exceeds eps are
        removed and returned as candidate pairs for :meth:`refine_pairs`."""
        H, L = self.H, self.links
        e_exp = H.exposure[L.src]
        F = L.F / L.W      # a roulette survivor's own error, as in _step
        w, Bq = H.weight[L.recv] * H.boost[L.recv], H.B[L.src].max(1) / e_exp

        def error(kernel):
            return bf_error(w, w * Bq, e_exp, H.Brange[L.src], kernel, F)

        # a link accepted on its bound: the bound again, and where that no longer
        # suffices the exact oracle, as _step would have computed it
        b = np.flatnonzero(L.bound)
        kernel = L.kernel.copy()
        kernel[b] = np.maximum(kernel[b], self._bound(L.recv[b], L.src[b]))
        b = b[error(kernel)[b] > eps]
        if len(b):
            p, q = L.recv[b], L.src[b]
            code = self.facing(p, q)
            var, src_term = self._variation(p, q, code, self._oracle(p, q, code))
            L.kernel[b] = kernel[b] = np.maximum(L.kernel[b], np.maximum(var, src_term))
            L.bound[b] = False
        err = error(kernel)
        floor = self.at_min_area(L.recv) & self.at_min_area(L.src)
        redo = (err > eps) & ~floor
        p, q = L.recv[redo], L.src[redo]
        L.take(~redo)
        return p, q

    # -- analytic lights ------------------------------------------------------------------
    def _outside(self, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        """(k, K) which of the points x (k,K,3) on elements p (k,) lie outside every closed
        object: all of them on an element found wholly exposed, each one probed (a ray,
        as :meth:`Hierarchy.probe_exposure`) on the others. The elements are probed
        first."""
        H = self.H
        H.probe_exposure(p, self.occ, self.rng)
        out = np.ones(x.shape[:2], bool)
        part = np.flatnonzero(H.exposed_fraction(p) < 1.0)
        if len(part):
            out[part] = H.outside(p[part], x[part], self.occ, self.rng)
        return out

    def refine_lights(self, lights: Lights, p: np.ndarray, li: np.ndarray) -> np.ndarray:
        """Direct irradiance (n,3) from point, spot and sun lights, stored on the elements
        where the light's variation over the element (shadow edges included) is under eps.

        As every element's gathered irradiance, it is its exposed part's: the mean over
        the sample points outside closed objects (:meth:`_outside`). Averaged with the
        points under a box, a floor element at the box's foot had e times its light and
        its radiosity e^2 times (B = e rho H); with all its points under the box, none,
        and the roulette then dropped every pair with that dark source: a sunlit box's
        side lost the floor's light along its foot (a quarter of the closed form at a
        corner on the floor)."""
        H = self.H
        Hd_parts = []
        K = self.light_samples
        while len(p):
            self.tick("link")
            k = len(p)
            x = points_at(H.tri[p], sample_bary(k, K, self.rng))
            nrm = np.repeat(H.normal[p], K, 0)
            lk = np.repeat(li, K)
            Ev = shadowed_irradiance(lights, lk, x.reshape(-1, 3), nrm, self.occ,
                                     self.rng).reshape(k, K, 3)
            out = self._outside(p, x)
            n_out = out.sum(1)
            mean = (Ev * out[..., None]).sum(1) / np.maximum(n_out, 1)[:, None]
            lum = Ev.max(2)
            err = H.weight[p] * H.boost[p] * (np.where(out, lum, -np.inf).max(1)
                                              - np.where(out, lum, np.inf).min(1))
            err[n_out == 0] = 0.0
            # partly exposed, but no sample outside: its light is unknown, not 0
            blind = (n_out == 0) & (H.exposed_fraction(p) > 0)
            self.ray_bytes = k * K * RAY_BYTES
            floor = self.at_min_area(p) | self._over_budget()
            ok = ((err <= self.eps) & ~blind) | floor
            lone = np.flatnonzero(ok & blind)
            if len(lone):
                # at the minimum area: its light at a corner outside (Hierarchy.outside_corner)
                has, y = H.outside_corner(p[lone], self.occ, self.rng)
                lone = lone[has]
                mean[lone] = shadowed_irradiance(lights, li[lone], y[has], H.normal[p[lone]],
                                                 self.occ, self.rng)
            Hd_parts.append((p[ok], mean[ok]))
            sp = p[~ok]
            H.ensure_children(sp)
            p = H.children(sp).ravel()
            li = np.repeat(li[~ok], 4)
        Hd = np.zeros((H.n, 3))
        for rows, val in Hd_parts:
            np.add.at(Hd, rows, val)
        return Hd


def sample_visibility(H: Hierarchy, occ: Occluders, q: np.ndarray, x: np.ndarray,
                      nx: np.ndarray, y: np.ndarray, traced: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Shadow rays for K point pairs per row, as links and the final gather use them.

    q (k,) source rows; x, y (k,K,3) receiver and source points (x may be (k,1,3): one
    receiver point per row); nx (k,3) receiver normals;
    traced (k,K) which samples to trace (the others count as not visible).
    Returns (vis (k,K) in {0, 1}, ahead (k,K): the source point lies in front of the
    receiver point's plane). The visibility of a pair is ``sum(vis) / sum(ahead)``: source
    points behind the receiver's plane (clipped away by the form factor) are not traced
    and do not dilute it.

    A source point inside a closed object radiates nothing: the element's radiosity is
    spread over its exposed part only (Hierarchy.exposure, from its own probe rays).
    Seen from outside, the object blocks it; seen from a receiver point inside the same
    object (a desk leg's faces inside its top), it is not. So a visible point of a
    source partly inside a closed object is probed too (a ray along its normal, as
    :meth:`Hierarchy.probe_exposure`) and counts as hidden when inside. Without this a
    small element that saw such a source passed on up to 40 times its radiosity and an
    office cluster's solve diverged (residual 0.3 after 100 iterations)."""
    in_front = np.matmul(y - x, nx[:, :, None])[..., 0] > 0   # einsum is 3x slower
    go = traced & in_front
    k, K = go.shape
    every = go.all()          # (the final gather's samples, all in front of their point)
    partly = H.exposed_fraction(q) < 1.0
    if every:                 # the pairs in row order, without index arrays
        a, b = np.broadcast_to(x, y.shape).reshape(-1, 3), y.reshape(-1, 3)
        na, nq, part = np.repeat(nx, K, 0), np.repeat(H.normal[q], K, 0), np.repeat(partly, K)
    else:
        rows, cols = np.nonzero(go)
        a, b = np.broadcast_to(x, y.shape)[rows, cols], y[rows, cols]
        na, nq, part = nx[rows], H.normal[q[rows]], partly[rows]
    seen = occ.segments_visible(a, b, na, nq) > 0
    check = np.flatnonzero(seen & part)
    seen[check] = ~occ.inside(b[check], nq[check], nq[check])
    if every:
        return seen.reshape(k, K).astype(float), in_front
    vis = np.zeros((k, K))
    vis[rows, cols] = seen
    return vis, in_front


class Cancellation:
    """Polls the caller's cancel check and reports progress between batches."""

    def __init__(self, progress, cancel):
        self.progress, self.cancel = progress, cancel

    def __call__(self, phase: str, fraction: float = -1.0, message: str = "") -> None:
        if self.cancel is not None and self.cancel():
            raise Cancelled(f"cancelled during {phase}")
        if self.progress is not None and fraction >= 0:
            self.progress(phase, fraction, message)

    def within(self, phase: str, fraction: float, prefix: str):
        """A tick for work done inside another phase's step (a multigrid pass's solve, in
        the refinement): it reports ``phase`` at ``fraction``, its own message after
        ``prefix``, so that the caller's progress does not jump ahead to that work's own
        phase and stand there while the step goes on."""
        def tick(_phase: str, frac: float = -1.0, message: str = "") -> None:
            self(phase, fraction if frac >= 0 else -1.0, f"{prefix}{message}")
        return tick
