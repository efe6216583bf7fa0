"""Prealignment filter on simulated campaigns: accuracy, covariance honesty, compass disturbance,
missing sensors and bad input. Real filter runs on simulated sensor streams, no mocks."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))

from prealignment_nees import SENSOR_CONFIGS, make_setups, run_campaign, truth_project  # noqa: E402

from tls_registration.core.prealignment import Prealigner, PrealignmentConfig  # noqa: E402
from tls_registration.core.sensors import GNSS_GBAS_FIX, GNSS_NO_FIX, SensorLog, SiteReference  # noqa: E402
from tls_registration.core.transforms import delta, from_xyz_rpy  # noqa: E402
from tls_registration.sim.sensors import simulate_sensors  # noqa: E402

DEG = np.pi / 180.0
SITE = SiteReference()


def _stats(rows):
    pos = np.array([r["pos_err_m"] for r in rows])
    yaw = np.array([r["rel_yaw_err_deg"] for r in rows])
    tilt = np.array([r["tilt_err_deg"] for r in rows])
    nees = np.array([r["nees"] for r in rows])
    return pos, yaw, tilt, nees


def test_indoor_line_imu_compass_100_setups_with_steel():
    setups = make_setups(101, np.random.default_rng(11), steel_every=7)
    rows = run_campaign(setups, SITE, SENSOR_CONFIGS["IMU + compass"], seed=5)
    pos, yaw, tilt, nees = _stats(rows)
    assert len(rows) == 100
    assert pos.max() <= 0.3
    assert yaw.max() <= 3.0
    assert tilt.max() <= 0.02
    assert 0.5 <= nees.mean() <= 2.0
    assert all(r["det"].all() for r in rows)
    steel = [r for r in rows if r["index"] % 7 == 6]
    assert all(any("compass rejected" in n for n in r["prior"].notes) for r in steel)


def test_outdoor_loop_rtk():
    setups = make_setups(40, np.random.default_rng(12), outdoor=True, rtk=True, loop=True)
    rows = run_campaign(setups, SITE, SENSOR_CONFIGS["IMU + compass + RTK"], seed=6)
    pos, yaw, tilt, nees = _stats(rows)
    assert all("gnss_rtk" in r["prior"].sources for r in rows)
    # from the third scan on the project heading in ENU is known from GNSS (scan 1 relies on the
    # compass heading to rotate the GNSS difference; its error is the IMU's there)
    assert pos[1:].max() <= 0.05
    assert pos.max() <= 0.1
    assert tilt.max() <= 0.02
    assert 0.5 <= nees.mean() <= 2.0


def test_outdoor_standalone_gnss():
    setups = make_setups(40, np.random.default_rng(13), outdoor=True, rtk=False)
    rows = run_campaign(setups, SITE, SENSOR_CONFIGS["IMU + compass + standalone GNSS"], seed=7)
    pos, yaw, tilt, nees = _stats(rows)
    assert all("gnss" in r["prior"].sources for r in rows)
    assert pos.max() <= 0.3 and yaw.max() <= 3.0 and tilt.max() <= 0.02
    assert 0.4 <= nees.mean() <= 2.0


def _two_scans(dist=(0.0, 0.0, 0.0), sensors=None, seed=3, n=3):
    setups = make_setups(n, np.random.default_rng(21))
    setups[-1].mag_disturbance_T = dist
    cfg = dict(imu=True, mag=True, gnss=False, baro=False)
    cfg.update(sensors or {})
    return setups, simulate_sensors(setups, SITE, cfg, np.random.default_rng(seed))


def _run(setups, log, cfg=None, site=SITE, register=True):
    pa = Prealigner(cfg, site)
    pa.add_log(log)
    truth = truth_project(setups)
    priors = []
    for i, s in enumerate(setups):
        priors.append(pa.prior_for_scan(i, s.t_start_ns, s.t_end_ns))
        if register:
            pa.set_registered_pose(i, truth[i], np.diag([1e-6] * 3 + [1e-8] * 3))
    return priors, truth


def test_disturbed_compass_detected_and_harmless():
    clean, log0 = _two_scans()
    p0, truth = _run(clean, log0)
    # a disturbance that keeps magnitude and dip nearly unchanged (only the heading is pulled, ~14 deg)
    B_h = SITE.mag_total_T * np.cos(SITE.mag_dip_deg * DEG)
    dec = SITE.mag_declination_deg * DEG
    perp = np.array([np.cos(dec), -np.sin(dec), 0.0])  # horizontal, perpendicular to the field
    bad, log1 = _two_scans(dist=tuple(0.25 * B_h * perp))
    p1, _ = _run(bad, log1)
    assert any("compass rejected" in n for n in p1[-1].notes)
    assert "compass" not in p1[-1].sources
    d = delta(p1[-1].T_project_scan, p0[-1].T_project_scan)
    assert abs(d[5]) <= p0[-1].sigma[5]
    assert np.linalg.norm(d[:3]) <= np.linalg.norm(p0[-1].sigma[:3])
    # the steel case of the simulator's campaigns (magnitude changes) is caught by the magnitude test
    bad2, log2 = _two_scans(dist=(0.0, 0.0, 6e-6))
    p2, _ = _run(bad2, log2)
    assert any("field magnitude" in n for n in p2[-1].notes)


def test_no_sensor_at_all_says_so():
    setups = make_setups(3, np.random.default_rng(2))
    priors, truth = _run(setups, SensorLog())
    assert np.allclose(priors[0].T_project_scan, np.eye(4))
    for pr in priors[1:]:
        assert not pr.determined.any()
        assert np.all(np.diag(pr.covariance)[:3] >= 1e6 - 1) and np.all(np.diag(pr.covariance)[3:] >= 9.0)
        assert pr.sources == []
    # position defaults to the previous registered pose
    assert np.allclose(priors[2].T_project_scan[:3, 3], truth[1][:3, 3], atol=1e-3)


@pytest.mark.parametrize("missing", ["imu", "mag", "gnss", "baro"])
def test_each_sensor_missing(missing):
    setups = make_setups(5, np.random.default_rng(31), outdoor=True, rtk=True)
    cfg = dict(imu=True, mag=True, gnss=True, baro=True)
    cfg[missing] = False
    log = simulate_sensors(setups, SITE, cfg, np.random.default_rng(4))
    priors, truth = _run(setups, log)
    for i, pr in enumerate(priors[1:], 1):
        assert np.all(np.isfinite(pr.T_project_scan)) and np.all(np.isfinite(pr.covariance))
        d = delta(truth[i], pr.T_project_scan)
        det = pr.determined
        if missing != "imu":
            assert det.all()
            assert np.linalg.norm(d[:3]) < 0.1 and abs(d[5]) < 1 * DEG
        else:
            # RTK + compass + barometer without IMU: roll / pitch are not measured by an inclinometer (the
            # field direction alone holds them to several degrees), so the compass heading (dip 64.5 deg) is
            # too poor to rotate GNSS differences: only the height is known to centimetres
            assert det[2] and pr.sigma[3] > 1 * DEG and pr.sigma[4] > 1 * DEG
            assert not det[0] and not det[1] and not det[5]
            assert abs(d[2]) < 0.1
            assert "imu" not in pr.sources and "gnss_rtk" in pr.sources
        # the honest part: determined errors within 4 sigma
        assert np.all(np.abs(d[det]) <= 4.0 * pr.sigma[det] + 1e-9)


def test_barometer_only_gives_height():
    setups = make_setups(4, np.random.default_rng(41))
    log = simulate_sensors(setups, SITE, dict(imu=False, mag=False, gnss=False, baro=True), np.random.default_rng(1))
    priors, truth = _run(setups, log)
    for i, pr in enumerate(priors[1:], 1):
        assert list(pr.determined) == [False, False, True, False, False, False]
        assert abs(truth[i][2, 3] - pr.T_project_scan[2, 3]) < 4 * pr.sigma[2] and pr.sigma[2] < 1.0


def test_imu_without_site_reference():
    setups = make_setups(6, np.random.default_rng(51))
    log = simulate_sensors(setups, SITE, dict(imu=True, mag=False, gnss=False, baro=False), np.random.default_rng(2))
    priors, truth = _run(setups, log, site=None)
    for i, pr in enumerate(priors[1:], 1):
        d = delta(truth[i], pr.T_project_scan)
        assert pr.determined.all() and np.linalg.norm(d[:3]) < 0.3 and abs(d[5]) < 1 * DEG


def test_bad_values_rejected_with_notes():
    setups = make_setups(3, np.random.default_rng(61), outdoor=True, rtk=True)
    log = simulate_sensors(setups, SITE, None, np.random.default_rng(5))
    pa = Prealigner(None, SITE)
    # corrupt streams: NaN and zero vectors, then samples going back in time
    k = len(log.imu_t) // 2
    log.imu_gyro[k] = np.nan
    log.imu_accel[k + 1] = 0.0
    log.mag_field[10] = 0.0
    log.mag_field[11] = np.nan
    log.pressure_pa[5] = np.nan
    log.gnss_llh[0] = np.nan
    log.gnss_status[1] = GNSS_NO_FIX
    pa.add_log(log)
    pa.add_imu(int(log.imu_t[10]), [0.0, 0.0, 0.0], [0.0, 0.0, 9.8])  # time going backwards
    pa.add_imu(int(log.imu_t[-1]) + 10_000_000, [np.nan, 0, 0], [0, 0, 9.8])
    pa.add_imu(int(log.imu_t[-1]) + 20_000_000, [0, 0, 0], [0, 0, 0])
    pa.add_mag(int(log.mag_t[-1]) + 1, [0.0, 0.0, 0.0])
    pa.add_gnss(int(log.gnss_t[-1]) + 1, [np.nan, 8.0, 100.0], np.eye(3), GNSS_GBAS_FIX)
    pa.add_gnss(int(log.gnss_t[-1]) + 2, [50.0, 8.0, 100.0], np.full((3, 3), np.nan), GNSS_NO_FIX)
    pa.add_pressure(int(log.pressure_t[-1]) + 1, float("nan"))
    pa.add_pressure(int(log.pressure_t[0]), 100000.0)  # backwards
    pr = pa.prior_for_scan(0, setups[0].t_start_ns, setups[0].t_end_ns)
    text = " | ".join(pr.notes)
    for frag in [
        "imu sample rejected: not finite",
        "imu sample rejected: time not increasing",
        "magnetometer sample rejected",
        "gnss sample rejected",
        "barometer sample rejected",
    ]:
        assert frag in text, (frag, text)
    truth = truth_project(setups)
    pa.set_registered_pose(0, truth[0], np.eye(6) * 1e-8)
    pa.set_registered_pose(0, np.full((4, 4), np.nan), np.eye(6))  # rejected, no crash
    pr1 = pa.prior_for_scan(1, setups[1].t_start_ns, setups[1].t_end_ns)
    assert np.all(np.isfinite(pr1.covariance)) and pr1.determined.all()
    assert any("registered pose of scan 0 rejected" in n for n in pr1.notes)
    d = delta(truth[1], pr1.T_project_scan)
    assert np.linalg.norm(d[:3]) < 0.2 and np.all(np.abs(d) <= 4.0 * pr1.sigma)
    # a scan with its end before its start does not crash either
    pr2 = pa.prior_for_scan(2, setups[2].t_start_ns, setups[2].t_start_ns - 5)
    assert any("scan end before its start" in n for n in pr2.notes)


def test_late_registration_reprocesses_and_manual_prior_overrides():
    setups = make_setups(4, np.random.default_rng(71))
    log = simulate_sensors(setups, SITE, dict(gnss=False, baro=False), np.random.default_rng(8))
    truth = truth_project(setups)
    C = np.diag([1e-6] * 3 + [1e-8] * 3)
    in_order, _ = _run(setups, log)
    pa = Prealigner(None, SITE)
    pa.add_log(log)
    pa.prior_for_scan(0, setups[0].t_start_ns, setups[0].t_end_ns)
    pa.set_registered_pose(0, truth[0], C)
    pa.prior_for_scan(1, setups[1].t_start_ns, setups[1].t_end_ns)
    pa.prior_for_scan(2, setups[2].t_start_ns, setups[2].t_end_ns)  # before scan 1 is registered
    pa.set_registered_pose(1, truth[1], C)  # late: scan 2 is re-processed
    pa.set_registered_pose(2, truth[2], C)
    late = pa.prior_for_scan(3, setups[3].t_start_ns, setups[3].t_end_ns)
    assert np.allclose(late.T_project_scan, in_order[3].T_project_scan, atol=1e-9)
    # manual prealignment replaces the sensors' pose for that scan
    T_manual = from_xyz_rpy([1.0, 2.0, 0.0], [0.0, 0.0, 0.3])
    pa.set_manual_prior(3, T_manual, 0.5, [0.1, 0.1, 5.0])
    pa.set_manual_prior(3, T_manual, 0.5, [0.1, 0.1, 5.0])
    pr = pa.prior_for_scan(3, setups[3].t_start_ns, setups[3].t_end_ns)
    assert np.allclose(pr.T_project_scan, T_manual) and "manual" in pr.sources
    assert np.allclose(pr.sigma, np.r_[[0.5] * 3, np.array([0.1, 0.1, 5.0]) * DEG])


def test_streaming_single_samples_match_add_log():
    setups = make_setups(2, np.random.default_rng(81), outdoor=True, rtk=True)
    log = simulate_sensors(setups, SITE, None, np.random.default_rng(9))
    a, _ = _run(setups, log, register=False)
    pa = Prealigner(None, SITE)
    for k in range(len(log.imu_t)):
        pa.add_imu(int(log.imu_t[k]), log.imu_gyro[k], log.imu_accel[k])
    for k in range(len(log.mag_t)):
        pa.add_mag(int(log.mag_t[k]), log.mag_field[k])
    for k in range(len(log.gnss_t)):
        pa.add_gnss(int(log.gnss_t[k]), log.gnss_llh[k], log.gnss_cov[k], int(log.gnss_status[k]))
    for k in range(len(log.pressure_t)):
        pa.add_pressure(int(log.pressure_t[k]), log.pressure_pa[k], log.pressure_var[k])
    b = [pa.prior_for_scan(i, s.t_start_ns, s.t_end_ns) for i, s in enumerate(setups)]
    assert np.allclose(a[1].T_project_scan, b[1].T_project_scan) and np.allclose(a[1].covariance, b[1].covariance)


def test_config_yaml_matches_dataclass_defaults():
    cfg = PrealignmentConfig.from_dict(yaml.safe_load((ROOT / "config" / "prealignment_defaults.yaml").read_text()))
    assert cfg == PrealignmentConfig()
    with pytest.raises(ValueError):
        PrealignmentConfig.from_dict({"no_such_setting": 1})


# ---------------------------------------------------------------------------------------- ENU project frame
def test_enu_frame_first_scan_at_its_gnss_position():
    """project_frame 'enu': the first prior is its GNSS position (RTK noise) and compass heading, in the ENU
    frame of the SiteReference (= the simulator's world frame); later priors chain from the registered
    poses and stay within 5 cm. The prior carries the setup's averaged fix for the block adjustment."""
    setups = make_setups(6, np.random.default_rng(91), outdoor=True, rtk=True)
    log = simulate_sensors(setups, SITE, SENSOR_CONFIGS["IMU + compass + RTK"], np.random.default_rng(9))
    pa = Prealigner(PrealignmentConfig(project_frame="enu"), SITE)
    pa.add_log(log)
    for i, s in enumerate(setups):
        pr = pa.prior_for_scan(i, s.t_start_ns, s.t_end_ns)
        T_true = s.T_world_scanner
        d = delta(T_true, pr.T_project_scan)
        assert pr.frame == "enu" and pr.determined.all()
        assert pr.gnss_enu is not None and pr.gnss_cov.shape == (3, 3)
        assert np.all(np.abs(d) <= 4.0 * pr.sigma + 1e-9), (i, d, pr.sigma)
        if i == 0:
            # position = the averaged fix with its covariance (8 mm / 15 mm), heading = compass (degrees)
            assert np.allclose(pr.T_project_scan[:3, 3], pr.gnss_enu)
            assert np.allclose(pr.covariance[:3, :3], pr.gnss_cov)
            assert np.linalg.norm(d[:2]) < 0.04 and abs(d[2]) < 0.06
            assert 0.5 * DEG < pr.sigma[5] < 5 * DEG and abs(d[5]) < 4 * pr.sigma[5]
            assert "compass" in pr.sources and "gnss_rtk" in pr.sources
        else:
            assert np.linalg.norm(d[:3]) <= 0.05
        pa.set_registered_pose(i, T_true, np.diag(np.r_[[0.002] * 3, [0.005 * DEG] * 3] ** 2))


def test_enu_frame_without_compass_heading_undetermined():
    setups = make_setups(2, np.random.default_rng(92), outdoor=True, rtk=True)
    log = simulate_sensors(setups, SITE, dict(imu=True, mag=False, gnss=True, baro=True), np.random.default_rng(3))
    pa = Prealigner(PrealignmentConfig(project_frame="enu"), SITE)
    pa.add_log(log)
    pr = pa.prior_for_scan(0, setups[0].t_start_ns, setups[0].t_end_ns)
    assert list(pr.determined) == [True, True, True, True, True, False]
    assert np.linalg.norm(pr.T_project_scan[:2, 3] - setups[0].T_world_scanner[:2, 3]) < 0.04


def test_project_frame_auto_and_errors():
    out = make_setups(2, np.random.default_rng(93), outdoor=True, rtk=True)
    ind = make_setups(2, np.random.default_rng(94))
    for setups, site, want in ((out, SITE, "enu"), (out, None, "first_scan"), (ind, SITE, "first_scan")):
        log = simulate_sensors(setups, SITE, SENSOR_CONFIGS["IMU + compass + RTK"], np.random.default_rng(5))
        pa = Prealigner({"project_frame": "auto"}, site)
        pa.add_log(log)
        pr = pa.prior_for_scan(0, setups[0].t_start_ns, setups[0].t_end_ns)
        assert pr.frame == want
        if want == "first_scan":
            assert np.allclose(pr.T_project_scan[:3, 3], 0.0, atol=1e-6)
    with pytest.raises(ValueError, match="SiteReference"):
        Prealigner({"project_frame": "enu"}, None)
    with pytest.raises(ValueError, match="project_frame"):
        PrealignmentConfig.from_dict({"project_frame": "utm"})


def test_registered_pose_given_again_counts_once_and_replays_from_it():
    """The block adjustment hands the same poses again after every solve: the next prior must not
    change (the pose measurement is applied once), and only scans after a changed one are re-processed."""
    setups = make_setups(5, np.random.default_rng(71))
    log = simulate_sensors(setups, SITE, dict(gnss=False, baro=False), np.random.default_rng(8))
    truth = truth_project(setups)
    C = np.diag([1e-4] * 3 + [1e-6] * 3)  # a loose pose: a second measurement would show
    once, again = Prealigner(None, SITE), Prealigner(None, SITE)
    for pa in (once, again):
        pa.add_log(log)
    for i in range(4):
        for pa in (once, again):
            pa.prior_for_scan(i, setups[i].t_start_ns, setups[i].t_end_ns)
        once.set_registered_pose(i, truth[i], C)
        for k in range(i + 1):  # every pose again, as after each adjustment
            again.set_registered_pose(k, truth[k], C)
    a = once.prior_for_scan(4, setups[4].t_start_ns, setups[4].t_end_ns)
    b = again.prior_for_scan(4, setups[4].t_start_ns, setups[4].t_end_ns)
    assert np.allclose(a.T_project_scan, b.T_project_scan, atol=1e-9)
    assert np.allclose(a.covariance, b.covariance, rtol=1e-6, atol=1e-15)
    # a changed pose of scan 3 re-processes scans 3 and 4 only
    calls = []
    orig = once._process
    once._process = lambda rec, notes: (calls.append(rec.index), orig(rec, notes))
    once.set_registered_pose(3, truth[3], C * 0.5)
    once.prior_for_scan(4, setups[4].t_start_ns, setups[4].t_end_ns)
    assert calls == [3, 4]


def test_manual_prior_with_a_zero_quaternion_is_refused_and_the_prior_stays():
    """/tls/manual_prealignment with orientation (0, 0, 0, 0): a clear error, and the scan keeps the prior
    its sensors give (nothing of the bad message enters the filter)."""
    from tls_registration.app.sensor_feed import SensorFeed
    from tls_registration.io import messages as M

    setups = make_setups(2, np.random.default_rng(95))
    log = simulate_sensors(setups, SITE, SENSOR_CONFIGS["IMU + compass"], np.random.default_rng(6))
    ref = Prealigner(None, SITE)
    ref.add_log(log)
    pa = Prealigner(None, SITE)
    pa.add_log(log)
    feed = SensorFeed(pa)
    msg = M.pose_with_covariance_stamped(setups[1].t_start_ns, "scan_0001", np.eye(4), np.eye(6) * 1e-4)
    msg.pose.pose.orientation.w = 0.0
    with pytest.raises(ValueError, match="zero or non-finite quaternion"):
        feed.manual(msg)
    for i in (0, 1):
        a = ref.prior_for_scan(i, setups[i].t_start_ns, setups[i].t_end_ns)
        b = pa.prior_for_scan(i, setups[i].t_start_ns, setups[i].t_end_ns)
        assert np.array_equal(a.T_project_scan, b.T_project_scan) and np.array_equal(a.covariance, b.covariance)
        assert "manual" not in b.sources


def test_roll_pitch_carried_without_a_still_window_is_no_inclination_observation():
    """A setup without a still window (scan ended as the IMU moved) has roll and pitch only carried by the
    gyros from the previous registered pose: the prior says so, and the network does not take them as an
    inclinometer observation (they are the previous pose's tilt again; on interior_200 such priors were
    30-75 mdeg off with 10-14 mdeg sigma)."""
    from tls_registration.app.priors import prior_from_values, prior_values
    from tls_registration.core.network import Network

    setups = make_setups(3, np.random.default_rng(71))
    log = simulate_sensors(setups, SITE, dict(gnss=False, baro=False), np.random.default_rng(8))
    truth = truth_project(setups)
    pa = Prealigner(None, SITE)
    pa.add_log(log)
    C = np.diag([1e-6] * 3 + [1e-8] * 3)
    p0 = pa.prior_for_scan(0, setups[0].t_start_ns, setups[0].t_end_ns)
    pa.set_registered_pose(0, truth[0], C)
    p1 = pa.prior_for_scan(1, setups[1].t_start_ns, setups[1].t_start_ns)  # no still window
    assert p0.roll_pitch_measured is True and "accelerometer" in p0.sources
    assert p1.roll_pitch_measured is False and any("still window too short" in n for n in p1.notes)
    # the flag travels with the prior's status values (prealignment node -> block_adjuster)
    assert prior_from_values(p1.T_project_scan, p1.covariance, prior_values(p1)).roll_pitch_measured is False
    assert prior_from_values(p0.T_project_scan, p0.covariance, prior_values(p0)).roll_pitch_measured is True
    assert prior_from_values(p0.T_project_scan, p0.covariance, {}).roll_pitch_measured is None
    net = Network()
    for i, p in enumerate((p0, p1)):
        net.add_inclination(i, p.T_project_scan, p.covariance, measured=p.roll_pitch_measured)
    assert [o.id for o in net.ba.obs.values() if o.kind == "inclination"] == ["inclination scan_0000"]
    assert net.not_levelled == {1}


def test_a_detached_scan_no_longer_anchors_later_priors():
    """The block adjustment detached scan 1 (its registrations removed as blunders): clear_registered_pose
    re-processes it from its own sensor data, and scan 2's prior is the one it would have had without
    scan 1's registered pose - not one carried from a pose that is no longer in the network."""
    setups = make_setups(3, np.random.default_rng(72))
    log = simulate_sensors(setups, SITE, dict(gnss=False, baro=False), np.random.default_rng(9))
    truth = truth_project(setups)
    C = np.diag([1e-6] * 3 + [1e-8] * 3)

    def run(give_and_clear: bool):
        pa = Prealigner(None, SITE)
        pa.add_log(log)
        pa.prior_for_scan(0, setups[0].t_start_ns, setups[0].t_end_ns)
        pa.set_registered_pose(0, truth[0], C)
        pa.prior_for_scan(1, setups[1].t_start_ns, setups[1].t_end_ns)
        if give_and_clear:
            wrong = truth[1].copy()
            wrong[:3, 3] += [0.3, -0.2, 0.0]
            pa.set_registered_pose(1, wrong, C)
            anchored = pa.prior_for_scan(2, setups[2].t_start_ns, setups[2].t_end_ns).T_project_scan.copy()
            assert pa.clear_registered_pose(1) and not pa.clear_registered_pose(1)
            return pa.prior_for_scan(2, setups[2].t_start_ns, setups[2].t_end_ns), anchored
        return pa.prior_for_scan(2, setups[2].t_start_ns, setups[2].t_end_ns)

    ref = run(False)
    cleared, anchored = run(True)
    assert np.linalg.norm(anchored[:3, 3] - ref.T_project_scan[:3, 3]) > 0.1  # the wrong anchor mattered
    assert np.allclose(cleared.T_project_scan, ref.T_project_scan, atol=1e-9)
    assert np.allclose(cleared.covariance, ref.covariance, atol=1e-12)


def test_registered_pose_feeds_back_what_the_filter_does_not_know():
    """A registered (adjusted) pose is a measurement of the pose less this scan's own inclination (the
    prior's roll and pitch, which the adjustment took as an observation): a registered tilt whose
    information is just that inclination's moves nothing, while position and heading follow the
    registered pose; a registered tilt much tighter than the inclination (the registrations determine
    it) is taken up.  With ``registered_tilt_feedback`` the adjusted tilt is always taken as given."""
    setups = make_setups(3, np.random.default_rng(72))
    log = simulate_sensors(setups, SITE, dict(gnss=False, baro=False), np.random.default_rng(9))
    truth = truth_project(setups)

    def run(tilt_feedback, T1, tilt_var=None):
        pa = Prealigner(PrealignmentConfig(registered_tilt_feedback=tilt_feedback), SITE)
        pa.add_log(log)
        pa.prior_for_scan(0, setups[0].t_start_ns, setups[0].t_end_ns)
        pa.set_registered_pose(0, truth[0], np.diag([1e-6] * 3 + [1e-10] * 3))
        p1 = pa.prior_for_scan(1, setups[1].t_start_ns, setups[1].t_end_ns)
        var = 0.5 * (p1.covariance[3, 3] + p1.covariance[4, 4]) if tilt_var is None else tilt_var
        C = np.diag([1e-6] * 3 + [var, var, 1e-10])
        pa.set_registered_pose(1, T1, C)
        pr = pa.prior_for_scan(2, setups[2].t_start_ns, setups[2].t_end_ns)
        assert pr.relative_to == 1
        return pr.T_project_scan, pr.T_project_scan @ np.linalg.inv(
            pr.T_relative
        )  # scan 2, the scan-1 pose it is relative to

    shift = from_xyz_rpy([0.3, -0.2, 0.0], [0.0, 0.0, 0.5 * DEG])  # position and heading
    tilt = from_xyz_rpy([0.0, 0.0, 0.0], [0.05 * DEG, 0.0, 0.0])  # 50 mdeg of roll (project frame)
    for fb in (True, False):
        T2, _ = run(fb, truth[1])
        T2s, _ = run(fb, shift @ truth[1])
        d = delta(T2s, shift @ T2)  # scan 2 moves with scan 1
        # (0.36 m off the prior is a reset of the pose: the biases learn nothing from it, as they do from
        # the true pose, so the two carries differ by a few cm more than the 5 cm of a measurement)
        assert abs(d[5]) < 0.1 * DEG and np.linalg.norm(d[:3]) < 0.1, d
    # the registered tilt carries no more than the scan's own inclination: nothing of it is taken
    _, P1 = run(False, truth[1])
    _, P1t = run(False, tilt @ truth[1])
    assert abs(delta(P1t, P1)[3]) / DEG < 0.005
    # ... but taken as given with registered_tilt_feedback
    _, P1 = run(True, truth[1])
    _, P1t = run(True, tilt @ truth[1])
    assert abs(delta(P1t, P1)[3]) / DEG > 0.02
    # a registered tilt the registrations determine far better than the inclination is taken up
    _, P1 = run(False, truth[1], tilt_var=(0.0005 * DEG) ** 2)
    _, P1t = run(False, tilt @ truth[1], tilt_var=(0.0005 * DEG) ** 2)
    assert abs(delta(P1t, P1)[3]) / DEG > 0.04
