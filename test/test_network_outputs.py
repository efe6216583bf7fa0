"""The network outputs sent as changes between full snapshots (io/outputs.py NetworkOutputs): a receiver
that applies every message in order knows, after every update, each scan's status and reason, each
registered scan's pose (within the tolerance) and every marker; after a full snapshot all of it exactly.
The offline command ends its session with a full snapshot, /tls/map included."""

from __future__ import annotations

import numpy as np
import pytest

from tls_registration.app.offline import process_bag
from tls_registration.core.feedback import PoseUpdates
from tls_registration.core.network import NetworkState, RegistrationState, ScanState
from tls_registration.core.output_policy import OutputPolicy
from tls_registration.core.scan import snapshot_kind
from tls_registration.core.transforms import boxplus, from_xyz_rpy
from tls_registration.io import messages as M
from tls_registration.io.outputs import DELETE, DELETEALL, NetworkOutputs


class Receiver:
    """What a subscriber of /tls/scan_poses, /tls/network/markers and /tls/network/status keeps."""

    def __init__(self):
        self.poses, self.status, self.markers = {}, {}, {}
        self.pose_updates = PoseUpdates()  # what the prealignment and ICP nodes pass on
        self.passed = {}
        self.maps = 0

    def apply(self, outs):
        for topic, _, m in outs:
            m = M.deserialize(M.serialize(m, _), _)  # what travels is the CDR
            if topic == "/tls/scan_poses":
                _, _, child, T, C = M.read_odometry(m)
                self.poses[child] = T
                if self.pose_updates.changed(int(child[5:]), T):
                    self.passed[child] = T
            elif topic == "/tls/network/status":
                recs = M.read_diagnostics(m)
                if snapshot_kind(recs) == "full":
                    self.status = {}
                for r in recs:
                    if r["name"] != "network snapshot":
                        self.status[r["name"]] = (r["values"]["status"], r["values"]["reason"])
                for r in recs:  # a detached scan is forgotten (core.pipeline.detached_scans)
                    if r["name"].startswith("scan_") and r["values"]["status"] == "failed":
                        self.pose_updates.detached(int(r["name"][5:]))
            elif topic == "/tls/network/markers":
                for mk in m.markers:
                    if mk.action == DELETEALL:
                        self.markers = {}
                    elif mk.action == DELETE:
                        self.markers.pop((mk.ns, mk.id), None)
                    else:
                        self.markers[(mk.ns, mk.id)] = mk
            elif topic == "/tls/map":
                self.maps += 1


def _network(rng, n_steps=40):
    """A growing network, one state per update: new scans, creeping and jumping poses (a loop closure),
    a scan detached and back, registrations changing status and reason."""
    scans: dict[int, ScanState] = {}
    regs: list[RegistrationState] = []
    for k in range(n_steps):
        scans[k] = ScanState(
            k,
            1000 + k,
            status="registered",
            reason="2 registrations",
            T=from_xyz_rpy([2.0 * k, 0.3 * k, 0.0], [0, 0, 0.1 * k]),
            covariance=np.eye(6) * 1e-6,
            sigma_position_mm=0.5 + 0.01 * k,
            sigma_orientation_mgon=1.0,
        )
        if k:
            regs.append(
                RegistrationState(
                    k - 1,
                    k,
                    np.eye(4),
                    np.eye(6),
                    1000 + k,
                    "accepted",
                    "controlled",
                    values={"partial_redundancy_mean": "0.4"},
                )
            )
        for s in (s for s in scans.values() if s.T is not None):  # creeping (mostly below the tolerance)
            s.T = boxplus(s.T, np.r_[rng.normal(0, 3e-5, 3), rng.normal(0, 1e-6, 3)])
            s.sigma_position_mm *= 1.0 + rng.normal(0, 0.02)
        if k == 25:  # a loop closes: everything moves
            for s in (s for s in scans.values() if s.T is not None):
                s.T = boxplus(s.T, np.r_[0.004, -0.002, 0.0, 0.0, 0.0, 1e-4])
        if k == 12:
            regs[3].status, regs[3].reason = "removed", "removed as a blunder"
            scans[4].status, scans[4].reason, scans[4].T = "failed", "not registered: removed", None
        if k == 18:
            scans[4].status, scans[4].reason = "flagged", "dead end"
            scans[4].T = from_xyz_rpy([8.0, 1.2, 0.0], [0, 0, 0.4])
        if k % 7 == 3:
            regs[-1].reason = f"controlled, w {k}"
        yield NetworkState([scans[i] for i in sorted(scans)], list(regs), {"passed": True, "text": f"passed {k}"}, {})


def _check(rx: Receiver, st: NetworkState, exact: bool):
    want = {s.id: (s.status, s.reason) for s in st.scans}
    got = {k: v for k, v in rx.status.items() if k.startswith("scan_")}
    assert got == want
    for r in st.registrations:
        assert rx.status[r.name] == (r.status, r.reason)
    assert rx.status["network global test"][1] == st.global_test["text"]
    placed = {s.id: s.T for s in st.scans if s.T is not None and s.status in ("registered", "flagged")}
    for sid, T in placed.items():
        d = np.abs(rx.poses[sid][:3, 3] - T[:3, 3]).max()
        # within the tolerance of the last pose passed on; a pose re-sent for its sigma alone leaves the
        # reference of the tolerance where the receivers' PoseUpdates have it: within twice of the last sent
        assert d <= (1e-9 if exact else 2e-4 + 1e-9), (sid, d)
    pos = {
        mk.id: np.array([mk.pose.position.x, mk.pose.position.y, mk.pose.position.z])
        for (ns, _), mk in rx.markers.items()
        if ns == "scan_positions"
    }
    assert sorted(pos) == sorted(s.index for s in st.scans if s.T is not None)
    for s in st.scans:
        if s.T is not None:
            assert np.abs(pos[s.index] - s.T[:3, 3]).max() <= (1e-6 if exact else 1e-3 + 1e-6)
    labels = {mk.id for (ns, _), mk in rx.markers.items() if ns == "scan_labels"}
    assert labels == set(pos)


def test_a_receiver_of_the_changes_knows_the_whole_network_after_every_update():
    rng = np.random.default_rng(3)
    out = NetworkOutputs(OutputPolicy(snapshot_every=10))
    rx = Receiver()
    feedback = PoseUpdates()  # what the offline Session passes on itself
    sizes = []
    for k, st in enumerate(_network(rng)):
        outs = out.build(st, 2000 + k)
        rx.apply(outs)
        full = k % 10 == 0
        assert out.last["full"] == full
        assert any(t == "/tls/poses" for t, _, _ in outs) == full
        _check(rx, st, exact=full)
        # the nodes pass on exactly the poses the offline session passes on (same tolerance)
        for s in st.scans:
            if s.T is not None and s.status in ("registered", "flagged"):
                if feedback.changed(s.index, s.T):
                    assert np.allclose(rx.passed[s.id], s.T, atol=1e-12), (k, s.id)
            elif s.status == "failed":
                feedback.detached(s.index)
        if not full:
            sizes.append((out.last["scan_poses"], out.last["status"], len(st.scans)))
    # between the full snapshots the updates carry what changed, not the whole network
    late = [x for x in sizes[-8:]]
    assert all(p < n / 2 and s < n / 2 for p, s, n in late if n > 30), late


def test_snapshot_every_one_sends_everything_every_time():
    out = NetworkOutputs(OutputPolicy(snapshot_every=1))
    for k, st in enumerate(_network(np.random.default_rng(1), 6)):
        outs = out.build(st, k)
        assert out.last["full"]
        n = sum(1 for s in st.scans if s.T is not None and s.status in ("registered", "flagged"))
        assert sum(1 for t, _, _ in outs if t == "/tls/scan_poses") == n


def test_the_display_keeps_what_a_delta_does_not_mention():
    from tls_registration.display.state import DisplayState
    from tls_registration.nodes.display import marker_changes

    states = list(_network(np.random.default_rng(2), 14))
    out = NetworkOutputs(OutputPolicy(snapshot_every=10))
    d = DisplayState()
    for k, st in enumerate(states):
        for t, _ty, m in out.build(st, 5000 + k):
            if t == "/tls/network/status":
                d.on_status(M.read_diagnostics(m))
            elif t == "/tls/network/markers":
                d.on_markers(*marker_changes(m))
    snap = d.snapshot()
    assert {s["id"]: s["st"] for s in snap["scans"]} == {s.id: s.status for s in states[-1].scans}
    assert not out.last["full"] and out.last["status"] < len(states[-1].scans)
    assert set(d.marker_pos) == {s.id for s in states[-1].scans if s.T is not None}
    # a full snapshot without a scan (a restarted adjuster) removes it
    st = states[-1]
    st2 = NetworkState(st.scans[:5], [r for r in st.registrations if r.b < 5], st.global_test, {})
    for t, _ty, m in NetworkOutputs().build(st2, 9999, full=True):
        if t == "/tls/network/status":
            d.on_status(M.read_diagnostics(m))
        elif t == "/tls/network/markers":
            d.on_markers(*marker_changes(m))
    assert {s["id"] for s in d.snapshot()["scans"]} == {s.id for s in st2.scans}
    assert set(d.marker_pos) == {s.id for s in st2.scans if s.T is not None}


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    from tls_registration.sim.bag import write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign

    d = tmp_path_factory.mktemp("outputs")
    camp = simulate_campaign("two_rooms", seed=7, points_per_scan=40_000).first(6)
    bag = d / "six.mcap"
    write_campaign_bag(camp, bag)
    params = d / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    outputs:\n      snapshot_every: 4\n")
    process_bag(bag, d / "out", params_file=params, progress=False)
    return d / "out"


def test_the_offline_session_ends_with_the_full_network(processed):
    import json

    from tls_registration.io.bags import BagReader

    poses = json.loads((processed / "poses.json").read_text())["scans"]
    rx = Receiver()
    last = {}
    for m in BagReader(processed / "session.mcap"):
        if m.topic in ("/tls/scan_poses", "/tls/network/status", "/tls/network/markers", "/tls/map", "/tls/poses"):
            msg = m.decode()
            if m.topic == "/tls/network/status":
                recs = M.read_diagnostics(msg)
                if not any(r["hardware_id"] == "block_adjuster" for r in recs):
                    continue  # a stage's event, not the adjuster's
            rx.apply([(m.topic, m.msgtype, msg)])
            last[m.topic] = msg
    assert rx.maps >= 2  # the first update, every 4th and the last
    assert snapshot_kind(M.read_diagnostics(last["/tls/network/status"])) == "full"
    assert len(last["/tls/poses"].poses) == sum(1 for s in poses if s["status"] in ("registered", "flagged"))
    assert any(mk.action == DELETEALL for mk in last["/tls/network/markers"].markers)
    for s in poses:
        assert rx.status[s["id"]] == (s["status"], s["reason"])
        if s["status"] in ("registered", "flagged"):
            assert np.abs(rx.poses[s["id"]] - np.array(s["T_project_scan"])).max() < 1e-9
