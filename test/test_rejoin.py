"""A node (re)started into a running graph rebuilds its state from what the others keep latched
(nodes/rejoin.py) and then computes what the node it replaces would have computed.

The graph is not replayed live here (a replay cannot start the fresh node at a chosen moment; the live
SIGKILL runs are test_node_restart.py): a recorded graph session is published by this test, transient
local as the stages publish it, into a fresh node, up to the moment the original node produced its result;
the fresh node's result must be the original's within 0.1 mm.
"""

import json
import subprocess
import sys

import numpy as np
import pytest
from live import read_json, spin_until
from supervision import PARAMS, Run, cut_demo, domain

from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader
from tls_registration.io.qos import TOPIC_QOS
from tls_registration.launcher import MODULES, graph_env

pytestmark = [pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning"), pytest.mark.slow]
N_SCANS = 4
STAGE_TOPICS = [
    "/tls/scans",
    "/tls/targets",
    "/tls/prealignment",
    "/tls/prealignment/relative",
    "/tls/registrations",
    "/tls/scan_poses",
    "/tls/network/relative_poses",
    "/tls/network/status",
]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rejoin")
    bag = cut_demo(tmp / "cut.mcap", N_SCANS)
    run = Run(bag, tmp / "out", domain(12), record=True)
    rc = run.wait(600)
    assert rc == 0, run.text[-3000:]
    return tmp / "out"


def _stage(rec_msg) -> set[str]:
    return {s.hardware_id for s in rec_msg.status}


class Feeder:
    """A probe node publishing recorded messages latched (each topic with the contract's depth)."""

    def __init__(self, dom: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from tls_registration.nodes.common import msg_class, qos_latched

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=dom)
        self.node = rclpy.create_node("rejoin_feeder", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.msg_class, self.qos_latched = msg_class, qos_latched
        self.pubs = {}
        self.received = []

    def publish(self, m):
        if m.topic not in self.pubs:
            depth = max(s.depth for s in TOPIC_QOS[m.topic])
            self.pubs[m.topic] = self.node.create_publisher(
                self.msg_class(m.msgtype), m.topic, self.qos_latched(max(depth, 1000))
            )
        self.pubs[m.topic].publish(m.data)

    def listen(self, topic, msgtype):
        self.node.create_subscription(
            self.msg_class(msgtype),
            topic,
            lambda d: self.received.append(M.deserialize(d, msgtype)),
            self.qos_latched(5000),
            raw=True,
        )

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _start(name, dom, tmp, *params):
    log = open(tmp / f"{name}.log", "wb")
    cmd = [sys.executable, "-m", MODULES[name], "--ros-args", "--params-file", str(PARAMS)]
    for p in params:
        cmd += ["-p", p]
    return subprocess.Popen(cmd, env=graph_env(dom), stdout=log, stderr=subprocess.STDOUT)


def _stop(p):
    import signal

    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_a_restarted_icp_node_registers_the_next_scan_as_the_original_did(session, tmp_path):
    msgs = list(BagReader(session / "session.mcap", STAGE_TOPICS))
    last = f"scan_{N_SCANS - 1:04d}"
    regs = [m for m in msgs if m.topic == "/tls/registrations" and m.decode().child_frame_id == last]
    assert regs, "the original run registered no pair of the last scan"
    t_cut = min(m.log_time_ns for m in regs)
    original = {}
    for m in regs:
        d = m.decode()
        original[d.header.frame_id] = M.read_odometry(d)[3]
    # what a restarted ICP node finds: the others' latched outputs before its result (its own died with it)
    feed = [
        m
        for m in msgs
        if m.log_time_ns < t_cut
        and m.topic != "/tls/registrations"
        and not (m.topic == "/tls/network/status" and _stage(m.decode()) == {"icp_registration"})
    ]
    dom = int(domain(13))
    f = Feeder(dom)
    p = None
    try:
        for m in feed:
            f.publish(m)
        f.listen("/tls/registrations", M.ODOMETRY)
        p = _start("icp_registration", dom, tmp_path)

        def got_all():
            return {r.header.frame_id for r in f.received if r.child_frame_id == last} >= set(original)

        assert spin_until(f.ex, 240, got_all), (tmp_path / "icp_registration.log").read_text()[-3000:]
    finally:
        if p is not None:
            _stop(p)
        f.close()
    log = (tmp_path / "icp_registration.log").read_text()
    assert f"rejoined the running graph: {N_SCANS - 1} scans already settled" in log, log[-2000:]
    new = {r.header.frame_id: M.read_odometry(r)[3] for r in f.received if r.child_frame_id == last}
    assert not {r.child_frame_id for r in f.received} - {last}  # the settled scans were not registered again
    for a, T in original.items():
        dt = np.linalg.norm(new[a][:3, 3] - T[:3, 3])
        dR = new[a][:3, :3].T @ T[:3, :3]
        ang = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))
        assert dt < 1e-4 and ang < 5e-6, (a, dt, ang)


def test_a_restarted_block_adjuster_rebuilds_the_network(session, tmp_path):
    msgs = [
        m
        for m in BagReader(session / "session.mcap", STAGE_TOPICS)
        if m.topic not in ("/tls/scan_poses", "/tls/network/relative_poses")
        and not (m.topic == "/tls/network/status" and "block_adjuster" in _stage(m.decode()))
    ]
    dom = int(domain(14))
    f = Feeder(dom)
    out = tmp_path / "out"
    p = None
    try:
        for m in msgs:
            f.publish(m)
        p = _start("block_adjuster", dom, tmp_path, f"output_dir:={out}")

        def final():
            d = read_json(out / "poses.json")
            return d is not None and d.get("final") and len(d["scans"]) == N_SCANS

        assert spin_until(f.ex, 240, final), (tmp_path / "block_adjuster.log").read_text()[-3000:]
    finally:
        if p is not None:
            _stop(p)
        f.close()
    want = {s["id"]: s for s in json.loads((session / "poses.json").read_text())["scans"]}
    got = {s["id"]: s for s in json.loads((out / "poses.json").read_text())["scans"]}
    assert set(got) == set(want)
    for sid, s in want.items():
        assert got[sid]["status"] == s["status"], (sid, got[sid]["status"], s["status"])
        if s.get("T_project_scan"):
            d = np.linalg.norm(np.array(got[sid]["T_project_scan"])[:3, 3] - np.array(s["T_project_scan"])[:3, 3])
            assert d < 1e-4, (sid, d)
