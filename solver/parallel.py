"""Workers for the solver's loops: forked processes for whole solves and long batch loops,
threads for short loops and where the platform cannot fork.

numpy's large array operations release the GIL; embreex's ray queries do not (measured:
a million occlusion rays take as long on two threads as on one). So two threads overlap
only a batch's array work with another's rays. Independent solves (a localised scene's
clusters, :func:`forked_map`) and batch loops of :data:`FORK_MIN_ITEMS` or more batches
(the final gather's, :func:`ordered_map`) therefore run in forked worker processes where
the platform can fork (Linux, macOS): a fork of the solving process costs about 15 ms,
its batches are inherited through it and only their results are pickled back (DRAFT
Cornell evaluation: 2.0 s on threads, 1.2 s in processes of 64k-pair batches). Shorter
loops (a refinement step's few link batches) stay on threads, where a fork would cost
more than it saves.
One rule keeps the machine from being over-subscribed: a thread or process that is
already a worker (a localised cluster solve, :func:`solver.localise._map`) runs its own
loops in line.

A fork copies only the forking thread: a lock that another thread of the process (Blender's,
a library's pool) held at that instant stays held in the child, which then waits for it
forever. Such a worker sleeps: its CPU time stops. A busy worker whose CPU time has not
moved for :data:`STALL_SECONDS` is killed and its job is computed in the calling process
instead (the same result: jobs are deterministic), and :func:`stalled_workers` counts it
for the bake's report. CPU time is read from ``/proc`` (Linux); where there is none, a
worker is only watched for dying.

Results never depend on the worker count: each batch gets its own random generator,
seeded from the caller's seed and the batch's index (:func:`batch_rng`), and results come
back in batch order.
"""
from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from multiprocessing.connection import wait as wait_ready
from multiprocessing.reduction import ForkingPickler

import numpy as np

from .errors import SolverError

_worker = threading.local()
CAN_FORK = "fork" in multiprocessing.get_all_start_methods()
FORK_MIN_ITEMS = 8    # batch loops this long run in processes (a fork costs ~15 ms)
_forked_jobs = None   # (fn, jobs, occ) of the map starting its workers: they inherit it
STALL_SECONDS = 60.0  # a busy worker whose CPU time stands still this long is stuck
_stalled = 0          # workers replaced so far in this process (stalled_workers)
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def stalled_workers() -> int:
    """How many stuck workers this process has replaced so far (see the module's note)."""
    return _stalled


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` (None where /proc does not tell)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICK   # utime, stime
    except (OSError, IndexError, ValueError):
        return None


def in_worker() -> bool:
    """True on a thread this module (or the localised solve) started."""
    return getattr(_worker, "active", False)


def as_worker(fn):
    """``fn`` wrapped to mark its thread as a worker while it runs."""
    def run(*args):
        _worker.active = True
        try:
            return fn(*args)
        finally:
            _worker.active = False
    return run


def batch_rng(seed: int, stream: int, index: int) -> np.random.Generator:
    """The random generator of batch ``index`` of a loop identified by ``stream``."""
    return np.random.default_rng((int(seed), int(stream), int(index)))


def keyed_uniform(keys: np.ndarray, seed: int) -> np.ndarray:
    """(k,) uniform numbers in [0, 1), one per integer key, a function of (key, seed) only
    (splitmix64): a draw that must not depend on what else a batch holds (the final
    gather's roulette per (point, link): a vertex on an element boundary that falls in
    the neighbouring leaf at another scene scale changes its own pairs only)."""
    with np.errstate(over="ignore"):
        z = ((keys.astype(np.uint64) + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
             + np.uint64(int(seed) & (2 ** 63 - 1)))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * 2.0 ** -53


def ordered_map(fn, items, threads: int, poll=None, occ=None, fork: bool = True):
    """Yield ``fn(item)`` for each item, in order, computed on up to ``threads`` workers:
    forked processes where the platform forks (:func:`forked_imap`; ``occ``, the
    :class:`~solver.visibility.Occluders` the items trace against, gets the workers' ray
    counts), threads elsewhere or with ``fork=False`` (array work without rays, which
    numpy runs without the GIL); in line when ``threads`` < 2, on a worker, or for one
    item. ``poll(i)`` runs on the calling thread before item ``i`` is started (or, in
    processes, about every 0.1 s with the count of items done) -- the place for progress
    reports and the cancel check; an exception it raises stops the loop."""
    items = list(items)
    if threads < 2 or in_worker() or len(items) < 2:
        for i, it in enumerate(items):
            if poll is not None:
                poll(i)
            yield fn(it)
        return
    if fork and CAN_FORK and len(items) >= FORK_MIN_ITEMS:
        yield from forked_imap(fn, items, threads, poll, occ, window=2 * threads)
        return
    work = as_worker(fn)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        queue: deque = deque()
        for i, it in enumerate(items):
            if poll is not None:
                poll(i)
            queue.append(pool.submit(work, it))
            if len(queue) >= threads:
                yield queue.popleft().result()
        while queue:
            yield queue.popleft().result()


def _serve(conn) -> None:
    """A forked worker: run the jobs whose indices arrive on ``conn``, send back
    ``(index, ok, result or exception, rays traced)``, until it receives None."""
    _worker.active = True
    fn, jobs, occ = _forked_jobs
    while True:
        i = conn.recv()
        if i is None:
            return
        rays0 = occ.rays if occ is not None else 0
        try:
            out = (i, True, fn(jobs[i]))
        except BaseException as exc:  # the caller re-raises it
            out = (i, False, exc)
        out += ((occ.rays - rays0) if occ is not None else 0,)
        try:
            conn.send(out)
        except Exception as exc:     # a result or an exception that does not pickle
            conn.send((i, False, SolverError(f"a worker's result could not be sent back: "
                                             f"{type(exc).__name__}: {exc}"), 0))


def forked_map(fn, jobs: list, workers: int, poll=None) -> list:
    """``[fn(job) for job in jobs]`` in up to ``workers`` forked processes, each taking the
    next job when it is free (:func:`forked_imap` without a window)."""
    return list(forked_imap(fn, jobs, workers, poll))


def forked_imap(fn, jobs: list, workers: int, poll=None, occ=None, window=None):
    """Yield ``fn(job)`` for each job, in job order, computed in up to ``workers`` forked
    processes; results are pickled back. The processes inherit ``fn`` and ``jobs`` by the
    fork, so neither need pickle. A free worker takes the next job -- as soon as its
    result is read, before it is unpickled here --, unless that job is ``window`` or more
    jobs ahead of the next result to yield (which bounds the results held here).
    ``poll(done)`` runs on the calling thread about every 0.1 s (progress, the cancel
    check); an exception it raises -- or one a job raises, re-raised here -- stops the
    workers at once. A worker that dies (killed for memory) is a SolverError, not a hang;
    one whose CPU time stands still for STALL_SECONDS is killed and its job computed here
    (and, once no worker is left, every job after it).
    ``occ``: an Occluders whose ray count gets the rays the workers traced."""
    global _forked_jobs, _stalled
    mp = multiprocessing.get_context("fork")
    n = len(jobs)
    window = n if window is None else max(int(window), 1)
    procs, conns = [], []
    _forked_jobs = (fn, jobs, occ)
    try:
        for _ in range(min(workers, n)):
            ours, theirs = mp.Pipe()
            p = mp.Process(target=_serve, args=(theirs,), daemon=True,
                           name="radiosity-worker")
            p.start()
            theirs.close()
            procs.append(p)
            conns.append(ours)
    finally:
        _forked_jobs = None
    results = {}
    busy = {}                       # conn -> (process, job index)
    idle = list(zip(conns, procs))
    watch = {}                      # conn -> (wall, CPU seconds) when its CPU last moved
    next_watch = time.monotonic() + 1.0
    given = yielded = done = 0

    def dispatch():
        nonlocal given
        while idle and given < min(n, yielded + window):
            conn, proc = idle.pop()
            conn.send(given)
            busy[conn] = (proc, given)
            watch[conn] = (0.0, None)    # sampled by stuck() (a /proc read costs ~0.1 ms)
            given += 1

    def stuck() -> list:
        """The busy workers whose CPU time has stood still for STALL_SECONDS."""
        now, out = time.monotonic(), []
        for conn, (proc, _) in busy.items():
            t, cpu = watch[conn]
            now_cpu = _cpu_seconds(proc.pid)
            if now_cpu is None:
                continue
            if cpu is None or now_cpu > cpu:
                watch[conn] = (now, now_cpu)
            elif now - t > STALL_SECONDS and not conn.poll():
                out.append(conn)
        return out

    def run_here(i):
        """Job i computed in this process, as a worker would (its loops in line)."""
        nonlocal done
        results[i] = as_worker(fn)(jobs[i])
        done += 1

    try:
        while yielded < n:
            dispatch()
            if poll is not None:
                poll(done)
            ready = wait_ready(list(busy) + [p.sentinel for p, _ in busy.values()], 0.1)
            got = []
            for conn in [c for c in ready if c in busy]:
                proc, _ = busy.pop(conn)
                try:
                    got.append(conn.recv_bytes())
                except EOFError:
                    raise SolverError("a worker process ended without its result (killed "
                                      "for lack of memory?)") from None
                idle.append((conn, proc))
            # the freed workers take their next jobs before the results are unpickled
            # (an office cluster's result at depth 1 on a 16-office floor: 98 MB, 0.35 s
            # to unpickle, while its worker waited)
            dispatch()
            for payload in got:
                i, ok, value, rays = ForkingPickler.loads(payload)
                if not ok:
                    raise value
                if occ is not None:
                    occ.count_rays(rays)
                results[i] = value
                done += 1
            for conn, (proc, i) in list(busy.items()):
                if not proc.is_alive() and not conn.poll():
                    raise SolverError(f"a worker process died solving part {i + 1} of {n} "
                                      f"(exit code {proc.exitcode}; killed for lack of "
                                      "memory?)")
            if busy and time.monotonic() >= next_watch:
                hung = stuck()
                for conn in hung:
                    proc, i = busy.pop(conn)
                    proc.kill()
                    proc.join()
                    _stalled += 1
                    run_here(i)
                if hung and not busy and not idle:
                    break                  # every worker was stuck: the rest here, below
                if hung:                   # the others' clocks restart after the jobs here
                    watch.update({c: (0.0, None) for c in busy})
                next_watch = time.monotonic() + 1.0
            while yielded in results:
                yield results.pop(yielded)
                yielded += 1
        while yielded < n:
            if yielded not in results:
                if poll is not None:
                    poll(done)
                run_here(yielded)
            yield results.pop(yielded)
            yielded += 1
    finally:
        unfinished = bool(busy) or yielded < n
        for conn, _ in idle:
            if not unfinished:
                conn.send(None)
        for p in procs:
            if unfinished:
                p.terminate()
            p.join()
        for c in conns:
            c.close()
