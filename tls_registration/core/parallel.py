"""Chunked per-point passes over large scans: bounded temporaries, and both cores where it pays.

numpy releases the GIL inside its vector loops, so independent chunks run on two threads in
parallel; every chunk function writes only its own slice (or returns a value), so the result does
not depend on the scheduling.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

CHUNK = 1 << 20                              # points per chunk
WORKERS = min(2, os.cpu_count() or 1)        # the target computer has 2 cores

_pool: ThreadPoolExecutor | None = None


def spans(n: int, size: int | None = None) -> list[tuple[int, int]]:
    """[(start, stop)] covering range(n) in chunks of ``size`` (default ``CHUNK``)."""
    size = CHUNK if size is None else size
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def run(fn, chunks, workers: int | None = None) -> list:
    """``fn(a, b)`` for every (a, b) in ``chunks``; the results in chunk order."""
    global _pool
    w = WORKERS if workers is None else workers
    if w <= 1 or len(chunks) < 2:
        return [fn(a, b) for a, b in chunks]
    if _pool is None:
        _pool = ThreadPoolExecutor(WORKERS, thread_name_prefix="tls_chunks")
    return list(_pool.map(lambda ab: fn(*ab), chunks))


def rows(points, a: int, b: int, dtype=None, mask=None):
    """Contiguous copy of ``points[a:b]`` (N, 3) in ``dtype`` (default: its own), only the rows where
    ``mask`` (length b - a) is true. Column by column: a strided view into a message buffer copies
    about 3x faster that way than as a whole."""
    import numpy as np
    v = points[a:b]
    dt = np.dtype(v.dtype if dtype is None else dtype)
    if not v.flags.c_contiguous:
        out = np.empty(v.shape, dtype=dt if mask is None else v.dtype)
        for i in range(v.shape[1]):
            out[:, i] = v[:, i]
        v = out
    if mask is not None:
        v = v[mask]
    return np.asarray(v, dtype=dt) if v.dtype != dt else (v if v.base is not None or mask is not None else v.copy())
