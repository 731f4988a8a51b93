"""The solver's input: a scene as plain numpy arrays (no Blender types).

Layout
------
Triangles (``n`` of them, world space, metres):

=================  ============  ==========================================================
field              shape/dtype   meaning
=================  ============  ==========================================================
triangles          (n,3,3) f8    corner positions; the front face is given by the winding
                                 (normal = (v1-v0) x (v2-v0))
rho                (n,3) f8      diffuse reflectance per channel, in [0, 1)
emission           (n,3) f8      emitted radiance L_e, W/(m^2 sr) per channel
emission_two_sided (n,) bool     emission leaves both faces (Blender's Emission shader)
object_id          (n,) i4       which input object the triangle came from
material_id        (n,) i4       which material slot (only coplanar triangles of one object
                                 and one material are merged into a planar region)
baked              (n,) bool     the caller wants output on this triangle
occluder           (n,) bool     the triangle blocks light (both sides)
role               (n,) i1       localisation role of the triangle's object: AUTO (decided
                                 by the rule in :mod:`solver.cluster`), ENVIRONMENT or
                                 CLUSTER (always a cluster member)
keep_detail        (n,) bool     never simplified by the level of detail (:mod:`solver.lod`)
=================  ============  ==========================================================

Lights (``m`` of them), :class:`Lights`, hold Blender's own light parameters; the physical
rules that turn them into radiometric quantities live in :mod:`solver.lights`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from .errors import SolverError

POINT, SPOT, SUN, AREA = 0, 1, 2, 3
AUTO, ENVIRONMENT, CLUSTER = 0, 1, 2
ROLES = {"AUTO": AUTO, "ENVIRONMENT": ENVIRONMENT, "CLUSTER": CLUSTER}
SQUARE, RECTANGLE, DISK, ELLIPSE = 0, 1, 2, 3
LIGHT_KINDS = {"POINT": POINT, "SPOT": SPOT, "SUN": SUN, "AREA": AREA}
AREA_SHAPES = {"SQUARE": SQUARE, "RECTANGLE": RECTANGLE, "DISK": DISK, "ELLIPSE": ELLIPSE}


@dataclass(frozen=True)
class Lights:
    """Analytic lights, one row each (``m`` rows).

    kind          (m,) i1   POINT, SPOT, SUN or AREA
    position      (m,3) f8  world position (ignored for SUN)
    direction     (m,3) f8  unit vector the light points along: the light's local -Z
                            (spot axis, sun travel direction, area light's emitting side)
    axis_u        (m,3) f8  unit local X of an area light in world space (size along it)
    axis_v        (m,3) f8  unit local Y of an area light in world space (size_y along it)
    color         (m,3) f8  linear RGB colour
    energy        (m,) f8   Watts (POINT, SPOT, AREA) or strength in W/m^2 (SUN)
    exposure      (m,) f8   stops; the light is scaled by 2**exposure
    radius        (m,) f8   POINT/SPOT radius in metres (0 = a true point)
    angle         (m,) f8   SUN angular diameter in radians (soft shadows)
    soft_falloff  (m,) bool POINT/SPOT: E = I cos / (r^2 + R^2) instead of I cos / r^2
    spot_size     (m,) f8   full cone angle in radians
    spot_blend    (m,) f8   in [0, 1]
    shape         (m,) i1   AREA: SQUARE, RECTANGLE, DISK or ELLIPSE
    size          (m,) f8   AREA size (along axis_u)
    size_y        (m,) f8   AREA size_y (along axis_v; RECTANGLE and ELLIPSE only)
    normalize     (m,) bool AREA: power spread over the area (Blender's default)
    """

    kind: np.ndarray
    position: np.ndarray
    direction: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    color: np.ndarray
    energy: np.ndarray
    exposure: np.ndarray
    radius: np.ndarray
    angle: np.ndarray
    soft_falloff: np.ndarray
    spot_size: np.ndarray
    spot_blend: np.ndarray
    shape: np.ndarray
    size: np.ndarray
    size_y: np.ndarray
    normalize: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    def take(self, rows: np.ndarray) -> "Lights":
        """The lights ``rows`` (indices or a (m,) mask) selects, in order."""
        return Lights(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})

    @staticmethod
    def empty() -> "Lights":
        return Lights.from_list([])

    @staticmethod
    def from_list(rows: list[dict]) -> "Lights":
        """Build from a list of dicts; missing keys take Blender's defaults.

        Keys: kind ('POINT', 'SPOT', 'SUN', 'AREA'), position, direction, axis_u, axis_v,
        color, energy, exposure, radius, angle, soft_falloff, spot_size, spot_blend,
        shape ('SQUARE', ...), size, size_y, normalize.
        """
        defaults = dict(position=(0.0, 0.0, 0.0), direction=(0.0, 0.0, -1.0),
                        axis_u=(1.0, 0.0, 0.0), axis_v=(0.0, 1.0, 0.0), color=(1.0, 1.0, 1.0),
                        energy=10.0, exposure=0.0, radius=0.0, angle=0.0,
                        soft_falloff=True, spot_size=np.radians(45.0), spot_blend=0.15,
                        shape="SQUARE", size=1.0, size_y=1.0, normalize=True)
        full = [{**defaults, **r} for r in rows]

        def col(key, dtype, width=None):
            vals = [r[key] for r in full]
            if key == "kind":
                vals = [LIGHT_KINDS[v] if isinstance(v, str) else v for v in vals]
            if key == "shape":
                vals = [AREA_SHAPES[v] if isinstance(v, str) else v for v in vals]
            shape = (len(full), width) if width else (len(full),)
            return np.asarray(vals, dtype=dtype).reshape(shape)

        missing = [i for i, r in enumerate(rows) if "kind" not in r]
        if missing:
            raise SolverError(f"light {missing[0]} has no 'kind'")
        return Lights(kind=col("kind", np.int8), position=col("position", float, 3),
                      direction=_unit(col("direction", float, 3)),
                      axis_u=_unit(col("axis_u", float, 3)), axis_v=_unit(col("axis_v", float, 3)),
                      color=col("color", float, 3), energy=col("energy", float),
                      exposure=col("exposure", float), radius=col("radius", float),
                      angle=col("angle", float), soft_falloff=col("soft_falloff", bool),
                      spot_size=col("spot_size", float), spot_blend=col("spot_blend", float),
                      shape=col("shape", np.int8), size=col("size", float),
                      size_y=col("size_y", float), normalize=col("normalize", bool))


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


@dataclass(frozen=True)
class SolverScene:
    """Triangles and lights in world space; see the module docstring for the layout."""

    triangles: np.ndarray
    rho: np.ndarray
    emission: np.ndarray
    emission_two_sided: np.ndarray
    object_id: np.ndarray
    material_id: np.ndarray
    baked: np.ndarray
    occluder: np.ndarray
    lights: Lights = field(default_factory=Lights.empty)
    role: np.ndarray | None = None
    keep_detail: np.ndarray | None = None

    def __post_init__(self):
        if self.role is None:  # frozen: set the default through object.__setattr__
            object.__setattr__(self, "role", np.zeros(self.n_triangles, np.int8))
        if self.keep_detail is None:
            object.__setattr__(self, "keep_detail", np.zeros(self.n_triangles, bool))

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def fixed_emitters(self) -> np.ndarray:
        """(n,) bool: light that is not geometry -- rows that emit, and neither reflect,
        nor block light, nor are baked (a localised sub-scene's fixed emitters: the
        environment's light in a cluster's solve, a cluster's in the environment's,
        :mod:`solver.localise`)."""
        return (~self.occluder & ~self.baked & (self.rho.max(1) == 0)
                & (self.emission.max(1) > 0))

    def head(self, m: int) -> "SolverScene":
        """The scene of its first ``m`` triangles (the same lights)."""
        rows = {f.name: getattr(self, f.name)[:m] for f in fields(self) if f.name != "lights"}
        return SolverScene(lights=self.lights, **rows)

    @staticmethod
    def build(triangles, rho=0.8, emission=0.0, emission_two_sided=True, object_id=0,
              material_id=0, baked=True, occluder=True, lights: Lights | None = None,
              role=AUTO, keep_detail=False) -> "SolverScene":
        """Broadcast per-scene or per-triangle values to the full layout and validate."""
        tri = np.ascontiguousarray(np.asarray(triangles, dtype=float).reshape(-1, 3, 3))
        n = tri.shape[0]

        def per_tri(v, dtype, width=None):
            a = np.asarray(v, dtype=dtype)
            shape = (n, width) if width else (n,)
            return np.ascontiguousarray(np.broadcast_to(a, shape)).copy()

        scene = SolverScene(triangles=tri, rho=per_tri(rho, float, 3),
                            emission=per_tri(emission, float, 3),
                            emission_two_sided=per_tri(emission_two_sided, bool),
                            object_id=per_tri(object_id, np.int32),
                            material_id=per_tri(material_id, np.int32),
                            baked=per_tri(baked, bool), occluder=per_tri(occluder, bool),
                            lights=lights if lights is not None else Lights.empty(),
                            role=per_tri(ROLES.get(role, role) if isinstance(role, str)
                                         else role, np.int8),
                            keep_detail=per_tri(keep_detail, bool))
        scene.validate()
        return scene

    def validate(self) -> None:
        """Raise :class:`SolverError` with a message that says what to fix."""
        n = self.n_triangles
        if self.triangles.ndim != 3 or self.triangles.shape[1:] != (3, 3):
            raise SolverError("triangles must have shape (n, 3, 3)")
        for name in ("rho", "emission"):
            if getattr(self, name).shape != (n, 3):
                raise SolverError(f"{name} must have shape ({n}, 3)")
        for name in ("emission_two_sided", "object_id", "material_id", "baked", "occluder",
                     "role", "keep_detail"):
            if getattr(self, name).shape != (n,):
                raise SolverError(f"{name} must have shape ({n},)")
        if not np.isin(self.role, (AUTO, ENVIRONMENT, CLUSTER)).all():
            raise SolverError("role must be AUTO (0), ENVIRONMENT (1) or CLUSTER (2)")
        if not np.isfinite(self.triangles).all():
            bad = np.unique(self.object_id[~np.isfinite(self.triangles).all(axis=(1, 2))])
            raise SolverError(f"non-finite (NaN or infinite) coordinates in object(s) "
                              f"{bad.tolist()}")
        if not (np.isfinite(self.rho).all() and (self.rho >= 0).all() and (self.rho < 1).all()):
            raise SolverError("reflectance must be finite and in [0, 1) on every channel")
        if not (np.isfinite(self.emission).all() and (self.emission >= 0).all()):
            raise SolverError("emission must be finite and non-negative")
        L = self.lights
        for name in ("position", "direction", "color", "energy", "radius", "size", "size_y"):
            if not np.isfinite(getattr(L, name)).all():
                raise SolverError(f"a light has a non-finite {name}")
