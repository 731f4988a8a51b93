"""Illumination-guided level of detail (thesis chapter 6, §6.3), automatic.

The thesis simplified the geometry of dim clusters by hand before solving them; here the
localised solve (:mod:`solver.localise`) asks this module, per cluster, for a *stand-in*: a
simplified copy of the cluster's surfaces that its own sub-solve uses as receiver (and,
inside that sub-solve only, occluder) geometry. Everything else keeps the full-resolution
triangles — the environment's solve and the neighbouring clusters see the real geometry as
occluders, so shadows stay exact — and the solution is carried back to every point of the
full-resolution mesh by projection onto the stand-in (:meth:`StandIn.project`; a face the
simplifier left as it was is its own stand-in row): a point of a changed row is gathered
at the full-resolution point itself, with its own face's normal and the full-resolution
cluster as occluder, through the links of the stand-in leaf it projects into — or, for a
stand-in :data:`INTERPOLATE_RATIO` times coarser than the cluster (a heavy object), takes
the interpolated gather at the corners of the stand-in face it lands on
(:func:`solver.localise._on_full_mesh`).

Target face counts (:func:`plan`), per cluster ``k`` with ``F_k`` simplifiable faces of
total area ``A_k``:

1. light: ``rel_k = received_k / max(received)`` (the BFA estimate of the localisation,
   the light from the scene's lights onto the cluster's box); the kept fraction is
   ``f_k = clip(sqrt(rel_k), MIN_FRACTION, 1)`` — the brightest cluster keeps every face, a
   cluster receiving 4 % of its light keeps a fifth;
2. camera (only with ``settings.lod_camera``): ``f_k *= clip(d_near / d_k, MIN_FRACTION, 1)``
   with ``d_k`` the distance from the camera to the cluster's box centre and ``d_near`` the
   nearest cluster's — twice as far, half the faces;
3. resolution ceiling: faces much smaller than the solver's minimum element area
   ``a_min = settings.min_area * A_scene`` carry no lighting information of their own (the
   solve cannot resolve the light over them), so at most ``RESOLVE * A_k / a_min`` faces
   are kept even for a bright cluster — this is what lets a heavy, well-lit object be
   simplified too;
4. ``target = max(MIN_FACES, min(f_k F_k, ceiling))``; a cluster whose target would remove
   less than ``1 - MAX_KEEP`` of its faces, or that has fewer than ``MIN_FACES``
   simplifiable faces, is left alone ("too small").

Never simplified: emitting triangles, non-receivers (occluder-only surfaces), triangles of
objects marked ``keep_detail`` (:class:`~solver.scene.SolverScene`), degenerate triangles,
and anything not in a cluster (the environment).

Simplification (:func:`simplify`) keeps the silhouette: the cluster's simplifiable triangles
are welded into indexed meshes per *part* (object, material and optical attributes, as
:func:`solver.surfaces.prepare` groups), then split along *feature edges* — open boundary
edges, non-manifold or inconsistently wound edges, and edges whose dihedral angle exceeds
:data:`FEATURE_DEG` — into smooth *patches* with their own vertex copies. Every feature edge
is thereby a patch border, and ``fast_simplification.simplify(..., preserve_border=True)``
(0.2.0: no edge touching a border vertex collapses) keeps every border vertex where it is,
so outlines, creases and the cluster's bounding box are unchanged; only patch interiors
are decimated. One simplifier call per cluster over all its patches lets the quadric error
order the collapses across them. (fast_simplification keeps its mesh in module state, so
calls are serialised by a lock; stand-ins are made in the calling thread, before the
cluster solves start.)

Layout of a :class:`StandIn` for a cluster of ``n`` input rows (``rows``, into the scene
the cluster belongs to; "local row" ``i`` means ``rows[i]``):

=============  ===========  ===============================================================
field          shape/dtype  meaning
=============  ===========  ===============================================================
tri            (m,3,3) f8   stand-in triangles: the ``s`` simplified faces, then the kept
                            input rows in input order (``m = s + kept``)
source         (m,) i8      local row each stand-in triangle takes its attributes from
kept_row       (n,) i8      the stand-in row that is the local row itself, corners in its
                            order: a kept row, or a face the simplifier left as it was (its
                            three vertices unmoved and still joined); -1: projected
corner_vert    (n,3) i8     simplifier input vertex of each corner (-1: kept row)
vert_out       (V,) i8      output vertex (of the simplified faces) each input vertex
                            ended in (its collapse chain's survivor)
ring_start     (W+1,) i8    CSR over output vertices: ``ring[ring_start[w]:...]`` are the
ring           (r,) i8      simplified faces of output vertex ``w``'s two-ring
vert_pos       (V,3) f8     the input vertices' positions
=============  ===========  ===============================================================
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .geometry import normals_areas
from .surfaces import _row_ids, connected_components

FEATURE_DEG = 40.0   # dihedral above which an edge is a crease that is kept (a 12-gon's 30 deg is smooth)
MIN_FRACTION = 0.1   # a cluster keeps at least this fraction of its faces (light, camera)
MIN_FACES = 64       # ... and at least this many; fewer simplifiable faces: "too small"
MAX_KEEP = 0.9       # a target keeping more than this fraction is not worth a stand-in
RESOLVE = 4.0        # faces kept per minimum element area (the resolution ceiling)
AGGRESSIVENESS = 7.0  # fast_simplification's default
PAIR_BATCH = 1 << 20  # (point, candidate face) pairs per projection step
INTERPOLATE_RATIO = 8  # a stand-in this many times coarser is interpolated, not gathered per point
TIE_REL = 1e-9        # faces this close (relative) to a point's closest distance are tied

_LOCK = threading.Lock()


# ---------------------------------------------------------------------------- targets

@dataclass(frozen=True)
class Target:
    """One cluster's LOD decision: simplify ``faces`` simplifiable faces (of ``total`` in
    the cluster) to ``target`` (``target == faces``: not simplified), and why."""

    total: int
    faces: int
    target: int
    why: str

    @property
    def simplify(self) -> bool:
        return self.target < self.faces


def simplifiable(scene, rows: np.ndarray) -> np.ndarray:
    """(len(rows),) bool: rows of a cluster that may be simplified (module docstring)."""
    _, area = normals_areas(scene.triangles[rows])
    ext = np.ptp(scene.triangles[rows].reshape(-1, 3), axis=0).max() if len(rows) else 1.0
    keep = scene.keep_detail[rows] if scene.keep_detail is not None else False
    return ((scene.emission[rows].max(1) <= 0) & ((scene.rho[rows].max(1) > 0)
                                                  | scene.baked[rows])
            & ~keep & (area > 1e-12 * max(ext, 1e-300) ** 2))


def plan(scene, members: list, received: np.ndarray, box_min: np.ndarray,
         box_max: np.ndarray, min_element_area: float, camera=None) -> list[Target]:
    """Per-cluster :class:`Target` (the rule of the module docstring). ``members`` (c) row
    arrays of ``scene``; ``received`` (c,) W; boxes (c,3); ``min_element_area`` m^2;
    ``camera`` a world position or None."""
    c = len(members)
    rel = np.asarray(received, float) / max(float(np.max(received, initial=0.0)), 1e-300)
    frac = np.clip(np.sqrt(np.maximum(rel, 0.0)), MIN_FRACTION, 1.0)
    cam = np.ones(c)
    if camera is not None and c:
        d = np.linalg.norm(0.5 * (box_min + box_max) - np.asarray(camera, float), axis=1)
        cam = np.clip(max(d.min(), 1e-300) / np.maximum(d, 1e-300), MIN_FRACTION, 1.0)
    out = []
    for k in range(c):  # a loop over clusters
        rows = members[k]
        ok = simplifiable(scene, rows)
        F = int(ok.sum())
        _, area = normals_areas(scene.triangles[rows[ok]])
        ceiling = RESOLVE * float(area.sum()) / max(min_element_area, 1e-300)
        want = frac[k] * cam[k] * F
        target = int(round(max(MIN_FACES, min(want, ceiling))))
        if F < MIN_FACES or target > MAX_KEEP * F:
            why = (f"too small: {F} simplifiable faces" if F < MIN_FACES else
                   f"full detail: receives {100 * rel[k]:.0f} % of the brightest cluster's "
                   "light and its faces are resolvable")
            if F == 0:
                why = "nothing to simplify (emitters, keep full detail or non-receivers)"
            out.append(Target(len(rows), F, F, why))
            continue
        reasons = []
        if want <= ceiling:
            reasons.append(f"{'dim' if frac[k] < 1 else 'lit'}: receives "
                           f"{100 * rel[k]:.0f} % of the brightest cluster's light")
            if cam[k] < 1:
                reasons.append(f"far: {1 / cam[k]:.1f}x the nearest cluster's distance "
                               "from the camera")
        else:
            reasons.append(f"resolution: faces below 1/{RESOLVE:g} of the minimum element "
                           f"area ({min_element_area:.3g} m^2)")
        if (~ok).any():
            reasons.append(f"{int((~ok).sum())} faces kept (emitters, keep full detail, "
                           "non-receivers)")
        out.append(Target(len(rows), F, target, "; ".join(reasons)))
    return out


# ---------------------------------------------------------------------------- stand-ins

@dataclass
class StandIn:
    """A cluster's simplified surfaces and the map from its full-resolution rows onto them
    (layout in the module docstring)."""

    tri: np.ndarray
    source: np.ndarray
    kept_row: np.ndarray
    corner_vert: np.ndarray
    vert_out: np.ndarray
    ring_start: np.ndarray
    ring: np.ndarray
    full_tri: np.ndarray      # (n,3,3) the full-resolution triangles (local rows)
    vert_pos: np.ndarray      # (V,3) the simplifier's input vertex positions
    n_simplified: int

    @property
    def n_faces(self) -> int:
        return len(self.tri)

    @property
    def interpolated(self) -> bool:
        """At most 1/:data:`INTERPOLATE_RATIO` of the cluster's faces (a heavy object): its
        full-resolution points interpolate the gather at the stand-in's corners
        (:func:`solver.localise._on_full_mesh`)."""
        return len(self.full_tri) >= INTERPOLATE_RATIO * self.n_faces

    @cached_property
    def face_normal(self) -> np.ndarray:
        """(m,3) unit normals of the stand-in triangles."""
        return normals_areas(self.tri)[0]

    @cached_property
    def corner_projection(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`project` of every corner of the full-resolution rows, rows in order
        ((3n,) stand-in rows, (3n,3) barycentric): computed once, for the cluster's solve
        and each coupling round."""
        n = len(self.full_tri)
        return self.project(np.repeat(np.arange(n), 3), np.tile(np.eye(3), (n, 1)))

    def project(self, local_rows: np.ndarray, bary: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Points (local row (k,), barycentric (k,3)) of the full-resolution mesh onto the
        stand-in: (stand-in row (k,), barycentric (k,3)). A row with a stand-in row of its
        own (``kept_row``: kept, or a face the simplifier left as it was) is itself; a point
        of another simplified row goes to the closest point of the simplified faces around
        the survivors of its three corners (its own patch, by construction: patches share no
        vertex). Where several faces are closest -- the point is on a stand-in vertex or
        edge -- it takes the one whose normal is nearest its own row's: the full-resolution
        corners of a vertex are evaluated each with (about) its own face's normal, as
        without LOD, not all with the first face around the vertex."""
        local_rows = np.asarray(local_rows, np.int64)
        bary = np.asarray(bary, float)
        out_r = self.kept_row[local_rows].copy()
        out_b = bary.copy()
        sim = out_r < 0
        # a corner's distances are computed once per input vertex (its survivor's ring);
        # only the choice among equally close faces is made per corner
        corner = sim & (bary.max(1) == 1.0)
        m = np.flatnonzero(corner)
        if len(m):
            v = self.corner_vert[local_rows[m], bary[m].argmax(1)]
            uv, inv = np.unique(v, return_inverse=True)
            out_r[m], out_b[m] = self._nearest(self.vert_pos[uv], self.vert_out[uv][:, None],
                                               self._row_normal(local_rows[m]), inv.ravel())
        m = np.flatnonzero(sim & ~corner)
        if len(m):
            p = np.einsum("kc,kcx->kx", bary[m], self.full_tri[local_rows[m]])
            out_r[m], out_b[m] = self._nearest(
                p, self.vert_out[self.corner_vert[local_rows[m]]],
                self._row_normal(local_rows[m]), np.arange(len(m)))
        return out_r, out_b

    def _row_normal(self, local_rows: np.ndarray) -> np.ndarray:
        return normals_areas(self.full_tri[local_rows])[0]

    def _nearest(self, p: np.ndarray, w: np.ndarray, nrm: np.ndarray, owner: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Closest points to ``p`` (k,3) on the simplified faces around output vertices
        ``w`` (k,j), for queries (c) at point ``owner`` (c,) with normal ``nrm`` (c,3):
        (face (c,), barycentric (c,3)). Of the faces within :data:`TIE_REL` of a point's
        closest distance, each query takes the one whose normal is nearest its own (then
        the lowest face)."""
        k = len(p)
        cnt = (self.ring_start[w + 1] - self.ring_start[w])           # (k,j)
        tot = cnt.sum(1)
        # candidate faces per point: the rings of its corners' survivors, as CSR (sorted
        # by point)
        who = np.repeat(np.arange(k), tot)
        starts = np.repeat(self.ring_start[w].ravel(), cnt.ravel())
        off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt.ravel()) - cnt.ravel(),
                                                    cnt.ravel())
        cand = self.ring[starts + off]
        d = np.empty(len(cand))
        for s in range(0, len(cand), PAIR_BATCH):
            wh, cf = who[s:s + PAIR_BATCH], cand[s:s + PAIR_BATCH]
            _, q = closest_point(p[wh], self.tri[cf])
            d[s:s + PAIR_BATCH] = ((q - p[wh]) ** 2).sum(1)
        best = np.full(k, np.inf)
        has = tot > 0
        if len(cand):
            best[has] = np.minimum.reduceat(d, (np.cumsum(tot) - tot)[has])
        tol = (TIE_REL * float(np.linalg.norm(np.ptp(self.vert_pos, axis=0)))) ** 2
        tie = d <= best[who] * (1 + TIE_REL) + tol
        tw, tf = who[tie], cand[tie]
        tb, _ = closest_point(p[tw], self.tri[tf])
        # per query, its point's tied faces
        tcnt = np.bincount(tw, minlength=k)
        qc = tcnt[owner]
        qq = np.repeat(np.arange(len(owner)), qc)
        ti = np.repeat((np.cumsum(tcnt) - tcnt)[owner], qc) + (
            np.arange(int(qc.sum())) - np.repeat(np.cumsum(qc) - qc, qc))
        score = (self.face_normal[tf[ti]] * nrm[qq]).sum(1)
        o = np.lexsort((tf[ti], -score, qq))
        first = o[np.r_[True, qq[o][1:] != qq[o][:-1]]] if len(o) else o
        out_f = np.zeros(len(owner), np.int64)
        out_b = np.full((len(owner), 3), 1.0 / 3.0)
        out_f[qq[first]], out_b[qq[first]] = tf[ti[first]], tb[ti[first]]
        return out_f, out_b


def closest_point(p: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of triangles (k,3,3) to points (k,3): barycentric (k,3) and position
    (k,3) — Ericson's region tests (Real-Time Collision Detection §5.1.5), vectorised."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v = np.where(den != 0, vb / den, 0.0)
        w = np.where(den != 0, vc / den, 0.0)
        out = np.stack([1 - v - w, v, w], 1)                       # inside the face
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
    z = np.zeros_like(d1)
    o = np.ones_like(d1)
    # later assignments take precedence in the order of Ericson's early returns, reversed
    cases = [((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), np.stack([z, 1 - t_bc, t_bc], 1)),
             ((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - t_ac, z, t_ac], 1)),
             ((d6 >= 0) & (d5 <= d6), np.stack([z, z, o], 1)),
             ((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - t_ab, t_ab, z], 1)),
             ((d3 >= 0) & (d4 <= d3), np.stack([z, o, z], 1)),
             ((d1 <= 0) & (d2 <= 0), np.stack([o, z, z], 1))]
    for m, val in cases:
        out[m] = val[m]
    return out, np.einsum("kc,kcx->kx", out, tri)


def _patches(tri: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weld ``tri`` (s,3,3) per group and split along feature edges: (s,3) patch-local
    vertex ids (patches share none) and (s,) patch ids."""
    s = len(tri)
    vid = _row_ids(np.repeat(group, 3), tri.reshape(-1, 3)).reshape(s, 3)
    nrm, _ = normals_areas(tri)
    a = vid.ravel()
    b = vid[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * (int(vid.max()) + 1) + hi
    face = np.repeat(np.arange(s), 3)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    start = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    count = np.diff(np.r_[start, len(sk)])
    pair = start[count == 2]                    # manifold edges (others are features)
    e0, e1 = order[pair], order[pair + 1]
    fa, fb = face[e0], face[e1]
    opposite = a[e0] != a[e1]                   # consistently wound: traversed both ways
    smooth = opposite & ((nrm[fa] * nrm[fb]).sum(1) >= np.cos(np.radians(FEATURE_DEG)))
    patch = connected_components(s, fa[smooth], fb[smooth])
    local = _row_ids(np.repeat(patch, 3), vid.ravel()).reshape(s, 3)
    return local, patch


def simplify(tri: np.ndarray, group: np.ndarray, target: int) -> StandIn | None:
    """Stand-in for a cluster's simplifiable triangles ``tri`` (s,3,3) of parts ``group``
    (s,): at most about ``target`` faces (fewer interior vertices, fewer removed), or None
    when nothing can be removed (no patch has an interior vertex). The returned StandIn
    covers exactly these rows (all through the simplifier, ``kept_row`` the faces it left
    as they were; the caller adds kept rows)."""
    import fast_simplification

    s = len(tri)
    local, _ = _patches(tri, group)
    nv = int(local.max()) + 1
    pts = np.zeros((nv, 3))
    pts[local.ravel()] = tri.reshape(-1, 3)
    # a patch vertex is interior when its edges all have two faces (a closed fan)
    a, b = local.ravel(), local[:, [1, 2, 0]].ravel()
    ek = np.minimum(a, b) * nv + np.maximum(a, b)
    uk, cnt = np.unique(ek, return_counts=True)
    border = np.zeros(nv, bool)
    border[uk[cnt != 2] // nv] = True
    border[uk[cnt != 2] % nv] = True
    if border.all() or target >= s:
        return None
    with _LOCK:
        out_pts, out_faces, coll = fast_simplification.simplify(
            pts, local.astype(np.int32), target_count=int(target), agg=AGGRESSIVENESS,
            preserve_border=True, return_collapses=True)
    out_faces = np.asarray(out_faces, np.int64).reshape(-1, 3)
    if len(out_faces) >= s or len(out_faces) == 0:
        return None
    # each input vertex's survivor: follow the collapse chains (i1 merged into i0)
    parent = np.arange(nv)
    coll = np.asarray(coll, np.int64).reshape(-1, 2)
    parent[coll[:, 1]] = coll[:, 0]
    while True:
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    # the simplifier numbers its surviving vertices in input order
    survivors = np.unique(parent)
    if len(survivors) != len(out_pts) or not np.allclose(out_pts[np.searchsorted(
            survivors, np.flatnonzero(border))], pts[border]):
        return None  # isolated survivors: the output cannot be mapped back safely
    vert_out = np.searchsorted(survivors, parent)
    # a face's attributes: those of an input row of its patch (a corner's row)
    first_row = np.full(nv, -1, np.int64)
    first_row[local.ravel()[::-1]] = np.repeat(np.arange(s), 3)[::-1]
    src_row = _face_source(out_faces[:, 0], survivors, first_row)
    # faces the simplifier left as they were are their rows' own stand-in rows: corners
    # in the rows' order, attributes from the rows
    same = _unchanged(local, parent, vert_out, out_faces, out_pts, pts)
    rows = np.flatnonzero(same >= 0)
    out_faces[same[rows]] = vert_out[local[rows]]
    src_row[same[rows]] = rows
    ftri = out_pts[out_faces]
    ring_start, ring = _rings(out_faces, len(out_pts))
    return StandIn(tri=ftri, source=src_row, kept_row=same,
                   corner_vert=local, vert_out=vert_out, ring_start=ring_start, ring=ring,
                   full_tri=tri, vert_pos=pts, n_simplified=len(out_faces))


def _unchanged(local: np.ndarray, parent: np.ndarray, vert_out: np.ndarray,
               out_faces: np.ndarray, out_pts: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(s,) i8: for each input face (``local`` (s,3) vertex ids), the output face that is
    the same triangle -- its three vertices survived unmoved and an output face joins
    them, wound the same way -- or -1. One input face per output face (a duplicated input
    face's copies are projected)."""
    out = np.full(len(local), -1, np.int64)
    still = (parent == np.arange(len(parent))) & (out_pts[vert_out] == pts).all(1)
    cand = np.flatnonzero(still[local].all(1))
    if len(cand) == 0 or len(out_faces) == 0:
        return out

    def cyclic(f):  # each face's vertex cycle from its smallest vertex: one key per winding
        r = (f.argmin(1)[:, None] + np.arange(3)) % 3
        return np.take_along_axis(f, r, 1)

    ids = _row_ids(np.concatenate([cyclic(out_faces), cyclic(vert_out[local[cand]])]))
    io, ii = ids[:len(out_faces)], ids[len(out_faces):]
    face_of = np.full(int(ids.max()) + 1, -1, np.int64)
    face_of[io[::-1]] = np.arange(len(out_faces))[::-1]
    f = face_of[ii]
    hit = f >= 0
    _, first = np.unique(f[hit], return_index=True)   # the first input face per output face
    keep = np.flatnonzero(hit)[first]
    out[cand[keep]] = f[keep]
    return out


def _rings(faces: np.ndarray, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR (start (nv+1,), faces) of each vertex's two-ring of faces: the faces around it
    and around its neighbours. A collapsed vertex's survivor may have moved a face or two
    away from it: its own fan alone can miss the closest point."""
    f1 = np.repeat(np.arange(len(faces)), 3)
    v1 = faces.ravel()
    o = np.argsort(v1, kind="stable")
    start1 = np.r_[0, np.cumsum(np.bincount(v1, minlength=nv))]
    fan = f1[o]
    # (vertex, neighbour) pairs through its faces, then the neighbours' fans
    vv = np.repeat(v1, 3)
    nb = faces[f1].ravel()
    key = np.unique(vv * nv + nb)
    vv, nb = key // nv, key % nv
    cnt = start1[nb + 1] - start1[nb]
    who = np.repeat(vv, cnt)
    off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    face = fan[np.repeat(start1[nb], cnt) + off]
    key = np.unique(who * len(faces) + face)
    who, face = key // len(faces), key % len(faces)
    start = np.r_[0, np.cumsum(np.bincount(who, minlength=nv))]
    return start.astype(np.int64), face.astype(np.int64)


def _face_source(first_corner: np.ndarray, survivors: np.ndarray,
                 first_row: np.ndarray) -> np.ndarray:
    """An input row of each output face's patch: the row of its first corner's survivor
    (a survivor is an input vertex of the same patch)."""
    return first_row[survivors[first_corner]]


def stand_in(scene, rows: np.ndarray, group: np.ndarray, target: Target) -> StandIn | None:
    """The cluster ``rows`` (of ``scene``, groups ``group`` (len(rows),)) with its
    simplifiable rows simplified towards ``target.target`` faces and the rest kept; None
    when nothing was removed."""
    ok = simplifiable(scene, rows)
    sel = np.flatnonzero(ok)
    si = simplify(scene.triangles[rows[sel]], group[sel], target.target)
    if si is None:
        return None
    kept = np.flatnonzero(~ok)
    n = len(rows)
    s = si.n_simplified
    kept_row = np.full(n, -1, np.int64)
    kept_row[sel] = si.kept_row
    kept_row[kept] = s + np.arange(len(kept))
    corner_vert = np.full((n, 3), -1, np.int64)
    corner_vert[sel] = si.corner_vert
    return StandIn(tri=np.concatenate([si.tri, scene.triangles[rows[kept]]]),
                   source=np.concatenate([sel[si.source], kept]), kept_row=kept_row,
                   corner_vert=corner_vert, vert_out=si.vert_out, ring_start=si.ring_start,
                   ring=si.ring, full_tri=scene.triangles[rows], vert_pos=si.vert_pos,
                   n_simplified=s)
