"""Sensor models of the simulator: IMU, magnetometer, GNSS and barometer along a campaign's timeline.

The scanner stands still during each setup's ``[t_start_ns, t_end_ns]`` and ``settle_s`` before it; in
between it is carried along a smooth path: minimum-jerk position and orientation between the two setup
poses, a lift of the tripod, a walking bob, a yaw swing of the operator and a tilt of the carried
scanner, all vanishing with their first two derivatives at both ends.

Error models (defaults in :data:`DEFAULT_SENSOR_CONFIG`, chosen for the MEMS IMU and sensors built into a
current terrestrial scanner and matching the guide's Table 1):

* gyro: true rate incl. earth rotation + per-campaign bias (0.05 deg/s, 1 sigma per axis) + bias random
  walk (rate random walk 10 deg/h/sqrt(h)) + white noise (ARW 0.15 deg/sqrt(h)) + scale factor (0.1 %).
* accelerometer: specific force (REP 145: incl. gravity, +g on z when level and still) + per-campaign
  bias 1 mm/s^2 (0.1 mg, the residual after the scanner's compensator calibration, which gives the
  guide's ~0.01 deg levelling) + bias random walk 2e-5 m/s^2/sqrt(s) + white noise (VRW 0.06 m/s/sqrt(h)).
  Free-inertial drift of this IMU over a 15 s carry is a few decimetres (Table 1: ~30 cm for 10-20 s);
  zero-velocity updates at arrival bring it down to centimetres.
* magnetometer: (I + soft iron) R^T (B_site + B_disturbance) + hard iron + white noise; residual hard
  iron 0.3 uT and soft iron 0.5 % after calibration (~1 deg heading), plus the setup's steel disturbance
  while the scanner stands at that setup.
* GNSS (only while standing at setups with ``sky_open``): RTK 8 mm horizontal / 15 mm vertical (1 sigma,
  status GBAS) or standalone 2.5 m / 5 m (status FIX). 90 % of the variance is a per-setup constant
  (multipath, time-correlated), 10 % is white per epoch; the reported covariance is the total.
* barometer: standard-atmosphere pressure of the true height + white noise of 0.1 m equivalent per
  sample + a drift random walk of 1 m/sqrt(h) (weather).

Sensor profiles (all off by default, so the default streams are those of the model above, draw for draw;
:mod:`tls_registration.sim.sensor_profiles` names and draws combinations of them):

* ``imu_still_rate_hz``: the IMU rate while the scanner stands (the carry keeps ``imu_rate_hz``; a rate
  change at every departure and arrival), ``accel_bias_m_s2`` / ``gyro_bias_deg_s``: the turn-on biases as
  fixed body-frame vectors (instead of the normal draw), ``imu_gaps``: the number of IMU drop-outs of
  ``imu_gap_s`` (min, max) seconds at random times, ``imu_jitter_s``: white timestamp jitter (the sample
  is taken at the true time, stamped off by it), ``imu_reorder_fraction``: the share of samples
  delivered after their successor (swapped in the log's order, stamps unchanged);
* ``mag_disturbed_fraction``: the share of setups with an extra steel disturbance of
  ``mag_disturbance_T`` (min, max) tesla in a random direction (on top of the setup's own);
* ``gnss_mode``: ``scene`` (the setups' flags), ``off``, ``standalone`` or ``rtk`` (every open-sky setup).

Everything is deterministic for a given ``rng``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from tls_registration.core import geodesy
from tls_registration.core.sensors import GNSS_FIX, GNSS_GBAS_FIX, SensorLog, SiteReference
from tls_registration.sim.setups import Setup

__all__ = ["DEFAULT_SENSOR_CONFIG", "simulate_sensors", "carry_trajectory"]

DEG = np.pi / 180.0

DEFAULT_SENSOR_CONFIG: dict = {
    # which sensors exist
    "imu": True,
    "mag": True,
    "gnss": True,
    "baro": True,
    # rates
    "imu_rate_hz": 100.0,
    "mag_rate_hz": 10.0,
    "gnss_rate_hz": 1.0,
    "baro_rate_hz": 10.0,
    # carry path
    "settle_s": 3.0,  # at rest before each scan starts
    "lift_m": 0.25,  # tripod lifted while carried
    "walk_bob_m": 0.01,  # vertical bob of the steps
    "step_hz": 1.8,
    "yaw_swing_deg": 15.0,  # the operator's swing about the vertical (random sign)
    "carry_tilt_deg": 10.0,  # the scanner tilts while carried (random sign / axis)
    # gyro
    "gyro_arw_deg_sqrt_h": 0.15,
    "gyro_bias_sigma_deg_s": 0.05,
    "gyro_bias_rw_deg_h_sqrt_h": 10.0,
    "gyro_scale_sigma": 1e-3,
    "earth_rate": True,
    # accelerometer
    "accel_vrw_m_s_sqrt_h": 0.06,
    "accel_bias_sigma_m_s2": 1.0e-3,
    "accel_bias_rw_m_s2_sqrt_s": 2.0e-5,
    # magnetometer
    "mag_noise_T": 0.1e-6,
    "hard_iron_sigma_T": 0.3e-6,
    "soft_iron_sigma": 5e-3,
    # GNSS
    "rtk_sigma_h_m": 0.008,
    "rtk_sigma_v_m": 0.015,
    "standalone_sigma_h_m": 2.5,
    "standalone_sigma_v_m": 5.0,
    "gnss_setup_fraction": 0.9,  # share of the variance that is constant during a setup
    # barometer
    "baro_noise_m": 0.1,
    "baro_drift_m_sqrt_h": 1.0,
    # sensor profiles (see the module docstring; None / 0 / 'scene' = off)
    "imu_still_rate_hz": None,
    "accel_bias_m_s2": None,
    "gyro_bias_deg_s": None,
    "imu_gaps": 0,
    "imu_gap_s": (0.3, 2.0),
    "imu_jitter_s": 0.0,
    "imu_reorder_fraction": 0.0,
    "mag_disturbed_fraction": 0.0,
    "mag_disturbance_T": (2e-6, 10e-6),
    "gnss_mode": "scene",
}

GNSS_MODES = ("scene", "off", "standalone", "rtk")


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 0 -> 1, clipped to [0, 1] (rounding gave 1 + 1e-15, which Slerp refuses)."""
    return np.clip(tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2), 0.0, 1.0)


def _bump(tau: np.ndarray) -> np.ndarray:
    """Smooth bump 0 -> 1 -> 0 with zero first and second derivatives at both ends."""
    return 64.0 * tau**3 * (1.0 - tau) ** 3


def _bump_dd(tau: np.ndarray) -> np.ndarray:
    """Second derivative of :func:`_bump` with respect to tau."""
    # with u = tau - tau^2: d2/dtau2 [64 u^3] = 64 (6 u (1 - 2 tau)^2 - 6 u^2)
    u = tau - tau**2
    return 64.0 * (6.0 * u * (1.0 - 2.0 * tau) ** 2 - 6.0 * u**2)


def carry_trajectory(
    T0: np.ndarray, T1: np.ndarray, t: np.ndarray, duration_s: float, params: dict
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World pose along a carry from ``T0`` to ``T1`` at times ``t`` (s since departure, 0..duration).

    Returns rotations (N, 3, 3), positions (N, 3) and accelerations (N, 3) in the world frame.
    ``params`` holds lift_m, walk_bob_m, step_hz, yaw_swing (rad, signed), tilt (rad), tilt_axis (3,).
    """
    D = float(duration_s)
    tau = np.clip(t / D, 0.0, 1.0)
    s = _min_jerk(tau)
    s_dd = (60.0 * tau - 180.0 * tau**2 + 120.0 * tau**3) / D**2
    p0, p1 = T0[:3, 3], T1[:3, 3]
    dp = p1 - p0
    env = _bump(tau)
    env_dd = _bump_dd(tau) / D**2
    w = 2.0 * np.pi * params["step_hz"]
    bob = params["walk_bob_m"]
    lift = params["lift_m"]
    pos = p0 + s[:, None] * dp
    pos[:, 2] += lift * env + bob * env * np.sin(w * t)
    acc = s_dd[:, None] * dp
    # d2/dt2 [env * sin(wt)] = env'' sin + 2 env' w cos - env w^2 sin
    env_d = 64.0 * 3.0 * (tau - tau**2) ** 2 * (1.0 - 2.0 * tau) / D
    acc[:, 2] += lift * env_dd + bob * (
        env_dd * np.sin(w * t) + 2.0 * env_d * w * np.cos(w * t) - env * w**2 * np.sin(w * t)
    )
    # orientation: geodesic interpolation, yaw swing about world z, tilt about a body axis
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    R_path = slerp(s)
    swing = Rotation.from_rotvec(np.outer(params["yaw_swing"] * env * np.sin(np.pi * tau), [0.0, 0.0, 1.0]))
    tilt = Rotation.from_rotvec(np.outer(params["tilt"] * env, params["tilt_axis"]))
    R = (swing * R_path * tilt).as_matrix()
    return R, pos, acc


def _rates_from_rotations(R: np.ndarray, dt) -> np.ndarray:
    """Body-frame angular rate that takes R[k] exactly into R[k+1] over dt (a scalar, or the (N-1,)
    sample intervals; last one repeated)."""
    dt = dt if np.isscalar(dt) else np.asarray(dt, float)[:, None]
    inc = Rotation.from_matrix(np.einsum("nji,njk->nik", R[:-1], R[1:])).as_rotvec() / dt
    return np.vstack([inc, inc[-1:] if len(inc) else np.zeros((1, 3))])


def _imu_times(cfg: dict, t_begin: int, t_finish: int, carries: list[dict]) -> np.ndarray:
    """The IMU's sample times: ``imu_rate_hz`` throughout, or (``imu_still_rate_hz``) that rate while
    standing and ``imu_rate_hz`` while carried (from each departure to its arrival)."""
    step = int(round(1e9 / cfg["imu_rate_hz"]))
    if not cfg["imu_still_rate_hz"]:
        return np.arange(t_begin, t_finish, step, dtype=np.int64)
    still = int(round(1e9 / cfg["imu_still_rate_hz"]))
    parts, t = [], t_begin
    for c in carries:
        parts.append(np.arange(t, c["t0"], still, dtype=np.int64))
        parts.append(np.arange(c["t0"], c["t1"], step, dtype=np.int64))
        t = c["t1"]
    parts.append(np.arange(t, t_finish, still, dtype=np.int64))
    return np.concatenate(parts)


def _imu_delivery(cfg: dict, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """What the driver delivers of the samples taken at ``t``: (stamps, index of the sample) after the
    gaps (drop-outs), the timestamp jitter and the reordering of the profile (none by default)."""
    keep = np.ones(len(t), bool)
    lo, hi = cfg["imu_gap_s"]
    for _ in range(int(cfg["imu_gaps"])):
        t0 = rng.uniform(t[0], t[-1])
        keep &= ~((t >= t0) & (t < t0 + rng.uniform(lo, hi) * 1e9))
    idx = np.flatnonzero(keep)
    stamps = t[idx].copy()
    if cfg["imu_jitter_s"] > 0:
        stamps = stamps + np.round(rng.normal(0.0, cfg["imu_jitter_s"] * 1e9, len(stamps))).astype(np.int64)
        # a stamp never jumps over its neighbours' true times (jitter, not reordering)
        stamps = np.maximum.accumulate(stamps)
        stamps[1:] = np.maximum(stamps[1:], stamps[:-1] + 1)
    if cfg["imu_reorder_fraction"] > 0 and len(idx) > 2:
        sw = np.flatnonzero(rng.random(len(idx) - 1) < cfg["imu_reorder_fraction"])
        sw = sw[np.r_[True, np.diff(sw) > 1]] if len(sw) else sw  # no sample swapped twice
        order = np.arange(len(idx))
        order[sw], order[sw + 1] = sw + 1, sw
        idx, stamps = idx[order], stamps[order]
    return stamps, idx


def _random_walk(rng: np.random.Generator, n: int, sigma_step: float, dims: int = 3) -> np.ndarray:
    return np.cumsum(rng.normal(0.0, sigma_step, size=(n, dims)), axis=0)


def simulate_sensors(
    setups: list[Setup], site: SiteReference, config: dict | None, rng: np.random.Generator
) -> SensorLog:
    """Sensor streams for a campaign (see the module docstring for the models and defaults).

    The timeline runs from ``settle_s`` before the first setup's start to the last setup's end. Each
    carry starts at ``setups[i].t_end_ns`` and arrives ``settle_s`` before ``setups[i+1].t_start_ns``.
    The sensors draw from ``rng`` in a fixed order (carries, IMU, magnetometer, GNSS, barometer), so a
    campaign is the same draw for draw for a given generator.
    """
    cfg = dict(DEFAULT_SENSOR_CONFIG)
    if config:
        cfg.update(config)
    log = SensorLog()
    if not setups:
        return log
    settle_ns = int(cfg["settle_s"] * 1e9)
    t_begin = int(setups[0].t_start_ns) - settle_ns
    t_finish = int(setups[-1].t_end_ns)
    for a, b in zip(setups[:-1], setups[1:]):
        if b.t_start_ns <= a.t_end_ns:
            raise ValueError("setups must be time-ordered and non-overlapping")
    carries = _plan_carries(setups, cfg, settle_ns, rng)

    def truth(t_ns: np.ndarray):
        return _truth(setups, carries, settle_ns, t_ns)

    g = geodesy.normal_gravity(site.lat_deg, site.h_m)
    w_ie = geodesy.earth_rate_enu(site.lat_deg) if cfg["earth_rate"] else np.zeros(3)
    if cfg["imu"]:
        _simulate_imu(log, cfg, t_begin, t_finish, carries, truth, g, w_ie, rng)
    if cfg["mag"]:
        _simulate_mag(log, cfg, setups, site, t_begin, t_finish, truth, rng)
    if cfg["gnss_mode"] not in GNSS_MODES:
        raise ValueError(f"gnss_mode {cfg['gnss_mode']!r}: one of {', '.join(GNSS_MODES)}")
    if cfg["gnss"] and cfg["gnss_mode"] != "off":
        _simulate_gnss(log, cfg, setups, site, settle_ns, rng)
    if cfg["baro"]:
        _simulate_baro(log, cfg, site, t_begin, t_finish, truth, rng)
    return log


def _plan_carries(setups: list[Setup], cfg: dict, settle_ns: int, rng: np.random.Generator) -> list[dict]:
    """The carries between consecutive setups, planned once so that every sensor sees the same path: each
    from the setup's end to ``settle_s`` before the next one's start (at most 70 % of the gap), with its
    yaw swing's sign, the tilt's size and its horizontal axis drawn."""
    carries = []
    for i in range(len(setups) - 1):
        t0 = int(setups[i].t_end_ns)
        gap = int(setups[i + 1].t_start_ns) - t0
        dur = gap - settle_ns if gap - settle_ns > 0.3 * gap else 0.7 * gap
        axis = rng.normal(size=3)
        axis[2] = 0.0
        axis /= max(np.linalg.norm(axis), 1e-9)
        carries.append(
            dict(
                t0=t0,
                t1=t0 + int(dur),
                dur=dur * 1e-9,
                i=i,
                params=dict(
                    lift_m=cfg["lift_m"],
                    walk_bob_m=cfg["walk_bob_m"],
                    step_hz=cfg["step_hz"],
                    yaw_swing=cfg["yaw_swing_deg"] * DEG * rng.choice([-1.0, 1.0]),
                    tilt=cfg["carry_tilt_deg"] * DEG * rng.uniform(0.3, 1.0),
                    tilt_axis=axis,
                ),
            )
        )
    return carries


def _truth(setups: list[Setup], carries: list[dict], settle_ns: int, t_ns: np.ndarray):
    """World rotation, position, acceleration at integer-ns times; index of the setup being at (-1 while
    carried): at rest at the next setup before its start (the last after its end), on the carry's
    trajectory while carried, at rest at the arrival's setup between arrival and its settle window."""
    n = len(t_ns)
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    a = np.zeros((n, 3))
    at_setup = np.full(n, -1)
    # default: rest at the setup that is next (before its start) or last (after its end)
    starts = np.array([s.t_start_ns for s in setups])
    nxt = np.clip(np.searchsorted(starts - settle_ns, t_ns, side="right") - 1, 0, len(setups) - 1)
    for k in range(len(setups)):
        m = nxt == k
        R[m] = setups[k].T_world_scanner[:3, :3]
        p[m] = setups[k].T_world_scanner[:3, 3]
        at_setup[m] = k
    for c in carries:
        m = (t_ns >= c["t0"]) & (t_ns < c["t1"])
        if not np.any(m):
            continue
        tt = (t_ns[m] - c["t0"]) * 1e-9
        Rc, pc, ac = carry_trajectory(
            setups[c["i"]].T_world_scanner, setups[c["i"] + 1].T_world_scanner, tt, c["dur"], c["params"]
        )
        R[m], p[m], a[m] = Rc, pc, ac
        at_setup[m] = -1
    # rest between arrival and the settle window of the next setup
    for c in carries:
        m = (t_ns >= c["t1"]) & (t_ns < setups[c["i"] + 1].t_start_ns - settle_ns)
        R[m] = setups[c["i"] + 1].T_world_scanner[:3, :3]
        p[m] = setups[c["i"] + 1].T_world_scanner[:3, 3]
        at_setup[m] = c["i"] + 1
    return R, p, a, at_setup


def _simulate_imu(log: SensorLog, cfg: dict, t_begin: int, t_finish: int, carries, truth, g: float, w_ie, rng) -> None:
    """The IMU stream: gyro = (1 + s) w_true + bias (turn-on + random walk) + white noise (s the drawn
    scale factor error), accel = the specific force at the sample interval's middle + bias (turn-on +
    random walk) + white noise, the noise densities scaled by each sample's interval; then the profile's
    drop-outs, jitter and reordering."""
    t = _imu_times(cfg, t_begin, t_finish, carries)
    n = len(t)
    if cfg["imu_still_rate_hz"]:
        dt = np.diff(t, append=t[-1] + int(round(1e9 / cfg["imu_still_rate_hz"]))) * 1e-9  # (n,) intervals
        half = np.round(dt * 0.5e9).astype(np.int64)
        dt_col = dt[:, None]
    else:
        dt = 1.0 / cfg["imu_rate_hz"]
        half = int(round(dt * 0.5e9))
        dt_col = dt
    R, p, a, _ = truth(t)
    R_mid, _, a_mid, _ = truth(t + half)
    w_true = _rates_from_rotations(R, dt if np.isscalar(dt) else dt[:-1]) + np.einsum("nji,j->ni", R, w_ie)
    f_true = np.einsum("nji,nj->ni", R_mid, a_mid + np.array([0.0, 0.0, g]))
    arw = cfg["gyro_arw_deg_sqrt_h"] * DEG / 60.0  # rad/sqrt(s)
    rrw = cfg["gyro_bias_rw_deg_h_sqrt_h"] * DEG / 3600.0 / 60.0  # rad/s/sqrt(s)
    scale = 1.0 + rng.normal(0.0, cfg["gyro_scale_sigma"], 3)
    bg0 = rng.normal(0.0, cfg["gyro_bias_sigma_deg_s"] * DEG, 3)
    if cfg["gyro_bias_deg_s"] is not None:
        bg0 = np.asarray(cfg["gyro_bias_deg_s"], float) * DEG
    bg = bg0 + _random_walk(rng, n, rrw * np.sqrt(dt_col))
    gyro = w_true * scale + bg + rng.normal(0.0, arw / np.sqrt(dt_col), (n, 3))
    vrw = cfg["accel_vrw_m_s_sqrt_h"] / 60.0
    ba0 = rng.normal(0.0, cfg["accel_bias_sigma_m_s2"], 3)
    if cfg["accel_bias_m_s2"] is not None:
        ba0 = np.asarray(cfg["accel_bias_m_s2"], float)
    ba = ba0 + _random_walk(rng, n, cfg["accel_bias_rw_m_s2_sqrt_s"] * np.sqrt(dt_col))
    accel = f_true + ba + rng.normal(0.0, vrw / np.sqrt(dt_col), (n, 3))
    if cfg["imu_gaps"] or cfg["imu_jitter_s"] > 0 or cfg["imu_reorder_fraction"] > 0:
        t, k = _imu_delivery(cfg, t, rng)
        gyro, accel = gyro[k], accel[k]
    log.imu_t, log.imu_gyro, log.imu_accel = t, gyro, accel


def _simulate_mag(
    log: SensorLog, cfg: dict, setups, site: SiteReference, t_begin: int, t_finish: int, truth, rng
) -> None:
    """The magnetometer stream: (I + soft iron) R^T (B_site + B_disturbance) + hard iron + white noise, the
    setup's steel disturbance (and the profile's extra one) while the scanner stands at that setup."""
    t = np.arange(t_begin, t_finish, int(round(1e9 / cfg["mag_rate_hz"])), dtype=np.int64)
    R, _, _, at = truth(t)
    dip, dec = site.mag_dip_deg * DEG, site.mag_declination_deg * DEG
    B = site.mag_total_T * np.array([np.cos(dip) * np.sin(dec), np.cos(dip) * np.cos(dec), -np.sin(dip)])
    Bw = np.tile(B, (len(t), 1))
    extra = np.zeros((len(setups), 3))
    if cfg["mag_disturbed_fraction"] > 0:
        lo, hi = cfg["mag_disturbance_T"]
        for k in np.flatnonzero(rng.random(len(setups)) < cfg["mag_disturbed_fraction"]):
            d = rng.normal(size=3)
            extra[k] = d / np.linalg.norm(d) * rng.uniform(lo, hi)
    for k, s in enumerate(setups):
        Bw[at == k] += np.asarray(s.mag_disturbance_T, float) + extra[k]
    S = rng.normal(0.0, cfg["soft_iron_sigma"], (3, 3))
    S = 0.5 * (S + S.T)
    hard = rng.normal(0.0, cfg["hard_iron_sigma_T"], 3)
    body = np.einsum("nji,nj->ni", R, Bw)
    log.mag_t = t
    log.mag_field = body @ (np.eye(3) + S).T + hard + rng.normal(0.0, cfg["mag_noise_T"], (len(t), 3))


def _simulate_gnss(log: SensorLog, cfg: dict, setups, site: SiteReference, settle_ns: int, rng) -> None:
    """The GNSS stream at open-sky setups, from the settle window to the setup's end: RTK or standalone by
    the mode and the setup's flag, the error a per-setup constant (``gnss_setup_fraction`` of the
    variance: multipath) plus white noise per epoch, the reported covariance the total."""
    ts, llh, covs, st = [], [], [], []
    ref = (site.lat_deg, site.lon_deg, site.h_m)
    f_set = cfg["gnss_setup_fraction"]
    for s in setups:
        if not s.sky_open:
            continue
        if cfg["gnss_mode"] == "rtk" or (s.rtk and cfg["gnss_mode"] == "scene"):
            sig = np.array([cfg["rtk_sigma_h_m"]] * 2 + [cfg["rtk_sigma_v_m"]])
            status = GNSS_GBAS_FIX
        else:
            sig = np.array([cfg["standalone_sigma_h_m"]] * 2 + [cfg["standalone_sigma_v_m"]])
            status = GNSS_FIX
        te = np.arange(
            int(s.t_start_ns) - settle_ns,
            int(s.t_end_ns) + 1,
            int(round(1e9 / cfg["gnss_rate_hz"])),
            dtype=np.int64,
        )
        e_setup = rng.normal(0.0, sig * np.sqrt(f_set))
        enu = s.T_world_scanner[:3, 3] + e_setup + rng.normal(0.0, 1.0, (len(te), 3)) * sig * np.sqrt(1 - f_set)
        ts.append(te)
        llh.append(geodesy.enu_to_llh(enu, ref))
        covs.append(np.tile(np.diag(sig**2), (len(te), 1, 1)))
        st.append(np.full(len(te), status, np.int8))
    if ts:
        log.gnss_t = np.concatenate(ts)
        log.gnss_llh = np.concatenate(llh)
        log.gnss_cov = np.concatenate(covs)
        log.gnss_status = np.concatenate(st)


def _simulate_baro(log: SensorLog, cfg: dict, site: SiteReference, t_begin: int, t_finish: int, truth, rng) -> None:
    """The barometer stream: the standard-atmosphere pressure of the true height plus a drift random walk
    (weather) and white noise, its variance the height noise through dh/dp."""
    dt = 1.0 / cfg["baro_rate_hz"]
    t = np.arange(t_begin, t_finish, int(round(dt * 1e9)), dtype=np.int64)
    _, p, _, _ = truth(t)
    drift = _random_walk(rng, len(t), cfg["baro_drift_m_sqrt_h"] / 60.0 * np.sqrt(dt), 1)[:, 0]
    h = site.h_m + p[:, 2] + drift + rng.normal(0.0, cfg["baro_noise_m"], len(t))
    pa = geodesy.pressure_from_height(h, site.sea_level_pa)
    log.pressure_t = t
    log.pressure_pa = pa
    log.pressure_var = (cfg["baro_noise_m"] / np.abs(geodesy.dheight_dpressure(pa, site.sea_level_pa))) ** 2
