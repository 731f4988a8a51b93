"""Robustness of the solver (issue 8): random scenes, the memory budget, threads.

- Hypothesis draws random triangle soups lit by random point lights and emitting triangles;
  every solve either raises the domain error (:class:`SolverError`) or gives finite,
  non-negative values whose absorbed and reflected power stay within the emitted power.
- A scene that needs more memory than the budget finishes under it and says so.
- The localised solve gives the same arrays on one and on two workers, and on two workers
  that get stuck (the calling process takes their jobs over).
"""
from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from scenes.description import to_solver_scene
from scenes.office import chairs_scene
from solver import Lights, SolverError, SolverScene, SolverSettings, parallel, solve, \
    solve_localised

from solver_scenes import grid

DRAFT = SolverSettings.preset("DRAFT", multigrid_passes=1, max_iterations=40)
coord = st.floats(-1.0, 1.0, allow_nan=False, width=32)


@st.composite
def soups(draw):
    n = draw(st.integers(1, 10))
    tri = np.array(draw(st.lists(coord, min_size=9 * n, max_size=9 * n)),
                   float).reshape(n, 3, 3)
    rho = np.array(draw(st.lists(st.floats(0.0, 0.5), min_size=n, max_size=n)))
    emit = np.array(draw(st.lists(st.sampled_from([0.0, 0.0, 0.0, 1.0, 5.0]),
                                  min_size=n, max_size=n)))
    n_lights = draw(st.integers(0, 2))
    lights = [dict(kind="POINT", position=tuple(draw(st.lists(st.floats(-2, 2), min_size=3,
                                                              max_size=3))),
                   energy=draw(st.floats(0.0, 100.0)), radius=draw(st.floats(0.0, 0.3)))
              for _ in range(n_lights)]
    return tri, rho, emit, lights


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(soups())
def test_random_soups_are_finite_non_negative_and_conserve_energy(case):
    tri, rho, emit, lights = case
    try:
        scene = SolverScene.build(tri, rho=np.repeat(rho[:, None], 3, 1),
                                  emission=np.repeat(emit[:, None], 3, 1),
                                  emission_two_sided=True, object_id=np.arange(len(tri)),
                                  lights=Lights.from_list(lights))
        sol = solve(scene, DRAFT)
    except SolverError as e:          # the domain error, with a message
        assert str(e)
        return
    for output in ("IRRADIANCE", "RADIANCE"):
        v = sol.corner_values(output)
        assert v.shape == (len(tri), 3, 3)
        assert np.isfinite(v).all() and (v >= 0).all()
    f = sol.flux()
    # emitted power: the point lights' plus both faces of every emitting triangle
    emitted = sum(r["energy"] for r in lights) + 2.0 * float(np.max(f["emitted"]))
    for key in ("incident", "absorbed", "reflected"):
        assert np.isfinite(f[key]).all() and (f[key] >= -1e-12).all()
    # rho <= 0.5: the power reflected over all bounces is at most the power emitted
    # (rho/(1-rho) <= 1); 5 % for the shadow rays' sampling noise
    assert float(np.max(f["reflected"])) <= 1.05 * emitted + 1e-9
    assert float(np.max(f["absorbed"])) <= 1.05 * emitted + 1e-9


def _room():
    floor = grid(6, (-1, -1, 0), (2, 0, 0), (0, 2, 0))
    ceiling = grid(4, (-1, -1, 1.5), (0, 2, 0), (2, 0, 0))
    box = grid(2, (-0.2, -0.2, 0.4), (0, 0.4, 0), (0.4, 0, 0))
    T = np.concatenate([floor, ceiling, box])
    oid = np.repeat([0, 1, 2], [len(floor), len(ceiling), len(box)])
    lights = Lights.from_list([dict(kind="POINT", energy=60, position=(0.3, 0.1, 1.0)),
                               dict(kind="AREA", size=0.4, energy=40, position=(-0.4, 0, 1.4))])
    return SolverScene.build(T, rho=0.6, object_id=oid, lights=lights)


def _held(sol) -> int:
    return int(sol.hierarchy.nbytes() + sol.links.nbytes())


def test_memory_budget_caps_refinement_and_the_report_says_so():
    scene = _room()
    free = solve(scene, SolverSettings.preset("MEDIUM"))
    assert free.report["counts"]["refinement_capped"] is False
    need = _held(free)
    budget = need / 4
    capped = solve(scene, SolverSettings.preset("MEDIUM", memory_budget_mb=budget / 2 ** 20))
    rep = capped.report
    assert rep["counts"]["refinement_capped"] is True
    assert "refinement capped by the memory budget" in rep["notes"]
    # it finished under the budget (the check runs before every batch) and still lit
    assert _held(capped) <= budget
    assert capped.report["counts"]["elements"] < free.report["counts"]["elements"]
    v = capped.corner_values("IRRADIANCE")
    assert np.isfinite(v).all() and v.mean() > 0.5 * free.corner_values("IRRADIANCE").mean()


def test_default_memory_budget_is_a_fraction_of_free_memory():
    from solver import settings as S
    free = S.available_memory_mb()
    assert free is not None and free > 0      # Linux: /proc/meminfo
    assert SolverSettings().memory_budget_mb == S.DEFAULT_MEMORY_BUDGET_MB
    assert S.MIN_BUDGET_MB <= S.DEFAULT_MEMORY_BUDGET_MB
    with pytest.raises(SolverError, match="memory_budget_mb"):
        SolverSettings(memory_budget_mb=0).validate()


def test_a_duplicated_face_is_solved_like_its_copy():
    """Coincident copies of faces (an artist's doubled faces): a quad apart from the
    floor, a triangle, a quad of the floor. Two copies overlap, so they are not one
    planar region (joined, a lone quad's or triangle's copies made a region without a
    boundary to triangulate, and the solve failed), and under a sun every corner of
    every copy is at E / pi = S / pi."""
    floor = grid(4, (0, 0, 0), (1, 0, 0), (0, 1, 0))
    quad = grid(1, (5, 0, 0), (1, 0, 0), (0, 1, 0))
    tri = np.concatenate([floor, quad, quad, floor[[5, 21]],   # a quad apart, twice;
                          quad[:1] + [0, 3, 0], quad[:1] + [0, 3, 0]])  # a triangle twice
    S = 3.0
    sun = Lights.from_list([dict(kind="SUN", direction=(0.0, 0.0, -1.0), energy=S)])
    sol = solve(SolverScene.build(tri, rho=0.5, lights=sun), DRAFT)
    np.testing.assert_allclose(sol.corner_values("IRRADIANCE"), S / np.pi, rtol=1e-9)


def test_one_and_two_workers_give_identical_arrays():
    """With two workers the clusters are solved in forked processes (where the platform
    forks) and come back as their solutions: the corners and the values at arbitrary
    points afterwards (a lightmap's texels) are the in-line solve's, bit for bit."""
    scene, _ = to_solver_scene(chairs_scene(2, seed=2))
    rng = np.random.default_rng(5)
    tri = rng.integers(0, scene.n_triangles, 300)
    bary = rng.dirichlet(np.ones(3), 300)
    out = {}
    for threads in (1, 2):
        st_ = SolverSettings.preset("DRAFT", method="LOCALISED", threads=threads)
        sol = solve_localised(scene, st_)
        out[threads] = (sol.corner_values("RADIANCE"), sol.corner_values("IRRADIANCE"),
                        sol.evaluate(tri, bary))
    assert out[1][0].max() > 0 and out[1][2].max() > 0
    for a, b in zip(out[1], out[2]):
        assert np.array_equal(a, b)


@pytest.mark.skipif(not parallel.CAN_FORK, reason="this platform cannot fork")
def test_a_bake_whose_workers_get_stuck_finishes_with_the_same_arrays(monkeypatch):
    """Forked workers that hang (as on a lock the fork copied held) are replaced by the
    calling process after STALL_SECONDS: the bake finishes with the in-line arrays."""
    scene, _ = to_solver_scene(chairs_scene(2, seed=2))
    st_ = SolverSettings.preset("DRAFT", method="LOCALISED", threads=1)
    sol = solve_localised(scene, st_)
    want = sol.corner_values("IRRADIANCE")

    def stuck(conn):                    # a worker asleep for ever, its CPU time still
        threading.Event().wait()

    monkeypatch.setattr(parallel, "_serve", stuck)
    monkeypatch.setattr(parallel, "STALL_SECONDS", 1.0)
    before = parallel.stalled_workers()
    sol = solve_localised(scene, replace(st_, threads=2))
    assert parallel.stalled_workers() > before
    assert np.array_equal(sol.corner_values("IRRADIANCE"), want)
