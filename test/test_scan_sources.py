"""Scan files as a source: ingest_files -> an input bag that `process` registers; priors from file
poses; the folder watcher; the RIEGL VZ layout of the demo bag registered end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tls_registration.app.offline import process_bag
from tls_registration.core.evaluation import relative_errors
from tls_registration.core.transforms import boxplus
from tls_registration.io import messages as M
from tls_registration.io import pointcloud2
from tls_registration.io.bags import BagReader
from tls_registration.io.scan_files import write_scan_file
from tls_registration.io.scan_sources import DirWatcher, ingest_files, scans_from_file, watch_to_bag

REPO = Path(__file__).resolve().parent.parent
DEMO = REPO / "bags" / "demo_two_rooms.mcap"


@pytest.fixture(scope="module")
def campaign_files(tmp_path_factory):
    """Four setups of two_rooms as an E57 with 2 scans, a PTX and a PLY, each with a noisy pose prior
    (5 cm, 0.5 deg), plus a truncated LAS in the middle of the list."""
    from tls_registration.sim.campaign import simulate_campaign

    d = tmp_path_factory.mktemp("files")
    camp = simulate_campaign("two_rooms", seed=3, points_per_scan=60_000)
    S, T = camp.scans[:4], camp.truth[:4]
    rng = np.random.default_rng(1)
    poses = [boxplus(t, np.r_[rng.normal(0, 0.05, 3), rng.normal(0, np.radians(0.5), 3)]) for t in T]
    write_scan_file(d / "a.e57", [s.points for s in S[:2]], [s.attributes for s in S[:2]], poses[:2])
    write_scan_file(d / "b.ptx", [S[2].points], [S[2].attributes], [poses[2]])
    write_scan_file(d / "bad.las", S[0].points[:5000])
    (d / "bad.las").write_bytes((d / "bad.las").read_bytes()[:40_000])
    write_scan_file(d / "c.ply", S[3].points, S[3].attributes, poses[3])
    files = [d / "a.e57", d / "b.ptx", d / "bad.las", d / "c.ply"]
    return d, files, S, T, poses


def test_ingest_files_writes_the_input_contract(campaign_files):
    d, files, S, T, poses = campaign_files
    r = ingest_files(files, d / "in.mcap", frame_id="riegl_vz_socs")
    assert [s["file"].split("/")[-1] for s in r["scans"]] == ["a.e57", "a.e57", "b.ptx", "c.ply"]
    assert [s["entry"] for s in r["scans"]] == [0, 1, 0, 0]
    assert len(r["failed"]) == 1 and r["failed"][0]["file"].endswith("bad.las") and "LAS" in r["failed"][0]["reason"]
    msgs = list(BagReader(d / "in.mcap"))
    assert [m.topic for m in msgs] == ["/tls/manual_prealignment", "/scanner/points"] * 4
    assert all(a.log_time_ns < b.log_time_ns for a, b in zip(msgs, msgs[1:]))
    clouds = [m.decode() for m in msgs if m.topic == "/scanner/points"]
    priors = [m.decode() for m in msgs if m.topic == "/tls/manual_prealignment"]
    stamps = [M.stamp_ns(c.header) for c in clouds]
    assert stamps == sorted(set(stamps)) and stamps == [s["stamp_ns"] for s in r["scans"]]
    for k, (c, p) in enumerate(zip(clouds, priors)):
        assert c.header.frame_id == "riegl_vz_socs" and p.header.frame_id == f"scan_{k:04d}"
        assert M.stamp_ns(p.header) == stamps[k]
        assert np.allclose(M.pose_to_T(p.pose.pose), poses[k], atol=1e-6)
        sd = np.sqrt(np.diag(np.asarray(p.pose.covariance).reshape(6, 6)))
        assert np.allclose(sd[:3], 0.1) and np.allclose(np.degrees(sd[3:]), [1, 1, 5])
        pts, attrs, _ = pointcloud2.decode(c)
        assert len(pts) == len(S[k].points) and "reflectance" in attrs
    names = [f.name for f in clouds[0].fields]
    assert names[:3] == ["x", "y", "z"] and clouds[0].fields[0].datatype == 7


def test_process_registers_the_files_bag(campaign_files, tmp_path):
    d, files, S, T, poses = campaign_files
    bag = tmp_path / "in.mcap"
    ingest_files(files, bag)
    s = process_bag(bag, tmp_path / "out", progress=False)
    assert s["scans"] == 4 and s["registered"] == 4, s
    est = {
        k: np.array(e["T_project_scan"])
        for k, e in enumerate(json.loads((tmp_path / "out" / "poses.json").read_text())["scans"])
    }
    errs = relative_errors(est, dict(enumerate(T)))
    t = np.array([e[0] for e in errs.values()])
    r = np.array([e[1] for e in errs.values()])
    assert np.sqrt(np.mean(t**2)) < 0.01 and np.sqrt(np.mean(r**2)) < 0.05, (t, r)


def test_ptx_header_transform_and_pcd_viewpoint_are_priors(tmp_path):
    from scipy.spatial.transform import Rotation

    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    pose[:3, 3] = [10.0, -2.0, 1.0]
    pts = np.random.default_rng(0).uniform(-5, 5, (1000, 3))
    write_scan_file(tmp_path / "a.ptx", [pts, pts], None, [pose, np.eye(4)])
    write_scan_file(tmp_path / "b.pcd", pts, None, pose)
    write_scan_file(tmp_path / "c.las", pts)
    sc = scans_from_file(tmp_path / "a.ptx") + scans_from_file(tmp_path / "b.pcd") + scans_from_file(tmp_path / "c.las")
    assert np.allclose(sc[0].pose, pose) and np.allclose(sc[2].pose, pose)
    assert sc[3].pose is None
    assert sc[1].stamp_ns > sc[0].stamp_ns  # one file, two scans: distinct increasing stamps
    r = ingest_files([tmp_path / "c.las"], tmp_path / "x.mcap")
    assert [m.topic for m in BagReader(tmp_path / "x.mcap")] == ["/scanner/points"]  # no pose, no prior
    assert r["scans"][0]["prior"] is False


def test_large_coordinates_are_float64(tmp_path):
    pts = np.random.default_rng(0).uniform(-5, 5, (1000, 3)) + [500_000.0, 5_000_000.0, 300.0]
    write_scan_file(tmp_path / "geo.las", pts)
    ingest_files([tmp_path / "geo.las"], tmp_path / "g.mcap")
    c = next(iter(BagReader(tmp_path / "g.mcap"))).decode()
    assert c.fields[0].datatype == 8
    assert np.allclose(pointcloud2.decode(c)[0], pts, atol=1e-3)


def test_chunked_files_bag(tmp_path):
    pts = np.random.default_rng(0).uniform(-5, 5, (10_000, 3))
    write_scan_file(tmp_path / "a.ply", pts)
    r = ingest_files([tmp_path / "a.ply"], tmp_path / "c.mcap", chunk_points=3000, frame_id="vz")
    clouds = [m.decode() for m in BagReader(tmp_path / "c.mcap")]
    assert r["scans"][0]["chunks"] == 4 and [c.header.frame_id for c in clouds] == [f"vz#chunk={i}/4" for i in range(4)]
    assert sum(c.width for c in clouds) == 10_000


def test_dir_watcher_order_settle_and_rewrites(tmp_path):
    now = [0.0]
    w = DirWatcher(tmp_path, settle_s=1.0, clock=lambda: now[0])
    (tmp_path / "b.ply").write_bytes(b"1")
    (tmp_path / ".hidden.ply").write_bytes(b"1")
    (tmp_path / "c.ply.part").write_bytes(b"1")
    (tmp_path / "notes.txt").write_bytes(b"1")
    assert w.poll() == []
    now[0] = 0.5
    (tmp_path / "a.ply").write_bytes(b"1")  # arrives after b
    assert w.poll() == []
    now[0] = 1.2
    assert w.poll() == [tmp_path / "b.ply"]  # a not settled yet
    now[0] = 1.6
    assert w.poll() == [tmp_path / "a.ply"]
    assert w.poll() == []
    (tmp_path / "b.ply").write_bytes(b"12")  # rewritten: handed out again once settled
    now[0] = 2.0
    assert w.poll() == []
    now[0] = 3.1
    assert w.poll() == [tmp_path / "b.ply"]
    (tmp_path / "c.ply.part").rename(tmp_path / "c.ply")
    now[0] = 3.2
    w.poll()
    now[0] = 4.3
    assert w.poll() == [tmp_path / "c.ply"]


def test_dir_watcher_can_skip_existing(tmp_path):
    (tmp_path / "old.ply").write_bytes(b"1")
    now = [0.0]
    w = DirWatcher(tmp_path, settle_s=0.0, existing=False, clock=lambda: now[0])
    assert w.poll() == [] and w.poll() == []
    (tmp_path / "new.ply").write_bytes(b"1")
    w.poll()
    assert w.poll() == [tmp_path / "new.ply"]


def test_watch_to_bag(tmp_path):
    d = tmp_path / "in"
    d.mkdir()
    write_scan_file(d / "a.pcd", np.random.default_rng(0).uniform(-5, 5, (2000, 3)))
    (d / "z.ply").write_bytes(b"ply\nformat ascii 1.0\n")  # truncated header
    r = watch_to_bag(d, tmp_path / "w.mcap", settle_s=0.0, poll_s=0.05, idle_exit_s=0.5)
    assert len(r["scans"]) == 1 and len(r["failed"]) == 1 and "truncated header" in r["failed"][0]["reason"]
    assert [m.topic for m in BagReader(tmp_path / "w.mcap")] == ["/scanner/points"]


def test_demo_bag_is_the_riegl_vz_layout_and_registers_offline(demo_offline):
    """Issue 7 item 4: the demo bag's clouds are exactly the RIEGL VZ driver layout (x, y, z, r float32
    + deviation float32, frame riegl_vz_socs) and the offline command registers every scan."""
    clouds = [m.decode() for m in BagReader(DEMO, ["/scanner/points"])]
    assert len(clouds) == 10
    for c in clouds:
        assert [(f.name, f.offset, f.datatype, f.count) for f in c.fields] == [
            ("x", 0, 7, 1),
            ("y", 4, 7, 1),
            ("z", 8, 7, 1),
            ("r", 12, 7, 1),
            ("deviation", 16, 7, 1),
        ]
        assert c.point_step == 20 and not c.is_bigendian and c.height == 1
        assert c.header.frame_id == "riegl_vz_socs"
    s, _ = demo_offline  # process of the demo bag with config/small_interior.yaml (conftest.py, shared)
    assert s["scans"] == 10 and s["registered"] == 10 and s["failed"] == 0, s


def test_exact_riegl_vz_driver_layout_xyzr_is_ingested_and_registered(tmp_path, demo_offline):
    """Issue 7: a PointCloud2 in exactly the RIEGL VZ driver layout - x, y, z, r float32 (point_step 16,
    no deviation field), frame riegl_vz_socs - goes through the offline command end to end: the demo
    bag with its clouds re-encoded so, every scan registered, the poses as with the demo's own layout."""
    from tls_registration.io.bags import BagWriter

    bag = tmp_path / "xyzr.mcap"
    with BagWriter(bag) as w:
        for m in BagReader(DEMO):
            if m.topic != "/scanner/points":
                w.write(m.topic, m.msgtype, m.data, m.log_time_ns)
                continue
            c = m.decode()
            pts, attrs, _ = pointcloud2.decode(c)
            out = M.pointcloud(
                M.stamp_ns(c.header),
                c.header.frame_id,
                np.asarray(pts, np.float32),
                {"reflectance": np.asarray(attrs["reflectance"], np.float32)},
            )
            assert [(f.name, f.offset, f.datatype) for f in out.fields] == [
                ("x", 0, 7),
                ("y", 4, 7),
                ("z", 8, 7),
                ("r", 12, 7),
            ] and out.point_step == 16
            assert out.header.frame_id == "riegl_vz_socs"
            w.write_msg(m.topic, m.msgtype, out, m.log_time_ns)
    s = process_bag(bag, tmp_path / "out", params_file=REPO / "config" / "small_interior.yaml", progress=False)
    assert s["scans"] == 10 and s["registered"] == 10 and s["failed"] == 0, s
    ref, ref_out = demo_offline  # the demo's own layout, same parameters (conftest.py, shared)
    assert ref["registered"] == 10
    a = json.loads((tmp_path / "out" / "poses.json").read_text())["scans"]
    b = json.loads((ref_out / "poses.json").read_text())["scans"]
    d = max(
        np.abs(np.array(x["T_project_scan"])[:3, 3] - np.array(y["T_project_scan"])[:3, 3]).max() for x, y in zip(a, b)
    )
    assert d < 0.002, d  # without the deviation field the geometric mixed-pixel test stands in
