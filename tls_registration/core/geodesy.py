"""Geodesy helpers: WGS84 LLH <-> ECEF <-> local east-north-up, normal gravity, earth rate and the
standard-atmosphere barometric height.

All angles of geographic coordinates are degrees, heights are ellipsoidal metres. Functions accept a
single point (shape (3,)) or arrays (shape (N, 3)).

The coordinate conversions are PROJ's (pyproj): geographic 3D (EPSG:4979) <-> geocentric (EPSG:4978),
and the topocentric (ENU) conversion at a reference point; only the ENU rotation matrix (for rotating
covariances and vectors), normal gravity, the earth rate and the standard atmosphere are formulas here.
A projected CRS (UTM, national grids) is core/georeference.py.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from pyproj import Transformer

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


@lru_cache(maxsize=1)
def _geodetic_to_geocentric() -> Transformer:
    return Transformer.from_crs(4979, 4978, always_xy=True)


@lru_cache(maxsize=64)
def _topocentric(lat: float, lon: float, h: float) -> Transformer:
    """ECEF -> ENU at (lat, lon, h) (PROJ's topocentric conversion); its inverse ENU -> ECEF."""
    return Transformer.from_pipeline(f"+proj=topocentric +ellps=WGS84 +lat_0={lat!r} +lon_0={lon!r} +h_0={h!r}")


def _ref(ref_llh) -> tuple[float, float, float]:
    r = np.asarray(ref_llh, float).reshape(3)
    return float(r[0]), float(r[1]), float(r[2])


def llh_to_ecef(llh) -> np.ndarray:
    llh = np.asarray(llh, float)
    x, y, z = _geodetic_to_geocentric().transform(llh[..., 1], llh[..., 0], llh[..., 2])
    return np.stack([np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)], axis=-1)


def ecef_to_llh(xyz) -> np.ndarray:
    xyz = np.asarray(xyz, float)
    lon, lat, h = _geodetic_to_geocentric().transform(xyz[..., 0], xyz[..., 1], xyz[..., 2], direction="INVERSE")
    return np.stack([np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)], axis=-1)


def R_enu_ecef(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation taking ECEF vectors into the local ENU frame at (lat, lon)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def ecef_to_enu(xyz, ref_llh) -> np.ndarray:
    xyz = np.asarray(xyz, float)
    e, n, u = _topocentric(*_ref(ref_llh)).transform(xyz[..., 0], xyz[..., 1], xyz[..., 2])
    return np.stack([np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)], axis=-1)


def enu_to_ecef(enu, ref_llh) -> np.ndarray:
    enu = np.asarray(enu, float)
    x, y, z = _topocentric(*_ref(ref_llh)).transform(enu[..., 0], enu[..., 1], enu[..., 2], direction="INVERSE")
    return np.stack([np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)], axis=-1)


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
