"""The scan_ingest node over real DDS, on this test's own ROS domain: malformed clouds, chunked scans
and a watched folder each end with the right status on /tls/network/status."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
from test_ingest_corpus import STAMP, XYZ, fields, raw_cloud, room

from tls_registration.core.chunks import split_cloud
from tls_registration.io import messages as M
from tls_registration.io.scan_files import write_scan_file
from tls_registration.launcher import graph_env

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


def _domain(offset):
    return (int(os.environ.get("ROS_DOMAIN_ID", "60")) * 7 + offset) % 90 + 120


class Probe:
    """A private rclpy context on ``domain``: publishes raw CDR to /scanner/points, collects statuses
    and /tls/scans."""

    def __init__(self, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from tls_registration.nodes.common import msg_class, qos_events

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("ingest_probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.pub = self.node.create_publisher(msg_class(M.POINTCLOUD2), "/scanner/points", qos_events(10))
        self.statuses, self.scans, self.manual = [], [], []
        self.node.create_subscription(
            msg_class(M.DIAGNOSTIC_ARRAY),
            "/tls/network/status",
            lambda d: self.statuses.extend(M.read_diagnostics(M.deserialize(d, M.DIAGNOSTIC_ARRAY))),
            qos_events(100),
            raw=True,
        )
        self.node.create_subscription(
            msg_class(M.POINTCLOUD2),
            "/tls/scans",
            lambda d: self.scans.append(M.deserialize(d, M.POINTCLOUD2)),
            qos_events(10),
            raw=True,
        )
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

    def wait_for_ingest(self, timeout=20.0):
        return self.spin(
            timeout,
            lambda: self.pub.get_subscription_count() >= 1 and self.node.count_publishers("/tls/network/status") >= 1,
        )

    def publish(self, msg):
        self.pub.publish(M.serialize(msg, M.POINTCLOUD2) if not isinstance(msg, bytes) else msg)

    def by_scan(self):
        out = {}
        for s in self.statuses:
            out.setdefault(s["name"], []).append(s)
        return out

    def close(self):
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _start_ingest(domain, tmp_path, *params):
    env = graph_env(domain)
    log = open(tmp_path / "scan_ingest.log", "wb")
    p = subprocess.Popen(
        [sys.executable, "-m", "tls_registration.nodes.ingest", "--ros-args", *params],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    return p


def _stop(p, tmp_path):
    import signal

    p.send_signal(signal.SIGINT)
    try:
        rc = p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        p.kill()
        rc = p.wait()
    return rc, (tmp_path / "scan_ingest.log").read_text(errors="replace")


def _good(stamp, n=30_000):
    p = room(n)
    return M.pointcloud(
        stamp,
        "riegl_vz_socs",
        p,
        {"reflectance": np.full(n, -10.0, np.float32), "deviation": np.full(n, 2.0, np.float32)},
    )


@pytest.fixture
def probe_and_node(request, tmp_path):
    domain = _domain(request.param["offset"])
    proc = _start_ingest(domain, tmp_path, *request.param.get("params", []))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        probe = Probe(domain)
    try:
        assert probe.wait_for_ingest(), "scan_ingest did not come up"
        yield probe, proc
    finally:
        probe.close()
        rc, log = _stop(proc, tmp_path)
        request.node.ingest_log = log
        assert rc == 0, log[-3000:]


@pytest.mark.parametrize("probe_and_node", [{"offset": 1}], indirect=True)
def test_three_malformed_and_one_good_cloud(probe_and_node):
    probe, _ = probe_and_node
    bad_short = _good(STAMP + 1)
    bad_short.data = bad_short.data[:1000]
    probe.publish(bad_short)  # scan_0000
    probe.publish(raw_cloud(1, 100, fields(*XYZ[1:]), 12, 1200, bytes(1200)))  # scan_0001
    probe.publish(b"\x00\x01\x00\x00" + b"\xff" * 40)  # scan_0002: corrupt CDR
    probe.publish(_good(STAMP + 4))  # scan_0003
    assert probe.spin(30, lambda: len(probe.by_scan()) >= 4 and len(probe.scans) >= 1)
    probe.spin(0.5)
    st = {k: v[-1] for k, v in probe.by_scan().items()}
    assert sorted(st) == ["scan_0000", "scan_0001", "scan_0002", "scan_0003"], st
    assert st["scan_0000"]["values"]["status"] == "failed" and "data has" in st["scan_0000"]["message"]
    assert (
        st["scan_0001"]["values"]["status"] == "failed" and "required field 'x' missing" in st["scan_0001"]["message"]
    )
    assert st["scan_0002"]["values"]["status"] == "failed" and "cannot decode" in st["scan_0002"]["message"]
    assert st["scan_0003"]["values"]["status"] == "pending" and "ingested" in st["scan_0003"]["message"]
    assert all(s["hardware_id"] == "scan_ingest" for s in st.values())
    assert len(probe.scans) == 1 and probe.scans[0].header.frame_id == "scan_0003"
    assert M.stamp_ns(probe.scans[0].header) == STAMP + 4


@pytest.mark.parametrize("probe_and_node", [{"offset": 2, "params": ["-p", "chunk_timeout_s:=1.5"]}], indirect=True)
def test_chunked_scans_over_dds(probe_and_node):
    """A scan in 4 chunks (out of order) is assembled and ingested; a scan missing one of its 3
    chunks fails with 'incomplete: 2 of 3 chunks' after the timeout; a plain scan in between keeps
    its place in the arrival order."""
    probe, _ = probe_and_node
    whole = _good(STAMP + 10, 40_000)

    def make(fid, h, w, row, data):
        return M.T[M.POINTCLOUD2](
            header=M.header(STAMP + 10, fid),
            height=h,
            width=w,
            fields=whole.fields,
            is_bigendian=False,
            point_step=whole.point_step,
            row_step=row,
            data=np.ascontiguousarray(data),
            is_dense=True,
        )

    parts = split_cloud(whole, 4, make)
    lost = split_cloud(
        _good(STAMP + 20),
        3,
        lambda f, h, w, r, d: M.T[M.POINTCLOUD2](
            header=M.header(STAMP + 20, f),
            height=h,
            width=w,
            fields=whole.fields,
            is_bigendian=False,
            point_step=whole.point_step,
            row_step=r,
            data=np.ascontiguousarray(d),
            is_dense=True,
        ),
    )
    for c in (parts[3], parts[1], lost[0], parts[0], lost[2]):
        probe.publish(c)
    probe.publish(_good(STAMP + 30))  # a plain scan while chunks are pending
    probe.publish(parts[2])  # completes the first scan
    assert probe.spin(30, lambda: len(probe.by_scan()) >= 3)
    probe.spin(0.5)
    st = {k: v[-1] for k, v in probe.by_scan().items()}
    assert st["scan_0000"]["values"]["status"] == "pending", st  # the plain scan came complete first
    assert st["scan_0000"]["values"]["stamp_ns"] == str(STAMP + 30)
    assert st["scan_0001"]["values"]["stamp_ns"] == str(STAMP + 10)
    assert st["scan_0001"]["values"]["chunks"] == "4" and "40000 points in" in st["scan_0001"]["message"]
    f = st["scan_0002"]
    assert f["values"]["status"] == "failed" and "incomplete: 2 of 3 chunks" in f["message"], f
    assert f["values"]["stamp_ns"] == str(STAMP + 20)
    assert [m.header.frame_id for m in probe.scans] == ["scan_0000", "scan_0001"]


@pytest.fixture
def watch_dir(tmp_path):
    d = tmp_path / "incoming"
    d.mkdir()
    return d


def test_watched_folder(tmp_path, watch_dir):
    """Files dropped into watch_dir become scans in arrival order; a truncated file gets a failed
    status with the reason; a file's pose goes out on /tls/manual_prealignment (frame = scan id)."""
    domain = _domain(3)
    proc = _start_ingest(
        domain, tmp_path, "-p", f"watch_dir:={watch_dir}", "-p", "watch_settle_s:=0.5", "-p", "watch_period_s:=0.2"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        probe = Probe(domain)
    try:
        assert probe.wait_for_ingest()
        assert probe.spin(10, lambda: probe.node.count_publishers("/tls/manual_prealignment") >= 1)
        probe.spin(1.0)
        pose = np.eye(4)
        pose[:3, 3] = [2.0, 1.0, 0.0]
        write_scan_file(watch_dir / "a.ply", room(20_000), {"reflectance": np.full(20_000, -8.0, np.float32)}, pose)
        assert probe.spin(20, lambda: len(probe.by_scan()) >= 1)
        bad = watch_dir / "b.pcd"
        write_scan_file(tmp_path / "b.pcd", room(20_000))
        bad.write_bytes((tmp_path / "b.pcd").read_bytes()[:50_000])  # truncated
        assert probe.spin(20, lambda: len(probe.by_scan()) >= 2)
        write_scan_file(tmp_path / "c.e57", [room(20_000, seed=1), room(20_000, seed=2)], None, [pose, pose])
        os.replace(tmp_path / "c.e57", watch_dir / "c.e57")
        assert probe.spin(30, lambda: len(probe.by_scan()) >= 4 and len(probe.scans) >= 3)
        probe.spin(0.5)
    finally:
        probe.close()
        rc, log = _stop(proc, tmp_path)
    assert rc == 0, log[-3000:]
    st = {k: v[-1] for k, v in probe.by_scan().items()}
    assert sorted(st) == ["scan_0000", "scan_0001", "scan_0002", "scan_0003"], (st, log[-2000:])
    assert st["scan_0000"]["values"]["file"].endswith("a.ply") and st["scan_0000"]["values"]["status"] == "pending"
    b = st["scan_0001"]
    assert (
        b["values"]["status"] == "failed" and "truncated PCD" in b["message"] and b["values"]["file"].endswith("b.pcd")
    )
    assert st["scan_0002"]["values"]["file_entry"] == "0" and st["scan_0003"]["values"]["file_entry"] == "1"
    assert [m.header.frame_id for m in probe.scans] == ["scan_0000", "scan_0002", "scan_0003"]
    assert sorted(m.header.frame_id for m in probe.manual) == ["scan_0000", "scan_0002", "scan_0003"]
    assert np.allclose(M.pose_to_T(probe.manual[0].pose.pose), pose)
