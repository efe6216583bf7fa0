"""End to end over real DDS: the demo bag (plus a malformed scan) through the node graph as separate
processes on this test's own ROS_DOMAIN_ID (conftest.demo_graph); the recorded MCAP is read back with rosbags."""

import json
import subprocess

import numpy as np
import pytest

from tls_registration.core.evaluation import relative_errors
from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader

OUTPUTS = [
    "/tls/scans",
    "/tls/prealignment",
    "/tls/registrations",
    "/tls/scan_poses",
    "/tls/poses",
    "/tls/map",
    "/tls/network/markers",
    "/tls/network/status",
]


@pytest.fixture(scope="module")
def graph_run(demo_graph):
    """The finished live run of conftest.demo_graph (the demo bag with a malformed scan injected between its
    4th and 5th, rate 8, recorded; test_display_browser watched the same run on the field display)."""
    rc, text = demo_graph.wait(timeout=400 + demo_graph.TIMEOUT_S)
    return subprocess.CompletedProcess([], rc, text, ""), demo_graph.out, demo_graph.bag


def test_graph_exits_cleanly(graph_run):
    proc, out, _ = graph_run
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    # every node was stopped with SIGINT and exited 0 within the launcher's 5 s grace period
    stopped = [line for line in proc.stdout.splitlines() if line.startswith("stopped:")][-1]
    for node in ("scan_ingest", "prealignment", "icp_registration", "block_adjuster", "mcap_recorder", "bag_player"):
        assert f"{node} rc=0" in stopped


def test_every_scan_has_a_status_and_the_malformed_one_failed(graph_run):
    _, out, bag = graph_run
    poses = json.loads((out / "poses.json").read_text())["scans"]
    assert len(poses) == 11
    assert all(s["status"] != "pending" and s["reason"] for s in poses)
    bad = poses[4]
    assert bad["status"] == "failed" and "malformed PointCloud2" in bad["reason"], bad
    assert poses[5]["status"] in ("registered", "flagged"), poses[5]  # the next scan is still registered


def test_registered_scans_match_ground_truth(graph_run):
    _, out, bag = graph_run
    poses = json.loads((out / "poses.json").read_text())["scans"]
    truth_by_stamp = {}
    for m in BagReader(bag, ["/ground_truth/scan_poses"]):
        stamp, _, _, T, _ = M.read_odometry(m.decode())
        truth_by_stamp[stamp] = T
    est = {s["stamp_ns"]: np.array(s["T_project_scan"]) for s in poses if s["status"] in ("registered", "flagged")}
    assert len(est) >= 9
    errs = relative_errors(est, truth_by_stamp)
    t = np.array([e[0] for e in errs.values()])
    r = np.array([e[1] for e in errs.values()])
    assert np.sqrt(np.mean(t**2)) <= 0.005 and np.sqrt(np.mean(r**2)) <= 0.02, (t, r)


def test_recorded_mcap_holds_every_output_topic(graph_run):
    from rosbags.highlevel import AnyReader

    _, out, _ = graph_run
    poses = json.loads((out / "poses.json").read_text())["scans"]
    registered = {s["id"] for s in poses if s["status"] in ("registered", "flagged")}
    with AnyReader([out / "session.mcap"]) as r:
        topics = {c.topic for c in r.connections}
        for t in OUTPUTS:
            assert t in topics, t
        sp = [
            r.deserialize(raw, c.msgtype)
            for c, _, raw in r.messages(connections=[c for c in r.connections if c.topic == "/tls/scan_poses"])
        ]
    final = [m.child_frame_id for m in sp[-len(registered) :]]
    assert sorted(final) == sorted(registered)  # the final adjustment: one message per scan
    assert all(m.header.frame_id == "project" for m in sp)


def test_tf_of_the_live_graph_places_every_scan(graph_run):
    """/tf_static from the block adjuster: live where tf2_msgs imports (then in session.mcap), else in the
    fallback file output_dir/tf_static.mcap; either way the last message chains every placed scan to
    ``project`` with its adjusted pose. session.mcap's channels carry the publishers' offered QoS."""
    import numpy as np
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    from tls_registration.io.messages import read_tf

    _, out, _ = graph_run
    poses = {
        s["id"]: np.array(s["T_project_scan"])
        for s in json.loads((out / "poses.json").read_text())["scans"]
        if s["status"] in ("registered", "flagged")
    }
    with AnyReader([out / "session.mcap"]) as r:
        live = [c for c in r.connections if c.topic == "/tf_static"]
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    src = out / "session.mcap" if live else out / "tf_static.mcap"
    with AnyReader([src]) as r:
        conns = [c for c in r.connections if c.topic == "/tf_static"]
        last = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)][-1]
    tf = read_tf(last)
    assert set(tf) == set(poses)
    for sid, T in poses.items():
        parent, Tp = tf[sid]
        assert parent == "project"
        np.testing.assert_allclose(Tp, T, atol=1e-9)
    assert all(q.durability == QosDurability.TRANSIENT_LOCAL for q in qos["/tls/map"])
    assert qos["/tls/scans"] and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in qos["/tls/scans"])
    assert qos["/scanner/imu"] and all(q.durability == QosDurability.VOLATILE for q in qos["/scanner/imu"])
