"""Gather and push-pull (thesis §3.5), level by level, to a residual tolerance.

One Jacobi iteration on the hierarchy:

- gather: ``G = bincount(recv, F * B[src] / e[src])`` per channel (``e`` the source's
  exposed fraction, :attr:`Hierarchy.exposure`), plus the analytic lights' direct
  irradiance ``Hd`` stored where their links ended;
- push: walk the levels top down, each element's total ``Ht = G + Ht[parent]``;
- leaves: ``B = e (Be + rho * Ht)``, ``e`` the leaf's exposed fraction: a leaf partly
  inside a closed object emits and reflects from its exposed part only (its enclosed part
  gets no light), so that ``B / e`` -- what a source radiates, above -- is what its
  exposed part does; a wholly enclosed leaf, e = 0, has B = 0;
- pull: walk the levels bottom up, each parent's B = area-weighted mean of its 4 children.

After convergence each element also gets the spread of the leaf radiosities below it
(``H.Brange``), which the refinement oracle uses: a link to a large source with a bright
spot misstates the transfer even when the form factor is accurate.

The residual is max |B_new - B| / max B over elements; iteration stops under the tolerance.
"""
from __future__ import annotations

import numpy as np

from .hierarchy import Hierarchy
from .refine import Links


def solve_system(H: Hierarchy, links: Links, Hd: np.ndarray, tolerance: float,
                 max_iterations: int, tick=None) -> tuple[np.ndarray, int, float]:
    """Iterate to convergence; updates H.B in place. Returns (Ht per element (n,3) — the
    total irradiance, valid on leaves —, iterations, final residual)."""
    n = H.n
    levels = H.levels()
    leaves = H.first_child < 0
    pulls = []
    for lev in levels[::-1]:
        par = lev[H.first_child[lev] >= 0]
        if len(par):
            kids = H.children(par)
            pulls.append((par, kids, H.area[kids] / H.area[par][:, None]))
    pushes = [(lev, H.parent[lev]) for lev in levels[1:]]
    recv, src = links.recv, links.src
    # sources radiate from their exposed part only: each link's weight on its source's B
    # is F / e[src], fixed through the iterations
    Fe = links.F / H.exposure[src]
    # ... and a leaf emits and gathers with the weight of its exposed fraction, so that
    # B / e is what its exposed part radiates (the light inside a closed object stays
    # there). Unweighted, a leaf a tenth exposed radiated ten times its reflected light
    # from that tenth; a wholly enclosed one (e = 0, divided by MIN_EXPOSURE) a hundred
    # times, and two such links both ways kept an office's sub-solve at the iteration
    # cap (residual 0.2, gains rho F / e up to 17)
    e = H.exposed_fraction()[:, None]
    Be, rho = H.Be * e, H.rho * e
    B = H.B.copy()
    Ht = np.zeros((n, 3))
    residual, it = np.inf, 0
    for it in range(1, max_iterations + 1):
        if tick is not None:
            tick("solve", min(1.0, it / max_iterations), f"iteration {it}")
        # the gather channel by channel from a contiguous column: a (links, 3) product
        # and strided bincount weights took 3x as long (the DRAFT Cornell box's four
        # systems, replayed: 0.53-0.69 s, this way 0.18-0.25 s)
        Bt = np.ascontiguousarray(B.T)
        G = Hd.copy()
        for c in range(3):
            G[:, c] += np.bincount(recv, Fe * Bt[c][src], minlength=n)
        Ht = G
        for lev, par in pushes:
            Ht[lev] += Ht[par]
        Bn = np.where(leaves[:, None], Be + rho * Ht, 0.0)
        for par, kids, w in pulls:
            Bn[par] = (Bn[kids] * w[..., None]).sum(1)
        scale = max(float(Bn.max()), 1e-300)
        residual = float(np.abs(Bn - B).max()) / scale
        B = Bn
        if residual < tolerance:
            break
    H.B = B
    H.Brange = radiosity_range(H, B, pulls)
    return Ht, it, residual


def radiosity_range(H: Hierarchy, B: np.ndarray, pulls) -> np.ndarray:
    """(n,) spread (max - min over the brightest channel) of the leaf radiosities under
    each element: how far a link to the element as a whole misstates its light."""
    lum = B.max(1)
    lo, hi = lum.copy(), lum.copy()
    for par, kids, _ in pulls:  # bottom up
        lo[par] = lo[kids].min(1)
        hi[par] = hi[kids].max(1)
    return hi - lo
