"""The valid ranges and choices of the ``icp``, ``filters`` and ``prealignment`` settings, by field name:
the ``rules`` their ``from_dict`` gives :func:`~tls_registration.core.config.load_section` (the other
sections carry theirs in their fields' metadata). Lengths, times, sigmas and factors are positive or at
least zero, fractions lie in [0, 1], probabilities in (0, 1), counts are at least what the method needs
(a plane needs three points)."""
from __future__ import annotations

from .config import FRACTION, NON_NEGATIVE, POSITIVE, PROBABILITY

AT_LEAST_ONE = {"min": 1}
PLANE_POINTS = {"min": 3}

ICP_RANGES = {
    "voxel_size": POSITIVE, "coarse_factor": NON_NEGATIVE, "coarse_max_distance": POSITIVE,
    "coarse_iterations": NON_NEGATIVE, "max_iterations": AT_LEAST_ONE, "max_correspondence_distance": POSITIVE,
    "noise_m": POSITIVE, "max_samples": AT_LEAST_ONE, "min_target_points": PLANE_POINTS,
    "max_planarity": FRACTION, "min_source_points": PLANE_POINTS, "max_source_planarity": FRACTION,
    "normal_cos_min": {"min": -1, "max": 1}, "kernel_sigmas": POSITIVE, "tol_translation_m": POSITIVE,
    "tol_rotation_rad": POSITIVE, "correlation_length": POSITIVE, "min_correspondences": NON_NEGATIVE,
    "min_overlap": FRACTION, "max_rms_factor": POSITIVE, "max_freespace_fraction": FRACTION,
    "freespace_margin_m": NON_NEGATIVE, "prior_chi2": POSITIVE, "min_support": NON_NEGATIVE,
    "min_support_solve": NON_NEGATIVE, "perturb_translation_m": NON_NEGATIVE, "perturb_rotation_deg": NON_NEGATIVE,
    "perturb_runs": NON_NEGATIVE, "weak_ratio": POSITIVE, "weak_min_sigma_m": NON_NEGATIVE,
    "covariance_model": {"choices": ("surface_bias", "inflation")},
    "bias_patches": {"choices": ("strips", "cells")},
}

FILTER_RANGES = {
    "min_valid_range_m": NON_NEGATIVE, "min_range_m": NON_NEGATIVE, "max_range_m": POSITIVE,
    "deviation_max": NON_NEGATIVE, "mixed_noise_m": NON_NEGATIVE, "mixed_noise_ppm": NON_NEGATIVE,
    "mixed_between_k": NON_NEGATIVE, "mixed_between_m": NON_NEGATIVE, "mixed_gap_m": NON_NEGATIVE,
    "mixed_gap_rel": NON_NEGATIVE, "mixed_smooth_ratio": NON_NEGATIVE, "mixed_limb_lines": NON_NEGATIVE,
    "mixed_limb_m": NON_NEGATIVE, "mixed_max_run": AT_LEAST_ONE, "mixed_strip_frac": NON_NEGATIVE,
    "mixed_continuation_frac": NON_NEGATIVE, "mixed_continuation_k": NON_NEGATIVE,
    "mixed_row_pair_k": NON_NEGATIVE, "flying_gap_m": NON_NEGATIVE, "flying_gap_rel": NON_NEGATIVE,
    "flying_radius": {"min": 1, "max": 4}, "flying_min_directions": {"min": 0, "max": 8},
    "flying_k": AT_LEAST_ONE, "flying_factor": POSITIVE, "flying_max_points": NON_NEGATIVE,
    "moving_bin_deg": POSITIVE, "moving_margin_m": NON_NEGATIVE, "moving_margin_rel": NON_NEGATIVE,
    "moving_max_range_m": POSITIVE, "moving_max_fraction": FRACTION, "moving_max_other_points": AT_LEAST_ONE,
}

PREALIGNMENT_RANGES = {
    "gyro_arw_deg_sqrt_h": NON_NEGATIVE, "gyro_bias_sigma_deg_s": NON_NEGATIVE,
    "gyro_bias_rw_deg_h_sqrt_h": NON_NEGATIVE, "gyro_scale_sigma": NON_NEGATIVE,
    "accel_vrw_m_s_sqrt_h": NON_NEGATIVE, "accel_bias_sigma_m_s2": NON_NEGATIVE,
    "accel_bias_rw_m_s2_sqrt_s": NON_NEGATIVE, "static_accel_floor_m_s2": NON_NEGATIVE,
    "static_gyro_floor_rad_s": NON_NEGATIVE, "zupt_sigma_m_s": POSITIVE,
    "still_gyro_rad_s": POSITIVE, "still_accel_m_s2": POSITIVE, "still_margin_s": NON_NEGATIVE,
    "still_min_s": NON_NEGATIVE, "imu_max_gap_s": POSITIVE, "tilt_prior_sigma_deg": POSITIVE,
    "unknown_position_sigma_m": POSITIVE, "unknown_yaw_sigma_deg": POSITIVE,
    "compass_heading_sigma_deg": POSITIVE, "mag_magnitude_gate_T": POSITIVE, "mag_dip_gate_deg": POSITIVE,
    "mag_gate_prob": PROBABILITY, "gnss_min_status": {"min": -1, "max": 2},
    "gnss_default_sigma_m": {"type": tuple[float, float, float], **POSITIVE},
    "gnss_gate_prob": PROBABILITY, "gnss_heading_gate_deg": POSITIVE, "baro_floor_m": NON_NEGATIVE,
    "baro_drift_m_sqrt_h": NON_NEGATIVE, "determined_sigma_m": POSITIVE, "determined_sigma_deg": POSITIVE,
    "undetermined_var_m2": POSITIVE, "undetermined_var_rad2": POSITIVE, "max_buffer_s": POSITIVE,
}
