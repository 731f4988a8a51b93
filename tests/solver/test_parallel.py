"""Forked worker processes for independent solves (:func:`solver.parallel.forked_map`) and
for long batch loops (:func:`solver.parallel.ordered_map`, the final gather).

Results come back in job order whatever the workers' speed; a job's exception is raised in
the caller; a worker that dies (as the kernel kills one out of memory) is a SolverError,
not a hang; a batch loop yields in order while holding no more than its window of results,
and the rays its workers trace are counted in the caller's Occluders; an exception from the
caller's poll (the user's cancel) stops the workers at once; a worker takes its next job
while the caller unpickles its last result; an unpickled Occluders builds its embree scene
at its first query; a worker stuck asleep (as on a lock the fork copied held) is replaced
by computing its job in the caller, one that computes for long is left alone. What a cluster solve hands back through the fork (its solution,
rebuilt with its own embree scene) is tested in test_robustness (one and two workers, the
same bake and the same values at arbitrary points).
"""
from __future__ import annotations

import os
import pickle
import threading
import time

import numpy as np
import pytest

from solver import SolverError, parallel
from solver.parallel import CAN_FORK, FORK_MIN_ITEMS, forked_map, in_worker, ordered_map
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
    """... and an unpickled one builds its embree scene at its first query only (most
    solutions handed back are never traced again), once, whichever thread asks first."""
    from concurrent.futures import ThreadPoolExecutor
    rng = np.random.default_rng(1)
    tri = rng.random((500, 1, 3)) + 0.05 * rng.standard_normal((500, 3, 3))
    occ = Occluders(tri)
    a, b = rng.random((20000, 3)), rng.random((20000, 3))
    again = pickle.loads(pickle.dumps(occ))
    assert again._scene is None
    v = occ.segments_visible(a, b)
    assert 0 < v.mean() < 1
    with ThreadPoolExecutor(2) as pool:
        both = list(pool.map(lambda _: again.segments_visible(a, b), range(2)))
    assert all(np.array_equal(v, w) for w in both)
    assert again.rays == 2 * len(a)


def _loaded_at(delay):
    """Unpickles (in the caller) by sleeping ``delay`` s; returns when that ended."""
    time.sleep(delay)
    return time.perf_counter()


class _SlowToUnpickle:
    def __reduce__(self):
        return _loaded_at, (0.5,)


def test_a_free_worker_takes_its_next_job_before_the_caller_unpickles_the_result():
    # one worker: job 1 can start only once the caller has read job 0's result; it must
    # not wait until that result is unpickled (an office cluster's: 0.35 s)
    out = forked_map(lambda j: (time.perf_counter(), _SlowToUnpickle()), [0, 1], 1)
    (start0, loaded0), (start1, _) = out
    assert start1 < loaded0 - 0.3


def test_a_batch_loop_runs_in_processes_in_order_and_counts_their_rays():
    rng = np.random.default_rng(2)
    tri = rng.random((300, 1, 3)) + 0.05 * rng.standard_normal((300, 3, 3))
    occ = Occluders(tri)
    a, b = rng.random((16, 5000, 3)), rng.random((16, 5000, 3))
    assert len(a) >= FORK_MIN_ITEMS
    running = []

    def batch(i):
        time.sleep(0.02 * (i % 3))          # finish out of order
        return i, os.getpid(), occ.segments_visible(a[i], b[i])

    def poll(done):
        running.append(done)

    out = list(ordered_map(batch, range(len(a)), 2, poll, occ))
    assert [r[0] for r in out] == list(range(len(a)))
    assert os.getpid() not in {r[1] for r in out}
    assert occ.rays == a.shape[0] * a.shape[1]          # counted here, traced there
    inline = [occ.segments_visible(a[i], b[i]) for i in range(len(a))]
    assert all(np.array_equal(r[2], v) for r, v in zip(out, inline))
    assert running                                       # progress and cancel were polled


def test_a_batch_loop_holds_only_its_window():
    # batch 0 is slow, the rest instant: without a window the other worker would run every
    # later batch meanwhile and all their results would wait here; with the window (2 x
    # workers) it may run only batches 1-3 ahead of batch 0
    def batch(i):
        t = time.perf_counter()
        if i == 0:
            time.sleep(0.5)
        return i, t, time.perf_counter()

    out = list(ordered_map(batch, range(12), 2))
    assert [r[0] for r in out] == list(range(12))
    zero_done = out[0][2]
    assert all(r[1] < zero_done for r in out[1:4])
    assert all(r[1] >= zero_done - 1e-3 for r in out[4:])


def _hang_in_a_fork(parent: int) -> None:
    """What a child of a multi-threaded process does when a lock it needs was held by a
    thread the fork did not copy: wait for ever, asleep."""
    if os.getpid() != parent:
        lock = threading.Lock()
        lock.acquire()
        lock.acquire()


def test_a_worker_stuck_on_a_lock_is_replaced_and_its_job_computed_here(monkeypatch):
    monkeypatch.setattr(parallel, "STALL_SECONDS", 1.0)
    parent, before = os.getpid(), parallel.stalled_workers()

    def job(j):
        if j == 2:
            _hang_in_a_fork(parent)
        return j * j, os.getpid()

    t = time.perf_counter()
    out = forked_map(job, list(range(6)), 2)
    assert time.perf_counter() - t < 20
    assert [r[0] for r in out] == [j * j for j in range(6)]
    assert out[2][1] == parent and {r[1] for r in out[:2] + out[3:]} - {parent}
    assert parallel.stalled_workers() == before + 1


def test_when_every_worker_is_stuck_the_rest_runs_here_in_order(monkeypatch):
    monkeypatch.setattr(parallel, "STALL_SECONDS", 1.0)
    parent, before = os.getpid(), parallel.stalled_workers()

    def batch(i):
        _hang_in_a_fork(parent)
        return i, os.getpid()

    polls = []
    out = list(ordered_map(batch, range(FORK_MIN_ITEMS + 2), 2, polls.append))
    assert out == [(i, parent) for i in range(FORK_MIN_ITEMS + 2)]
    assert parallel.stalled_workers() == before + 2
    assert polls[-1] == FORK_MIN_ITEMS + 1          # progress polled for the ones run here


def test_a_worker_busy_for_longer_than_the_stall_time_is_left_alone(monkeypatch):
    monkeypatch.setattr(parallel, "STALL_SECONDS", 0.5)
    parent, before = os.getpid(), parallel.stalled_workers()

    def job(j):
        end = time.perf_counter() + 2.5
        while time.perf_counter() < end:    # computing: its CPU time moves
            pass
        return os.getpid()

    out = forked_map(job, [0, 1], 2)
    assert parent not in out and parallel.stalled_workers() == before
