"""A recorder killed mid-write (SIGKILL) leaves an MCAP the seeking readers refuse; `tls-registration
recover` rewrites it into one that mcap's seeking reader and rosbags open, with >= 99 % of what was
published before the kill and everything published more than 1 s before it (the recorder flushes its
chunk every 0.2 s)."""

import os
import signal
import subprocess
import sys
import time

import pytest
from supervision import domain, wait_for

from tls_registration.io import messages as M
from tls_registration.io.recover import recover
from tls_registration.launcher import Graph, graph_env

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")
RATE_HZ = 100.0
SECONDS = 25.0  # 2500 messages: the 1 % allowed (25) is more than one flush interval (0.2 s = 20)


def _imu(i: int):
    return M.imu(i * 10**7, "imu", [0.001 * (i % 7), 0.0, 0.0], [0.0, 0.0, 9.81])


def test_sigkill_of_the_recorder_then_recover(tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from tls_registration.nodes.common import msg_class, qos_events

    dom = int(domain(10))
    bag = tmp_path / "session.mcap"
    g = Graph(graph_env(dom), log_dir=tmp_path / "logs")
    rec = g.start("mcap_recorder", params={"output": str(bag)})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=dom)
    node = rclpy.create_node("crash_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pub = node.create_publisher(msg_class(M.IMU), "/scanner/imu", qos_events(2000))
    sent: list[tuple[int, float]] = []  # (sample index, time published)
    try:
        wait_for(lambda: pub.get_subscription_count() >= 1, 60, "the recorder to subscribe")
        t0 = time.monotonic()
        i = 0
        while time.monotonic() - t0 < SECONDS:
            due = t0 + i / RATE_HZ
            if time.monotonic() < due:
                time.sleep(due - time.monotonic())
            pub.publish(M.serialize(_imu(i), M.IMU))
            sent.append((i, time.monotonic()))
            i += 1
        os.kill(rec.proc.pid, signal.SIGKILL)  # mid-stream: the publisher has not stopped
        t_kill = time.monotonic()
        rec.proc.wait()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        g.stop()

    from mcap.reader import make_reader

    with open(bag, "rb") as fh:  # what the kill left: the seeking reader refuses it
        with pytest.raises(Exception):  # noqa: B017  (mcap raises its own error types)
            list(make_reader(fh).iter_messages())

    out = tmp_path / "recovered.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "tls_registration.cli", "recover", str(bag), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "recovered" in r.stdout and "/scanner/imu" in r.stdout

    with open(out, "rb") as fh:  # mcap's seeking reader: summary, index, messages
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        stamps = [M.stamp_ns(M.deserialize(m.data, M.IMU).header) for _, _, m in reader.iter_messages()]
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as ar:
        n_rosbags = sum(1 for _ in ar.messages())
    got = {s // 10**7 for s in stamps}
    assert n_rosbags == len(stamps)
    fraction = len(got) / len(sent)
    assert fraction >= 0.99, f"{len(got)} of {len(sent)} recovered ({fraction:.3%})"
    old = [i for i, t in sent if t < t_kill - 1.0]
    missing = [i for i in old if i not in got]
    assert not missing, f"{len(missing)} messages published > 1 s before the kill lost: {missing[:10]}"
    rep = recover(bag, tmp_path / "again.mcap")  # the library call reports the same count
    assert rep.messages == len(stamps) and not rep.complete
