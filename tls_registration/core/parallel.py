"""Chunked per-point passes over large scans: bounded temporaries, and both cores where it pays.

numpy releases the GIL inside its vector loops, so independent chunks run on two threads in
parallel; every chunk function writes only its own slice (or returns a value), so the result does
not depend on the scheduling.

Chunks are 2**18 points: a float64 temporary of a chunk is 2 MB, so the dozen temporaries of a pass
on two threads stay near 50 MB and mostly in cache, and the threads' malloc arenas recycle them
(fresh multi-MB temporaries in the main thread are page-faulted in every time: about as costly as
the arithmetic on them).
"""

from __future__ import annotations

import os
import threading
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager

import numpy as np

CHUNK = 1 << 18  # points per chunk
WORKERS = min(2, os.cpu_count() or 1)  # the target computer has 2 cores

_pool: ThreadPoolExecutor | None = None
_local = threading.local()  # .serial: this thread runs its passes alone (a pool thread, or a
# thread inside :func:`serial`)


def _mark_serial() -> None:
    _local.serial = True


def is_serial() -> bool:
    """True in a pool thread and inside :func:`serial`: :func:`run`, :func:`run_ordered` and
    :func:`submit` then run their work in the calling thread (a pool task never waits on the pool)."""
    return getattr(_local, "serial", False)


@contextmanager
def serial():
    """Run this thread's passes without the pool, e.g. while the pool runs the other half of a split
    task (the results are the same: every pass is independent of its scheduling)."""
    old = getattr(_local, "serial", False)
    _local.serial = True
    try:
        yield
    finally:
        _local.serial = old


def threads() -> int:
    """Threads a pass started in this thread may use: ``WORKERS``, 1 in serial mode."""
    return 1 if is_serial() else WORKERS


def spans(n: int, size: int | None = None) -> list[tuple[int, int]]:
    """[(start, stop)] covering range(n) in chunks of ``size`` (default ``CHUNK``)."""
    size = CHUNK if size is None else size
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def _get_pool() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(WORKERS, thread_name_prefix="tls_chunks", initializer=_mark_serial)
    return _pool


def run(fn, chunks, workers: int | None = None) -> list:
    """``fn(a, b)`` for every (a, b) in ``chunks``; the results in chunk order."""
    w = WORKERS if workers is None else workers
    if w <= 1 or len(chunks) < 2 or is_serial():
        return [fn(a, b) for a, b in chunks]
    return list(_get_pool().map(lambda ab: fn(*ab), chunks))


def submit(fn, *args):
    """``fn(*args)`` on the pool; a future (``.result()``). For one independent task that overlaps
    with the caller's own work; it must not wait on other pool tasks."""
    if WORKERS <= 1 or is_serial():
        f: Future = Future()
        f.set_result(fn(*args))
        return f
    return _get_pool().submit(fn, *args)


def run_ordered(work, merge, chunks, workers: int | None = None) -> None:
    """``work(a, b)`` for every chunk on the pool, ``merge(k, result)`` in the calling thread in chunk
    order, one at a time, with at most ``workers + 1`` results waiting.

    For sums that must come out bit-identical to one sequential pass over the points (a float sum
    depends on its order): the chunks' terms are computed in parallel, added in point order."""
    w = WORKERS if workers is None else workers
    if w <= 1 or len(chunks) < 2 or is_serial():
        for k, (a, b) in enumerate(chunks):
            merge(k, work(a, b))
        return
    pool = _get_pool()
    pending: deque = deque()
    nxt = 0
    for k in range(len(chunks)):
        while nxt < len(chunks) and len(pending) <= w:
            pending.append(pool.submit(work, *chunks[nxt]))
            nxt += 1
        merge(k, pending.popleft().result())


def column(points, j: int, a: int, b: int, dtype=None, mask=None) -> np.ndarray:
    """Contiguous copy of ``points[a:b, j]`` in ``dtype`` (default: its own), only the rows where
    ``mask`` (length b - a) is true. One column at a time: a strided column of a message buffer
    copies several times faster than whole (N, 3) rows, and the per-point arithmetic is per column."""
    v = points[a:b, j]
    if mask is not None:
        v = v[mask]
        return v if dtype is None or v.dtype == dtype else v.astype(dtype)
    return np.array(v, dtype=dtype)


def columns(points, a: int, b: int, dtype=None, mask=None) -> list[np.ndarray]:
    """[x, y, z]: :func:`column` for the three coordinates."""
    return [column(points, j, a, b, dtype, mask) for j in range(3)]
