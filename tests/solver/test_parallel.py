"""Forked worker processes for independent solves (:func:`solver.parallel.forked_map`).

Results come back in job order whatever the workers' speed; a job's exception is raised in
the caller; a worker that dies (as the kernel kills one out of memory) is a SolverError,
not a hang; an exception from the caller's poll (the user's cancel) stops the workers at
once. What a cluster solve hands back through the fork (its solution, rebuilt with its own
embree scene) is tested in test_robustness (one and two workers, the same bake and the
same values at arbitrary points).
"""
from __future__ import annotations

import os
import pickle
import time

import numpy as np
import pytest

from solver import SolverError
from solver.parallel import CAN_FORK, forked_map, in_worker
from solver.visibility import Occluders

pytestmark = pytest.mark.skipif(not CAN_FORK, reason="this platform cannot fork")


def test_results_in_job_order_and_jobs_run_in_workers():
    def job(j):
        time.sleep(0.05 * (j % 3))          # finish out of order
        return j * j, os.getpid(), in_worker()

    out = forked_map(job, list(range(7)), 2)
    assert [r[0] for r in out] == [j * j for j in range(7)]
    pids = {r[1] for r in out}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    assert all(r[2] for r in out)           # nested loops run in line there


def test_a_jobs_exception_is_raised_in_the_caller():
    def job(j):
        if j == 3:
            raise SolverError(f"bad part {j}")
        return j

    with pytest.raises(SolverError, match="bad part 3"):
        forked_map(job, list(range(6)), 2)


def test_a_worker_that_dies_is_an_error_not_a_hang():
    def job(j):
        if j == 1:
            os._exit(9)                     # as the OOM killer would end it
        return j

    t = time.perf_counter()
    with pytest.raises(SolverError, match="died|ended"):
        forked_map(job, list(range(4)), 2)
    assert time.perf_counter() - t < 30


def test_the_callers_poll_stops_the_workers():
    polls = []

    def poll(done):
        polls.append(done)
        if len(polls) > 3:
            raise KeyboardInterrupt("cancelled")

    t = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        forked_map(lambda j: time.sleep(60), list(range(4)), 2, poll)
    assert time.perf_counter() - t < 10     # the sleeping workers were terminated


def test_occluders_pickle_as_their_triangles_and_trace_the_same():
    rng = np.random.default_rng(1)
    tri = rng.random((500, 1, 3)) + 0.05 * rng.standard_normal((500, 3, 3))
    occ = Occluders(tri)
    a, b = rng.random((20000, 3)), rng.random((20000, 3))
    again = pickle.loads(pickle.dumps(occ))
    v = occ.segments_visible(a, b)
    assert 0 < v.mean() < 1
    assert np.array_equal(v, again.segments_visible(a, b))
