"""TF and QoS in session.mcap: /tf_static (tf2_msgs/TFMessage) decodes with rosbags and chains every placed
scan to ``project`` with its adjusted pose; every channel's offered_qos_profiles holds the publishers' QoS
the way rosbag2 writes it (rosbags parses it back: latched topics transient local)."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from scipy.spatial.transform import Rotation

from tls_registration.app.offline import process_bag
from tls_registration.core.scan import PLACED
from tls_registration.io.results import read_poses
from tls_registration.sim.bag import write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tf")
    bag = d / "in.mcap"
    write_campaign_bag(simulate_campaign("two_rooms", seed=3, points_per_scan=20_000).first(3), bag)
    process_bag(bag, d / "res", progress=False)
    return d / "res"


def _chain(tf: dict, frame: str) -> tuple[str, np.ndarray]:
    """Walk child -> parent to the root; (root, T_root_frame)."""
    T = np.eye(4)
    seen = set()
    while frame in tf:
        assert frame not in seen, "a cycle in the TF tree"
        seen.add(frame)
        parent, Tp = tf[frame]
        T = Tp @ T
        frame = parent
    return frame, T


def test_tf_static_chains_every_placed_scan_to_project(run: Path):
    poses = read_poses(run / "poses.json")["scans"]
    placed = {s["id"]: s["T_project_scan"] for s in poses if s["status"] in PLACED}
    assert len(placed) >= 3
    with AnyReader([run / "session.mcap"]) as r:
        conns = [c for c in r.connections if c.topic == "/tf_static"]
        assert conns and conns[0].msgtype == "tf2_msgs/msg/TFMessage"
        msgs = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
    assert msgs
    last = msgs[-1]  # a static broadcaster's latest message holds the full set
    tf = {}
    for t in last.transforms:
        q, p = t.transform.rotation, t.transform.translation
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        T[:3, 3] = [p.x, p.y, p.z]
        tf[t.child_frame_id] = (t.header.frame_id, T)
    assert set(tf) == set(placed)
    for sid, T_true in placed.items():
        root, T = _chain(tf, sid)
        assert root == "project"
        np.testing.assert_allclose(T, T_true, atol=1e-9)


def test_channels_carry_the_offered_qos_profiles(run: Path):
    with AnyReader([run / "session.mcap"]) as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert all(qos.values()), [t for t, q in qos.items() if not q]
    for t in ("/tls/map", "/tls/poses", "/tf_static", "/tls/scan_poses", "/tls/network/markers"):
        assert all(q.durability == QosDurability.TRANSIENT_LOCAL for q in qos[t]), t
    assert qos["/tf_static"][0].depth == 1
    # every stage output is latched with a deep history, for a node restarted into the graph (nodes/rejoin.py)
    assert qos["/tls/scans"][0].durability == QosDurability.TRANSIENT_LOCAL and qos["/tls/scans"][0].depth == 500
    assert all(q.reliability == QosReliability.RELIABLE for qs in qos.values() for q in qs)
    assert len(qos["/tls/network/status"]) == 4  # four publishers: ingest, prealignment, icp, block adjuster


def test_replay_offers_latched_topics_as_latched_again(run: Path):
    from rclpy.qos import DurabilityPolicy

    from tls_registration.io.qos import recorded_qos
    from tls_registration.nodes.player import replay_qos

    rec = recorded_qos(run / "session.mcap")
    assert replay_qos(rec["/tls/map"]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert replay_qos(rec["/tls/scan_poses"]).depth == 5000
    assert replay_qos(rec["/tls/scans"]).depth == 500
    assert replay_qos(None).durability == DurabilityPolicy.VOLATILE  # a bag recorded without QoS
    # ... but the scan topic: its last scans kept for an ingest restarted mid-replay
    assert replay_qos(None, "/scanner/points").durability == DurabilityPolicy.TRANSIENT_LOCAL
