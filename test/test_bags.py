"""MCAP files we write are readable by rosbags and mcap-ros2-support; we read rosbag2 folders too."""

from pathlib import Path

import numpy as np

from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader, BagWriter


def _write(path, n=30):
    rng = np.random.default_rng(0)
    with BagWriter(path, chunk_size=256 * 1024) as w:
        for i in range(n):
            w.write_msg(
                "/tls/scan_poses",
                M.ODOMETRY,
                M.odometry(i, "project", f"scan_{i:04d}", np.eye(4), np.eye(6) * i),
                1000 + i,
            )
            w.write_msg(
                "/scanner/points", M.POINTCLOUD2, M.pointcloud(i, "riegl_vz_socs", rng.normal(size=(5000, 3))), 1000 + i
            )


def test_mcap_read_back_by_rosbags_and_mcap_ros2(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    p = tmp_path / "a.mcap"
    _write(p)
    with AnyReader([p]) as r:
        odo = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/tls/scan_poses"]
    assert [o.child_frame_id for o in odo] == [f"scan_{i:04d}" for i in range(30)]
    assert odo[7].pose.covariance[0] == 7.0
    msgs = list(read_ros2_messages(str(p)))
    assert len(msgs) == 60 and msgs[1].channel.topic in ("/tls/scan_poses", "/scanner/points")
    ours = list(BagReader(p, ["/scanner/points"]))
    assert len(ours) == 30 and ours[3].decode().header.stamp.nanosec == 3


def test_rosbag2_folder_sqlite3(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    folder = tmp_path / "bag2"
    with Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = w.add_connection("/scanner/imu", M.IMU, typestore=M.TYPESTORE)
        for i in range(10):
            w.write(c, 100 + i, M.serialize(M.imu(100 + i, "s", [0, 0, 0.1 * i], [0, 0, 9.81]), M.IMU))
    got = list(BagReader(folder))
    assert len(got) == 10 and abs(got[4].decode().angular_velocity.z - 0.4) < 1e-12


def test_truncated_mcap_gives_messages_before_damage_and_a_reason(tmp_path):
    p = tmp_path / "t.mcap"
    _write(p, 60)
    data = p.read_bytes()
    q = tmp_path / "cut.mcap"
    q.write_bytes(data[: len(data) // 2])
    r = BagReader(q)
    got = list(r)
    assert 0 < len(got) < 120
    assert r.error and "truncated" in r.error
    assert all(m.topic in ("/tls/scan_poses", "/scanner/points") for m in got)


def test_missing_bag_is_a_clear_error(tmp_path):
    import pytest

    with pytest.raises(FileNotFoundError):
        BagReader(Path(tmp_path / "nope.mcap"))
