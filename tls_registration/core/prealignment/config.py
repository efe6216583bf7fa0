"""Settings of the prealignment filter: noise model, gates and thresholds, and the project frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

from tls_registration.core.config import load_section, section_dict
from tls_registration.core.config_ranges import PREALIGNMENT_RANGES
from tls_registration.core.sensors import GNSS_FIX

PROJECT_FRAMES = ("first_scan", "enu", "auto")


@dataclass
class PrealignmentConfig:
    """Noise model, gates and thresholds. Defaults: see ``config/prealignment_defaults.yaml``."""

    # IMU (scanner-grade MEMS)
    gyro_arw_deg_sqrt_h: float = 0.15
    gyro_bias_sigma_deg_s: float = 0.1  # turn-on bias, before the first still window
    gyro_bias_rw_deg_h_sqrt_h: float = 10.0
    gyro_scale_sigma: float = 1e-3
    accel_vrw_m_s_sqrt_h: float = 0.06
    accel_bias_sigma_m_s2: float = 0.025  # turn-on bias of a MEMS IMU (2.5 mg; issue 23: up to 5 mg)
    accel_bias_rw_m_s2_sqrt_s: float = 2.0e-5
    earth_rate: bool = True
    static_accel_floor_m_s2: float = 1e-4  # vibration / model floor of a still-window mean
    static_gyro_floor_rad_s: float = 2e-6
    zupt_sigma_m_s: float = 1e-4
    # honesty (issue 23): the relative prior of a carry never claims less than what a residual bias of
    # this size leaves over the carry's moving time t (position b t^2: the bias and the tilt error it
    # leaves, g * (b / g) t^2 / 2 each; tilt b / g; heading b_g t), and the carry's covariance is
    # inflated when the arrival's own innovation tests (zero velocity, specific force) fail at this
    # probability
    carry_accel_floor_m_s2: float = 1.0e-4  # bias left unestimated after levelling (~0.01 mg)
    carry_gyro_floor_deg_s: float = 2.0e-4
    innovation_gate_prob: float = 0.999
    # stillness detection
    still_gyro_rad_s: float = 0.005  # 0.5 s moving average of |w - bg|
    still_accel_m_s2: float = 0.03  # 0.5 s moving average of ||f - ba| - g|
    still_margin_s: float = 3.0  # integrated before/after the detected motion
    still_min_s: float = 1.0  # shortest usable still window
    imu_max_gap_s: float = 0.5  # larger IMU gaps during a carry: motion unknown
    reorder_window_s: float = 1.0  # a sample this much older than the newest is put in order, not rejected
    # no IMU
    tilt_prior_sigma_deg: float = 10.0  # levelled by the tripod bubble, nothing measured
    unknown_position_sigma_m: float = 100.0
    unknown_yaw_sigma_deg: float = 104.0  # uniform heading
    # compass
    compass_heading_sigma_deg: float = 2.0
    # a compass that nothing checks (the scanner's heading unknown, e.g. after an IMU gap) may be disturbed
    # by steel as much as the magnitude and dip gates let through (~20 deg at mid latitudes)
    compass_unverified_sigma_deg: float = 12.0
    mag_magnitude_gate_T: float = 2.0e-6
    mag_dip_gate_deg: float = 1.5
    mag_gate_prob: float = 0.999
    # GNSS
    gnss_min_status: int = GNSS_FIX
    gnss_default_sigma_m: tuple = (3.0, 3.0, 6.0)  # when a fix comes without covariance
    gnss_gate_prob: float = 0.999
    gnss_heading_gate_deg: float = 3.0  # horizontal GNSS needs the project heading to this
    # barometer
    baro_floor_m: float = 0.05
    baro_drift_m_sqrt_h: float = 1.0
    # output
    determined_sigma_m: float = 5.0
    determined_sigma_deg: float = 10.0
    undetermined_var_m2: float = 1.0e6
    undetermined_var_rad2: float = float(math.pi**2)
    max_buffer_s: float = 7200.0
    # project frame: 'first_scan' (the levelled first scan: origin, heading), 'enu' (the local ENU frame of
    # the SiteReference: needs one) or 'auto' (ENU when a SiteReference is known and the first scan has a
    # usable GNSS fix, else first_scan).
    project_frame: str = "first_scan"
    # the registered (adjusted) pose of a scan is a measurement less the information of the scan's own
    # inclination (the prior's roll and pitch, which the adjustment took as an observation and this
    # filter already has): taken back whole it would count that levelling twice and make the relative
    # priors' tilt over-confident (see Prealigner.set_registered_pose).  True: the whole adjusted pose.
    registered_tilt_feedback: bool = False
    # a registered pose this far from the filter's (chi-square of position and heading, both covariances) is a
    # reset: the filter's pose, velocity and IMU errors are inflated by NIS / dof before it is measured, so
    # the pose follows it and the biases learn from it, rather than an over-confident state fighting it
    registered_reset_prob: float = 0.9999

    @classmethod
    def from_dict(cls, d: dict | None) -> PrealignmentConfig:
        d = section_dict(d, "prealignment")
        if "prealignment" in d and isinstance(d["prealignment"], dict):
            d = d["prealignment"]
        return load_section(
            cls, d, "prealignment", rules={**PREALIGNMENT_RANGES, "project_frame": {"choices": PROJECT_FRAMES}}
        )
