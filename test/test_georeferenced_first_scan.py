"""A georeferenced run whose project frame is the levelled first scan (issue 19: ``project_frame:
first_scan``, as without a GNSS fix at the first scan): four setups of the simulated courtyard_georef
campaign, four control points of role control in ETRS89 / UTM 32N. The control points tie the block to the
site through the levelled transform project -> ENU (4 unknowns of the block adjustment). Against the
simulator's truth: every scan in the CRS within a few mm and 3 sigma of its stated covariance, the transform
within 3 sigma, the residual table, the LAS export in the CRS; and a run with one control point only: not
applied, said why."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_georeferenced_run import las_export_in_crs

from tls_registration.app.offline import process_bag
from tls_registration.core.transforms import delta
from tls_registration.sim.georeferenced import georeferenced_campaign

N = 4


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("georef_first")
    r = georeferenced_campaign(d, n_setups=N, points_per_scan=400_000, project_frame="first_scan")
    s = process_bag(r.bag, d / "out", params_file=r.params, progress=False)
    return r, s, d / "out"


def test_scan_poses_in_the_crs_through_the_control_points_transform(run):
    r, s, out = run
    assert s["registered"] == N
    poses = json.loads((out / "poses.json").read_text())
    assert poses["project_frame"] == "first_scan" and poses["crs"]["code"] == "EPSG:25832"
    d = poses["crs"]["datum"]
    assert d["holds_datum"] and len(d["control_points"]) >= 3 and not d["rejected"]
    truth = r.truth_in_crs()
    geo = r.geo()
    for p, t, st in zip(poses["crs"]["scans"], truth, r.campaign.setups):
        e = np.array(p["position"]) - t
        sig = np.array(p["sigma_position_m"])
        assert np.linalg.norm(e) < 0.006, (p["id"], e)
        assert np.all(np.abs(e) < 3 * sig), (p["id"], e, sig)  # the transform's share is in the sigmas
        assert np.all(sig < 0.004), sig
        # the whole pose in the CRS (rigid at the origin) against the true one there, with its 6x6 covariance
        d = delta(geo.rigid_at(st.T_world_scanner), np.array(p["T_crs_scan"]))
        s6 = np.sqrt(np.diag(np.array(p["covariance"])))
        assert np.all(np.abs(d[3:]) < 3 * s6[3:]) and math.degrees(np.linalg.norm(d[3:])) < 0.01, (p["id"], d, s6)
    # the transform project -> ENU against the truth: the first scan's true position and heading
    st = poses["site_reference"]["site_transform"]
    T0 = r.campaign.setups[0].T_world_scanner
    e_t = np.array(st["t_m"]) - T0[:3, 3]
    e_k = math.radians(st["kappa_deg"]) - math.atan2(T0[1, 0], T0[0, 0])
    sig = st["sigma"]
    assert np.all(np.abs(e_t) < 3 * np.array(sig["t_m"])) and abs(e_k) < 3 * sig["kappa_rad"], (e_t, e_k, sig)


def test_residual_table_in_the_crs(run):
    r, s, out = run
    cp = json.loads((out / "registrations.json").read_text())["control_points"]
    assert cp["role"] == "control" and cp["applied"] and cp["crs"] == "EPSG:25832" and cp["ok"]
    assert cp["table"]["n"] >= 5 and all(x["used"] for x in cp["rows"])
    assert cp["table"]["rows"]["maximum"]["dist"] < 0.008 and not cp["rejected"]
    assert "Rz(kappa)" in cp["method"]
    html = (out / "report.html").read_text()
    assert "Datum:</b> the control points" in html and "levelled transform project" in html


def test_las_export_in_the_crs(run, tmp_path):
    r, s, out = run
    assert "levelled first scan" in las_export_in_crs(r, out, tmp_path / "g.las")["transformation"]


def test_one_control_point_is_not_applied(tmp_path):
    """Two setups, the control-point file cut to GCP0: the transform needs two points apart in plan - not
    applied, the report says why, the scans stay in the project frame (no crs block), no crash."""
    r = georeferenced_campaign(tmp_path, n_setups=2, points_per_scan=150_000, project_frame="first_scan")
    lines = r.control_points.read_text().splitlines()
    r.control_points.write_text("\n".join([lines[0]] + [x for x in lines[1:] if x.startswith("GCP0,")]) + "\n")
    s = process_bag(r.bag, tmp_path / "out", params_file=r.params, progress=False)
    assert s["registered"] == 2
    poses = json.loads((tmp_path / "out" / "poses.json").read_text())
    assert poses["project_frame"] == "first_scan" and "crs" not in poses
    cp = json.loads((tmp_path / "out" / "registrations.json").read_text())["control_points"]
    assert not cp["applied"] and not cp["ok"] and "needs 2 apart in plan" in cp["reason"]
    assert "not applied" in (tmp_path / "out" / "report.html").read_text()
