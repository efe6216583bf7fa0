"""Every node is its own process and exits 0 within 5 s of SIGINT (also while it is busy)."""

import os
import signal
import subprocess
import sys
import time

import numpy as np

from tls_registration.io import messages as M
from tls_registration.io.bags import BagWriter
from tls_registration.launcher import MODULES, graph_env


def test_each_node_exits_zero_within_5s_of_sigint(tmp_path):
    bag = tmp_path / "tiny.mcap"
    with BagWriter(bag) as w:
        for i in range(200):
            w.write_msg("/scanner/imu", M.IMU, M.imu(i * 10**7, "s", [0, 0, 0], [0, 0, 9.81]), i * 10**7)
        w.write_msg("/scanner/points", M.POINTCLOUD2, M.pointcloud(0, "s", np.random.rand(50000, 3) * 10), 10**9)
    env = graph_env(int(os.environ.get("ROS_DOMAIN_ID", "50")) % 100 + 110)
    extra = {
        "mcap_recorder": ["-p", f"output:={tmp_path / 'rec.mcap'}"],
        "bag_player": ["-p", f"bag:={bag}", "-p", "loop:=true", "-p", "rate:=5.0"],
    }
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", mod, "--ros-args", *extra.get(name, [])],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        for name, mod in MODULES.items()
    }
    # the recorder writing (it discovered the player's topics; the bag loops); the nodes that are still
    # importing their libraries when the signal comes (seven processes starting on two cores) exit at once
    t_end = time.monotonic() + 90.0
    while time.monotonic() < t_end and not (
        (tmp_path / "rec.mcap").exists() and (tmp_path / "rec.mcap").stat().st_size
    ):
        time.sleep(0.5)
    time.sleep(2.0)
    for name, p in procs.items():
        assert p.poll() is None, f"{name} died early: {p.stdout.read().decode()[-2000:]}"
    t0 = time.monotonic()
    for p in procs.values():
        p.send_signal(signal.SIGINT)
    for name, p in procs.items():
        try:
            rc = p.wait(timeout=max(0.1, 5.0 - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            p.kill()
            raise AssertionError(f"{name} did not exit within 5 s of SIGINT") from None
        assert rc == 0, f"{name} exited {rc}: {p.stdout.read().decode()[-2000:]}"
    from tls_registration.io.bags import BagReader

    r = BagReader(tmp_path / "rec.mcap")
    assert sum(1 for _ in r) > 0 and r.error is None  # the recorder finished its file


def test_a_node_stopped_while_it_starts_exits_zero_at_once():
    """SIGINT while a node still imports its libraries: exit 0 within a second (nothing to save yet), not
    after the imports (seconds on a loaded machine) nor with a KeyboardInterrupt traceback."""
    env = graph_env(int(os.environ.get("ROS_DOMAIN_ID", "50")) % 100 + 111)
    p = subprocess.Popen(
        [sys.executable, "-m", MODULES["icp_registration"], "--ros-args"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    time.sleep(0.5)  # its stop handler installed (50 ms), its libraries not yet imported (about 2 s)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    rc = p.wait(timeout=10)
    out = p.stdout.read().decode()
    assert rc == 0 and time.monotonic() - t0 < 1.5 and "Traceback" not in out, (rc, out[-2000:])


def test_a_stop_inside_code_run_from_a_string_still_exits_zero(tmp_path):
    """The stop signal lands while the node runs code built from a string (rosbags makes its (de)serializers
    with exec): the interrupt is caught, the node ends normally, and the process exits 0 - not -2 by the
    interpreter's own SIGINT at exit (what CI saw once from the prealignment node, with no traceback)."""
    (tmp_path / "stop_in_exec.py").write_text(
        "import os, signal, threading\n"
        "import tls_registration.nodes as N\n"
        "N.STARTED.set(); N.INTERRUPTIBLE.set()\n"
        "threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
        "try:\n"
        "    exec('import time\\nt = time.monotonic()\\nwhile time.monotonic() - t < 10: time.sleep(0.01)')\n"
        "except KeyboardInterrupt:\n"
        "    print('stopped in exec', N.STOP.is_set())\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    p = subprocess.run([sys.executable, "-m", "stop_in_exec"], env=env, capture_output=True, text=True, timeout=30)
    assert (p.returncode, p.stdout.strip()) == (0, "stopped in exec True"), (p.returncode, p.stdout, p.stderr)
