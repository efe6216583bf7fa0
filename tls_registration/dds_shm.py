"""The shared-memory files a dead Fast DDS participant leaves in /dev/shm, found and removed.

Fast DDS (resources/fastdds_local.xml) gives each participant a 256 MiB segment (``fastdds_<16 hex>``) and
listening ports (``fastdds_port<N>``), each with a lock file (``_el`` / ``_sl``) that its owner holds
(flock) while it lives, and a port mutex (``sem.fastdds_port<N>_mutex``). A process killed by SIGKILL
leaves them behind: the segments hold RAM until reboot (run after run, a machine ran out of memory), and a
node restarted into the graph can fail to open a port of the same number ("RTPS_TRANSPORT_SHM Error:
Failed init_port fastdds_port...: open_and_lock_file failed"), after which messages sent to it over shared
memory are lost. A file whose lock nobody holds belongs to no live process: it is removed (the rule of
Fast DDS's own ``fastdds shm clean``, whose tool is not on the PyPI wheels' PATH)."""

from __future__ import annotations

import fcntl
import os
import re
from pathlib import Path

SHM = Path("/dev/shm")
_SEGMENT_LOCK = re.compile(r"^fastdds_[0-9a-f]{16}_el$")
_PORT_LOCK = re.compile(r"^fastdds_port\d{1,5}_(el|sl)$")


def _locked(path: Path) -> bool:
    """Whether a live process holds the lock of ``path`` (a non-blocking exclusive flock fails)."""
    try:
        with open(path, "ab") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(f, fcntl.LOCK_UN)
        return False
    except OSError:
        return True


def _remove(path: Path) -> int:
    try:
        os.remove(path)
        return 1
    except OSError:  # gone meanwhile, or not ours
        return 0


def release_dead_participants(shm: Path = SHM, newer_than: float | None = None) -> int:
    """Remove the segments and ports of dead participants from ``shm`` (only files modified at or after
    ``newer_than``, a time.time(), when given). Returns the number of files removed."""
    if not shm.is_dir():
        return 0
    removed = 0
    for lock in sorted(shm.iterdir()):
        name = lock.name
        seg, port = _SEGMENT_LOCK.match(name), _PORT_LOCK.match(name)
        if not (seg or port):
            continue
        try:
            if newer_than is not None and lock.stat().st_mtime < newer_than:
                continue
        except OSError:
            continue
        if _locked(lock):
            continue
        base = name[:-3]
        removed += _remove(shm / base) + _remove(lock)
        if port:
            removed += _remove(shm / f"sem.{base}_mutex")
    return removed
