"""The shared-memory files of dead Fast DDS participants are removed, those of live ones kept
(tls_registration/dds_shm.py)."""

import fcntl
import os
import time

from tls_registration.dds_shm import release_dead_participants


def _make(d, base):
    for f in (base, base + "_el"):
        (d / f).write_bytes(b"x")


def test_unlocked_segments_and_ports_removed_locked_kept(tmp_path):
    _make(tmp_path, "fastdds_0123456789abcdef")  # a dead participant's segment
    _make(tmp_path, "fastdds_port40421")  # its port, with the port mutex
    (tmp_path / "sem.fastdds_port40421_mutex").write_bytes(b"x")
    _make(tmp_path, "fastdds_fedcba9876543210")  # a live participant's segment: its lock held
    (tmp_path / "unrelated_el").write_bytes(b"x")
    with open(tmp_path / "fastdds_fedcba9876543210_el", "ab") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert release_dead_participants(tmp_path) == 5
    assert sorted(f.name for f in tmp_path.iterdir()) == [
        "fastdds_fedcba9876543210",
        "fastdds_fedcba9876543210_el",
        "unrelated_el",
    ]


def test_only_files_of_this_session(tmp_path):
    _make(tmp_path, "fastdds_0123456789abcdef")
    old = time.time() - 3600
    for f in tmp_path.iterdir():
        os.utime(f, (old, old))
    assert release_dead_participants(tmp_path, newer_than=time.time() - 60) == 0
    assert release_dead_participants(tmp_path) == 2
    assert release_dead_participants(tmp_path / "none") == 0
