"""The field_display node over real DDS (this test's own ROS domain): it receives every topic it shows
from publishers with the QoS of the topic contract (io/qos.py TOPIC_QOS: /tls/network/status has three
volatile publishers and the block adjuster's transient-local one, published before the display starts
for the latter), a write from the page reaches /tls/manual_prealignment with the gesture's pose and
sigma, and the page says the run has ended when the last status publisher is gone."""

import json
import os
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from live import free_port, wait_for

from tls_registration.core.scan import status_record
from tls_registration.io import messages as M
from tls_registration.io.qos import TOPIC_QOS

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


def _domain():
    return int(os.environ.get("ROS_DOMAIN_ID", "60")) % 20 + 140


def _profile(spec):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if spec.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


class Probe:
    """The graph's publishers as the contract specifies them, and a reader of /tls/manual_prealignment."""

    def __init__(self, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from tls_registration.nodes.common import msg_class, qos_events

        self.rclpy, self.ctx = rclpy, rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("display_probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        from rclpy.event_handler import PublisherEventCallbacks

        # every publisher counts the subscriptions that request a QoS it does not offer
        self.incompatible = []
        cbs = PublisherEventCallbacks(incompatible_qos=lambda e: self.incompatible.append(e.last_policy_kind))
        self.status = [
            self.node.create_publisher(
                msg_class(M.DIAGNOSTIC_ARRAY), "/tls/network/status", _profile(s), event_callbacks=cbs
            )
            for s in TOPIC_QOS["/tls/network/status"]
        ]
        self.poses = self.node.create_publisher(
            msg_class(M.ODOMETRY), "/tls/scan_poses", _profile(TOPIC_QOS["/tls/scan_poses"][0])
        )
        self.priors = self.node.create_publisher(
            msg_class(M.ODOMETRY), "/tls/prealignment", _profile(TOPIC_QOS["/tls/prealignment"][0])
        )
        self.manual = []
        self.node.create_subscription(
            msg_class(M.POSE_WITH_COV_STAMPED),
            "/tls/manual_prealignment",
            lambda d: self.manual.append(M.deserialize(d, M.POSE_WITH_COV_STAMPED)),
            qos_events(10),
            raw=True,
        )

    def spin(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
            if until is not None and until():
                return True
        return until() if until else True

    def close(self):
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _api(url):
    try:
        with urllib.request.urlopen(url, timeout=2) as r:
            return json.loads(r.read())
    except (OSError, ValueError):
        return None


S0 = 1_700_000_000_000_000_000


def test_display_receives_every_status_publisher_and_sends_the_crews_writes(tmp_path):
    from tls_registration.launcher import graph_env

    domain = _domain()
    probe = Probe(domain)
    disp = None
    try:
        # the block adjuster's latched snapshot is out before the display starts (a display joining late)
        snap = [
            status_record("network snapshot", "registered", "", "block_adjuster", 0, {"snapshot": "full"}),
            status_record("scan_0000", "registered", "datum", "block_adjuster", S0, {"index": 0}),
        ]
        probe.status[3].publish(M.serialize(M.diagnostic_array(S0, snap), M.DIAGNOSTIC_ARRAY))
        probe.poses.publish(
            M.serialize(M.odometry(S0, "project", "scan_0000", np.eye(4), np.eye(6) * 1e-8), M.ODOMETRY)
        )
        port = free_port()
        log = open(tmp_path / "display.log", "wb")
        disp = subprocess.Popen(
            [sys.executable, "-m", "tls_registration.nodes.display", "--ros-args", "-p", f"port:={port}"],
            env=graph_env(domain),
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        url = f"http://127.0.0.1:{port}"
        wait_for(lambda: _api(url + "/api/state"), 30, "the display's server")
        probe.spin(20, lambda: all(p.get_subscription_count() >= 1 for p in probe.status))
        assert all(p.get_subscription_count() >= 1 for p in probe.status), "a status publisher is not matched"
        probe.spin(1.0)
        assert probe.incompatible == [], "the display requests a QoS the contract's publishers do not offer"
        # each volatile publisher (the ingest, prealignment and ICP stages) sends one scan's event
        T = np.eye(4)
        for k, pub in enumerate(probe.status[:3], start=1):
            rec = status_record(
                f"scan_{k:04d}",
                "failed",
                f"stage {k} says no",
                ["scan_ingest", "prealignment", "icp_registration"][k - 1],
                S0 + k,
            )
            pub.publish(M.serialize(M.diagnostic_array(S0 + k, [rec]), M.DIAGNOSTIC_ARRAY))
            T[0, 3] = 3.0 * k
            probe.priors.publish(
                M.serialize(M.odometry(S0 + k, "project", f"scan_{k:04d}", T, np.eye(6) * 0.01), M.ODOMETRY)
            )

        def all_in():
            st = _api(url + "/api/state")
            got = {s["id"]: s["st"] for s in st["scans"]} if st else {}
            return (
                st
                if got
                == {"scan_0000": "registered", "scan_0001": "failed", "scan_0002": "failed", "scan_0003": "failed"}
                else None
            )

        st = None
        t0 = time.monotonic()
        while st is None and time.monotonic() - t0 < 20:
            probe.spin(0.3)
            st = all_in()
        assert st is not None, _api(url + "/api/state")
        assert st["adjustments"] >= 1  # the latched snapshot of the block adjuster's publisher
        assert {s["id"]: s["src"] for s in st["scans"]}["scan_0002"] == "prior"

        # a write from the page (with the printed token) reaches /tls/manual_prealignment
        out = (tmp_path / "display.log").read_text()
        token = out.split("?token=")[1].split()[0]
        body = json.dumps(
            {"scan": "scan_0002", "x": 4.0, "y": 1.0, "yaw_deg": 30.0, "sigma_xy_m": 0.2, "sigma_yaw_deg": 5.0}
        ).encode()
        req = urllib.request.Request(
            url + "/api/manual_prealignment",
            data=body,
            method="POST",
            headers={"Content-Type": "application/json", "X-TLS-Token": token},
        )
        with urllib.request.urlopen(req, timeout=5) as r:
            assert r.status == 200
        assert probe.spin(10, lambda: probe.manual)
        m = probe.manual[0]
        Tm = M.pose_to_T(m.pose.pose)
        C = np.asarray(m.pose.covariance).reshape(6, 6)
        assert m.header.frame_id == "scan_0002" and np.allclose(Tm[:2, 3], [4.0, 1.0])
        assert np.degrees(np.arctan2(Tm[1, 0], Tm[0, 0])) == pytest.approx(30.0)
        assert np.sqrt(C[0, 0]) == pytest.approx(0.2) and np.degrees(np.sqrt(C[5, 5])) == pytest.approx(5.0)
        assert np.sqrt(C[2, 2]) == pytest.approx(0.1)  # height kept from the prior, with its sigma

        # the graph stops: the page keeps the state and says the run has ended
        for p in probe.status:
            probe.node.destroy_publisher(p)
        ended = wait_for(lambda: (lambda s: s if s and s["ended"] else None)(_api(url + "/api/state")), 15, "the end")
        assert len(ended["scans"]) == 4
    finally:
        if disp is not None:
            disp.send_signal(2)
            try:
                disp.wait(timeout=10)
            except subprocess.TimeoutExpired:
                disp.kill()
        probe.close()
