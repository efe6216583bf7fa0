"""tls_registration/heap.py: freed heap memory goes back to the system between scans (glibc)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tls_registration import heap

SCRIPT = r"""
import numpy as np
from tls_registration import heap

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024

heap.configure()
# 300 MB in 96 KB arrays (below malloc's mmap threshold: from the heap), freed but for the last, which
# holds the heap's top so that free() alone cannot shrink it
blocks = [np.full(12_000, 1.0) for _ in range(3200)]
last = blocks[-1]
del blocks
before = rss_mb()
released = heap.release()
after = rss_mb()
print(before, after, released)
"""


def test_release_returns_the_freed_heap_to_the_system():
    if heap._glibc() is None:
        pytest.skip("not glibc")
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60, check=True)
    before, after, released = out.stdout.split()
    assert released == "True"
    # 300 MB were freed but held by malloc; released, the process is at least 250 MB smaller
    assert float(before) - float(after) > 250, out.stdout


def test_release_at_most_once_per_interval():
    if heap._glibc() is None:
        pytest.skip("not glibc")
    heap.release()
    assert heap.release(min_interval_s=3600.0) is False
