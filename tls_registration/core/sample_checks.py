"""Sensor samples checked where they enter (ROS-free): a sample with a non-finite or physically
impossible value is rejected before it reaches the prealignment filter, counted per topic with the
first reason, and reported ("n samples of /scanner/imu rejected: ...") on /tls/network/status and in
poses.json. One NaN in a Kalman filter poisons every later prior; a rejected sample is a gap the
filter already handles.

The bounds are those of any sensor a scanner carries, wide enough never to reject a real sample:

==========  ===================================================================================
IMU         angular velocity |w| <= 50 rad/s per axis (MEMS gyros saturate at 35 rad/s, 2000 deg/s);
            linear acceleration <= 500 m/s^2 per axis (50 g: beyond any MEMS range)
mag         |B| per axis <= 1e-3 T (the Earth's field is 25-65 uT; a tesla-scale value is a unit error)
GNSS        latitude in [-90, 90], longitude in [-180, 180] deg, height in [-1000, 10000] m (the
            ellipsoidal height of any site on land), covariance finite with a diagonal >= 0
pressure    15 000 - 120 000 Pa (Everest's summit ~33 kPa, the Dead Sea shore ~107 kPa), variance >= 0
==========  ===================================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SampleCheck", "check_imu", "check_mag", "check_gnss", "check_pressure"]

GYRO_MAX_RAD_S = 50.0
ACC_MAX_M_S2 = 500.0
MAG_MAX_T = 1e-3
HEIGHT_RANGE_M = (-1000.0, 10_000.0)
PRESSURE_RANGE_PA = (15_000.0, 120_000.0)


def _vec(name: str, v: np.ndarray, limit: float, unit: str) -> str | None:
    if not np.all(np.isfinite(v)):
        return f"non-finite {name} {np.round(v, 6).tolist()}"
    if np.max(np.abs(v)) > limit:
        return f"{name} {np.round(v, 6).tolist()} out of range (|each axis| <= {limit:g} {unit})"
    return None


def check_imu(gyro, acc) -> str | None:
    """The reason an IMU sample is unusable, or None."""
    return _vec("angular_velocity", np.asarray(gyro, float), GYRO_MAX_RAD_S, "rad/s") or _vec(
        "linear_acceleration", np.asarray(acc, float), ACC_MAX_M_S2, "m/s^2"
    )


def check_mag(b) -> str | None:
    return _vec("magnetic_field", np.asarray(b, float), MAG_MAX_T, "T")


def check_gnss(llh, cov) -> str | None:
    lat, lon, h = (float(x) for x in np.asarray(llh, float))
    if not all(np.isfinite([lat, lon, h])):
        return f"non-finite latitude/longitude/altitude {[lat, lon, h]}"
    if not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 180.0:
        return f"latitude {lat:g} / longitude {lon:g} deg out of range ([-90, 90], [-180, 180])"
    if not HEIGHT_RANGE_M[0] <= h <= HEIGHT_RANGE_M[1]:
        return f"altitude {h:g} m out of range [{HEIGHT_RANGE_M[0]:g}, {HEIGHT_RANGE_M[1]:g}] m"
    C = np.asarray(cov, float)
    if not np.all(np.isfinite(C)) or np.any(np.diag(C) < 0):
        return "position_covariance not finite or with a negative variance"
    return None


def check_pressure(pa: float, var: float) -> str | None:
    if not np.isfinite(pa):
        return f"non-finite fluid_pressure {pa}"
    if not PRESSURE_RANGE_PA[0] <= pa <= PRESSURE_RANGE_PA[1]:
        return f"fluid_pressure {pa:g} Pa out of range [{PRESSURE_RANGE_PA[0]:g}, {PRESSURE_RANGE_PA[1]:g}] Pa"
    if not np.isfinite(var) or var < 0:
        return f"variance {var} not finite and >= 0"
    return None


@dataclass
class SampleCheck:
    """Rejected samples per topic: the count, the first reason and its stamp."""

    rejected: dict[str, int] = field(default_factory=dict)
    first: dict[str, tuple[int, str]] = field(default_factory=dict)
    version: int = 0  # bumped on every rejection (a reporter sends only when it changed)

    def reject(self, topic: str, stamp_ns: int, reason: str) -> None:
        self.rejected[topic] = self.rejected.get(topic, 0) + 1
        self.first.setdefault(topic, (int(stamp_ns), reason))
        self.version += 1

    def lines(self) -> list[str]:
        """One plain line per topic: 'n samples of /scanner/imu rejected: <first reason> (first at t s)'."""
        return [
            f"{n} sample{'s' if n != 1 else ''} of {t} rejected: {self.first[t][1]} "
            f"(first at {self.first[t][0] / 1e9:.3f} s)"
            for t, n in sorted(self.rejected.items())
        ]
