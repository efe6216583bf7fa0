"""bag_player replays a rosbag2 folder with a topic filter and its timing; mcap_recorder records it."""

import os
import subprocess
import sys
import time

import numpy as np

from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader
from tls_registration.launcher import MODULES, graph_env


def test_player_filters_topics_and_keeps_timing(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    folder = tmp_path / "bag2"
    t0 = 1_700_000_000 * 10**9
    with Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        ci = w.add_connection("/scanner/imu", M.IMU, typestore=M.TYPESTORE)
        cm = w.add_connection("/scanner/mag", M.MAGNETIC_FIELD, typestore=M.TYPESTORE)
        for i in range(20):  # 2 s of data at 10 Hz
            t = t0 + i * 10**8
            w.write(ci, t, M.serialize(M.imu(t, "s", [0, 0, 0.01 * i], [0, 0, 9.81]), M.IMU))
            w.write(cm, t, M.serialize(M.magnetic_field(t, "s", [2e-5, 0, -4e-5]), M.MAGNETIC_FIELD))
    env = graph_env(int(os.environ.get("ROS_DOMAIN_ID", "60")) % 100 + 120)
    rec = subprocess.Popen(
        [sys.executable, "-m", MODULES["mcap_recorder"], "--ros-args", "-p", f"output:={tmp_path / 'rec.mcap'}"],
        env=env,
    )
    try:
        time.sleep(1.5)
        t_start = time.monotonic()
        play = subprocess.run(
            [
                sys.executable,
                "-m",
                MODULES["bag_player"],
                "--ros-args",
                "-p",
                f"bag:={folder}",
                "-p",
                "rate:=2.0",
                "-p",
                "topics:=['/scanner/imu']",
                "-p",
                "wait_for_subscribers:=1",
            ],
            env=env,
            timeout=60,
            capture_output=True,
            text=True,
        )
        elapsed = time.monotonic() - t_start
        assert play.returncode == 0, play.stdout + play.stderr
        time.sleep(0.5)
    finally:
        rec.send_signal(2)
        assert rec.wait(timeout=5) == 0
    got = list(BagReader(tmp_path / "rec.mcap"))
    assert {m.topic for m in got} == {"/scanner/imu"}  # the filter held
    assert len(got) == 20  # nothing lost
    z = [m.decode().angular_velocity.z for m in got]
    assert np.allclose(z, 0.01 * np.arange(20))  # in order
    lt = np.array([m.log_time_ns for m in got]) / 1e9
    assert 0.7 < lt[-1] - lt[0] < 1.3  # 1.9 s of bag time at rate 2
    assert elapsed < 20
