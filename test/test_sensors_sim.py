"""Simulator sensor models: determinism, REP 145 conventions, error magnitudes of the guide's Table 1."""

from __future__ import annotations

import numpy as np

from tls_registration.core import geodesy
from tls_registration.core.sensors import GNSS_FIX, GNSS_GBAS_FIX, SiteReference
from tls_registration.core.transforms import exp_so3, from_xyz_rpy, rpy_of
from tls_registration.sim.sensors import simulate_sensors
from tls_registration.sim.setups import Setup

SITE = SiteReference()
DEG = np.pi / 180.0
NOISE_FREE = dict(
    gyro_arw_deg_sqrt_h=0,
    gyro_bias_sigma_deg_s=0,
    gyro_bias_rw_deg_h_sqrt_h=0,
    gyro_scale_sigma=0,
    accel_vrw_m_s_sqrt_h=0,
    accel_bias_sigma_m_s2=0,
    accel_bias_rw_m_s2_sqrt_s=0,
    earth_rate=False,
)


def _setups(n=4, sky=(False, True, True, False), rtk=(False, True, False, False)):
    out, t = [], 0
    for i in range(n):
        out.append(
            Setup(
                from_xyz_rpy([6.0 * i, 2.0 * (i % 2), 0.3 * i], [0.01, -0.02, 0.7 * i]),
                t,
                t + int(20e9),
                sky_open=sky[i % len(sky)],
                rtk=rtk[i % len(rtk)],
                mag_disturbance_T=(5e-6, 0.0, 0.0) if i == 3 else (0.0, 0.0, 0.0),
            )
        )
        t += int(38e9)
    return out


def _strapdown(log, T0, g, t0, t1):
    R, p, v = T0[:3, :3].copy(), T0[:3, 3].copy(), np.zeros(3)
    i0, i1 = np.searchsorted(log.imu_t, [t0, t1])
    dt = 0.01
    for k in range(i0, i1):
        Rm = R @ exp_so3(log.imu_gyro[k] * dt / 2)
        a = Rm @ log.imu_accel[k] - np.array([0.0, 0.0, g])
        p, v, R = p + v * dt + 0.5 * a * dt * dt, v + a * dt, R @ exp_so3(log.imu_gyro[k] * dt)
    return R, p


def test_deterministic_and_rates():
    s = _setups()
    a = simulate_sensors(s, SITE, None, np.random.default_rng(1))
    b = simulate_sensors(s, SITE, None, np.random.default_rng(1))
    assert np.array_equal(a.imu_gyro, b.imu_gyro) and np.array_equal(a.gnss_llh, b.gnss_llh)
    assert np.allclose(np.diff(a.imu_t), 1e7) and np.allclose(np.diff(a.mag_t), 1e8)
    assert a.imu_t[0] == s[0].t_start_ns - int(3e9) and a.imu_t[-1] <= s[-1].t_end_ns


def test_noise_free_imu_reproduces_the_path():
    s = _setups()
    log = simulate_sensors(s, SITE, NOISE_FREE, np.random.default_rng(2))
    g = geodesy.normal_gravity(SITE.lat_deg, SITE.h_m)
    R, p = _strapdown(log, s[0].T_world_scanner, g, s[0].t_end_ns, s[-1].t_start_ns)
    assert np.linalg.norm(p - s[-1].T_world_scanner[:3, 3]) < 1e-3
    assert (
        np.degrees(
            np.linalg.norm(
                rpy_of(
                    np.block(
                        [[R.T @ s[-1].T_world_scanner[:3, :3], np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]
                    )
                )
            )
        )
        < 1e-6
    )


def test_levelling_and_free_inertial_drift_match_table_1():
    s = _setups()
    g = geodesy.normal_gravity(SITE.lat_deg, SITE.h_m)
    drifts, tilts = [], []
    for seed in range(6):
        log = simulate_sensors(s, SITE, None, np.random.default_rng(seed))
        m = (log.imu_t >= s[1].t_start_ns) & (log.imu_t <= s[1].t_end_ns)
        f = log.imu_accel[m].mean(axis=0)
        f_w = s[1].T_world_scanner[:3, :3] @ f
        tilts.append(np.degrees(np.arctan2(np.hypot(f_w[0], f_w[1]), f_w[2])))
        # free inertial over one carry (15 s) from the true start state, gyro bias removed at rest
        rest = (log.imu_t >= s[0].t_start_ns) & (log.imu_t <= s[0].t_end_ns)
        log.imu_gyro = log.imu_gyro - log.imu_gyro[rest].mean(axis=0)
        R, p = _strapdown(log, s[0].T_world_scanner, g, s[0].t_end_ns, s[1].t_start_ns - int(3e9))
        drifts.append(np.linalg.norm(p - s[1].T_world_scanner[:3, 3]))
    assert np.max(tilts) < 0.02  # ~0.01 deg levelling
    assert 0.02 < np.median(drifts) < 1.0  # decimetres after 15 s (Table 1: ~30 cm)


def test_gnss_only_outdoors_with_status_and_sigma():
    s = _setups(8)
    log = simulate_sensors(s, SITE, None, np.random.default_rng(3))
    ref = (SITE.lat_deg, SITE.lon_deg, SITE.h_m)
    enu = geodesy.llh_to_enu(log.gnss_llh, ref)
    for st in s:
        m = (log.gnss_t >= st.t_start_ns - int(3e9)) & (log.gnss_t <= st.t_end_ns)
        if not st.sky_open:
            assert not m.any()
            continue
        assert m.sum() >= 20
        err = np.linalg.norm(enu[m].mean(axis=0)[:2] - st.T_world_scanner[:2, 3])
        if st.rtk:
            assert set(log.gnss_status[m]) == {GNSS_GBAS_FIX} and err < 0.05
            assert np.allclose(np.sqrt(log.gnss_cov[m][:, 0, 0]), 0.008)
        else:
            assert set(log.gnss_status[m]) == {GNSS_FIX} and err < 15.0


def test_magnetometer_and_barometer():
    s = _setups()
    log = simulate_sensors(s, SITE, None, np.random.default_rng(4))
    mags = np.linalg.norm(log.mag_field, axis=1)
    at = lambda k, t: (t >= s[k].t_start_ns) & (t <= s[k].t_end_ns)  # noqa: E731
    assert abs(mags[at(0, log.mag_t)].mean() - SITE.mag_total_T) < 1.5e-6
    # field direction in the world frame: dip and declination of the site
    m_w = s[1].T_world_scanner[:3, :3] @ log.mag_field[at(1, log.mag_t)].mean(axis=0)
    assert abs(np.degrees(np.arctan2(-m_w[2], np.hypot(m_w[0], m_w[1]))) - SITE.mag_dip_deg) < 1.5
    assert abs(np.degrees(np.arctan2(m_w[0], m_w[1])) - SITE.mag_declination_deg) < 3.0
    # steel at setup 3 pulls the heading
    m3 = s[3].T_world_scanner[:3, :3] @ log.mag_field[at(3, log.mag_t)].mean(axis=0)
    assert abs(np.degrees(np.arctan2(m3[0], m3[1])) - SITE.mag_declination_deg) > 8.0
    # barometer: height difference of setups 0 and 3 (0.9 m) within ~1 m
    h = geodesy.height_from_pressure(log.pressure_pa, SITE.sea_level_pa)
    dh = h[at(3, log.pressure_t)].mean() - h[at(0, log.pressure_t)].mean()
    assert abs(dh - 0.9) < 1.0
    assert np.all(log.pressure_var > 0)


def test_sensors_can_be_switched_off_and_geodesy_round_trip():
    log = simulate_sensors(
        _setups(), SITE, dict(imu=False, mag=False, gnss=False, baro=False), np.random.default_rng(5)
    )
    assert len(log.imu_t) == len(log.mag_t) == len(log.gnss_t) == len(log.pressure_t) == 0
    ref = (SITE.lat_deg, SITE.lon_deg, SITE.h_m)
    enu = np.array([[123.4, -56.7, 8.9], [0.0, 0.0, 0.0]])
    assert np.allclose(geodesy.llh_to_enu(geodesy.enu_to_llh(enu, ref), ref), enu, atol=1e-6)
    assert abs(geodesy.height_from_pressure(geodesy.pressure_from_height(250.0)) - 250.0) < 1e-9


def test_sensor_profiles_rate_change_biases_and_random_draws():
    """The issue-23 profile: 100 Hz while carried, 10 Hz while set up, the fixed 3 mg turn-on bias in the
    still accelerometer; random profiles are deterministic and stay within the issue's ranges; unknown
    profile names are refused with the choices."""
    from tls_registration.sim.sensor_profiles import MG, PROFILE_NAMES, random_profile, sensor_profile

    s = _setups(sky=(False,), rtk=(False,))
    prof = sensor_profile("issue23")
    log = simulate_sensors(s, SITE, dict(prof, gyro_arw_deg_sqrt_h=0, accel_vrw_m_s_sqrt_h=0), np.random.default_rng(4))
    dt = np.diff(log.imu_t) * 1e-9
    still = (log.imu_t[:-1] > s[1].t_start_ns) & (log.imu_t[:-1] < s[1].t_end_ns)
    carried = (log.imu_t[:-1] > s[0].t_end_ns + int(1e9)) & (log.imu_t[:-1] < s[0].t_end_ns + int(5e9))
    assert np.allclose(dt[still], 0.1) and np.allclose(dt[carried], 0.01)
    f = log.imu_accel[1:][still].mean(axis=0)
    g = geodesy.normal_gravity(SITE.lat_deg, SITE.h_m)
    f_true = s[1].T_world_scanner[:3, :3].T @ [0.0, 0.0, g]
    assert abs(np.linalg.norm(f - f_true) / MG - 3.0) < 0.2
    assert log.gnss_t.size == 0
    a, b = random_profile(5), random_profile(5)
    assert a == b
    for k in range(30):
        p = random_profile(k)
        assert 10.0 <= p["imu_rate_hz"] <= 400.0
        assert np.linalg.norm(p["accel_bias_m_s2"]) <= 5.0 * MG + 1e-12
        assert np.linalg.norm(p["gyro_bias_deg_s"]) <= 0.05 + 1e-12
        assert p["gnss_mode"] in ("off", "standalone", "rtk")
    try:
        sensor_profile("nope")
    except ValueError as e:
        assert all(n in str(e) for n in PROFILE_NAMES)
    else:
        raise AssertionError("unknown profile accepted")


def test_default_profile_draws_the_streams_of_the_default_model():
    """The default profile is the empty one: the same streams, sample for sample, as no configuration."""
    from tls_registration.sim.sensor_profiles import sensor_profile

    s = _setups()
    a = simulate_sensors(s, SITE, None, np.random.default_rng(6))
    b = simulate_sensors(s, SITE, sensor_profile("default") or None, np.random.default_rng(6))
    c = simulate_sensors(s, SITE, dict(imu_still_rate_hz=None, imu_gaps=0, gnss_mode="scene"), np.random.default_rng(6))
    for x in (b, c):
        for f in ("imu_t", "imu_gyro", "imu_accel", "mag_field", "gnss_llh", "pressure_pa"):
            assert np.array_equal(getattr(a, f), getattr(x, f)), f
