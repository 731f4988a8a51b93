"""Solver settings: a frozen dataclass, quality presets, and every tolerance in one place.

Thresholds are relative so that they mean the same at every scene scale:

- ``bf_epsilon``: BF refinement threshold. A link p <- q is accepted when
  ``w_p * F_pq * B_q <= bf_epsilon * B_ref`` where ``B_ref`` is the scene's mean emitted
  radiosity seen by the receivers (total emitted power / total receiving area) and ``w_p``
  is the receiver's reflectance (1 on baked receivers, whose irradiance is the output).
- ``min_area``: elements are not subdivided below ``min_area * A_scene`` where ``A_scene``
  is the total area of the receiving triangles.
- ``link_epsilon``: lazy linking threshold (thesis §3.4): a root pair is only linked when its
  brightness ``B_q * rho_p`` exceeds ``link_epsilon * B_ref``; default ``bf_epsilon / 5``.
- ``shadow_rays``: jittered point pairs per link (and per element-light pair).
- ``residual_tolerance``: Jacobi iterations stop when the relative change of B is below it.
- ``method``: 'LOCALISED' (scene localisation, :mod:`solver.localise`) or 'HIERARCHICAL'
  (one hierarchical solve of the whole scene, for comparison).
- ``recursion_depth``: how many times a detached cluster is localised again (thesis §4.5).
- ``detach_threshold``: a cluster is detached from another when the flux they exchange is
  below ``detach_threshold * Phi`` (``Phi`` = the scene's emitted power); ``None`` sets it
  from the scene's light as ``link_eps``, the level below which lazy linking ignores light.
- ``memory_budget_mb``: what refinement may hold (elements, links and one batch of shadow
  rays, estimated as it goes, :meth:`refine.Refiner.memory_estimate`). When the estimate
  reaches it, no element is subdivided further: the solve finishes with the elements it has
  and the report says ``refinement_capped``. The default is :data:`MEMORY_FRACTION` of the
  memory that was available when the extension loaded (at least :data:`MIN_BUDGET_MB`),
  fixed for the session so that a bake does not depend on what else runs meanwhile.
- ``threads``: workers for the localised solve's independent cluster solves -- forked
  processes where the platform forks (Linux, macOS), threads elsewhere -- and threads for
  a single solve's batch loops (:mod:`solver.parallel`). The result does not depend on it
  (bit for bit): every cluster solve has its own seeded random generator and the results
  are combined in cluster order.
- ``leaf_gather``: after the hierarchical solve, solve once more with every leaf gathering
  at its centre through all the links of its ancestor path, re-evaluated there
  (:func:`solve._leaf_gather`): the leaves' form factors then sum to what they see (a closed
  room balances exactly) at the cost of about one final gather per leaf, without new
  shadow rays where a link's own rays were unanimous. False: the thesis's solve.
- ``coupling``: keep the light a detached cluster exchanges with its environment (the
  environment's radiosity lights the cluster, and its surfaces' radiosity, as emitters,
  the environment); False is the thesis's method, for comparison.
- ``use_lod``: illumination-guided level of detail (:mod:`solver.lod`): a localised bake
  solves each dim (or unresolvably fine) cluster on a simplified stand-in and maps the
  solution back onto the full-resolution mesh. The HIERARCHICAL method ignores it (its
  report says so): it has no clusters to grade by light.
- ``lod_camera``: a world position (x, y, z) or None; with ``use_lod``, clusters far from
  it are simplified more (the thesis's second, view-dependent, control).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

from .errors import SolverError

MEMORY_FRACTION = 0.5     # of the available memory, the default memory budget
MIN_BUDGET_MB = 256.0
FALLBACK_BUDGET_MB = 4096.0


def available_memory_mb() -> float | None:
    """Memory available to new allocations (MB), or None where it cannot be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (AttributeError, ValueError, OSError):
        return None


def default_memory_budget_mb() -> float:
    """:data:`MEMORY_FRACTION` of the available memory, at least :data:`MIN_BUDGET_MB`."""
    free = available_memory_mb()
    if free is None:
        return FALLBACK_BUDGET_MB
    return max(MIN_BUDGET_MB, MEMORY_FRACTION * free)


DEFAULT_MEMORY_BUDGET_MB = round(default_memory_budget_mb())

QUALITY_PRESETS = ("DRAFT", "MEDIUM", "HIGH", "CUSTOM")
METHODS = ("LOCALISED", "HIERARCHICAL")


@dataclass(frozen=True)
class SolverSettings:
    bf_epsilon: float = 0.01
    min_area: float = 2e-5
    link_epsilon: float | None = None
    shadow_rays: int = 8
    light_samples: int = 8
    residual_tolerance: float = 1e-4
    max_iterations: int = 100
    multigrid_passes: int = 2
    seed: int = 0
    threads: int = 2
    memory_budget_mb: float = DEFAULT_MEMORY_BUDGET_MB
    leaf_gather: bool = True       # a last solve with the links re-evaluated at the leaves
    method: str = "LOCALISED"
    recursion_depth: int = 1
    detach_threshold: float | None = None
    coupling: bool = True
    use_lod: bool = False
    lod_camera: tuple | None = None

    @property
    def link_eps(self) -> float:
        return self.bf_epsilon / 5.0 if self.link_epsilon is None else self.link_epsilon

    def validate(self) -> None:
        if not (0 < self.bf_epsilon < 1):
            raise SolverError("bf_epsilon must be in (0, 1)")
        if not (0 < self.min_area < 1):
            raise SolverError("min_area must be in (0, 1)")
        if self.shadow_rays < 1 or self.light_samples < 1:
            raise SolverError("shadow_rays and light_samples must be at least 1")
        if not self.memory_budget_mb > 0:
            raise SolverError("memory_budget_mb must be positive")
        if self.max_iterations < 1:
            raise SolverError("max_iterations must be at least 1")
        if self.method not in METHODS:
            raise SolverError(f"unknown method {self.method!r}; use one of {METHODS}")
        if self.recursion_depth < 0:
            raise SolverError("recursion_depth must be 0 or more")
        if self.detach_threshold is not None and not (0 < self.detach_threshold < 1):
            raise SolverError("detach_threshold must be in (0, 1), or None for automatic")
        if self.lod_camera is not None and not (
                len(self.lod_camera) == 3 and all(math.isfinite(float(c))
                                                  for c in self.lod_camera)):
            raise SolverError("lod_camera must be a finite (x, y, z) position, or None")

    @staticmethod
    def preset(name: str, **overrides) -> "SolverSettings":
        base = {
            "DRAFT": SolverSettings(bf_epsilon=0.04, min_area=2e-4, shadow_rays=4,
                                    light_samples=4, multigrid_passes=1),
            "MEDIUM": SolverSettings(),
            "HIGH": SolverSettings(bf_epsilon=0.004, min_area=5e-6, shadow_rays=16,
                                   light_samples=16, residual_tolerance=1e-5,
                                   multigrid_passes=3),
        }
        if name == "CUSTOM":
            return replace(SolverSettings(), **overrides)
        if name not in base:
            raise SolverError(f"unknown quality preset {name!r}; use one of {QUALITY_PRESETS}")
        return replace(base[name], **overrides)
