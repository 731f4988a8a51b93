"""Scene localisation (thesis chapter 4), without its energy loss.

A scene is split into its *environment* (floor, walls: :mod:`solver.cluster`) and clusters
of nearby surfaces; every cluster that interacts weakly with the others is solved on its
own, with the piece of environment its shadow can fall on (its extremal footprint), so
the cost grows with the size of the largest cluster rather than with the square of the
scene's size.

Stages of :func:`solve_localised` (one level; recursion repeats them inside a cluster):

1. **cluster** — :func:`solver.cluster.cluster`.
2. **assess** (§4.3) — :func:`assess`: the flux each cluster receives from the lights
   (unshadowed, the box's projected area in the direction of each light, Gibson–Hubbold)
   and the flux every pair of clusters exchanges (BFA: mean radiosity x projected areas /
   (pi r^2), capped at the source's whole output). A pair that exchanges more than the
   threshold ``tau`` merges; ``tau = detach_threshold * Phi`` with ``Phi`` the scene's
   emitted power and the threshold, unless the user sets one, the lazy-linking level
   ``link_eps``: light under it is what the hierarchical solve itself would ignore.
   Each cluster keeps the lights that matter to it (:func:`relevant_lights`): the
   brightest first, until those left out bring together at most ``link_eps`` of its
   light — the tolerance lazy linking applies to every other source. A lamp three
   offices away neither casts a footprint nor is linked in the cluster's solve (its
   shadow of the cluster falls in the environment's solve, where the cluster occludes),
   so a cluster's cost does not grow with the number of lights in the scene.
3. **footprint** — :mod:`solver.footprint`: the extremal shadow footprint of each cluster's
   box from the vertices of its lights onto every receiving environment plane. Clusters
   whose boxes or footprints meet are *neighbours*: each occludes in the other's solve, and
   the coupling rounds carry the light between them; assessment and footprints repeat
   after every merge, to a fixpoint (merged boxes cast larger footprints). A small cluster
   (a monitor, a keyboard beside a plant; a bin beside a chair) is solved with its
   largest neighbour (:func:`pack_groups`): still detached from the support or the
   floor, but without a solve and a coupling exchange of its own, which cost more than
   its few links with the neighbour.
   A scene of one cluster that reflects at least :data:`ONE_PIECE_SHARE` of its light
   (a Cornell box's two boxes: a quarter) is solved in one piece (:func:`one_piece`):
   localisation would save it only the links between the cluster and its environment,
   and every coupling round would cost about what the first solves did.
4. **detach** (§4.3.2) — :func:`solver.detach.cut` cuts the footprints out of the
   environment's planar regions with the CDT; the pieces inside join their cluster -- a
   piece inside several footprints the nearest of their clusters (the floor under a
   chair standing in its desk's footprint is the chair's, whose solve alone carries the
   chair's bounce onto it exactly; by the lowest label, 2 of a 4-office floor's 6
   clusters had no floor of their own, and an 8-office floor at DRAFT 8.9 % less
   inter-reflected light than the one-solve bake, 139.2 W against 152.8 W; this way
   150.6 W).
5. **solve** (§4.3.3), *coupled* so that no energy is lost (the thesis's second drawback):

   - the environment sub-scene: every environment surface (the pieces under clusters
     included, not baked there) with the clusters' triangles as occluders only, so the
     clusters' shadows and the floor under them are right in the environment's bounce;
   - every cluster sub-scene, in parallel: its members and its footprint pieces as
     receivers, the rest of the environment as occluders, and the environment's solved
     radiosity as **fixed emitters** (a cut through its hierarchy of at most
     :data:`FIXED_EMITTERS` elements, fine near the cluster and coarse far from it, each a
     triangle emitting its B / pi from the front) — the light the thesis's detached
     clusters lost;
   - every cluster's solved radiosity as **surface emitters** for the environment: a
     coarse cut through its objects' hierarchy, each element emitting its B / pi from
     the front where it is -- a box's top towards the ceiling from the top's own height
     --, the objects' triangles occluding (:func:`_surface_emitters`); a round takes the
     :data:`SURFACE_EMITTERS` most powerful of a cluster's, and the rest (a nested
     level's many small roots) as a **shell proxy**, its box's faces emitting the rest's
     escaping light (:func:`_outgoing`);
   - **coupling rounds** (block Jacobi): radiosity being linear in the emission, the
     environment's answer to the surface emitters is a separate, dim solve with them as
     its only sources, added to the first; its light and the *other* clusters' surface
     emitters, as fixed emitters, light each cluster again (a dim solve without the
     lights) -- the light one cluster sends another directly, not only by way of the
     environment (two boxes facing each other had lost 10 % of their light) --, whose
     new light makes the next surface emitters — until a round carries less than
     :data:`COUPLING_TOL` of the
     reflected light, or :data:`COUPLING_ROUNDS`. A round's dim solve is refined for its
     receivers' whole light, what the solves before it gave them (:func:`_lit`,
     :func:`solver.solve.solve`'s ``lit``), not as if its own dim light were all, and
     to an error budget in proportion to the part of that light it brings
     (:func:`round_settings`: a round bringing an office 1 % of its light has 8 times
     the first solve's BF threshold, and adds at most a third of its noise). A
     closed room needs the rounds (its walls and the objects in it bounce light back
     and forth); an open floor hardly any.
     A round solves again only the clusters its light reaches. It leaves out the
     dimmest while what they would receive sums to at most :data:`COUPLING_TOL` of the
     reflected light, and each only where that is at most :data:`SKIP_TOL` of its own
     light (a box beside another, on a floor holding most of the scene's light, was
     otherwise left out of a round that brought it 2.3 % more). What a cluster would
     receive is an upper estimate that sees occlusion: :func:`incident_estimate` plus
     :data:`ESTIMATE_SIGMAS` standard errors, at most :func:`incident_bound` (an office's
     box bound was 8-13x what its re-solve then received: light passes through its box,
     and its members shade each other), and what a cluster left out would receive counts
     the later rounds' light it then loses too: the estimate over 1 - q, q its ratio to
     the cluster's estimate in the round before (at most :data:`MAX_ROUND_RATIO`). Each
     cluster it solves again keeps only the round's fixed emitters that light it
     (:func:`relevant_emitters`: the brightest first, by their bounds on the box of its
     members and footprint pieces, until those left out bound at most ``link_eps`` of the
     round's light to it).

   Every sub-solve refines against the whole scene's :class:`~solver.solve.Reference`, so
   each part gets the accuracy it would get in one solve.
6. **reintegrate** — each input corner takes its value from the sub-solve that owns it:
   members from their cluster's, environment corners from the environment's (plus the
   coupling rounds'), or, on a cut region, from the piece that contains the corner.
   Values come from the final gather at the corner itself, so no element boundary or
   T-vertex shows; along a footprint's edge the two sides differ only by the cluster's
   bounced light (the footprint is where its shadow ends).
7. **recursion** (§4.5) — inside a cluster, the objects stacked on others (a monitor on a
   table, :func:`_supports`) become sub-clusters, to ``recursion_depth`` levels; everything
   else (the table, a chair beside it, the footprint pieces) is that level's environment.
   Their footprints are cut from the supports' top faces only (their shadows elsewhere are
   in the nested environment solve, where they occlude; cutting every face of a table's
   legs made thousands of slivers and doubled the table's light). A nested level's
   solves, one after another in the worker that runs it, share one embree scene of the
   level's scene (:func:`solver.solve.level_occluders`): each of them carries the same
   occluders as copies (an office's: ~36,000 triangles, nearly every other office).
   A nested level gathers values at the corners its caller reads only -- its cluster's
   members, not the footprint pieces under the cluster, which take their roots' mean
   (a quarter of a 16-office floor's nested environments' final gather was spent there).

Layout: every stage works on a :class:`~solver.scene.SolverScene` (triangles and their
attributes as arrays, see :mod:`solver.scene`) and index arrays into it; a sub-scene is a
``SolverScene`` assembled by :func:`_assemble` from row selections of its parent plus new
triangles (fixed emitters). Fixed emitters are triangles with emission, no
reflectance, not baked and not occluding (:meth:`~solver.scene.SolverScene.fixed_emitters`;
the surface they stand for occludes through its own occluder copy).
"""
from __future__ import annotations

import threading
import time
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from .cluster import cluster as find_clusters
from .cluster import environment_mask, overlap_pairs
from .detach import detach as cut
from .errors import Cancelled, SolverError
from .footprint import footprint_on_plane, light_vertices
from .geometry import (box_distance, distinct_points, normals_areas, point_keys, points_at,
                       radii, sample_bary, subdivide, triangle_bary)
from . import lod
from .lights import intensity, radiance, shape_area, sun_irradiance
from .scene import CLUSTER, ENVIRONMENT, SUN, Lights, SolverScene
from .settings import SolverSettings
from .parallel import CAN_FORK, as_worker, forked_map, in_worker
from .final_gather import FinalGather
from .form_factors import point_to_clipped_triangle, point_to_triangle_bound
from .hierarchy import Hierarchy
from .solve import (Reference, _locate_csr, check_scene, level_occluders,
                    scene_reference, solve)
from .surfaces import (COPLANAR_COS, _locate_corners, _row_ids, connected_components,
                       find_regions, is_degenerate)
from .visibility import Occluders

TOP = "scene"            # the name of the scene's own level in the report's hierarchy
FIXED_EMITTERS = 1024    # at most this many fixed emitters stand for a solved environment
FIXED_EMITTER_ANGLE = 1.0   # ... each at most this size for its distance from the cluster
SURFACE_EMITTERS = 64    # at most this many stand for a cluster's light where they are ...
PROXY_GROWTH = 1e-2      # ... the rest by its box, grown by this fraction of its diagonal
REST_TOL = 0.02          # an object rests on another within this fraction of the lower's height
COUPLING_ROUNDS = 4      # at most this many environment <-> cluster exchanges after the first
COUPLING_TOL = 0.005     # ... stopping when one carries less than this of the reflected light
SKIP_TOL = 0.01          # a round leaves out a cluster it would add at most this of its light to
BOUND_ANGLE = 0.2        # incident_bound splits emitters larger than this for their distance
BOUND_SPLITS = 3         # ... at most this many times
ESTIMATE_POINTS = 256    # incident_estimate: receiver points, each gathering from ...
ESTIMATE_RAYS = 4        # ... this many emitters drawn by their bounds
ESTIMATE_SIGMAS = 2.0    # a round leaves a cluster out by its estimate + this many errors
MAX_ROUND_RATIO = 0.9    # ... and the later rounds', shrinking by at most this ratio a round
ROUND_NOISE = 1.0 / 3    # a round's re-solve adds at most this x its first solve's roulette noise
ROUND_EPS_MAX = 8.0      # ... by a BF threshold at most this many times the solve's
MERGE_ROUNDS = 16        # bound on footprint/assessment merge rounds (a fixpoint comes first)
PACK_RATIO = 0.1         # a cluster with at most this fraction of its
                         # largest neighbour's triangles is solved with it (pack_groups)
ONE_PIECE_SHARE = ROUND_NOISE ** 2  # a scene of one cluster reflecting this much of its
                         # light is solved in one piece (one_piece)
NORMAL_KEY = 2.0 ** 30   # full-resolution corners whose unit normals agree to 1 / this are
                         # one point of a LOD cluster's gather (_full_resolution_gather)


# ---------------------------------------------------------------------------- sub-scenes

def _take(scene: SolverScene, rows: np.ndarray, **override) -> dict:
    cols = {f: getattr(scene, f)[rows] for f in
            ("triangles", "rho", "emission", "emission_two_sided", "object_id", "material_id",
             "baked", "occluder", "role", "keep_detail")}
    for k, v in override.items():
        cols[k] = np.broadcast_to(np.asarray(v, cols[k].dtype), cols[k].shape).copy()
    return cols


def _rows(cols: dict, rows: np.ndarray, **override) -> dict:
    out = {k: v[rows] for k, v in cols.items()}
    for k, v in override.items():
        out[k] = np.broadcast_to(np.asarray(v, out[k].dtype), out[k].shape).copy()
    return out


def _as_occluder(cols: dict, emit: bool = False) -> dict:
    """Occluder-only copies: block light, receive nothing, and emit nothing unless
    ``emit`` (then their own emission, as the mesh emitters they are)."""
    keep = np.flatnonzero(cols["occluder"])
    off = {} if emit else dict(emission=0.0)
    return _rows(cols, keep, rho=0.0, baked=False, role=ENVIRONMENT, **off)


def _as_emitter(cols: dict) -> dict:
    """Emitting-only copies (a mesh's emission, one- or two-sided): emit, block and
    receive nothing -- fixed emitters whose geometry occludes through other rows."""
    return _rows(cols, np.arange(len(cols["rho"])), rho=0.0, baked=False, occluder=False,
                 role=ENVIRONMENT)


def _new(tri: np.ndarray, emission: np.ndarray, object_id: int) -> dict:
    n = len(tri)
    return dict(triangles=tri, rho=np.zeros((n, 3)), emission=emission,
                emission_two_sided=np.zeros(n, bool),
                object_id=np.full(n, object_id, np.int32),
                material_id=np.zeros(n, np.int32), baked=np.zeros(n, bool),
                occluder=np.zeros(n, bool), role=np.full(n, ENVIRONMENT, np.int8),
                keep_detail=np.zeros(n, bool))


def _assemble(parts: list[dict], lights) -> tuple[SolverScene, np.ndarray]:
    """One SolverScene from column dicts; returns it and each part's first row."""
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    starts = np.cumsum([0] + [len(p["triangles"]) for p in parts])
    cols["object_id"] = cols["object_id"].astype(np.int32)
    cols["material_id"] = cols["material_id"].astype(np.int32)
    cols["role"] = cols["role"].astype(np.int8)
    return SolverScene(lights=lights, **cols), starts


def _receiver(scene: SolverScene) -> np.ndarray:
    return (scene.rho.max(1) > 0) | scene.baked


def _groups(scene: SolverScene) -> np.ndarray:
    """Which triangles may share a planar region (as :func:`solver.solve.solve` groups)."""
    return _row_ids(scene.object_id, scene.material_id, scene.rho, scene.emission,
                    scene.emission_two_sided, scene.baked, scene.occluder)


def _planes(tri: np.ndarray, group: np.ndarray, mask: np.ndarray) -> list:
    """(origin, unit normal, corner points) of every planar region of the masked
    triangles: the receivers a footprint can fall on."""
    rows = np.flatnonzero(mask)
    R = find_regions(tri[rows], group[rows])
    out = []
    for r in range(R.n_regions):
        m = R.members(r)
        nrm = (R.normal[m] * R.area[m, None]).sum(0)
        out.append((tri[rows[m[0]], 0], nrm / np.linalg.norm(nrm), tri[rows[m]].reshape(-1, 3)))
    return out


# ---------------------------------------------------------------------------- assessment

def _proj_area(box_min: np.ndarray, box_max: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Projected area of boxes (..., 3) along unit directions d (..., 3), broadcast."""
    e = box_max - box_min
    faces = np.stack([e[..., 1] * e[..., 2], e[..., 0] * e[..., 2], e[..., 0] * e[..., 1]], -1)
    return (np.abs(d) * faces).sum(-1)


def assess(scene: SolverScene, box_min, box_max, area, rho
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """BFA estimates (thesis §4.3), per cluster: received flux (k,) W from the lights (max
    channel, unshadowed), the (k, k) flux exchanged between clusters (i -> j), and the
    (m, k) flux each light sends each cluster."""
    L = scene.lights
    k = len(box_min)
    c = 0.5 * (box_min + box_max)
    per_light = np.zeros((len(L), k))
    if len(L):
        d = L.position[:, None, :] - c[None]                 # (m, k, 3)
        r2 = np.maximum((d * d).sum(-1), 1e-300)
        u = d / np.sqrt(r2)[..., None]
        I = (intensity(L).max(1)[:, None]
             + (radiance(L).max(1) * shape_area(L))[:, None]
             * np.maximum(0.0, -(u * L.direction[:, None]).sum(-1)))
        E = I / r2
        sun = L.kind == SUN
        E[sun] = sun_irradiance(L).max(1)[sun][:, None]
        u[sun] = -L.direction[sun][:, None]
        per_light = E * _proj_area(box_min, box_max, u)
    recv = per_light.sum(0)
    B = rho * recv / np.maximum(area, 1e-300)
    d = c[None] - c[:, None]                                  # i -> j
    r2 = np.maximum((d * d).sum(-1), 1e-300)
    u = d / np.sqrt(r2)[..., None]
    Ai = _proj_area(box_min[:, None], box_max[:, None], u)   # i's box towards j
    Aj = _proj_area(box_min[None], box_max[None], u)         # j's box towards i
    F = np.minimum(Aj / (np.pi * r2), 1.0)
    X = B[:, None] * Ai * F
    np.fill_diagonal(X, 0.0)
    return recv, X, per_light


def _kept_light(sp: "Split", k: int) -> float:
    """The BFA estimate of the light cluster k's own lights send it (W)."""
    return float(sp.per_light[sp.lights[:, k], k].sum())


def relevant_lights(per_light: np.ndarray, tail: float) -> np.ndarray:
    """(m, k) bool: the lights each cluster (column) keeps, from the flux each light sends
    it (m, k): the brightest first, until the lights left out bring together at most
    ``tail`` of the cluster's light. A cluster no light reaches keeps them all."""
    m, k = per_light.shape
    if m == 0 or k == 0:
        return np.ones((m, k), bool)
    order = np.argsort(-per_light, axis=0, kind="stable")
    ranked = np.take_along_axis(per_light, order, 0)
    total = ranked.sum(0)
    left = total - np.cumsum(ranked, 0)       # what the lights after rank i bring
    keep_ranked = np.ones((m, k), bool)
    keep_ranked[1:] = left[:-1] > tail * total
    keep_ranked |= ~(total > 0)[None]
    keep = np.empty_like(keep_ranked)
    np.put_along_axis(keep, order, keep_ranked, 0)
    return keep


# ---------------------------------------------------------------------------- the split

@dataclass
class Split:
    """One level of localisation.

    env          (n,) bool  environment triangles of the scene
    label        (n,) i8    cluster of each triangle (-1 environment)
    box_min/max  (c,3) f8   cluster boxes
    footprints   list of (c) lists of (plane id, polygon (h,3))
    neighbours   list of (c) sorted lists: clusters whose box or footprints meet this one's
                 (each occludes in the other's solve; footprint overlaps go to the lower id)
    received     (c,) f8    light received (BFA estimate, W)
    reflected    (c,) f8    ... and reflected: times the members' mean reflectance (W)
    per_light    (m,c) f8   light each of the scene's lights sends each cluster (BFA, W)
    lights       (m,c) bool the lights each cluster keeps (:func:`relevant_lights`)
    exchanged    (c,) f8    flux exchanged with the other clusters (W)
    merges       list of str, why clusters were merged
    tau          float      the detachment threshold used (W)
    solve_group  (c,) i8    the solve each cluster joins (:func:`pack_groups`; split sets it
                 once the clusters and their neighbours are known)
    packed       None, or (c) lists: the triangle counts of the clusters each one's solve
                 holds (:func:`pack`)
    """

    env: np.ndarray
    label: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    footprints: list
    neighbours: list
    received: np.ndarray
    reflected: np.ndarray
    exchanged: np.ndarray
    per_light: np.ndarray
    lights: np.ndarray
    merges: list = field(default_factory=list)
    tau: float = 0.0
    solve_group: np.ndarray | None = None
    packed: list | None = None

    @property
    def n_clusters(self) -> int:
        return len(self.box_min)

    @property
    def sizes(self) -> np.ndarray:
        """(c,) the number of triangles of each cluster."""
        return np.bincount(self.label[self.label >= 0], minlength=self.n_clusters)


def _boxes(tri: np.ndarray, label: np.ndarray, k: int):
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    m = label >= 0
    p = tri[m].reshape(-1, 3)
    lab = np.repeat(label[m], 3)
    for a in range(3):
        np.minimum.at(lo[:, a], lab, p[:, a])
        np.maximum.at(hi[:, a], lab, p[:, a])
    return lo, hi


def _relabel(label: np.ndarray, groups: np.ndarray) -> np.ndarray:
    out = label.copy()
    m = label >= 0
    out[m] = groups[label[m]]
    return out


def split(scene: SolverScene, env: np.ndarray, settings: SolverSettings,
          phi: float, receivers: np.ndarray | None = None) -> Split:
    """Cluster, assess, footprint and merge (stages 1-3) for the non-environment
    triangles; ``phi`` the scene's emitted power (W, max channel); ``receivers`` the
    environment rows footprints are cast onto (all receiving environment by default; a
    nested level's supports)."""
    tri = scene.triangles
    cl = find_clusters(tri, scene.object_id, scene.role, environment=env)
    label = np.asarray(cl.label, np.int64)
    _, area = normals_areas(tri)
    recv_env = env & _receiver(scene)
    if receivers is not None:
        recv_env &= receivers
    planes = _planes(tri, _groups(scene), recv_env)
    emitters = tri[(scene.emission.max(1) > 0) & ~scene.fixed_emitters()]
    pts, dirs, p_own, d_own = light_vertices(scene.lights, emitters)
    m = len(scene.lights)
    rate = settings.detach_threshold if settings.detach_threshold is not None \
        else settings.link_eps
    tau = rate * phi
    merges: list[str] = []
    for _ in range(MERGE_ROUNDS):
        k = int(label.max()) + 1 if (label >= 0).any() else 0
        lo, hi = _boxes(tri, label, k)
        a_k = np.bincount(label[label >= 0], area[label >= 0], minlength=k)
        rho_k = np.bincount(label[label >= 0], (scene.rho.max(1) * area)[label >= 0],
                            minlength=k) / np.maximum(a_k, 1e-300)
        received, X, per_light = (assess(scene, lo, hi, a_k, rho_k) if k else
                                  (np.zeros(0), np.zeros((0, 0)), np.zeros((m, 0))))
        keep = relevant_lights(per_light, settings.link_eps)
        fps = [[] for _ in range(k)]
        # each cluster is its box plus one flat box per footprint: two clusters interact
        # when any of these meet (one box around both would merge far too much)
        blo, bhi, owner = [lo], [hi], [np.arange(k)]
        for i in range(k):  # a loop over clusters and receiving planes, not triangles
            # its lights' vertices, and every emitting triangle's
            kp = (p_own >= m) | keep[np.minimum(p_own, m - 1), i] if m else p_own >= 0
            kd = keep[d_own, i] if m else np.zeros(len(d_own), bool)
            for pi_, (origin, nrm, hull) in enumerate(planes):
                poly = footprint_on_plane(lo[i], hi[i], pts[kp], dirs[kd], origin, nrm,
                                          hull, p_own[kp], d_own[kd])
                if poly is not None and len(poly) >= 3:
                    fps[i].append((pi_, poly))
                    blo.append(poly.min(0)[None])
                    bhi.append(poly.max(0)[None])
                    owner.append(np.array([i]))
        owner = np.concatenate(owner)
        a, b = overlap_pairs(np.concatenate(blo), np.concatenate(bhi)) if k else ([], [])
        a, b = owner[np.asarray(a, np.int64)], owner[np.asarray(b, np.int64)]
        near = a != b
        neigh = [set() for _ in range(k)]
        for i, j in zip(a[near], b[near]):  # pairs of clusters, few
            neigh[i].add(int(j))
            neigh[j].add(int(i))
        exch = X + X.T
        # strong exchange: join each over-threshold cluster with its strongest partner
        strong = exch.max(1) > tau if k > 1 else np.zeros(k, bool)
        if not strong.any():
            sp = Split(env=env, label=label, box_min=lo, box_max=hi, footprints=fps,
                       neighbours=[sorted(x) for x in neigh], received=received,
                       reflected=rho_k * received, exchanged=exch.sum(1),
                       per_light=per_light, lights=keep,
                       merges=merges, tau=tau)
            return replace(sp, solve_group=pack_groups(sp))
        s_ = np.flatnonzero(strong)
        groups = connected_components(k, s_, exch[s_].argmax(1))
        merges.append(f"{len(s_)} cluster(s) exchange more than {tau:.3g} W with a "
                      "neighbour")
        label = _relabel(label, np.unique(groups, return_inverse=True)[1])
    raise SolverError("localisation did not settle: too many cluster merges")


def one_piece(sp: Split, phi: float, settings: SolverSettings, top: bool) -> str | None:
    """Why the scene split as ``sp`` is better solved in one piece, or None. A scene of
    one cluster gains from localisation only the links between the cluster and its
    environment, and pays for its coupling rounds; when the cluster's reflected light
    (``sp.reflected``, a BFA estimate) is at least :data:`ONE_PIECE_SHARE` of the scene's
    light ``phi`` (W), every round is re-solved at the first solve's accuracy
    (:func:`round_settings`) and costs about as much as the first solves: the DRAFT
    Cornell box (the two boxes one cluster, 24 % of the light in the closed room) took
    9.4 s localised against 4.5 s in one piece. A chair on a floor (0.4 %) or an office
    (8 %) is still localised. Only for the scene's ``top`` level (a nested level's light
    is its caller's), and only with ``settings.coupling`` (without, there are no rounds,
    and the thesis's uncoupled method is what is asked for)."""
    if not (top and settings.coupling) or sp is None or sp.n_clusters != 1:
        return None
    share = float(sp.reflected[0]) / max(phi, 1e-300)
    if share < ONE_PIECE_SHARE:
        return None
    return (f"the scene's only cluster, reflecting about {100 * share:.0f} % of its light: "
            f"coupling it with its environment would cost more than detaching it saves")


def pack_groups(sp: Split) -> np.ndarray:
    """(c,) the solve each cluster joins (0..g-1): a cluster with at most
    :data:`PACK_RATIO` times the triangles of its largest neighbour (whose box or
    footprints meet its own) is solved with that neighbour, transitively. It stays a
    cluster of its own in the localisation -- detached from the floor or the support it
    stands on --, but not a solve of its own: a solve costs what its fixed emitters and lights cost
    whatever its size, and two sibling solves exchange their light through a coupling
    round that solves each again, while the packed one's light between the two is exact
    and its extra links are at most 2 x PACK_RATIO of the neighbour's own. An office's
    monitor (10 triangles) and keyboard (6) beside its plant (705) on a 16-office floor at
    depth 1: 0.31 + 0.19 s for their own solves and 0.5 s for the office's coupling round
    among them, against 0.27 s more for the plant's and 0.14 s for the round; the
    16-office bake, serial, without and with packing run side by side, twice in swapped
    order: 139.3 / 146.0 s -> 129.5 / 134.0 s."""
    c, size = sp.n_clusters, sp.sizes
    a, b = [], []
    for i in range(c):    # a loop over clusters, not triangles
        if sp.neighbours[i]:
            j = max(sp.neighbours[i], key=lambda j: (size[j], -j))
            if size[i] <= PACK_RATIO * size[j]:
                a.append(i)
                b.append(j)
    groups = connected_components(c, np.asarray(a, np.int64), np.asarray(b, np.int64))
    return np.unique(groups, return_inverse=True)[1]


def pack(sp: Split, tri: np.ndarray) -> Split:
    """``sp`` with the clusters of each of its solve groups (``sp.solve_group``) as one: its
    members, footprints, lights and neighbours the union of theirs, its light (and, for
    the report, its exchange) the sum."""
    groups = sp.solve_group
    c = sp.n_clusters
    g = int(groups.max()) + 1 if c else 0
    if g == c:
        return sp
    label = _relabel(sp.label, groups)
    lo, hi = _boxes(tri, label, g)
    fps = [[] for _ in range(g)]
    neigh = [set() for _ in range(g)]
    for i in range(c):    # a loop over clusters
        fps[groups[i]] += sp.footprints[i]
        neigh[groups[i]] |= {int(groups[j]) for j in sp.neighbours[i]}
    size = sp.sizes

    def total(a):
        return np.stack([np.bincount(groups, r, minlength=g) for r in a]) if len(a) else a[:, :g]

    return replace(sp, label=label, box_min=lo, box_max=hi, footprints=fps,
                   neighbours=[sorted(x - {i}) for i, x in enumerate(neigh)],
                   received=np.bincount(groups, sp.received, minlength=g),
                   reflected=np.bincount(groups, sp.reflected, minlength=g),
                   exchanged=np.bincount(groups, sp.exchanged, minlength=g),
                   per_light=total(sp.per_light), lights=total(sp.lights) > 0,
                   merges=sp.merges + [f"{c - g} small cluster(s) solved with a neighbour"],
                   solve_group=np.arange(g),
                   packed=[size[groups == k].tolist() for k in range(g)])


# ---------------------------------------------------------------------------- solving



@dataclass
class _Context:
    settings: SolverSettings
    ref: Reference
    phi: float
    cancel: object
    progress: object
    threads: int
    cancelled: threading.Event = field(default_factory=threading.Event)
    fraction: float = 0.0     # of the 'solve' phase, as :meth:`poll` last reported it

    def check(self):
        if self.cancelled.is_set():
            raise Cancelled("cancelled")

    def cancel_requested(self) -> bool:
        """Whether the user asked to stop (main thread only, as :meth:`poll`)."""
        if self.cancel is not None and not in_worker() and self.cancel():
            self.cancelled.set()
        return self.cancelled.is_set()

    def poll(self, message: str, fraction: float = 0.0, phase: str = "solve") -> None:
        """Main thread only: the user's callbacks are not thread-safe (Blender's)."""
        if in_worker():
            return
        self.cancel_requested()
        if phase == "solve":
            self.fraction = fraction
        if self.progress is not None:
            self.progress(phase, fraction, message)
        self.check()

    def relay(self, name: str):
        """The progress callback of a sub-solve that runs on the main thread (the
        environment's, or the scene's when it is solved in one piece): the scene's own
        solve (``name`` :data:`TOP`) reports its phases as they are, as a HIERARCHICAL solve
        does; any other reports its phase and fraction in the message, at the 'solve'
        phase's fraction :meth:`poll` reported last. (Without it a scene solved in one
        piece showed 'solve' at its start for the whole bake, and heard a cancel only when
        it was done.)"""
        if self.progress is None:
            return None
        if name == TOP:
            return self.progress

        def relayed(phase, fraction, message=""):
            self.progress("solve", self.fraction, f"{name}: {phase} {100 * fraction:.0f}%")
        return relayed


@dataclass
class _Result:
    """What a (sub-)solve hands back for its scene: irradiance ``H`` (n,3,3) at the corners
    of the triangles it owns (zero elsewhere), ``evaluate(rows (k,), bary (k,3)) -> (k,3)``
    irradiance at points of them, its flux (over what it owns), ``escape`` (3,) the flux
    its objects send away from themselves, ``emitters`` (tri (m,3,3), L (m,3)) that light
    as fixed emitters on their own surfaces (:func:`_surface_emitters`), and its report
    ``node``."""

    H: np.ndarray
    evaluate: object
    flux: dict
    escape: np.ndarray
    emitters: tuple
    node: dict
    fixed: object = None   # keep_rows (n,) bool -> its light as fixed emitters (plain solves)
    solution: object = None  # the plain solve's solver.solve.Solution


def _lit(H: np.ndarray, n: int) -> np.ndarray:
    """(n,) the irradiance (W/m^2, brightest channel, mean of the corners) that the rows
    of a coupling round's sub-scene (of ``n``) have from the solves before it, ``H``
    (m,3,3) at the corners of its first m rows, for :func:`solver.solve.solve`'s ``lit``:
    the round's light is dim, but what it must be accurate against is each receiver's
    whole light (against its own, every receiver was at the dim floor and boosted
    1 / DIM_FLOOR times)."""
    out = np.zeros(n)
    m = min(len(H), n)
    out[:m] = H[:m].mean(1).max(1)
    return out


def _add(a: _Result, b: _Result, rows: int | None = None) -> _Result:
    """a + b (radiosity is linear in the emission): b solved the same first rows with
    other sources (``rows``: how many of b's rows are a's; the rest are its sources)."""
    n = min(rows if rows is not None else len(a.H), len(a.H), len(b.H))
    H = a.H.copy()
    H[:n] += b.H[:n]
    return _Result(H=H,
                   evaluate=_Sum(a.evaluate, b.evaluate),
                   flux=_sum_flux(a.flux, b.flux), escape=a.escape + b.escape,
                   emitters=_join(a.emitters, b.emitters), node=a.node, fixed=a.fixed)


def _join(*emitters) -> tuple[np.ndarray, np.ndarray]:
    """Fixed emitters (tri, L) of several parts as one: radiosity is linear in the
    emission, so a part and a coupling round's answer on the same surface simply add."""
    return (np.concatenate([t for t, _ in emitters] + [np.zeros((0, 3, 3))]),
            np.concatenate([L for _, L in emitters] + [np.zeros((0, 3))]))


def _sum_flux(*fs) -> dict:
    keys = ("incident", "absorbed", "reflected", "emitted")
    return {k: sum((np.asarray(f[k]) for f in fs if f), np.zeros(3)) for k in keys}


def round_settings(settings: SolverSettings, share: float) -> SolverSettings:
    """The settings of a coupling round's re-solve that brings its receivers about
    ``share`` of the light they already have: the BF threshold ``bf_epsilon`` times
    ``ROUND_NOISE^2 / share``, between 1 and :data:`ROUND_EPS_MAX`. The noise the links'
    Russian roulette adds to a receiver grows as sqrt(eps x the light it plays for)
    (:meth:`solver.refine.Refiner.roulette`), so the round's is then at most
    ROUND_NOISE of the first solve's (5 % more together, in quadrature), where a round
    refined to the first solve's threshold spent its links on light that was mostly a
    percent of its receivers' own. A round that brings a ninth of the light or more (a
    closed room's walls and the boxes in it) is refined as the first solve was."""
    f = float(np.clip(ROUND_NOISE ** 2 / max(share, 1e-300), 1.0, ROUND_EPS_MAX))
    return settings if f == 1.0 else replace(settings, bf_epsilon=settings.bf_epsilon * f)


def _plain(scene: SolverScene, ctx: _Context, own: np.ndarray, objects: np.ndarray,
           name: str, corners: np.ndarray | None = None, head: int | None = None,
           lit: np.ndarray | None = None, occluders=None, share: float = 1.0) -> _Result:
    """One hierarchical solve; ``own`` (n,) the rows whose corners and flux it reports,
    ``objects`` the rows whose light it hands on (``escape``, ``emitters``);
    ``corners`` the rows whose corners are gathered into ``H`` (default ``own``; a LOD
    stand-in's changed faces are not: its members are gathered at their own points; nor
    are footprint pieces, whose corners no caller reads: their rows of ``H`` hold their
    roots' mean irradiance);
    ``head``: the result covers the first rows only (``H`` and what ``evaluate`` takes):
    a sub-scene's own rows come first, its occluder copies and fixed emitters after;
    ``lit``: what a coupling round's rows already receive (:func:`_lit`);
    ``share``: an upper estimate of the part of that which the round brings them, which
    sets the round's error budget (:func:`round_settings`);
    ``occluders``: its level's shared occluders (:func:`solver.solve.level_occluders`)."""
    ctx.check()
    t0 = time.perf_counter()
    n = scene.n_triangles
    recv = _receiver(scene)
    if not recv.any():
        return _Result(H=np.zeros((n, 3, 3)), evaluate=_dark, flux=_sum_flux(),
                       escape=np.zeros(3), emitters=_join(),
                       node=dict(name=name, kind="solve", surfaces=0, seconds=0.0),
                       fixed=_no_fixed)
    st = ctx.settings if lit is None else round_settings(ctx.settings, share)
    # on the main thread the user's callbacks reach the solve's batches (its progress and
    # cancel checks); a worker's solve stops when the main thread has seen a cancel
    main = not in_worker()
    sol = solve(scene, st, progress=ctx.relay(name) if main else None,
                cancel=ctx.cancel_requested if main else ctx.cancelled.is_set,
                reference=ctx.ref, checks=False, lit=lit, occluders=occluders)
    H = np.zeros((n, 3, 3))
    read = own if corners is None else corners
    H[read] = np.pi * sol.corner_values("IRRADIANCE", np.flatnonzero(read))
    # the other own rows (footprint pieces: their callers read the input's corners, never
    # theirs) take their root's mean, enough for a coupling round's lit (_lit), without
    # a final gather at every piece corner (a keyboard's solve had 603 pieces to its 6
    # triangles)
    rest = np.flatnonzero(own & ~read & (sol.corner_root[:, 0] >= 0))
    if len(rest):
        H[rest] = sol.root_irradiance()[sol.corner_root[rest]]
    flux = sol.flux(own) if own.any() else _sum_flux()
    esc = _escape(sol, objects) if objects.any() else np.zeros(3)
    emit = _surface_emitters(sol, objects) if objects.any() else _join()
    rep = sol.report
    if head is not None and head < n:
        H, sol = H[:head], sol.head(head)
    node = dict(name=name, kind="solve", surfaces=int(own.sum()),
                seconds=time.perf_counter() - t0, phases=rep["phases"],
                incident_W=np.asarray(flux["incident"]).tolist(),
                reflected_W=np.asarray(flux["reflected"]).tolist(),
                counts={k: rep["counts"][k] for k in ("roots", "elements", "links", "rays",
                                                    "iterations", "residual")},
                capped=bool(rep["counts"].get("refinement_capped", False)),
                **({} if lit is None else dict(light_share=share, bf_epsilon=st.bf_epsilon)))
    return _Result(H=H, evaluate=_SolutionIrradiance(sol), flux=flux, escape=esc,
                   emitters=emit, node=node, fixed=partial(_fixed_emitters, sol),
                   solution=sol)


# A result's ``evaluate`` and ``fixed`` are picklable callables, not closures: a cluster
# solved in a worker process (:func:`solver.parallel.forked_map`) comes back as its result.

def _dark(rows, bary):
    return np.zeros((len(rows), 3))


def _no_fixed(keep, lo, hi):
    return np.zeros((0, 3, 3)), np.zeros((0, 3))


@dataclass
class _SolutionIrradiance:
    """Irradiance (k,3) at points of a plain solve's rows."""
    sol: object

    def __call__(self, rows, bary):
        return np.pi * self.sol.evaluate(rows, bary, "IRRADIANCE")


@dataclass
class _Sum:
    """The sum of two results' irradiance (the same rows solved with other sources)."""
    a: object
    b: object

    def __call__(self, rows, bary):
        return self.a(rows, bary) + self.b(rows, bary)


def _escape(sol, objects: np.ndarray) -> np.ndarray:
    """(3,) reflected flux that the ``objects`` rows send away from themselves — their
    reflected outgoing flux (leaves' (B - Be) A) less what of it they receive back from
    each other through the links: what a coupling round carries out of their cluster
    (their emission is in the environment's own solve, where they emit). Light they send
    to the environment's pieces under them counts as sent out: the environment's
    coupling solve carries its bounce (those pieces are receivers there)."""
    Hh = sol.hierarchy
    src_row = sol.root_source
    obj_root = np.zeros(len(src_row), bool)
    rcv_root = np.zeros(len(src_row), bool)
    ok = src_row >= 0
    obj_root[ok] = objects[src_row[ok]]
    rcv_root[ok] = objects[src_row[ok]]
    leaves = Hh.leaves
    leaves = leaves[obj_root[Hh.root[leaves]]]
    Br = Hh.B - Hh.Be
    BA = Br[leaves] * Hh.area[leaves][:, None]
    lk = sol.links
    m = obj_root[Hh.root[lk.src]] & rcv_root[Hh.root[lk.recv]]
    back = ((Hh.area[lk.recv[m]] * lk.F[m] / Hh.exposure[lk.src[m]])[:, None]
            * Br[lk.src[m]]).sum(0)
    return np.maximum(BA.sum(0) - back, 0.0)


def _surface_emitters(sol, objects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The solved radiosity of the ``objects`` rows as fixed emitters on their own
    surfaces, for the environment's coupling solve: a cut through their hierarchy of at
    most :data:`SURFACE_EMITTERS` elements (their roots, then the largest split first),
    each emitting its mean reflected radiosity (:func:`_fixed_emitters`; a mesh
    emitter's own light is in the environment's first solve). The objects' triangles
    are occluders there, so what they would send each other is blocked, not received.
    A shell proxy -- the objects' box, each face emitting what leaves through it --
    put the light in the wrong place: in a Cornell box (one cluster, the two boxes,
    whose light is half the ceiling's) the ceiling took 20 % less of the boxes' light
    than in the one-solve bake, 10-18 % less light in all; from their own surfaces, 1 %
    less."""
    rows = np.flatnonzero(objects)
    tri = sol.scene.triangles[rows]
    lo, hi = tri.min(axis=(0, 1)), tri.max(axis=(0, 1))
    return _fixed_emitters(sol, objects, lo, hi, SURFACE_EMITTERS, emitted=False)


def _outgoing(emitters: tuple, escape: np.ndarray, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """A cluster's light for a coupling round as fixed emitters (tri (m,3,3), L (m,3)):
    its :data:`SURFACE_EMITTERS` most powerful surface emitters where they are, and the
    rest -- a nested level's many small roots: a chair's parts, a plant's leaves -- as a
    shell proxy of its box [lo, hi] (grown by :data:`PROXY_GROWTH`), each face emitting,
    Lambertian, the rest's power that faces its way (by the emitters' normals), times
    the part of the cluster's light that escapes it (``escape`` (3,)): the proxy's light
    is not occluded by the cluster, as the surface emitters' is. On a 4-office floor at
    depth 1 the clusters have 500-2,000 surface emitters each, the 64 most powerful 62-88 %
    of their power; with all of them as they are, the first round's cluster solves took
    6.2 s instead of 1.8 s, the bake 16.9 s instead of 12.8 s."""
    tri, L = emitters
    if len(tri) <= SURFACE_EMITTERS:
        return tri, L
    normal, area = normals_areas(tri)
    power = np.pi * L * area[:, None]
    order = np.argsort(-power.max(1), kind="stable")
    keep, rest = order[:SURFACE_EMITTERS], order[SURFACE_EMITTERS:]
    total = power.sum(0)
    share = np.divide(escape, total, out=np.zeros(3), where=total > 0).clip(0.0, 1.0)
    w = np.maximum(0.0, normal[rest] @ _AXES.T)                      # (r,6)
    w /= np.maximum(w.sum(1, keepdims=True), 1e-300)
    g = PROXY_GROWTH * np.linalg.norm(hi - lo)
    lo, hi = lo - g, hi + g
    e = hi - lo
    face_area = np.array([e[1] * e[2]] * 2 + [e[0] * e[2]] * 2 + [e[0] * e[1]] * 2)
    face_L = (w.T @ power[rest]) * share / (np.pi * face_area[:, None])  # (6,3)
    return _join((tri[keep], L[keep]), (_box_triangles(lo, hi), np.repeat(face_L, 2, 0)))


_AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8,3) corners of a box, x fastest."""
    return np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1])
                     for x in (lo[0], hi[0])])


def _box_triangles(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(12,3,3) outward triangles of a box, two per face in the order of :data:`_AXES`."""
    c = _box_corners(lo, hi)
    quads = [(1, 3, 7, 5), (0, 4, 6, 2), (2, 6, 7, 3), (0, 1, 5, 4), (4, 5, 7, 6),
             (0, 2, 3, 1)]
    return np.array([[c[q[0]], c[q[i]], c[q[i + 1]]] for q in quads for i in (1, 2)])


_UNIT_BOX = _box_triangles(np.zeros(3), np.ones(3))
_UNIT_BOX_NORMAL = normals_areas(_UNIT_BOX)[0]          # (12,3): +-x, +-y, +-z, two each
_FACE_AXIS = np.repeat([0, 1, 2], 4)                    # (12,): the axis a face is normal to
_FACE_SIGN = np.tile([1, 1, -1, -1], 3)                 # (12,): ... and which way it faces
_FACE_SPAN = np.repeat([[1, 2], [0, 2], [0, 1]], 4, 0)  # (12,2): the axes it spans
_FACES = np.arange(12)
_UNIT_PLANE = _UNIT_BOX[_FACES, 0, _FACE_AXIS]          # (12,): where its plane cuts its axis


def _radius_and_distance(tri: np.ndarray, c: np.ndarray, box_min: np.ndarray,
                         box_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m,) radii of triangles tri (m,3,3) about their centres c (m,3), and (m,) the
    centres' distances from the box [box_min, box_max] (0 inside)."""
    return radii(tri, c), box_distance(c, box_min, box_max)


def incident_bound(tri: np.ndarray, L: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
                   per_triangle: bool = False) -> np.ndarray:
    """An upper bound (3,) on the flux (W) that triangles tri (m,3,3) emitting the
    Lambertian radiance L (m,3) from their front can send into the box [box_min, box_max],
    occlusion ignored: each one's power pi L A times a bound on its form factor to the box,
    the smaller of two (both hold for every point of the triangle, of radius r about its
    centre c):

    - near: the form factor from c to the box grown by r (every point of the triangle sees
      the box inside that grown box, from c's point of view), summed over the grown box's
      faces (Lambert's contour integral, clipped to the hemisphere); 1 where c is inside;
    - far: the box's faces that some corner of the triangle is in front of, their area
      over pi d^2 (d: c's distance from the box less r), times a bound on the emitter's
      cosine towards the box.

    Emitters large for their distance are first split (their quarters bound tighter).
    ``per_triangle``: the bound (m,3) of each triangle instead of their sum."""
    m = len(tri)
    if m == 0:
        return np.zeros((0, 3)) if per_triangle else np.zeros(3)
    origin = np.arange(m)
    c = tri.mean(1)
    r, d = _radius_and_distance(tri, c, box_min, box_max)
    for _ in range(BOUND_SPLITS):
        big = r > BOUND_ANGLE * d
        if not big.any():
            break
        tri = np.concatenate([tri[~big], subdivide(tri[big]).reshape(-1, 3, 3)])
        L = np.concatenate([L[~big], np.repeat(L[big], 4, 0)])
        origin = np.concatenate([origin[~big], np.repeat(origin[big], 4)])
        c = tri.mean(1)
        r, d = _radius_and_distance(tri, c, box_min, box_max)
    n, A = normals_areas(tri)
    lo, hi = box_min - r[:, None], box_max + r[:, None]
    e = hi - lo
    inside = ((c >= lo) & (c <= hi)).all(1)
    # near: only the grown box's faces whose plane c is in front of bring it light (the
    # others' form factor is 0, as point_to_clipped_triangle finds it), and none where c
    # is inside (1 there); each face's plane lies at lo + U e along its axis, as its corners
    plane = lo[:, _FACE_AXIS] + _UNIT_PLANE * e[:, _FACE_AXIS]                  # (m,12)
    front = np.where(_FACE_SIGN > 0, c[:, _FACE_AXIS] > plane, c[:, _FACE_AXIS] < plane)
    front &= (e[:, _FACE_SPAN[:, 0]] * e[:, _FACE_SPAN[:, 1]] > 0) & ~inside[:, None]
    i, j = np.nonzero(front)
    faces = lo[i, None] + _UNIT_BOX[j] * e[i, None]
    f = np.zeros((len(tri), 12))
    f[i, j] = point_to_clipped_triangle(c[i][:, None], n[i], faces, _UNIT_BOX_NORMAL[j])[:, 0]
    near = np.where(inside, 1.0, np.minimum(f.sum(1), 1.0))
    # far: a face (two of the box's triangles) counts where a corner is in front of it
    box = _box_triangles(box_min, box_max)
    _, ba = normals_areas(box)
    coord, at = tri[:, :, _FACE_AXIS], box[_FACES, 0, _FACE_AXIS]                # (m,3,12), (12,)
    ahead = np.where(_FACE_SIGN > 0, coord > at, coord < at)
    seen = ahead.any(1) @ ba
    d = d - r                     # the triangle's nearest possible point
    # the emitter's cosine towards any box point y from any of its points x: n.(y - x) is
    # at most the box corners' greatest height over its plane
    h = np.max(np.einsum("mx,kx->mk", n, _box_corners(box_min, box_max))
               - np.einsum("mx,mx->m", n, c)[:, None], axis=1)
    cos = np.clip(np.divide(h, d, out=np.ones_like(d), where=d > 0), 0.0, 1.0)
    far = np.divide(seen * cos, np.pi * d * d, out=np.ones_like(d), where=d > 0)
    F = np.minimum(near, far)
    flux = np.pi * L * (A * F)[:, None]
    if not per_triangle:
        return flux.sum(0)
    return np.stack([np.bincount(origin, flux[:, ch], minlength=m) for ch in range(3)], 1)


def incident_estimate(recv: np.ndarray, tri: np.ndarray, L: np.ndarray, occ: Occluders,
                      rng: np.random.Generator, points: int = ESTIMATE_POINTS,
                      rays: int = ESTIMATE_RAYS) -> tuple[np.ndarray, np.ndarray]:
    """An unbiased estimate (3,) of the flux (W) that triangles tri (m,3,3) emitting the
    Lambertian radiance L (m,3) from their front send onto the fronts of the receiving
    triangles recv (r,3,3), occlusion by ``occ`` included, and its standard error (3,).

    ``points`` points y on the receivers (area-weighted) each gather from ``rays``
    emitters drawn in proportion to a bound on the irradiance each sends y
    (:func:`~solver.form_factors.point_to_triangle_bound`, brightest channel): a sample
    is the exact clipped form factor to the emitter drawn times one shadow ray to a
    point on it, over its bound, times the sum of the bounds. Unlike
    :func:`incident_bound` (the flux into a box, unoccluded) it sees the light that
    passes through a cluster's box and the light its members shade."""
    n_r, a_r = normals_areas(recv)
    m, A_R = len(tri), float(a_r.sum())
    if m == 0 or not A_R > 0:
        return np.zeros(3), np.zeros(3)
    n_e, a_e = normals_areas(tri)
    c_e = tri.mean(1)
    r_e = radii(tri, c_e)
    Lm = L.max(1)
    pick = rng.choice(len(recv), points, p=a_r / A_R)
    y = points_at(recv[pick], sample_bary(points, 1, rng))[:, 0]
    ny = n_r[pick]
    # (points, m): bounds on the irradiance (brightest channel) each emitter sends each point
    yy, ee = np.repeat(np.arange(points), m), np.tile(np.arange(m), points)
    w = (np.pi * Lm[ee] * point_to_triangle_bound(y[yy], ny[yy], c_e[ee], r_e[ee], a_e[ee],
                                                 n_e[ee])).reshape(points, m)
    W = w.sum(1)
    # draws by each row's cumulative bounds, as one search: row i's scaled to [i, i + 1]
    row = np.arange(points)[:, None]
    scale = 1.0 / np.maximum(W, 1e-300)[:, None]
    cum = (np.cumsum(w, 1) * scale + row).ravel()
    u = rng.random((points, rays)) + row
    yi = np.repeat(np.arange(points), rays)
    e = np.minimum(np.searchsorted(cum, u.ravel(), side="right") - yi * m, m - 1)
    F = point_to_clipped_triangle(y[yi][:, None], ny[yi], tri[e], n_e[e])[:, 0]
    V = occ.segments_visible(y[yi], points_at(tri[e], sample_bary(len(e), 1, rng))[:, 0],
                             ny[yi], n_e[e])
    wb = w[yi, e]
    # a sample's irradiance, pi L F V W / wb: in each channel W F V / Fb x L / L_max
    val = np.divide(np.pi * W[yi] * F * V, wb, out=np.zeros(len(e)), where=wb > 0)[:, None] * L[e]
    E = val.reshape(points, rays, 3).mean(1)          # (points,3) irradiance estimates
    return A_R * E.mean(0), A_R * E.std(0) / np.sqrt(points)


def relevant_emitters(tri: np.ndarray, L: np.ndarray, box_min: np.ndarray,
                      box_max: np.ndarray, tail: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fixed emitters (tri (m,3,3), radiance L (m,3)) that matter to the cluster in
    the box [box_min, box_max], by the rule of :func:`relevant_lights` on their
    :func:`incident_bound`: the brightest first, until those left out bring together at
    most ``tail`` of what they all bring (bounds, occlusion ignored). Returns the kept
    (tri, L) and their bounds (k,3)."""
    keep, b = _relevant(tri, L, box_min, box_max, tail)
    return tri[keep], L[keep], b[keep]


def _relevant(tri: np.ndarray, L: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
              tail: float, two_sided: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`relevant_emitters`' choice as a mask (m,) bool, and every emitter's bound
    (m,3); ``two_sided`` (m,) bool: those emit from both faces (both bounds add)."""
    b = incident_bound(tri, L, box_min, box_max, per_triangle=True)
    if two_sided is not None and two_sided.any():
        b[two_sided] += incident_bound(tri[two_sided][:, ::-1], L[two_sided], box_min,
                                       box_max, per_triangle=True)
    return relevant_lights(b.max(1)[:, None], tail)[:, 0], b


def _piece_planes(tri: np.ndarray, group: np.ndarray, mask: np.ndarray) -> tuple:
    """The planar regions (:func:`_planes`) of a cluster's footprint pieces (the
    ``mask`` rows of tri (m,3,3), ``group`` as for :func:`_groups`) -- receivers of its
    solve beside its members -- as (lo (q,3), hi (q,3), normal (q,3), offset (q,)):
    each region's box, its unit normal n and n.x on it."""
    planes = _planes(tri, group, mask)
    pts = [p for _, _, p in planes]
    normal = np.array([n for _, n, _ in planes])
    offset = np.array([n @ o for o, n, _ in planes])
    return (np.array([p.min(0) for p in pts]), np.array([p.max(0) for p in pts]),
            normal, offset)


def _receiver_distance(c: np.ndarray, normal: np.ndarray, box_min, box_max, planes
                       ) -> np.ndarray:
    """(m,) distances of element centres c (m,3) with unit normals (m,3) from what a
    cluster's solve receives on: its members' box [box_min, box_max] and, unless they
    lie in its plane (coplanar surfaces exchange no light), each planar region of its
    pieces' box (:func:`_piece_planes`)."""
    dist = box_distance(c, box_min, box_max)
    if planes is None:
        return dist
    lo, hi, pn, off = planes
    tol = 1e-6 * max(float(np.linalg.norm(box_max - box_min)), 1e-300)
    for j in range(len(lo)):     # a loop over the pieces' few planar regions
        inside = ((np.abs(c @ pn[j] - off[j]) <= tol + 1e-6 * np.abs(off[j]))
                  & (normal @ pn[j] > COPLANAR_COS))
        dist = np.where(inside, dist, np.minimum(dist, box_distance(c, lo[j], hi[j])))
    return dist


def _fixed_emitters(sol, keep_rows: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
                    cap: int = FIXED_EMITTERS, emitted: bool = True, planes=None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The solved radiosity of a (sub-)environment as emitting triangles, for the cluster
    in the box [box_min, box_max]: a cut through its hierarchy on the roots of
    ``keep_rows``, top down, an element split into its children while its size (the
    radius of its corners about its centre) exceeds :data:`FIXED_EMITTER_ANGLE` times its
    centre's distance from the box (or, given its footprint pieces' ``planes``, from what
    it receives on: :func:`_receiver_distance`), to ``cap`` elements at most (the roots
    at least); each element with L = B / (pi e), its mean radiosity over its exposed part
    (B includes emission; ``emitted`` False: B - Be, its reflected light). Elements near
    the cluster are then fine (the floor in the cluster's own penumbra beside its
    footprint), far ones coarse. A cut by count alone (the deepest
    level with at most 32 elements) spread the bright floor's light over the dark floor
    beside the cluster: the chair's seat and back 2-3 % off the one-solve bake at
    MEDIUM. At 1.0 rather than 0.5 (fewer, larger fixed emitters far from the cluster,
    which its own refinement subdivides as sources where it needs to) a 16-office
    floor's solve at depth 1 has 9 % fewer links and took 54.8 s against 61.9 s, the
    same reflected flux; the chair's per-vertex RMS against the one-solve bake at MEDIUM
    3.8 -> 4.0 %. The exposed part: an element partly under an object emits B / e, the
    object hiding the rest, so the light that leaves is B A, as in the environment's
    solve."""
    Hh = sol.hierarchy
    src = sol.root_source
    # rows past the caller's are its sources (and past a trimmed solution's own rows)
    keep = np.zeros(max(len(keep_rows), int(src.max(initial=-1)) + 1), bool)
    keep[:len(keep_rows)] = keep_rows
    keep_root = np.zeros(len(src), bool)
    keep_root[src >= 0] = keep[src[src >= 0]]
    on = keep_root[Hh.root] & (Hh.B.max(1) > 0)
    sel = np.flatnonzero(on & (Hh.level == 0))
    done = []
    count = len(sel)
    while len(sel):
        c = Hh.centre[sel]
        size = radii(Hh.tri[sel], c)
        dist = _receiver_distance(c, Hh.normal[sel], box_min, box_max, planes)
        split = (Hh.first_child[sel] >= 0) & (size > FIXED_EMITTER_ANGLE * dist)
        if count + 3 * int(split.sum()) > cap:   # the nearest first, to the cap
            order = np.argsort(dist[split] - size[split], kind="stable")
            room = max(0, (cap - count) // 3)
            part = np.flatnonzero(split)[order[room:]]
            split[part] = False
        done.append(sel[~split])
        kids = Hh.children(sel[split]).ravel()
        count += 3 * int(split.sum())
        sel = kids[on[kids]]
    e = np.concatenate(done) if done else sel
    return Hh.tri[e], Hh.exposed_B(e, emitted) / np.pi


def _supports(scene: SolverScene, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Objects stacked on others among ``rows`` (a monitor on a table), for recursive
    localisation (§4.5: "clusters that contain objects stacked on top of other objects").
    An object rests on a *support* when its lowest point is within :data:`REST_TOL` of the
    support's box height from the support's top and their horizontal extents overlap (z is
    up, as in Blender); objects marked CLUSTER never support.

    Returns (tops, resting): rows of the supports' upward faces at their top -- where the
    stacked objects' footprints are cut --, and rows of the objects that rest on a support
    and carry none themselves -- the sub-clusters' members. Everything else (the supports,
    objects standing beside them) is the nested level's environment. Both are empty when
    nothing rests on anything."""
    none = rows[:0]
    oid = scene.object_id[rows]
    ids, inv = np.unique(oid, return_inverse=True)
    if len(ids) < 2:
        return none, none
    lo = np.full((len(ids), 3), np.inf)
    hi = np.full((len(ids), 3), -np.inf)
    p = scene.triangles[rows]
    for a in range(3):
        np.minimum.at(lo[:, a], inv, p[:, :, a].min(1))
        np.maximum.at(hi[:, a], inv, p[:, :, a].max(1))
    tol = REST_TOL * (hi[:, 2] - lo[:, 2])                   # (supporter,)
    rests = np.abs(lo[None, :, 2] - hi[:, None, 2]) <= tol[:, None]  # [s, o]: o on s's top
    overlap = ((lo[None, :, :2] < hi[:, None, :2]) & (hi[None, :, :2] > lo[:, None, :2])).all(-1)
    on = rests & overlap & ~np.eye(len(ids), dtype=bool)
    on &= np.array([not (scene.role[rows[inv == i]] == CLUSTER).any()
                    for i in range(len(ids))])[:, None]      # a loop over objects
    sup, stacked = on.any(1), on.any(0) & ~on.any(1)
    nz = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    up = nz[:, 2] > 0.9 * np.linalg.norm(nz, axis=1)
    top = up & (p[:, :, 2].max(1) >= hi[inv, 2] - tol[inv])
    return rows[sup[inv] & top], rows[stacked[inv]]


def _map(ctx: _Context, fn, jobs: list, size=None, what: str = "clusters solved") -> list:
    """fn over jobs (independent solves) on ``ctx.threads`` workers from the outermost
    level: forked processes where the platform forks (embreex's ray queries hold the GIL,
    so threads would share one core for them: :mod:`solver.parallel`), threads elsewhere;
    nested levels run in their worker. The main thread polls the user's cancel check and
    reports progress while it waits. ``size``: per job, an estimate of its cost (its
    receiving triangles); the largest start first, so that the last to finish is a small
    one (results still in job order). ``what``: the progress message's words for the
    jobs done."""
    if size is not None and len(jobs) > 1:
        order = np.argsort(-np.asarray(size, float), kind="stable")
        out = _map(ctx, fn, [jobs[i] for i in order], what=what)
        back = [None] * len(jobs)
        for i, r in zip(order, out):
            back[i] = r
        return back
    if in_worker() or ctx.threads < 2 or len(jobs) < 2:
        out = []
        for i, j in enumerate(jobs):
            ctx.poll(f"cluster {i + 1} of {len(jobs)}", i / max(len(jobs), 1))
            out.append(fn(j))
        return out

    def poll(done):
        ctx.poll(f"{what}: {done} of {len(jobs)}", done / len(jobs))

    if CAN_FORK:
        return forked_map(fn, jobs, ctx.threads, poll)
    work = as_worker(fn)
    with ThreadPoolExecutor(max_workers=ctx.threads) as pool:
        futs = [pool.submit(work, j) for j in jobs]
        try:
            while True:
                done = sum(f.done() for f in futs)
                poll(done)
                if done == len(futs):
                    break
                wait(futs, timeout=0.1, return_when=FIRST_EXCEPTION)
                if any(f.done() and f.exception() for f in futs):
                    break
        except BaseException:
            ctx.cancelled.set()
            raise
        return [f.result() for f in futs]


def _solve_level(scene: SolverScene, env: np.ndarray, depth: int, ctx: _Context,
                 name: str, cast_on: np.ndarray | None = None, head: int | None = None,
                 occluders=None, read: int | None = None) -> _Result:
    """Localise ``scene`` once (stages 1-6) and solve its parts; ``env`` (n,) its
    environment, ``cast_on`` the environment rows footprints fall on (all by default; a
    nested level's supports only: shadows elsewhere are in its environment solve, where
    its sub-clusters occlude); ``head`` as for :func:`_plain`; ``occluders``: a nested
    level's, shared by all its sub-solves and those of the levels below it (the top
    level's clusters, solved in worker processes, each build their own); ``read``: the
    caller reads the corners of the first ``read`` rows only (all by default; a nested
    level's caller its cluster's members, not the footprint pieces after them, whose rows
    of ``H`` then hold their roots' mean irradiance, as :func:`_plain` gives its unread
    rows). A level without clusters is solved in one piece."""
    t0 = time.perf_counter()
    n = scene.n_triangles
    recv = _receiver(scene)
    objects = ~env & recv
    reads = np.arange(n) < (n if read is None else read)   # rows whose corners are read
    recv_env = env & recv
    sp = (split(scene, env, ctx.settings, ctx.phi, cast_on)
          if objects.any() and recv_env.any() else None)
    why = one_piece(sp, ctx.phi, ctx.settings, top=depth == ctx.settings.recursion_depth)
    if sp is None or sp.n_clusters == 0 or why is not None:
        t_split = time.perf_counter() - t0
        res = _plain(scene, ctx, recv, objects, name, recv & reads, head=head,
                     occluders=occluders)
        if why is not None:
            res.node.update(one_piece=why, split_seconds=t_split)
        return res
    sp = pack(sp, scene.triangles)   # small clusters: one solve with a neighbour
                                     # (sp.solve_group)
    t_split = time.perf_counter() - t0
    c, label = sp.n_clusters, sp.label

    # detach: cut the footprints out of the environment's receiving regions
    ctx.poll(f"{name}: {c} clusters, cutting their footprints", phase="localise")
    t1 = time.perf_counter()
    er = np.flatnonzero(recv_env)
    group = _groups(scene)
    pc = cut(scene.triangles[er], group[er],
             [(poly, k) for k in range(c) for (_, poly) in sp.footprints[k]],
             boxes=(sp.box_min, sp.box_max))
    src = er[pc.source]
    n_p = len(pc.tri)
    whole = (pc.label < 0) & (np.abs(pc.tri - scene.triangles[src]).max(axis=(1, 2)) == 0)
    m_off = int(scene.material_id.max()) + 1
    # pieces under a cluster form their own regions (material id) and are baked by its solve
    pieces = _take(scene, src, triangles=pc.tri,
                   material_id=scene.material_id[src] + m_off * (pc.label + 1))
    pieces["baked"] = scene.baked[src] & (pc.label < 0)
    is_object = scene.role[src] != ENVIRONMENT      # a support (table) in a nested level
    other_env = _take(scene, np.flatnonzero(env & ~recv))  # occluders, fixed emitters
    t_detach = time.perf_counter() - t1

    # 1. the environment, with the clusters as occluders only -- that emit, where they
    # are mesh emitters: their direct light is the environment's, like the lights'
    env_scene, _ = _assemble([pieces, other_env,
                              _as_occluder(_take(scene, np.flatnonzero(label >= 0)),
                                           emit=True)],
                             scene.lights)
    ne = env_scene.n_triangles
    env_own = np.zeros(ne, bool)
    env_own[:n_p] = pc.label < 0
    env_obj = np.zeros(ne, bool)
    env_obj[:n_p] = is_object
    # the whole input triangles' corners are read from the environment's solve; a cut
    # one's from its pieces at the input's corners (_LevelIrradiance), not at theirs
    env_corners = np.zeros(ne, bool)
    # (a nested level's footprint pieces: no caller reads their corners)
    env_corners[:n_p] = (pc.label < 0) & whole & reads[src]
    res_env = _plain(env_scene, ctx, env_own, env_obj, name + "/environment", env_corners,
                     head=n_p, occluders=occluders)
    ctx.poll(f"{name}: environment solved")

    # 2. every cluster, with the environment's light as fixed emitters
    members = [np.flatnonzero(label == k) for k in range(c)]
    piece_of = [np.flatnonzero(pc.label == k) for k in range(c)]
    no_light = (np.zeros((0, 3, 3)), np.zeros((0, 3)))
    # what a cluster's solve receives on: its members and its footprint's pieces
    piece_min, piece_max = _boxes(pc.tri, pc.label, c)
    recv_min, recv_max = np.minimum(sp.box_min, piece_min), np.maximum(sp.box_max, piece_max)
    # where its environment's light must be fine: near its members and near its pieces
    # out of their own plane (a wall in a lamp's footprint, lit by the floor at its foot:
    # with the members' box alone, the floor there was emitters 1.5 m wide, and the
    # wall's lowest 30 cm 10-23 % too bright)
    piece_planes = [_piece_planes(pc.tri, group[src], pc.label == k) if len(piece_of[k])
                    else None for k in range(c)]

    emitting = (label >= 0) & (scene.emission.max(1) > 0)

    def lamps(k):
        """The other clusters' mesh emitters that light cluster k, chosen as fixed
        emitters are (:func:`relevant_emitters`): a lamp in the next office, as the
        lights are."""
        rows = np.flatnonzero(emitting & (label != k))
        if not len(rows):
            return rows
        keep, _ = _relevant(scene.triangles[rows], scene.emission[rows], recv_min[k],
                            recv_max[k], ctx.settings.link_eps,
                            scene.emission_two_sided[rows])
        return rows[keep]

    def cluster_scene(k, fixed, lights, dark):
        """Cluster k's sub-scene: members, its pieces, the rest of the environment and
        its neighbours as occluders, inherited fixed emitters, the other clusters' mesh
        emitters that light it, the given fixed emitters; ``dark``: every emission but
        the given fixed emitters' off (a coupling round)."""
        near = np.flatnonzero(np.isin(label, sp.neighbours[k]))  # their shadows reach k's
        off = dict(emission=0.0) if dark else {}
        si = standins[k]
        own = (_take(scene, members[k], **off) if si is None else  # LOD: receives on its stand-in
               _take(scene, members[k][si.source], triangles=si.tri, **off))
        parts = [own,
                 _rows(pieces, piece_of[k], baked=scene.baked[src[piece_of[k]]], **off),
                 _as_occluder(_rows(pieces, np.flatnonzero(pc.label != k))),
                 _rows(other_env, np.arange(len(other_env["rho"])), **off),
                 _as_occluder(_take(scene, near)), _new(fixed[0], fixed[1], -1)]
        if not dark:
            parts.append(_as_emitter(_take(scene, lamps(k))))
        sub, _ = _assemble(parts, lights)
        nm, nk = len(own["rho"]), len(piece_of[k])
        sub_own = np.zeros(sub.n_triangles, bool)
        sub_own[:nm + nk] = True
        sub_own &= _receiver(sub)
        # objects (not environment) whose light the surface emitters carry out: the
        # members, and in a nested level the pieces of its supports too
        sub_obj = sub_own & (sub.role != ENVIRONMENT)
        return sub, sub_own, sub_obj, nm

    def keep_for(k):
        keep = np.zeros(ne, bool)
        keep[:n_p] = pc.label != k
        return keep

    # level of detail (solver.lod): clusters solved in one piece get a stand-in
    standins: list = [None] * c
    lod_info: list = [None] * c
    targets = (lod.plan(scene, members, sp.received, sp.box_min, sp.box_max,
                        ctx.settings.min_area * ctx.ref.area, ctx.settings.lod_camera)
               if ctx.settings.use_lod else None)
    jobs = []
    for k in range(c):
        fixed = (res_env.fixed(keep_for(k), sp.box_min[k], sp.box_max[k],
                               planes=piece_planes[k])
                 if ctx.settings.coupling else no_light)
        sub, sub_own, sub_obj, nm = cluster_scene(k, fixed, scene.lights.take(sp.lights[:, k]), False)
        sub_env = cast = None
        if depth > 0:
            tops, stacked = _supports(sub, np.arange(nm))
            if len(stacked):
                sub_env = np.ones(sub.n_triangles, bool)
                sub_env[stacked] = False
                cast = np.zeros(sub.n_triangles, bool)
                cast[tops] = True
        if targets is not None:
            t = targets[k]
            lod_info[k] = dict(faces_before=len(members[k]), faces_after=len(members[k]),
                               why=t.why)
            if sub_env is not None:
                lod_info[k]["why"] = "localised again: its sub-clusters have their own LOD"
            elif t.simplify:
                ctx.poll(f"{name}: simplifying cluster {k + 1} of {c}")
                # serial, in the calling thread: fast_simplification is not re-entrant
                standins[k] = lod.stand_in(scene, members[k], group[members[k]], t)
                if standins[k] is None:
                    lod_info[k]["why"] = t.why + "; nothing removable (every vertex on a " \
                        "border or crease)"
                else:
                    lod_info[k]["faces_after"] = standins[k].n_faces
                    sub, sub_own, sub_obj, nm = cluster_scene(k, fixed, scene.lights.take(sp.lights[:, k]), False)
        jobs.append((sub, sub_env, cast, sub_own, sub_obj, f"{name}/{k}", k))

    def own_rows(k):
        """Cluster k's sub-scene rows its results are read on: members, then pieces."""
        return len(members[k]) + len(piece_of[k])

    def on_members(k, sub, sub_own, sub_obj, nm_, lit=None, share=1.0):
        """Cluster k's plain solve as a result on its full-resolution members (in its
        worker: the projection and the members' gather are part of the cluster's solve);
        ``lit`` as for :func:`_plain`."""
        si = standins[k]
        if si is None:   # the members' corners are read, the pieces' are not
            corners = sub_own.copy()
            corners[len(members[k]):] = False
            return _plain(sub, ctx, sub_own, sub_obj, nm_, corners, head=own_rows(k), lit=lit,
                          occluders=occluders, share=share)
        corners = sub_own.copy()
        corners[si.n_faces:] = False  # nor its pieces'
        if not si.interpolated:  # the stand-in's own corners are not needed
            corners[:si.n_simplified] = False
        res = _plain(sub, ctx, sub_own, sub_obj, nm_, corners, lit=lit, share=share)
        return _on_full_mesh(res, si, scene.occluder[members[k]], ctx)

    def cluster_lit(k, n_sub):
        """What cluster k's sub-scene rows have from its solves so far (:func:`_lit`): a
        stand-in's faces take the member each was made from; its pieces then none."""
        si = standins[k]
        H = results[k].H if si is None else results[k].H[si.source]
        return _lit(H, n_sub)

    def run(job):
        sub, sub_env, cast, sub_own, sub_obj, nm_, k = job
        if sub_env is not None:
            # one BVH for the nested level's every sub-solve, which run one after another
            # in the worker that runs the level (so each counts its own rays)
            shared = occluders if occluders is not None else level_occluders(sub)
            return _solve_level(sub, sub_env, depth - 1, ctx, nm_, cast, head=own_rows(k),
                                read=len(members[k]),
                                occluders=shared)
        return on_members(k, sub, sub_own, sub_obj, nm_)

    results = _map(ctx, run, jobs, [int(j[3].sum()) for j in jobs])

    # 3. coupling rounds (block Jacobi; radiosity is linear in the emission, so each round
    # is a dim solve with only the previous round's light as its sources): surface
    # emitters carry the clusters' new light into the environment, whose new light lights the
    # clusters again, until a round carries less than COUPLING_TOL of the reflected light
    rounds = []
    env_total = res_env
    if ctx.settings.coupling:
        reflected = max(float(_sum_flux(res_env.flux, *[r.flux for r in results])
                              ["reflected"].max()), 1e-300)
        new = list(enumerate(results))      # (cluster, its last round's result)
        # what the environment's receivers have, the pieces under the clusters included
        # (its own rows' flux leaves those out): a round's share of it (round_settings)
        env_light = (np.asarray(res_env.solution.flux()["incident"])
                     if res_env.solution is not None else np.zeros(3))
        level_occ = None
        last = np.full(c, np.nan)   # each cluster's upper estimate in the round before (W)
        for rnd in range(COUPLING_ROUNDS):
            pf = sum((r.escape for _, r in new), np.zeros(3))
            if pf.max() <= COUPLING_TOL * reflected:
                break
            outgoing = [_outgoing(r.emitters, r.escape, sp.box_min[k], sp.box_max[k])
                        for k, r in new]
            owner = np.repeat([k for k, _ in new], [len(t) for t, _ in outgoing])
            p_tri, p_L = _join(*outgoing)
            base = _take(env_scene, np.arange(ne), emission=0.0)
            d_scene, _ = _assemble([base, _new(p_tri, p_L, -1)], Lights.empty())
            d_own = np.zeros(d_scene.n_triangles, bool)
            d_own[:ne] = env_own
            d_corners = np.zeros(d_scene.n_triangles, bool)
            d_corners[:ne] = env_corners
            d_env = _plain(d_scene, ctx, d_own, np.zeros(d_scene.n_triangles, bool),
                           f"{name}/coupling {rnd + 1}: environment", d_corners, head=n_p,
                           lit=_lit(env_total.H[:n_p], d_scene.n_triangles),
                           occluders=occluders,
                           share=float(np.max(pf / np.maximum(env_light, 1e-300))))
            env_total = _add(env_total, d_env, ne)
            rounds.append(dict(escaped_W=pf.tolist(), emitters=len(p_tri),
                               environment=d_env.node))
            if rnd == COUPLING_ROUNDS - 1:
                break
            # each cluster is lit again by the environment's answer and, directly, by the
            # other clusters' surface emitters: light one cluster sends another (offices side by
            # side, each pair under the merge threshold) reaches it in this round rather
            # than only by way of the environment
            # Of these fixed emitters each cluster keeps those that bring it light, by the
            # rule lazy linking applies to every source (relevant_emitters, at link_eps):
            # a far office's emitters or floor cost its links to every root of the cluster
            # for next to nothing (a 16-office floor's round: 759k links in 21 s of
            # solves, 14 of 16 offices solved again; this way 13.9 s)
            if level_occ is None:   # the level's occluders (a nested level's are shared)
                level_occ = occluders if occluders is not None else \
                    Occluders(scene.triangles[scene.occluder])

            def offer(k, rnd=rnd, d_env=d_env):
                """Cluster k's fixed emitters of this round (tri, L), how many it was
                offered, and an upper estimate of what they bring it (W, brightest channel)."""
                t, L_ = d_env.fixed(keep_for(k), sp.box_min[k], sp.box_max[k],
                                    planes=piece_planes[k])
                t, L_ = np.concatenate([t, p_tri[owner != k]]), np.concatenate([L_, p_L[owner != k]])
                offered = len(t)
                t, L_, b = relevant_emitters(t, L_, recv_min[k], recv_max[k],
                                             ctx.settings.link_eps)
                est, err = incident_estimate(
                    np.concatenate([scene.triangles[members[k]], pc.tri[piece_of[k]]]),
                    t, L_, level_occ, np.random.default_rng([ctx.settings.seed, rnd, k]))
                most = np.minimum(b.sum(0), est + ESTIMATE_SIGMAS * err).max()
                return t, L_, offered, float(most)

            # the clusters' offers are independent: on the workers (2 s of serial work on a
            # 16-office floor)
            offers = _map(ctx, offer, list(range(c)), what="coupling round: clusters assessed")
            fixed = [(t, L_) for t, L_, _, _ in offers]
            offered = sum(o[2] for o in offers)
            upper = np.array([o[3] for o in offers])
            kept = sum(len(t) for t, _ in fixed)
            # the clusters this round's light hardly reaches are not solved again: the
            # dimmest, while their upper estimates of what they would receive sum to no
            # more than COUPLING_TOL of the reflected light (the rounds' own stopping rule),
            # of those it would add at most SKIP_TOL of their light to
            # -- counting what it would lose in the later rounds too: its answer to this
            # round's light is what lights the others, and itself by way of them, in the
            # next, so what a cluster left out loses is about this round's estimate times
            # 1 / (1 - q), q the ratio of its estimates in this round and the one before
            # (a round's light shrinks geometrically; two boxes facing each other: 18 %,
            # 4 %, 1.5 % of their light; left out of the third on an estimate of 1 %, a box came
            # out 2.4 % darker than HIERARCHICAL)
            has = np.array([r.flux["incident"].max() for r in results])
            # (no estimate before, the first round: q 0; one of 0 before: q at its most)
            with np.errstate(divide="ignore", invalid="ignore"):
                q = np.clip(np.nan_to_num(upper / last, nan=0.0), 0.0, MAX_ROUND_RATIO)
            lost = upper / (1.0 - q)
            last = upper
            small = np.flatnonzero(lost <= SKIP_TOL * has)
            order = small[np.argsort(lost[small], kind="stable")]
            skip = np.zeros(c, bool)
            skip[order[np.cumsum(lost[order]) <= COUPLING_TOL * reflected]] = True
            redo = np.flatnonzero(~skip)
            rounds[-1].update(fixed_emitters=int(kept),
                              fixed_emitters_left_out=int(offered - kept),
                              clusters_skipped=int(skip.sum()),
                              skipped_W=float(lost[skip].sum()))
            djobs = [(k, cluster_scene(k, fixed[k], Lights.empty(), True)) for k in redo]
            # each refined to the error budget of the part of its light the round brings
            # it (round_settings; the surface emitters' whole power for the environment)
            solved = _map(ctx, lambda kj: on_members(kj[0], *kj[1][:3], f"{name}/coupling",
                                                     cluster_lit(kj[0], kj[1][0].n_triangles),
                                                     upper[kj[0]] / max(has[kj[0]], 1e-300)),
                          djobs, [int(j[1][1].sum()) for j in djobs])
            new = list(zip(redo.tolist(), solved))
            for k, r in new:
                results[k] = _add(results[k], r)
            rounds[-1]["clusters_W"] = float(sum(r.flux["incident"].max() for _, r in new))
            # each re-solve names the cluster it is of
            rounds[-1]["clusters"] = [dict(r.node, cluster=k) for k, r in new]
            if not new:
                break

    # 4. reintegrate: every corner from the part that owns it
    where = np.full(n, -1, np.int64)        # the piece a whole environment triangle is
    where[src[whole]] = np.flatnonzero(whole)
    R = find_regions(scene.triangles[er], group[er])
    region_of = np.full(n, -1, np.int64)
    region_of[er[R.good]] = R.region
    local = np.full(n, -1, np.int64)        # a member's row in its cluster's sub-scene
    for k in range(c):
        local[members[k]] = np.arange(len(members[k]))
    piece_local = np.full(n_p, -1, np.int64)  # a piece's row in its cluster's sub-scene
    for k in range(c):
        piece_local[piece_of[k]] = len(members[k]) + np.arange(len(piece_of[k]))

    evaluate = _LevelIrradiance(label=label, local=local, where=where, region_of=region_of,
                                piece_local=piece_local, tri=scene.triangles, pieces=pc,
                                clusters=[r.evaluate for r in results],
                                environment=env_total.evaluate)

    H = np.zeros((n, 3, 3))
    H[src[whole]] = env_total.H[:n_p][whole]
    for k, r in enumerate(results):
        H[members[k]] = r.H[:len(members[k])]
    cut_rows = np.flatnonzero(recv_env & (where < 0) & (region_of >= 0))
    if len(cut_rows):
        H[cut_rows] = evaluate(np.repeat(cut_rows, 3),
                               np.tile(np.eye(3), (len(cut_rows), 1))).reshape(-1, 3, 3)
    flux = _sum_flux(env_total.flux, *[r.flux for r in results])
    node = dict(name=name, kind="localised", surfaces=int(recv.sum()),
                seconds=time.perf_counter() - t0, split_seconds=t_split,
                detach_seconds=t_detach, threshold_W=sp.tau, merges=sp.merges,
                coupling=rounds, environment=res_env.node,
                clusters=[dict(r.node, received_W=float(sp.received[k]),
                               lights=int(sp.lights[:, k].sum()),
                               lights_left_out_W=float(sp.received[k] - _kept_light(sp, k)),
                               exchanged_W=float(sp.exchanged[k]),
                               escaped_W=r.escape.tolist(),
                               box=[sp.box_min[k].tolist(), sp.box_max[k].tolist()],
                               footprints=len(sp.footprints[k]),
                               neighbours=sp.neighbours[k],
                               pieces=int(len(piece_of[k])),
                               **({} if sp.packed is None or len(sp.packed[k]) < 2 else
                                  dict(packed=sp.packed[k])),
                               **({} if lod_info[k] is None else dict(lod=lod_info[k])))
                          for k, r in enumerate(results)])
    if head is not None and head < n:
        H = H[:head]
        evaluate = replace(evaluate, label=label[:head], local=local[:head],
                           where=where[:head], region_of=region_of[:head],
                           tri=scene.triangles[:head])
    return _Result(H=H, evaluate=evaluate, flux=flux,
                   escape=env_total.escape + sum(r.escape for r in results),
                   emitters=_join(env_total.emitters, *[r.emitters for r in results]),
                   node=node)


@dataclass
class _LevelIrradiance:
    """Irradiance (k,3) at points (rows (k,), barycentrics (k,3)) of a localised level's
    scene, each from the part that owns it: a member from its cluster's result, a whole
    environment triangle from the environment's, a cut one from the piece that holds the
    point (in the environment's result or, under a footprint, its cluster's)."""
    label: np.ndarray        # (n,) cluster of every row (-1: environment)
    local: np.ndarray        # (n,) a member's row in its cluster's sub-scene
    where: np.ndarray        # (n,) the piece a whole environment triangle is (-1: cut)
    region_of: np.ndarray    # (n,) a receiving environment row's planar region
    piece_local: np.ndarray  # (pieces,) a piece's row in its cluster's sub-scene
    tri: np.ndarray          # (n,3,3) the level's triangles
    pieces: object           # solver.detach.Pieces
    clusters: list           # per cluster: its result's evaluate
    environment: object      # the environment's (with every coupling round)

    def __call__(self, rows, bary):
        rows = np.asarray(rows, np.int64)
        out = np.zeros((len(rows), 3))
        label, where, region_of, pc = self.label, self.where, self.region_of, self.pieces
        lab = label[rows]
        for k in np.unique(lab[lab >= 0]):
            m = np.flatnonzero(lab == k)
            out[m] = self.clusters[k](self.local[rows[m]], bary[m])
        m = np.flatnonzero((lab < 0) & (where[rows] >= 0))
        if len(m):
            out[m] = self.environment(where[rows[m]], bary[m])
        m = np.flatnonzero((lab < 0) & (where[rows] < 0) & (region_of[rows] >= 0))
        if len(m):
            x = np.einsum("kc,kcx->kx", bary[m], self.tri[rows[m]])
            p, pb = _locate_points(x, region_of[rows[m]], pc)
            pl = pc.label[p]
            e = pl < 0
            out[m[e]] = self.environment(p[e], pb[e])
            for k in np.unique(pl[~e]):
                mk = pl == k
                out[m[mk]] = self.clusters[k](self.piece_local[p[mk]], pb[mk])
        return out


def _on_full_mesh(r: _Result, si, occluder: np.ndarray, ctx: _Context) -> _Result:
    """A cluster solved on its LOD stand-in ``si`` as a result on its full-resolution
    members (``occluder`` (n,) bool: which of them block light). A point of a member is
    projected onto the stand-in (:meth:`lod.StandIn.project`), and then:

    - a member that is a stand-in row itself (kept, or a face the simplifier left as it
      was) is evaluated there, as the sub-solve evaluates its own rows;
    - a point of another member is gathered at the full-resolution point itself, with its
      own face's normal, through the links of the stand-in leaf its projection lands in
      (:func:`_full_resolution_gather`): the stand-in carries the solve (its elements'
      radiosity, the links' structure), the user's mesh the final gather -- the light a
      point receives depends on its normal at every resolution, and a stand-in face
      differs from the faces it replaces by up to tens of degrees (measured on the office
      plants' leaves: the per-vertex error grew from the solver's seed noise at under 5
      degrees to 30-45 % over 10 degrees when the gather took the stand-in face's normal);
    - but when the stand-in has at most 1/:data:`lod.INTERPOLATE_RATIO` of the members'
      faces (a heavy object), a point takes the linear interpolation of the sub-solve's
      gather at the corners of the stand-in face it lands on: one gather per stand-in
      corner, not per full-resolution corner, keeps a heavy object's cost independent of
      its triangle count.

    Rows past the members (its footprint pieces) follow the stand-in in the sub-scene,
    unchanged. ``H`` is the result at every member corner."""
    n = len(si.full_tri)
    full = None
    if not si.interpolated and r.solution is not None:
        sub = r.solution.scene
        nf = si.n_faces            # the stand-in's rows come first in the sub-scene
        rest = np.flatnonzero(sub.occluder[nf:] & ~r.solution.degenerate[nf:]) + nf
        full = Occluders(np.concatenate([si.full_tri[occluder], sub.triangles[rest]]))

    ev = _FullMeshIrradiance(result=r, standin=si, full=full, settings=ctx.settings)
    H = ev(np.repeat(np.arange(n), 3), np.tile(np.eye(3), (n, 1)),
           si.corner_projection).reshape(n, 3, 3)
    return _Result(H=H, evaluate=ev, flux=r.flux, escape=r.escape, emitters=r.emitters,
                   node=r.node, fixed=r.fixed)


@dataclass
class _FullMeshIrradiance:
    """Irradiance (k,3) at points of a LOD cluster's full-resolution members (rows past
    them: its footprint pieces), as :func:`_on_full_mesh` describes."""
    result: _Result          # the solve on the stand-in
    standin: object          # solver.lod.StandIn
    full: Occluders | None   # the sub-scene's occluders with the full-resolution members
    settings: SolverSettings

    def __call__(self, rows, bary, projected=None):
        si, r = self.standin, self.result
        n, s = len(si.full_tri), si.n_simplified
        rows = np.asarray(rows, np.int64)
        bary = np.asarray(bary, float)
        m = rows < n
        if projected is None:
            sr, sb = rows - n + si.n_faces, bary.copy()
            sr[m], sb[m] = si.project(rows[m], bary[m])
        else:  # every member corner, projected once per stand-in
            sr, sb = projected
        out = np.zeros((len(rows), 3))
        simp = m & (sr < s) & si.interpolated
        proj = np.zeros(len(rows), bool)
        if self.full is not None:
            proj[m] = si.kept_row[rows[m]] < 0
        if simp.any():  # the sub-solve's gather at the simplified faces' corners
            out[simp] = np.einsum("kc,kcx->kx", sb[simp], r.H[:s][sr[simp]])
        if proj.any():
            out[proj] = _full_resolution_gather(
                r, self.full, si.full_tri[rows[proj]], bary[proj], sr[proj], sb[proj],
                self.settings)
        rest_ = ~simp & ~proj
        if rest_.any():
            out[rest_] = r.evaluate(sr[rest_], sb[rest_])
        return out


def _full_resolution_gather(r: _Result, occ: Occluders, tri: np.ndarray, bary: np.ndarray,
                            s_row: np.ndarray, s_bary: np.ndarray, st: SolverSettings
                            ) -> np.ndarray:
    """Irradiance (k,3) at points of full-resolution triangles ``tri`` (k,3,3),
    barycentric ``bary`` (k,3), each gathered with its triangle's normal through the link
    path of the leaf of ``r``'s sub-solve that holds its projection (sub-scene row
    ``s_row`` (k,), barycentric ``s_bary`` (k,3)), against the occluders ``occ`` (the
    sub-scene's with the full-resolution members in place of the stand-in).

    Each distinct point (a corner shared by coplanar triangles is one) becomes an extra
    element below its leaf (a copy of the hierarchy with a childless row per point
    appended: the point's triangle, normal and centre, the leaf as parent), so that
    :class:`~solver.final_gather.FinalGather` collects the leaf's and its ancestors'
    links at the point, as it does for an output point of the stand-in."""
    t0 = time.perf_counter()
    nrm, area = normals_areas(tri)
    # a corner shared by coplanar triangles is one point (as Solution.irradiance counts
    # them): the same position and, to NORMAL_KEY, the same normal (+ 0.0: a rounded -0.0
    # is 0.0, byte for byte)
    sel, back = distinct_points(point_keys(np.round(nrm * NORMAL_KEY) + 0.0,
                                           np.einsum("kc,kcx->kx", bary, tri)))
    tri, bary, s_row, s_bary, nrm, area = (a[sel] for a in (tri, bary, s_row, s_bary, nrm,
                                                            area))
    sol = r.solution
    H = sol.hierarchy
    x = np.einsum("kc,kcx->kx", s_bary, sol.scene.triangles[s_row])
    root, rb = _locate_in_roots(sol, s_row, x)
    leaf = sol.gather.leaf_of(root, rb)
    k = len(tri)
    H2 = object.__new__(Hierarchy)
    H2.__dict__.update(H.__dict__)
    centre = tri.mean(1)
    extra = dict(tri=tri, normal=nrm, centre=centre, radius=radii(tri, centre), area=area,
                 parent=leaf, first_child=np.full(k, -1, np.int64), level=H.level[leaf] + 1)
    for f in Hierarchy._FIELDS:   # the rest as the leaf's (never read: points are no source)
        v = extra[f] if f in extra else getattr(H, f)[leaf]
        setattr(H2, f, np.concatenate([getattr(H, f), v]))
    H2.n = H.n + k
    rays0 = occ.rays
    g = FinalGather(H2, sol.links, sol.scene.lights, occ, st.shadow_rays, st.light_samples,
                    st.seed, threads=max(1, int(st.threads)), bright=sol.gather.bright)
    E = g.irradiance(H.n + np.arange(k), bary)
    phases, counts = sol.report["phases"], sol.report["counts"]
    phases["evaluate"] = phases.get("evaluate", 0.0) + time.perf_counter() - t0
    counts["evaluated_points"] = counts.get("evaluated_points", 0) + k
    counts["rays"] += occ.rays - rays0
    if "counts" in r.node:
        r.node["counts"]["rays"] += occ.rays - rays0
    return E[back]


def _locate_in_roots(sol, s_row: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The root of ``sol`` that holds each point ``x`` (k,3) of sub-scene rows ``s_row``
    (k,), and the point's barycentric coordinates in it (as
    :meth:`solver.solve.Solution.evaluate` locates a point)."""
    H = sol.hierarchy
    cand = sol.corner_root[s_row]
    best_r = cand[:, 0].copy()
    best_b = np.full((len(x), 3), np.nan)
    best_s = np.full(len(x), -np.inf)
    for j in range(3):
        bb = triangle_bary(x, H.tri[cand[:, j]])
        sc = bb.min(1)
        better = sc > best_s
        best_s[better], best_r[better], best_b[better] = sc[better], cand[better, j], bb[better]
    miss = best_s < -1e-6
    if miss.any():   # the point lies in a root none of the row's corners is in
        reg = sol.root_region[best_r[miss]]
        by_region = np.argsort(sol.root_region, kind="stable")
        lo = np.searchsorted(sol.root_region[by_region], reg, side="left")
        hi = np.searchsorted(sol.root_region[by_region], reg, side="right")
        best_r[miss], best_b[miss] = _locate_csr(x[miss], H.tri, by_region, lo, hi - lo)
    best_b = np.clip(best_b, 0, 1)
    return best_r, best_b / best_b.sum(1, keepdims=True)


def _locate_points(x: np.ndarray, region: np.ndarray, pc) -> tuple[np.ndarray, np.ndarray]:
    """The piece (of ``pc``) of the given region that holds each point, and the point's
    barycentric coordinates in it; one vectorised search per region."""
    piece = np.zeros(len(x), np.int64)
    bary = np.zeros((len(x), 3))
    for r in np.unique(region):
        m = np.flatnonzero(region == r)
        cand = np.flatnonzero(pc.region == r)
        pts = np.concatenate([x[m], np.repeat(x[m][-1:], (-len(m)) % 3, 0)])
        best, b = _locate_corners(pc.tri[cand], pts.reshape(-1, 3, 3))
        piece[m] = cand[best.ravel()[:len(m)]]
        bary[m] = b.reshape(-1, 3)[:len(m)]
    return piece, bary


# ---------------------------------------------------------------------------- entry point

@dataclass
class LocalisedSolution:
    """A localised solve's result, with the interface of :class:`solver.solve.Solution`
    that the Blender side uses (``corner_values``, ``evaluate``, ``flux``, ``report``)."""

    scene: SolverScene
    H: np.ndarray            # (n,3,3) irradiance at every input corner
    _evaluate: object
    _flux: dict
    report: dict

    def _convert(self, tri: np.ndarray, H: np.ndarray, output: str) -> np.ndarray:
        if output == "IRRADIANCE":
            return H / np.pi
        if output == "RADIANCE":
            s = self.scene
            return s.rho[tri][..., None, :] * H / np.pi + s.emission[tri][..., None, :] \
                if H.ndim == 3 else s.rho[tri] * H / np.pi + s.emission[tri]
        raise SolverError(f"unknown output {output!r}; use 'IRRADIANCE' or 'RADIANCE'")

    def corner_values(self, output: str = "IRRADIANCE", triangles=None) -> np.ndarray:
        tri = (np.arange(self.scene.n_triangles) if triangles is None
               else np.asarray(triangles, np.int64))
        return self._convert(tri, self.H[tri], output)

    def evaluate(self, tri_index, bary, output: str = "IRRADIANCE") -> np.ndarray:
        tri_index = np.asarray(tri_index, np.int64)
        H = self._evaluate(tri_index, np.asarray(bary, float))
        return self._convert(tri_index, H, output)

    def flux(self) -> dict:
        """Power (W, per channel) over every receiving surface: incident, absorbed,
        reflected, emitted (as :meth:`solver.solve.Solution.flux`)."""
        return dict(self._flux)


def solve_localised(scene: SolverScene, settings: SolverSettings | None = None,
                    progress=None, cancel=None) -> LocalisedSolution:
    """Solve ``scene`` by localisation (module docstring); the callbacks as for
    :func:`solver.solve.solve`, called from the calling thread only."""
    settings = settings or SolverSettings()
    settings.validate()
    scene.validate()
    check_scene(scene)
    t0 = time.perf_counter()
    ref = scene_reference(scene)
    if not ref.b_ref > 0:
        raise SolverError("the lights and emitters of the scene emit no light")
    ctx = _Context(settings=settings, ref=ref, phi=ref.b_ref * ref.area, cancel=cancel,
                   progress=progress, threads=max(1, int(settings.threads)))
    ctx.poll("clustering", phase="cluster")
    env = environment_mask(scene.triangles, scene.object_id, scene.role)
    # the environment found by the rule is environment in every part from here on
    work = replace(scene, role=np.where(env, ENVIRONMENT, scene.role).astype(np.int8))
    res = _solve_level(work, env, settings.recursion_depth, ctx, TOP)
    phases: dict = {}
    counts = dict(roots=0, elements=0, links=0, rays=0)
    capped = []
    solves = 0

    def walk(node, depth=0):
        nonlocal solves
        node["depth"] = depth
        solves += "counts" in node and node.get("kind") == "solve"
        if node.get("capped"):
            capped.append(node["name"])
        for k, v in node.get("phases", {}).items():
            phases[k] = phases.get(k, 0.0) + v
        for k in counts:
            counts[k] += node.get("counts", {}).get(k, 0)
        phases["cluster"] = phases.get("cluster", 0.0) + node.get("split_seconds", 0.0)
        phases["localise"] = phases.get("localise", 0.0) + node.get("detach_seconds", 0.0)
        kids = [node.get("environment")] + node.get("clusters", [])
        for r in node.get("coupling", []):
            kids += [r.get("environment")] + r.get("clusters", [])
        for child in kids:
            if child:
                walk(child, depth + 1)

    walk(res.node)
    n_clusters = 0

    def count(node):
        nonlocal n_clusters
        n_clusters += len(node.get("clusters", []))
        for ch in node.get("clusters", []):
            count(ch)

    count(res.node)
    _, area = normals_areas(scene.triangles)
    counts.update(input_triangles=scene.n_triangles,
                  degenerate_triangles=int(is_degenerate(area, scene.triangles).sum()),
                  clusters=n_clusters, solves=solves, refinement_capped=bool(capped))
    if settings.use_lod:
        lods = []

        def leaves(node):  # the clusters solved in one piece carry the LOD decision
            for ch in node.get("clusters", []):
                if ch.get("clusters"):
                    leaves(ch)
                elif "lod" in ch:
                    lods.append(ch["lod"])

        leaves(res.node)
        counts.update(lod_simplified=sum(d["faces_after"] < d["faces_before"] for d in lods),
                      lod_faces_before=sum(d["faces_before"] for d in lods),
                      lod_faces_after=sum(d["faces_after"] for d in lods))
    notes = [f"refinement capped by the memory budget in {', '.join(capped)}"] if capped else []
    if "one_piece" in res.node:
        notes.append(f"solved in one piece: {res.node['one_piece']}"
                     + ("; the level of detail, which grades clusters, simplified nothing"
                        if settings.use_lod else ""))
    report = dict(phases=phases, counts=counts, method="LOCALISED",
                  seconds=time.perf_counter() - t0, hierarchy=res.node, notes=notes)
    return LocalisedSolution(scene=scene, H=res.H, _evaluate=res.evaluate, _flux=res.flux,
                             report=report)


def preview(scene: SolverScene, settings: SolverSettings | None = None) -> list[dict]:
    """Clustering and localisation only (no solve), for the artist's preview: one dict per
    cluster, depth first — ``id``, ``parent`` (-1 at the top), ``depth``, ``box_min`` /
    ``box_max`` (tight box), ``grown_min`` / ``grown_max`` (grown by its footprints),
    ``footprints`` (convex (h,3) polygons), ``triangles`` (rows of ``scene``), ``object_ids``,
    ``surfaces``, ``received_W``, ``exchanged_W``, ``neighbours`` (ids of the clusters whose
    shadows meet its own), ``solved_with`` (the id of the cluster whose solve it joins,
    :func:`pack_groups`; its own id where it has a solve of its own), ``status``
    ('detached', or 'one piece' where the bake solves the scene in one piece:
    :func:`one_piece`) and ``why``."""
    settings = settings or SolverSettings()
    settings.validate()
    scene.validate()
    ref = scene_reference(scene)
    phi = ref.b_ref * ref.area
    out: list[dict] = []

    def level(sc: SolverScene, rows: np.ndarray, env: np.ndarray, depth: int, parent: int,
              cast=None):
        recv = _receiver(sc)
        if not ((~env & recv).any() and (env & recv).any()):
            return
        sp = split(sc, env, settings, phi, cast)
        whole = one_piece(sp, phi, settings, top=depth == 0)
        groups = sp.solve_group
        size = sp.sizes
        ids = []
        for k in range(sp.n_clusters):
            mem = np.flatnonzero(sp.label == k)
            polys = [p for _, p in sp.footprints[k]]
            pts = np.concatenate([sp.box_min[k:k + 1], sp.box_max[k:k + 1]] + polys)
            ids.append(len(out))
            out.append(dict(id=ids[-1], parent=parent, depth=depth, box_min=sp.box_min[k],
                            box_max=sp.box_max[k], grown_min=pts.min(0), grown_max=pts.max(0),
                            footprints=polys, triangles=rows[mem],
                            object_ids=np.unique(sc.object_id[mem]), surfaces=len(mem),
                            received_W=float(sp.received[k]),
                            exchanged_W=float(sp.exchanged[k]),
                            status="detached" if whole is None else "one piece"))
            if depth < settings.recursion_depth and whole is None:
                tops, stacked = _supports(sc, mem)
                if len(stacked):
                    sub, _ = _assemble([_take(sc, mem)], sc.lights)
                    level(sub, rows[mem], ~np.isin(mem, stacked), depth + 1, ids[-1],
                          np.isin(mem, tops))
        for k, cid in enumerate(ids):  # neighbours by their ids, once all are numbered
            near = [ids[j] for j in sp.neighbours[k]]
            mates = np.flatnonzero(groups == groups[k])
            host = ids[int(mates[np.argmax(size[mates])])]   # the largest of its solve's
            out[cid]["neighbours"] = near
            out[cid]["solved_with"] = host
            out[cid]["why"] = whole or "; ".join(
                sp.merges + ([f"its shadows meet clusters {near} (they occlude in its solve)"]
                             if near else ["its box and footprints reach no other cluster"])
                + ([f"small beside cluster {host}: solved with it"] if host != cid else []))

    level(scene, np.arange(scene.n_triangles),
          environment_mask(scene.triangles, scene.object_id, scene.role), 0, -1)
    return out
