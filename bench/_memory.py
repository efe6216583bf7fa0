"""Peak resident memory of the running process, for the benchmarks: in their own process and in the
child processes they time (which find this module through PYTHONPATH, see run_campaigns / bench_ingest)."""

from __future__ import annotations

import resource


def peak_rss_bytes() -> int:
    """VmHWM, the high-water mark of this process's own address space (Linux).  ru_maxrss is only the
    fallback elsewhere: Linux carries the parent's RSS at fork over into the child's ru_maxrss."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
