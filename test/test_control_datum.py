"""Control points as the datum of the block adjustment (role ``control``, core/control_datum.py): the CSV's
role column, CRS <-> project ENU by pyproj both ways, the observations in the adjustment against ground
truth, the datum rule (3 non-collinear, or 2 with the level), and a wrong control point named by data
snooping with the scans left where they belong."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tls_registration.core.adjustment import BlockAdjustment
from tls_registration.core.control_datum import ControlDatum, control_key
from tls_registration.core.control_points import ControlPoint, ControlPointConfig, parse_control_points
from tls_registration.core.georeference import ProjectToCrs, crs_of
from tls_registration.core.targets import KIND_SPHERE, Target
from tls_registration.core.transforms import delta, from_xyz_rpy, inv

SITE = (49.99, 8.27, 120.0)


def test_csv_role_column_and_errors():
    pts = parse_control_points("name,x,y,z,sigma,role\nA,1,2,3,0.002,control\nB,4,5,6,0.003,check\n")
    assert [(c.name, c.role, c.sigma) for c in pts] == [("A", "control", 0.002), ("B", "check", 0.003)]
    pts = parse_control_points("name,x,y,z,role\nA,1,2,3,CONTROL\n", default_sigma=0.004)
    assert pts[0].role == "control" and pts[0].sigma == 0.004
    with pytest.raises(ValueError, match=r":2: role must be one of check, control, got 'datum'"):
        parse_control_points("name,x,y,z,role\nA,1,2,3,datum\n")
    with pytest.raises(ValueError, match="header must be"):
        parse_control_points("name,x,y,z,role,role\nA,1,2,3,check,check\n")
    assert ControlPointConfig.from_dict({"role": "control"}).role == "control"


def test_crs_to_project_is_the_exact_inverse():
    geo = ProjectToCrs(crs_of("EPSG:25832"), SITE)
    p = np.array([[10.0, -32.0, 1.5], [0.0, 0.0, 0.0], [800.0, -650.0, 40.0]])
    X = geo.points(p)
    assert np.all(np.abs(geo.to_project(X) - p) < 1e-6)
    # UTM is not the ENU frame: 800 m away the grid differs from ENU by the convergence and scale (metres)
    assert np.linalg.norm((X[2] - X[1]) - (p[2] - p[1])) > 0.1


def _network(rng, blunder=None, n_points=5):
    """Five setups 10 m apart (ENU), registrations between neighbours (1 mm / 5 mdeg), inclinations, and the
    sphere targets each setup sees within 16 m (1 mm noise); control points 2 mm. ``blunder``: (name,
    offset) added to one point's known coordinates."""
    truth = {
        k: from_xyz_rpy(
            [10.0 * k, 3.0 * math.sin(k), 0.3 * k],
            [rng.normal(0, 0.01), rng.normal(0, 0.01), rng.uniform(-math.pi, math.pi)],
        )
        for k in range(5)
    }
    X = np.array([[5.0, 4.0, 1.5], [15.0, -4.0, 1.3], [25.0, 5.0, 1.7], [35.0, -3.0, 1.4], [40.0, 6.0, 1.6]])[:n_points]
    ba = BlockAdjustment()
    ba.set_datum("control")
    for k, T in truth.items():
        ba.add_scan(k, from_xyz_rpy(T[:3, 3] + rng.normal(0, 0.03, 3), [0, 0, 0]) @ _rot(T))  # GNSS-like start
        roll, pitch = _roll_pitch(T)
        ba.add_inclination(k, roll + rng.normal(0, 1e-4), pitch + rng.normal(0, 1e-4), sigma_deg=math.degrees(1e-4))
    for k in range(4):
        cov = np.diag([1e-3] * 3 + [math.radians(0.005)] * 3) ** 2
        Tm = inv(truth[k]) @ truth[k + 1]
        e = rng.multivariate_normal(np.zeros(6), cov)
        ba.add_registration(k, k + 1, from_xyz_rpy(e[:3], [0, 0, 0]) @ _expm(e[3:]) @ Tm, cov)
    known = X + rng.normal(0, 0.002, X.shape)
    if blunder is not None:
        known[int(blunder[0][1:])] += blunder[1]
    pts = [ControlPoint(f"C{j}", known[j], 0.002) for j in range(len(X))]
    cd = ControlDatum(pts, known, ControlPointConfig(role="control"))
    for k, T in truth.items():
        tg = []
        for x in X:
            p = inv(T)[:3, :3] @ x + inv(T)[:3, 3]
            if np.linalg.norm(p) < 16.0:
                tg.append(Target(p + rng.normal(0, 0.001, 3), np.eye(3) * 1e-6, KIND_SPHERE, 40, 0.0725, 0.001))
        cd.set_targets(k, tg)
    return truth, ba, cd


def _rot(T):
    R = np.eye(4)
    R[:3, :3] = T[:3, :3]
    return R


def _expm(phi):
    from scipy.spatial.transform import Rotation

    R = np.eye(4)
    R[:3, :3] = Rotation.from_rotvec(phi).as_matrix()
    return R


def _roll_pitch(T):
    u = T[:3, :3].T[:, 2]
    return math.atan2(u[1], u[2]), math.asin(-u[0])


def test_control_points_hold_the_network_within_their_accuracy():
    rng = np.random.default_rng(4)
    truth, ba, cd = _network(rng)
    added = cd.enter(ba)
    assert len([a for a in added if a.startswith("target")]) == sum(len(t) for t in cd.targets.values())
    st = cd.datum_state(ba)
    assert st["holds_datum"] and st["n"] == 5 and st["spread_m"] > 3.0
    res = ba.solve()
    assert not res.rejected
    for k, T in truth.items():
        e = delta(T, res.poses[k])
        assert np.linalg.norm(e[:3]) < 0.004, (k, e)  # 2 mm control points, 1 mm targets
        sig = np.sqrt(np.diag(res.pose_cov[k]))
        assert np.all(np.abs(e) < 5 * sig + 1e-9), (k, e, sig)  # no confidently wrong pose
    rep = cd.evaluate(res.poses, ba)
    assert rep["ok"] and rep["table"]["n"] == len(rep["rows"]) > 5 and not rep["rejected"]
    assert max(r["dist"] for r in rep["rows"]) < 0.01 and rep["datum"]["holds_datum"]
    # entering again adds nothing: matches are kept
    assert cd.enter(ba) == []


def test_datum_rule_three_non_collinear_or_two_with_the_level():
    ba = BlockAdjustment()
    pts = [ControlPoint("A", np.array([0.0, 0, 0]), 0.002), ControlPoint("B", np.array([10.0, 0, 0]), 0.002)]
    pts.append(ControlPoint("C", np.array([20.0, 0.01, 0]), 0.002))  # on the line A-B
    cd = ControlDatum(pts, np.array([c.X for c in pts]), ControlPointConfig(role="control"))
    ba.add_scan(0, np.eye(4))
    cd.set_targets(0, [Target(c.X.copy(), np.eye(3) * 1e-6, KIND_SPHERE, 40, 0.0725, 0.001) for c in pts[:2]])
    cd.enter(ba)
    st = cd.datum_state(ba)
    assert st["n"] == 2 and not st["holds_datum"]  # two points, no level
    ba.add_inclination(0, 0.0, 0.0)
    st = cd.datum_state(ba)
    assert st["holds_datum"] and st["levelled"] and abs(st["heading_sigma_rad"] - math.sqrt(2) * 0.002 / 10) < 1e-12
    ba2 = BlockAdjustment()
    ba2.add_scan(0, np.eye(4))
    cd2 = ControlDatum(pts, np.array([c.X for c in pts]), ControlPointConfig(role="control"))
    cd2.set_targets(0, [Target(c.X.copy(), np.eye(3) * 1e-6, KIND_SPHERE, 40, 0.0725, 0.001) for c in pts])
    cd2.enter(ba2)
    assert not cd2.datum_state(ba2)["holds_datum"]  # three collinear points without the level


def test_a_wrong_control_point_is_named_and_the_scans_stay():
    """C2 is 4 cm off in the file (within the 10 cm gate, so it is matched): data snooping removes its
    coordinates - the point is named - and not a registration; the poses stay within millimetres."""
    rng = np.random.default_rng(5)
    truth, ba, cd = _network(rng, blunder=("C2", np.array([0.03, -0.025, 0.0])))
    cd.enter(ba)
    res = ba.solve()
    assert res.rejected[0] == control_key("C2"), res.rejected
    assert not any(ba.obs[r].kind == "registration" for r in res.rejected)
    for k, T in truth.items():
        assert np.linalg.norm(delta(T, res.poses[k])[:3]) < 0.005, k
    rep = cd.evaluate(res.poses, ba)
    assert [r["control_point"] for r in rep["rejected"]] == ["C2"]
    c2 = [r for r in rep["rows"] if r["target"] == "C2"]
    assert c2 and all(not r["used"] and "C2" in r["rejected"] for r in c2)
    assert all(r["target"] != "C2" for r in rep["rows"] if r["used"]) and rep["table"]["n"] > 5
    assert all(0.02 < r["dist"] < 0.06 for r in c2)  # the blunder shows in its residuals


def test_in_a_first_scan_frame_they_are_check_points_after_a_rigid_fit():
    """Where the project frame is the levelled first scan (no GNSS fix at the first scan), the control points
    cannot be the datum: as check points (their ENU coordinates) the rigid fit finds the frame and the
    residuals stay at the targets' noise."""
    rng = np.random.default_rng(6)
    truth, ba, cd = _network(rng)
    T_p_enu = inv(truth[0])  # project = first scan's frame
    poses = {k: T_p_enu @ T for k, T in truth.items()}
    rep = cd.as_check().evaluate(poses)
    assert rep["ok"] and rep["role"] == "check" and rep["fit"]["n_distinct"] == 5
    assert np.allclose(rep["fit"]["T_control_project"], truth[0], atol=5e-3)
    assert max(r["dist"] for r in rep["rows"]) < 0.01


def test_matched_from_metres_off_as_with_standalone_gnss():
    """Start poses 2.5 m and 1 deg off (standalone GNSS), far beyond the 10 cm gate: the rigid fit over
    triangles of targets finds the frame, the targets are matched, and the control observations pull the
    network onto the points."""
    rng = np.random.default_rng(7)
    truth, ba, cd = _network(rng)
    off = from_xyz_rpy([2.0, -1.5, 0.3], [0.0, 0.0, math.radians(1.0)])
    for k in truth:
        ba.poses[k] = off @ ba.poses[k]
    added = cd.enter(ba)
    assert len([a for a in added if a.startswith("target")]) == sum(len(t) for t in cd.targets.values())
    res = ba.solve()
    assert not res.rejected
    for k, T in truth.items():
        e = delta(T, res.poses[k])
        assert np.linalg.norm(e[:3]) < 0.006, (k, e)  # metres off at the start, millimetres at the end
        assert np.all(np.abs(e) < 5 * np.sqrt(np.diag(res.pose_cov[k])) + 1e-9), (k, e)


# ---------------------------------------------------------------- a levelled first-scan project frame
def _first_scan_network(rng, blunder=None, n_points=5, datum="levelled"):
    """The network of :func:`_network` in the frame of the levelled first scan (no GNSS fix at the first
    scan): the adjustment's datum is that scan ('levelled'), the start poses a few cm / 0.05 deg off, and
    the control points' site ENU coordinates differ from the project frame by the true levelled transform
    ``T_site_project = [Rz(yaw_0), t_0]``."""
    truth, _, cd = _network(rng, blunder, n_points)
    T0 = truth[0]
    T_sp = from_xyz_rpy(T0[:3, 3], [0.0, 0.0, math.atan2(T0[1, 0], T0[0, 0])])
    P = {k: inv(T_sp) @ T for k, T in truth.items()}
    ba = BlockAdjustment()
    ba.set_datum(datum, 0)
    for k, T in P.items():
        off = np.eye(4) if k == 0 else from_xyz_rpy(rng.normal(0, 0.03, 3), rng.normal(0, math.radians(0.05), 3))
        ba.add_scan(k, off @ T)
        roll, pitch = _roll_pitch(T)
        ba.add_inclination(k, roll + rng.normal(0, 1e-4), pitch + rng.normal(0, 1e-4), sigma_deg=math.degrees(1e-4))
    for k in range(4):
        cov = np.diag([1e-3] * 3 + [math.radians(0.005)] * 3) ** 2
        e = rng.multivariate_normal(np.zeros(6), cov)
        ba.add_registration(k, k + 1, from_xyz_rpy(e[:3], [0, 0, 0]) @ _expm(e[3:]) @ inv(P[k]) @ P[k + 1], cov)
    return truth, T_sp, ba, cd


def _solve_first_scan(ba, cd):
    cd.enter(ba, frame="first_scan")
    cd.retest(ba)
    res = ba.solve()
    cd.after_solve(ba, res)
    return res


@pytest.mark.parametrize("datum", ["levelled", "first"])
def test_first_scan_frame_control_points_give_the_site_transform(datum):
    """Project frame = the levelled first scan: the control points (site ENU) enter through the levelled
    transform project -> site (4 unknowns); every pose in the site frame within 3 sigma of its stated
    covariance (the transform's share included) and a few mm of the truth; the transform within its
    sigma band of the truth; the residual table in the site's coordinates."""
    rng = np.random.default_rng(11)
    truth, T_sp, ba, cd = _first_scan_network(rng, datum=datum)
    res = _solve_first_scan(ba, cd)
    # the network keeps its own datum (the first scan: its position and heading, or all of it with 'first');
    # the transform's four unknowns take up what the control points give
    assert not res.rejected and res.datum["kind"] == datum
    assert [d["defect"] for d in res.datum["defects"]] == ([4] if datum == "levelled" else [])
    f = res.site_frames["site ENU"]
    e_f = f["value"] - np.array([*T_sp[:3, 3], math.atan2(T_sp[1, 0], T_sp[0, 0])])
    s_f = np.sqrt(np.diag(f["covariance"]))
    assert np.all(np.abs(e_f) < 3 * s_f), (e_f, s_f)
    assert np.all(s_f[:3] < 0.003) and s_f[3] < math.radians(0.01)
    assert float(e_f @ np.linalg.solve(f["covariance"], e_f)) < 16.3  # chi2(4) at 0.997
    site = cd.site_poses(ba, list(truth))
    assert sorted(site) == sorted(truth)
    for k, (T, C) in site.items():
        e = delta(truth[k], T)
        sig = np.sqrt(np.diag(C))
        assert np.linalg.norm(e[:3]) < 0.005, (k, e)
        assert np.all(np.abs(e[:3]) < 3 * sig[:3]), (k, e, sig)  # the datum's uncertainty is in the sigmas
        assert np.all(sig[:3] > 3e-4)  # the first scan too: it carries the transform's uncertainty
    rep = cd.evaluate(res.poses, ba)
    assert rep["applied"] and rep["ok"] and rep["datum"]["holds_datum"] and not rep["datum"]["pending"]
    assert rep["table"]["n"] == len(rep["rows"]) > 5 and max(r["dist"] for r in rep["rows"]) < 0.008
    st = rep["datum"]["site_transform"]
    assert np.allclose(st["T_site_project"], T_sp, atol=0.005) and "Rz(kappa)" in st["method"]


def test_first_scan_frame_a_wrong_control_point_is_named_the_others_hold():
    rng = np.random.default_rng(12)
    truth, T_sp, ba, cd = _first_scan_network(rng, blunder=("C2", np.array([0.03, -0.025, 0.01])))
    res = _solve_first_scan(ba, cd)
    assert res.rejected[0] == control_key("C2"), res.rejected
    assert not any(ba.obs[r].kind == "registration" for r in res.rejected)
    rep = cd.evaluate(res.poses, ba)
    assert [r["control_point"] for r in rep["rejected"]] == ["C2"]
    assert rep["datum"]["holds_datum"] and rep["datum"]["control_points"] == ["C0", "C1", "C3", "C4"]
    assert all(0.02 < r["dist"] < 0.06 for r in rep["rows"] if r["target"] == "C2")
    for k, (T, C) in cd.site_poses(ba, list(truth)).items():
        e = delta(truth[k], T)
        assert np.linalg.norm(e[:3]) < 0.005 and np.all(np.abs(e[:3]) < 3 * np.sqrt(np.diag(C))[:3]), (k, e)


def test_first_scan_frame_one_control_point_is_not_applied():
    """One control point cannot give the levelled transform (its heading): not applied, said why; the
    network stays in the project frame, no site poses, no crash."""
    rng = np.random.default_rng(13)
    truth, T_sp, ba, cd = _first_scan_network(rng, n_points=1)
    res = _solve_first_scan(ba, cd)
    assert not res.site_frames and "site ENU" not in ba.frames and not res.warnings
    assert cd.site_poses(ba, list(truth)) == {}
    rep = cd.evaluate(res.poses, ba)
    assert not rep["applied"] and not rep["ok"] and not rep["datum"]["holds_datum"]
    assert "needs 2 apart in plan" in rep["reason"] and "not applied" in rep["note"]


def test_first_scan_frame_two_control_points_suffice_with_the_level():
    """Two control points 13 m apart in plan (no triangle for a rigid fit): matched by their plan distance
    and height difference (both frames are level), the transform determined, the poses in the site frame
    within 3 sigma."""
    rng = np.random.default_rng(14)
    truth, T_sp, ba, cd = _first_scan_network(rng, n_points=2)
    res = _solve_first_scan(ba, cd)
    rep = cd.evaluate(res.poses, ba)
    assert rep["applied"] and rep["datum"]["holds_datum"] and rep["datum"]["control_points"] == ["C0", "C1"]
    for k, (T, C) in cd.site_poses(ba, list(truth)).items():
        e = delta(truth[k], T)
        assert np.linalg.norm(e[:3]) < 0.01 and np.all(np.abs(e[:3]) < 3 * np.sqrt(np.diag(C))[:3]), (k, e)


def test_first_scan_frame_scan_by_scan_a_blunder_among_the_first_three():
    """Scan by scan as in a run: the transform is determined from the first control points, one of them
    (C1) 4 cm off; whatever data snooping removes while the network is weak, the later points are still
    matched (from the check points' rigid fit when the adjustment's transform is stale), the good points
    are restored when re-tested and C1 alone is named at the end."""
    rng = np.random.default_rng(15)
    truth, T_sp, ba, cd = _first_scan_network(rng, blunder=("C1", np.array([0.03, -0.025, 0.0])))
    for n in range(2, 6):
        cd.enter(ba, set(range(n)), frame="first_scan")
        cd.retest(ba)
        res = ba.solve()
        cd.after_solve(ba, res)
    rep = cd.evaluate(res.poses, ba)
    assert rep["applied"] and [r["control_point"] for r in rep["rejected"]] == ["C1"]
    assert rep["datum"]["control_points"] == ["C0", "C2", "C3", "C4"]
    for k, (T, C) in cd.site_poses(ba, list(truth)).items():
        e = delta(truth[k], T)
        assert np.linalg.norm(e[:3]) < 0.005 and np.all(np.abs(e[:3]) < 3 * np.sqrt(np.diag(C))[:3]), (k, e)
