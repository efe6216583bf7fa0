"""The process's heap: keep a long campaign's resident memory near the memory it really holds.

Why. A scan's work allocates and frees hundreds of megabytes of numpy temporaries (reductions, k-d trees,
correspondences, the free-space test's threads). glibc's malloc keeps freed memory for reuse instead of
returning it to the system: in the main heap above its trim threshold, in one arena per thread (up to
8 per core), and in the holes between live blocks. On a 250-setup campaign through ``process`` the
process's RSS grew by about 1 MB per setup while the memory it held (tracemalloc) grew by a quarter of
that; ``malloc_trim(0)`` after a scan gave back 30-60 MB at once (docs/BENCHMARKS.md, the 1000-setup
campaign's memory).

What. :func:`configure` (once, at the start of a command or a node): at most two malloc arenas, so that
the worker threads share their freed memory instead of each keeping its own. :func:`release` (after each
scan, where the process is between scans): ``malloc_trim(0)``, which returns the free memory of every
arena, holes included, to the system. Both are glibc's; elsewhere (musl, macOS) they do nothing. A user's
own ``MALLOC_ARENA_MAX`` in the environment is left as it is.
"""

from __future__ import annotations

import ctypes
import os
import time

#: mallopt's parameter number of the arena limit (glibc malloc.h M_ARENA_MAX)
M_ARENA_MAX = -8

#: arenas allowed (the main one and one shared by the threads)
ARENAS = 2

_libc = None


def _glibc():
    """glibc's malloc functions, or None where the C library is another."""
    global _libc
    if _libc is None:
        try:
            lib = ctypes.CDLL(None)
            lib.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
            lib.malloc_trim.argtypes = [ctypes.c_size_t]
            _libc = lib
        except (OSError, AttributeError):
            _libc = False
    return _libc or None


def configure() -> bool:
    """At most :data:`ARENAS` malloc arenas (unless ``MALLOC_ARENA_MAX`` is set); True if applied. Call it
    before threads start: an arena once made stays."""
    lib = _glibc()
    if lib is None or "MALLOC_ARENA_MAX" in os.environ:
        return False
    return bool(lib.mallopt(M_ARENA_MAX, ARENAS))


_last = 0.0


def release(min_interval_s: float = 0.0) -> bool:
    """Return the heap's free memory to the system (``malloc_trim(0)``: some tens of milliseconds when it
    returns a few hundred MB, nothing when the heap has nothing free); at most once per
    ``min_interval_s``. True if memory was released."""
    global _last
    lib = _glibc()
    if lib is None:
        return False
    now = time.monotonic()
    if min_interval_s and now - _last < min_interval_s:
        return False
    _last = now
    return bool(lib.malloc_trim(0))
