"""Geodesy helpers: WGS84 LLH <-> ECEF <-> local east-north-up, normal gravity, earth rate and the
standard-atmosphere barometric height.

All angles of geographic coordinates are degrees, heights are ellipsoidal metres. Functions accept a
single point (shape (3,)) or arrays (shape (N, 3)).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "WGS84_A",
    "WGS84_F",
    "WGS84_E2",
    "EARTH_RATE",
    "llh_to_ecef",
    "ecef_to_llh",
    "R_enu_ecef",
    "ecef_to_enu",
    "enu_to_ecef",
    "llh_to_enu",
    "enu_to_llh",
    "normal_gravity",
    "earth_rate_enu",
    "pressure_from_height",
    "height_from_pressure",
    "dheight_dpressure",
]

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
EARTH_RATE = 7.292115e-5  # rad/s

# ICAO standard atmosphere (troposphere)
_T0, _L, _G0, _M, _RGAS = 288.15, 0.0065, 9.80665, 0.0289644, 8.31446
_EXP = _G0 * _M / (_RGAS * _L)  # 5.25588


def llh_to_ecef(llh) -> np.ndarray:
    llh = np.asarray(llh, float)
    lat, lon, h = np.radians(llh[..., 0]), np.radians(llh[..., 1]), llh[..., 2]
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    x = (n + h) * np.cos(lat) * np.cos(lon)
    y = (n + h) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * np.sin(lat)
    return np.stack([x, y, z], axis=-1)


def ecef_to_llh(xyz) -> np.ndarray:
    """Iterative inverse (converges to < 1e-9 m in a few iterations for terrestrial points)."""
    xyz = np.asarray(xyz, float)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    h = np.zeros_like(p)
    for _ in range(8):
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    return np.stack([np.degrees(lat), np.degrees(lon), h], axis=-1)


def R_enu_ecef(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation taking ECEF vectors into the local ENU frame at (lat, lon)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def ecef_to_enu(xyz, ref_llh) -> np.ndarray:
    ref = llh_to_ecef(ref_llh)
    return (np.asarray(xyz, float) - ref) @ R_enu_ecef(ref_llh[0], ref_llh[1]).T


def enu_to_ecef(enu, ref_llh) -> np.ndarray:
    ref = llh_to_ecef(ref_llh)
    return np.asarray(enu, float) @ R_enu_ecef(ref_llh[0], ref_llh[1]) + ref


def llh_to_enu(llh, ref_llh) -> np.ndarray:
    return ecef_to_enu(llh_to_ecef(llh), ref_llh)


def enu_to_llh(enu, ref_llh) -> np.ndarray:
    return ecef_to_llh(enu_to_ecef(enu, ref_llh))


def normal_gravity(lat_deg: float, h_m: float = 0.0) -> float:
    """Somigliana normal gravity with the free-air correction (m/s^2)."""
    s2 = np.sin(np.radians(lat_deg)) ** 2
    g0 = 9.7803253359 * (1.0 + 0.00193185265241 * s2) / np.sqrt(1.0 - WGS84_E2 * s2)
    return float(g0 - 3.086e-6 * h_m)


def earth_rate_enu(lat_deg: float) -> np.ndarray:
    """Earth rotation rate expressed in the local ENU frame (rad/s)."""
    lat = np.radians(lat_deg)
    return EARTH_RATE * np.array([0.0, np.cos(lat), np.sin(lat)])


def pressure_from_height(h_m, p0_pa: float = 101325.0):
    """Standard-atmosphere static pressure (Pa) at height h above the reference level of p0."""
    return p0_pa * (1.0 - _L * np.asarray(h_m, float) / _T0) ** _EXP


def height_from_pressure(p_pa, p0_pa: float = 101325.0):
    """Inverse of :func:`pressure_from_height` (barometric height, m)."""
    return _T0 / _L * (1.0 - (np.asarray(p_pa, float) / p0_pa) ** (1.0 / _EXP))


def dheight_dpressure(p_pa, p0_pa: float = 101325.0):
    """d h / d p (m/Pa, negative): converts pressure variances into height variances."""
    p = np.asarray(p_pa, float)
    return -_T0 / _L / _EXP / p0_pa * (p / p0_pa) ** (1.0 / _EXP - 1.0)
