"""Export of a processed result: E57, LAS, LAZ, PTX read back by independent readers (pye57, laspy, a PTX
parser written here) give the registered points within 0.1 mm of T_project_scan applied to the scans as
measured; the pose files hold the adjusted poses; a CRS export carries the CRS and the stated transform."""

from pathlib import Path

import laspy
import numpy as np
import pye57
import pytest
from pyproj import CRS, Transformer

from tls_registration.app.offline import process_bag
from tls_registration.cli import main
from tls_registration.io.bags import BagReader
from tls_registration.io.export import export_result
from tls_registration.io.export_source import ExportError
from tls_registration.io.messages import stamp_ns
from tls_registration.io.pointcloud2 import decode
from tls_registration.io.results import read_poses
from tls_registration.sim.bag import write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign

TOL_M = 1e-4  # 0.1 mm


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    bag = d / "in.mcap"
    write_campaign_bag(simulate_campaign("two_rooms", seed=3, points_per_scan=20_000).first(3), bag)
    process_bag(bag, d / "res", progress=False)
    return d / "res", bag


def _truth(res: Path, bag: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """scan id -> (registered points = T p, T, reflectance) from the bag and poses.json directly."""
    poses = read_poses(res / "poses.json")["scans"]
    by_stamp = {s["stamp_ns"]: s for s in poses if s["T_project_scan"] is not None}
    out = {}
    for m in BagReader(bag, ["/scanner/points"]):
        msg = m.decode()
        s = by_stamp.get(stamp_ns(msg.header))
        if s is None:
            continue
        p, a, _ = decode(msg)
        p = np.asarray(p, float)
        T = s["T_project_scan"]
        out[s["id"]] = (p @ T[:3, :3].T + T[:3, 3], T, np.asarray(a["reflectance"], float))
    return out


def test_every_scan_is_placed_in_the_fixture(result):
    res, bag = result
    assert len(_truth(res, bag)) == 3


def test_e57_read_back_by_pye57_applies_the_poses(result, tmp_path):
    res, bag = result
    truth = _truth(res, bag)
    info = export_result(res, "e57", tmp_path / "r.e57")
    assert info["scans"] == sorted(truth)
    f = pye57.E57(str(tmp_path / "r.e57"))
    assert f.scan_count == 3
    for i in range(f.scan_count):
        h = f.get_header(i)
        sid = h["name"].value()
        reg, T, refl = truth[sid]
        d = f.read_scan(i, intensity=True, transform=True, ignore_missing_fields=True)
        got = np.column_stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]])
        assert got.shape == reg.shape
        assert np.max(np.linalg.norm(got - reg, axis=1)) < TOL_M
        np.testing.assert_allclose(h.rotation_matrix, T[:3, :3], atol=1e-12)
        np.testing.assert_allclose(h.translation, T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(d["intensity"], refl, atol=1e-5)  # reflectance (dB) kept as intensity
    f.close()


@pytest.mark.parametrize("fmt", ["las", "laz"])
def test_las_laz_read_back_by_laspy(result, tmp_path, fmt):
    res, bag = result
    truth = _truth(res, bag)
    out = tmp_path / f"r.{fmt}"
    info = export_result(res, fmt, out)
    las = laspy.read(str(out))
    assert las.header.version.minor == 4
    assert info["points"] == len(las.points) == sum(len(v[0]) for v in truth.values())
    xyz = np.column_stack([las.x, las.y, las.z])
    src = np.asarray(las.point_source_id)
    ids = sorted(truth)
    for sid in ids:
        sel = src == int(sid.split("_")[1])
        reg, _, refl = truth[sid]
        assert sel.sum() == len(reg)
        assert np.max(np.linalg.norm(xyz[sel] - reg, axis=1)) < TOL_M
        np.testing.assert_allclose(np.asarray(las.reflectance)[sel], refl, atol=1e-6)
        assert len(np.unique(np.asarray(las.gps_time)[sel])) == 1
    assert las.header.parse_crs() is None  # no CRS asked for


def _parse_ptx(path: Path):
    """A PTX parser independent of the project's: header (cols, rows, position, axes, 4x4 transposed),
    points x y z i [r g b] in the scanner frame; (points in the registered frame, T)."""
    lines = path.read_text().splitlines()
    cols, rows = int(lines[0]), int(lines[1])
    M = np.array([[float(v) for v in lines[6 + k].split()] for k in range(4)])
    T = M.T
    pos = np.array([float(v) for v in lines[2].split()])
    np.testing.assert_allclose(pos, T[:3, 3], atol=1e-6)
    vals = np.array([[float(v) for v in ln.split()] for ln in lines[10 : 10 + cols * rows]])
    p = vals[:, :3]
    keep = np.any(p != 0, axis=1)
    return p[keep] @ T[:3, :3].T + T[:3, 3], T, vals[keep, 3]


def test_ptx_per_scan_with_the_registration_in_the_header(result, tmp_path):
    res, bag = result
    truth = _truth(res, bag)
    export_result(res, "ptx", tmp_path / "ptx")
    files = sorted((tmp_path / "ptx").glob("*.ptx"))
    assert [f.stem for f in files] == sorted(truth)
    for f in files:
        reg, T, refl = truth[f.stem]
        got, Tf, inten = _parse_ptx(f)
        assert got.shape == reg.shape
        assert np.max(np.linalg.norm(got - reg, axis=1)) < TOL_M
        np.testing.assert_allclose(Tf, T, atol=1e-6)  # header written to 1 micrometre / 1e-9
        assert 0.0 <= inten.min() and inten.max() <= 1.0
        assert np.corrcoef(inten, refl)[0, 1] > 0.99  # reflectance mapped monotonically into [0, 1]


def test_pose_files_hold_the_adjusted_poses(result, tmp_path):
    res, bag = result
    poses = {s["id"]: s for s in read_poses(res / "poses.json")["scans"]}
    export_result(res, "cloudcompare", tmp_path / "cc")
    for f in sorted((tmp_path / "cc").glob("*.txt")):
        np.testing.assert_allclose(np.loadtxt(f), poses[f.stem]["T_project_scan"], atol=1e-10)
    export_result(res, "csv", tmp_path / "p.csv")
    import csv

    from scipy.spatial.transform import Rotation

    with open(tmp_path / "p.csv") as fh:
        rows = list(csv.DictReader(ln for ln in fh if not ln.startswith("#")))
    assert [r["scan"] for r in rows] == sorted(poses)
    for r in rows:
        f = {k: float(v) for k, v in r.items() if k not in ("scan", "status")}
        T = poses[r["scan"]]["T_project_scan"]
        np.testing.assert_allclose([f["x"], f["y"], f["z"]], T[:3, 3], atol=1e-5)
        R = Rotation.from_euler("XYZ", [f["omega_deg"], f["phi_deg"], f["kappa_deg"]], degrees=True).as_matrix()
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-6)
        C = poses[r["scan"]]["covariance"]
        np.testing.assert_allclose(
            [f["sigma_x_m"], f["sigma_y_m"], f["sigma_z_m"]], np.sqrt(np.maximum(np.diag(C)[:3], 0)), atol=1e-6
        )
        # kappa is a rotation about z after omega, phi: for a levelled scan its sigma is the yaw's
        assert (
            abs(f["sigma_kappa_deg"] - np.degrees(np.sqrt(max(C[5, 5], 0))))
            < 0.1 * np.degrees(np.sqrt(max(C[5, 5], 0))) + 1e-5
        )


def test_voxel_thinning_keeps_measured_points(result, tmp_path):
    res, bag = result
    truth = _truth(res, bag)
    full = sum(len(v[0]) for v in truth.values())
    info = export_result(res, "las", tmp_path / "v.las", voxel=0.05, scan_ids=["scan_0001"])
    las = laspy.read(str(tmp_path / "v.las"))
    assert info["scans"] == ["scan_0001"] and set(np.unique(las.point_source_id)) == {1}
    assert 0 < len(las.points) < full / 3
    reg = truth["scan_0001"][0]
    xyz = np.column_stack([las.x, las.y, las.z])
    # every exported point is one of the measured ones (no centroid)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(reg).query(xyz)
    assert d.max() < TOL_M


def test_crs_export_needs_an_earth_fixed_project_frame(result, tmp_path):
    res, _ = result
    if read_poses(res / "poses.json").get("project_frame") == "enu":
        pytest.skip("this run is in ENU")
    with pytest.raises(ExportError, match="not tied to the Earth"):
        export_result(res, "las", tmp_path / "x.las", crs="EPSG:25832")


def test_cli_export_errors_are_one_line_exit_2(result, tmp_path, capsys):
    assert main(["export", str(tmp_path / "none"), "--to", "las"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a result folder" in err[0]
    res, _ = result
    assert main(["export", str(res), "--to", "csv", "--scans", "scan_0042", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown scan id(s): scan_0042" in err[0]


def test_georeferenced_las_carries_the_crs(result, tmp_path):
    """The same result with an ENU site reference: the LAS in UTM 32N holds the CRS as WKT (pyproj reads it
    back) and points equal PROJ's own transform of the project coordinates (via geographic coordinates)."""
    res, bag = result
    import json
    import shutil

    enu = tmp_path / "enu"
    shutil.copytree(res, enu)
    d = json.loads((enu / "poses.json").read_text())
    d["project_frame"] = "enu"
    d["site_reference"] = {"lat_deg": 49.99, "lon_deg": 8.27, "h_m": 120.0}
    (enu / "poses.json").write_text(json.dumps(d))
    info = export_result(enu, "las", tmp_path / "g.las", crs="EPSG:25832", bag=bag)
    las = laspy.read(str(tmp_path / "g.las"))
    crs = las.header.parse_crs()
    assert crs is not None and CRS(crs).to_epsg() == 25832
    assert "topocentric" in info["transformation"] and "EPSG:25832" in info["transformation"]
    truth = _truth(res, bag)
    reg = truth["scan_0002"][0][:500]
    # independent route: ENU -> ECEF by the textbook rotation, ECEF -> UTM by pyproj
    lat, lon, h = np.radians(49.99), np.radians(8.27), 120.0
    ecef0 = np.array(Transformer.from_crs(4979, 4978, always_xy=True).transform(8.27, 49.99, h))
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    R = np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])
    ecef = reg @ R + ecef0
    e, n, u = Transformer.from_crs(4978, 25832, always_xy=True).transform(ecef[:, 0], ecef[:, 1], ecef[:, 2])
    sel = np.asarray(las.point_source_id) == 2
    got = np.column_stack([las.x, las.y, las.z])[sel][:500]
    assert np.max(np.linalg.norm(got - np.column_stack([e, n, u]), axis=1)) < TOL_M
    # a rigid per-scan format is refused where the UTM scale factor makes it wrong beyond the tolerance
    with pytest.raises(ExportError, match="scale factor"):
        export_result(enu, "e57", tmp_path / "g.e57", crs="EPSG:25832", bag=bag, rigid_tolerance_m=1e-4)


def test_without_the_input_bag_the_reduced_scans_of_session_mcap(result, tmp_path):
    """A `run` folder (no timing.json naming the bag): the points are the reduced scans on /tls/scans, placed
    with the same adjusted poses."""
    import shutil

    from tls_registration.io import reduced as R
    from tls_registration.io.bags import BagReader as BR

    res, _ = result
    run = tmp_path / "run"
    shutil.copytree(res, run)
    (run / "timing.json").unlink()
    info = export_result(run, "e57", tmp_path / "r.e57")
    assert info["source"].startswith("session.mcap")
    poses = {s["id"]: s["T_project_scan"] for s in read_poses(run / "poses.json")["scans"]}
    cents = {}
    for m in BR(run / "session.mcap", ["/tls/scans"]):
        msg = m.decode()
        cents[msg.header.frame_id] = R.from_msg(msg, 0.05).centroids
    with pye57.E57(str(tmp_path / "r.e57")) as f:
        assert f.scan_count == len(poses)
        for i in range(f.scan_count):
            sid = f.get_header(i)["name"].value()
            d = f.read_scan(i, transform=True, ignore_missing_fields=True)
            got = np.column_stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]])
            T = poses[sid]
            want = cents[sid] @ T[:3, :3].T + T[:3, 3]
            assert got.shape == want.shape
            # E57 holds scanner-frame float32 (pye57): the centroids' float32 rounding, far below 0.1 mm
            assert np.max(np.linalg.norm(got - want, axis=1)) < TOL_M
