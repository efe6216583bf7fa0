"""A georeferenced run (issue 19): four setups of the simulated courtyard_georef campaign (RTK GNSS, sphere
targets on poles) with its control points given in ETRS89 / UTM 32N (EPSG:25832), three of role control
(the datum of the block adjustment) and one check point. Against the simulator's truth: the adjusted scan
positions in the CRS within the control points' accuracy and their stated sigmas, the residual tables, and
the LAS export in the CRS carrying it as WKT (pyproj reads it back)."""

from __future__ import annotations

import json

import laspy
import numpy as np
import pytest
from pyproj import CRS

from tls_registration.app.offline import process_bag
from tls_registration.core.control_points import ControlPointError
from tls_registration.io.export import export_result
from tls_registration.sim.georeferenced import georeferenced_campaign

N = 4


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("georef")
    r = georeferenced_campaign(d, n_setups=N, points_per_scan=400_000, roles={"GCP3": "check"})
    s = process_bag(r.bag, d / "out", params_file=r.params, progress=False)
    return r, s, d / "out"


def test_scan_positions_in_the_crs_within_the_control_points_accuracy(run):
    r, s, out = run
    assert s["registered"] == N
    poses = json.loads((out / "poses.json").read_text())
    assert poses["project_frame"] == "enu" and poses["crs"]["code"] == "EPSG:25832"
    assert poses["crs"]["datum"]["holds_datum"] and poses["crs"]["datum"]["control_points"] == ["GCP0", "GCP1", "GCP2"]
    truth = r.truth_in_crs()
    for sc, p, t in zip(poses["scans"], poses["crs"]["scans"], truth):
        e = np.array(p["position"]) - t
        # control points 2 mm per axis, sphere centres ~1-2 mm: a few mm in 3D, not the RTK's centimetres
        assert np.linalg.norm(e) < 0.006, (p["id"], e)
        sig = np.sqrt(np.diag(np.array(sc["covariance"]))[:3])
        assert np.all(sig < 0.004), sig  # the stationing accuracy is the control points', not GNSS's
        assert np.linalg.norm(e) < 5 * np.linalg.norm(sig) + 0.001, (p["id"], e, sig)  # not confidently wrong


def test_residual_tables_of_control_and_check_points(run):
    r, s, out = run
    cp = json.loads((out / "registrations.json").read_text())["control_points"]
    assert cp["role"] == "control" and cp["crs"] == "EPSG:25832" and cp["ok"]
    assert cp["datum"]["holds_datum"] and set(cp["datum"]["control_points"]) == {"GCP0", "GCP1", "GCP2"}
    assert cp["table"]["n"] >= 5 and all(r["used"] and r["role"] == "control" for r in cp["rows"])
    assert cp["table"]["rows"]["maximum"]["dist"] < 0.008 and not cp["rejected"]
    chk = cp["check"]["rows"]
    assert chk and all(c["target"] == "GCP3" and c["dist"] < 0.008 for c in chk)  # independent of the datum
    net = json.loads((out / "registrations.json").read_text())["network"]
    assert net["datum"]["kind"] == "control" and "control points" in net["datum"]["heading"]
    html = (out / "report.html").read_text()
    assert "Check points (not in the adjustment)" in html and "Datum:</b> the control points" in html


def las_export_in_crs(r, out, path) -> dict:
    """The merged LAS export of the run in ``out`` in EPSG:25832, read back by laspy: the CRS pyproj reads from
    its WKT is that one, and its points span the true scan positions in the CRS. Returns the export's info."""
    info = export_result(out, "las", path, crs="EPSG:25832", bag=r.bag, voxel=0.2)
    las = laspy.read(str(path))
    assert CRS(las.header.parse_crs()).to_epsg() == 25832
    xyz = np.column_stack([las.x, las.y, las.z])
    t = r.truth_in_crs()
    assert np.all(xyz.min(axis=0)[:2] < t.min(axis=0)[:2]) and np.all(xyz.max(axis=0)[:2] > t.max(axis=0)[:2])
    return info


def test_las_export_carries_the_crs(run, tmp_path):
    r, s, out = run
    assert "EPSG:25832" in las_export_in_crs(r, out, tmp_path / "g.las")["transformation"]


def test_control_role_needs_the_site_crs(run, tmp_path):
    """The control role needs the site's CRS; a first-scan project frame is tied to the site through the
    control points' levelled transform (test_georeferenced_first_scan.py), no longer refused."""
    r, _, _ = run
    from tls_registration.io.params import load_params

    p = load_params(r.params)
    p["site"] = {k: v for k, v in p["site"].items() if k != "crs"}
    from tls_registration.app.session import Session

    with pytest.raises(ControlPointError, match="site.crs"):
        Session(p)
    p = load_params(r.params)
    p["prealignment"] = {"project_frame": "first_scan"}
    from tls_registration.core.control_datum import ControlDatum

    assert isinstance(Session(p).control, ControlDatum)
