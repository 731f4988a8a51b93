"""The same scene and settings give the same bake, bit for bit."""
import numpy as np

from solver import Lights, SolverScene, SolverSettings, solve

from solver_scenes import grid


def test_two_solves_are_identical():
    floor = grid(8, (-1, -1, 0), (2, 0, 0), (0, 2, 0))
    box = grid(2, (-0.2, -0.2, 0.4), (0, 0.4, 0), (0.4, 0, 0))
    T = np.concatenate([floor, box])
    lights = Lights.from_list([dict(kind="AREA", size=0.5, energy=40, position=(0.3, 0, 1.2)),
                               dict(kind="POINT", energy=30, position=(-0.5, 0.2, 0.8), radius=0.1)])
    sc = SolverScene.build(T, rho=0.6, object_id=np.r_[np.zeros(len(floor)), np.ones(len(box))],
                           lights=lights)
    a = solve(sc, SolverSettings.preset("DRAFT")).corner_values("RADIANCE")
    b = solve(sc, SolverSettings.preset("DRAFT")).corner_values("RADIANCE")
    assert np.isfinite(a).all() and a.max() > 0
    assert np.array_equal(a, b)
    c = solve(sc, SolverSettings.preset("DRAFT", seed=1)).corner_values("RADIANCE")
    assert not np.array_equal(a, c)  # the seed is really used


def test_thread_count_does_not_change_the_bake(monkeypatch):
    """Shadow-ray batches run on worker threads (solver.parallel) with their own seeded
    generators, and the oracle's form factors are split over the threads: one thread and
    two give the same arrays. Small batches make this scene split into many."""
    import solver.final_gather as fg
    import solver.refine as rf
    monkeypatch.setattr(fg, "BATCH_PAIRS", 700)
    monkeypatch.setattr(rf, "PIECE", 50)
    monkeypatch.setattr(rf, "ORACLE_SPLIT", 16)
    floor = grid(8, (-1, -1, 0), (2, 0, 0), (0, 2, 0))
    box = grid(2, (-0.2, -0.2, 0.4), (0, 0.4, 0), (0.4, 0, 0))
    T = np.concatenate([floor, box])
    lights = Lights.from_list([dict(kind="AREA", size=0.5, energy=40, position=(0.3, 0, 1.2)),
                               dict(kind="SPOT", energy=30, position=(-0.5, 0.2, 0.8))])
    sc = SolverScene.build(T, rho=0.6, object_id=np.r_[np.zeros(len(floor)), np.ones(len(box))],
                           lights=lights)
    one = solve(sc, SolverSettings.preset("DRAFT", threads=1))
    two = solve(sc, SolverSettings.preset("DRAFT", threads=2))
    a, b = one.corner_values("RADIANCE"), two.corner_values("RADIANCE")
    assert np.isfinite(a).all() and a.max() > 0
    assert np.array_equal(a, b)
    assert one.report["counts"] == two.report["counts"]  # ray counts kept under a lock
