"""Sensor streams in plain arrays: the ROS-free form of the input topics.

All stamps are integer nanoseconds. Frames follow REP 103/145: the IMU and magnetometer are in the
scanner frame; specific force includes gravity (a levelled scanner at rest reads about +9.81 m/s^2 on z).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# sensor_msgs/NavSatStatus status values
GNSS_NO_FIX, GNSS_FIX, GNSS_SBAS_FIX, GNSS_GBAS_FIX = -1, 0, 1, 2


def _empty(*shape):
    return np.zeros((0, *shape))


@dataclass
class SensorLog:
    """Time-ordered sensor samples. Any stream may be empty (that sensor is absent)."""

    imu_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    imu_gyro: np.ndarray = field(default_factory=lambda: _empty(3))      # rad/s, scanner frame
    imu_accel: np.ndarray = field(default_factory=lambda: _empty(3))     # m/s^2 specific force incl. gravity
    mag_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mag_field: np.ndarray = field(default_factory=lambda: _empty(3))     # tesla, scanner frame
    gnss_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    gnss_llh: np.ndarray = field(default_factory=lambda: _empty(3))      # lat deg, lon deg, ellipsoidal h m
    gnss_cov: np.ndarray = field(default_factory=lambda: _empty(3, 3))   # ENU covariance m^2 (NavSatFix order)
    gnss_status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # GNSS_* above
    pressure_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pressure_pa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pressure_var: np.ndarray = field(default_factory=lambda: np.zeros(0))  # Pa^2 (0 = unknown)


@dataclass
class SiteReference:
    """Where on Earth the site is: the origin of the local east-north-up frame and the local
    geomagnetic field (used by the compass and its disturbance test)."""

    lat_deg: float = 49.99
    lon_deg: float = 8.27
    h_m: float = 120.0
    mag_total_T: float = 48.9e-6
    mag_dip_deg: float = 64.5          # inclination, positive down
    mag_declination_deg: float = 3.0   # east of true north
    sea_level_pa: float = 101325.0
