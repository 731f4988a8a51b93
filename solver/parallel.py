"""Worker threads for the solver's batch loops.

numpy's large array operations release the GIL; embreex's ray queries do not (measured:
a million occlusion rays take as long on two threads as on one). So two threads overlap
only a batch's array work with another's rays: the DRAFT Cornell solve and gather take
6.2 s instead of 7.3 s on a quiet 2-core machine. One rule keeps the machine from being
over-subscribed: a thread that is already a worker (a localised
cluster solve, :func:`solver.localise._map`) runs its own batch loops in line.

Results never depend on the thread count: each batch gets its own random generator,
seeded from the caller's seed and the batch's index (:func:`batch_rng`), and results come
back in batch order.
"""
from __future__ import annotations

import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import numpy as np

_worker = threading.local()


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


def ordered_map(fn, items, threads: int, poll=None):
    """Yield ``fn(item)`` for each item, in order, computed on up to ``threads`` worker
    threads (in line when ``threads`` < 2, on a worker, or for one item). ``poll(i)`` runs
    on the calling thread before item ``i`` is started -- the place for progress reports
    and the cancel check; an exception it raises stops the loop (the batches already
    running finish first)."""
    items = list(items)
    if threads < 2 or in_worker() or len(items) < 2:
        for i, it in enumerate(items):
            if poll is not None:
                poll(i)
            yield fn(it)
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
