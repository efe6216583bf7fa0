"""Sensor profiles of the simulator: named combinations of the sensor model's settings
(:data:`tls_registration.sim.sensors.DEFAULT_SENSOR_CONFIG`) and random ones drawn over the ranges real
scanners show (issue 23): IMU rates 10-400 Hz and a rate change between carried and set up, gaps,
timestamp jitter and reordering, accelerometer turn-on bias up to 5 mg, gyro bias up to 0.05 deg/s, the
scan's stamp anywhere in the still window (the settle time before it), the compass disturbed at random
setups, GNSS off / standalone / RTK, barometer drift.

``default`` is the empty profile: the simulator's own model (the bags of the campaigns).  A profile is a
plain dict of :func:`~tls_registration.sim.sensors.simulate_sensors` settings; :func:`profile_class`
names the class a benchmark reports it under.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NAMED_PROFILES", "MG", "random_profile", "sensor_profile", "profile_class", "PROFILE_NAMES"]

MG = 9.80665e-3  # 1 mg in m/s^2


def _vec(magnitude: float, direction) -> list[float]:
    d = np.asarray(direction, float)
    return [float(v) for v in d / np.linalg.norm(d) * magnitude]


NAMED_PROFILES: dict[str, dict] = {
    "default": {},
    # the independent campaign of issue 23: a MEMS IMU without the scanner's compensator calibration,
    # 100 Hz carried / 10 Hz set up, undisturbed compass, barometer, no GNSS
    "issue23": dict(
        imu_rate_hz=100.0,
        imu_still_rate_hz=10.0,
        accel_bias_m_s2=_vec(3.0 * MG, [0.8, -0.55, 0.25]),
        gyro_bias_deg_s=_vec(0.01, [0.3, -0.6, 0.74]),
        gnss_mode="off",
    ),
    # a consumer-grade MEMS at the bounds, with a poor driver
    "consumer_mems": dict(
        imu_rate_hz=50.0,
        accel_bias_m_s2=_vec(5.0 * MG, [-0.6, 0.7, 0.4]),
        gyro_bias_deg_s=_vec(0.05, [0.5, 0.5, -0.7]),
        imu_gaps=3,
        imu_jitter_s=0.002,
        imu_reorder_fraction=0.01,
        mag_disturbed_fraction=0.3,
    ),
    "low_rate": dict(imu_rate_hz=10.0, accel_bias_m_s2=_vec(2.0 * MG, [1, 1, 0.2])),
    "high_rate": dict(imu_rate_hz=400.0, imu_still_rate_hz=100.0, accel_bias_m_s2=_vec(2.0 * MG, [1, -1, 0.3])),
    "rtk": dict(gnss_mode="rtk", accel_bias_m_s2=_vec(3.0 * MG, [0.2, 1, 0.1])),
    "standalone": dict(gnss_mode="standalone", accel_bias_m_s2=_vec(3.0 * MG, [1, 0.2, 0.1])),
}
PROFILE_NAMES = (*NAMED_PROFILES, "random")


def random_profile(seed: int) -> dict:
    """A profile drawn over the ranges of the module docstring (deterministic for ``seed``)."""
    rng = np.random.default_rng([int(seed), 2323])
    rates = [10.0, 25.0, 50.0, 100.0, 200.0, 400.0]
    carry = float(rng.choice(rates))
    still = float(rng.choice(rates)) if rng.random() < 0.5 else None
    jitter_max = 0.3 / max(carry, still or carry)
    p = dict(
        imu_rate_hz=carry,
        imu_still_rate_hz=still,
        accel_bias_m_s2=_vec(rng.uniform(0.0, 5.0) * MG, rng.normal(size=3)),
        gyro_bias_deg_s=_vec(rng.uniform(0.0, 0.05), rng.normal(size=3)),
        accel_bias_rw_m_s2_sqrt_s=float(rng.uniform(1e-5, 5e-5)),
        imu_gaps=int(rng.choice([0, 0, 1, 2, 4])),
        imu_gap_s=(0.2, 3.0),
        imu_jitter_s=float(rng.choice([0.0, 0.2, 0.5, 1.0]) * jitter_max),
        imu_reorder_fraction=float(rng.choice([0.0, 0.0, 0.002, 0.01])),
        settle_s=float(rng.uniform(0.3, 12.0)),
        mag=bool(rng.random() < 0.9),
        mag_disturbed_fraction=float(rng.choice([0.0, 0.1, 0.3])),
        mag_disturbance_T=(2e-6, 15e-6),
        gnss_mode=str(rng.choice(["off", "standalone", "rtk"])),
        baro=bool(rng.random() < 0.8),
        baro_drift_m_sqrt_h=float(rng.uniform(0.3, 2.0)),
    )
    return p


def sensor_profile(name: str, seed: int = 0) -> dict:
    """The profile ``name`` (one of :data:`PROFILE_NAMES`; ``random`` draws one from ``seed``)."""
    if name == "random":
        return random_profile(seed)
    if name not in NAMED_PROFILES:
        raise ValueError(f"sensor profile {name!r}: one of {', '.join(PROFILE_NAMES)}")
    return dict(NAMED_PROFILES[name])


def profile_class(p: dict) -> str:
    """The class a benchmark reports a profile under: GNSS mode and accelerometer bias grade."""
    gnss = p.get("gnss_mode", "scene")
    ba = float(np.linalg.norm(p["accel_bias_m_s2"])) / MG if p.get("accel_bias_m_s2") is not None else 0.1
    return f"GNSS {gnss}, {'bias <= 2 mg' if ba <= 2.0 else 'bias 2-5 mg'}"
