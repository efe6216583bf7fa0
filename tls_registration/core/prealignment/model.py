"""The sensor model the filter predicts with: its settings, the noise densities (SI) of the IMU and the barometer, and
the site's reference fields (normal gravity, the earth rate in ENU, the direction of the earth's
magnetic field) at the :class:`~tls_registration.core.sensors.SiteReference`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tls_registration.core import geodesy
from tls_registration.core.sensors import SiteReference

from .config import PrealignmentConfig
from .state import DEG, FilterState, Rz


@dataclass
class SensorModel:
    """The filter's settings ``cfg``; noise densities: ``q_g`` gyro angle random walk (rad^2/s), ``q_a``
    accelerometer velocity random walk (m^2/s^3), ``q_bg`` / ``q_ba`` the biases' random walks, ``q_hb``
    the barometer's height drift (m^2/s).  Fields: ``g`` normal gravity (m/s^2), ``w_ie_enu`` the earth
    rate in ENU (zero without a known site or with ``earth_rate`` off), ``B_enu`` the unit magnetic field
    in ENU."""

    cfg: PrealignmentConfig
    site_ref: SiteReference
    g: float
    w_ie_enu: np.ndarray
    B_enu: np.ndarray
    q_g: float
    q_a: float
    q_bg: float
    q_ba: float
    q_hb: float

    @classmethod
    def build(cls, config: PrealignmentConfig, site: SiteReference | None) -> SensorModel:
        """The model at ``site`` (the default :class:`SiteReference` when None)."""
        site_ref = site if site is not None else SiteReference()
        s = site_ref
        g = geodesy.normal_gravity(s.lat_deg, s.h_m)
        w_ie_enu = geodesy.earth_rate_enu(s.lat_deg) if (config.earth_rate and site is not None) else np.zeros(3)
        dip, dec = s.mag_dip_deg * DEG, s.mag_declination_deg * DEG
        B_enu = np.array([math.cos(dip) * math.sin(dec), math.cos(dip) * math.cos(dec), -math.sin(dip)])
        # noise densities (SI)
        c = config
        return cls(
            cfg=config,
            site_ref=site_ref,
            g=g,
            w_ie_enu=w_ie_enu,
            B_enu=B_enu,
            q_g=(c.gyro_arw_deg_sqrt_h * DEG / 60.0) ** 2,
            q_a=(c.accel_vrw_m_s_sqrt_h / 60.0) ** 2,
            q_bg=(c.gyro_bias_rw_deg_h_sqrt_h * DEG / 3600.0 / 60.0) ** 2,
            q_ba=c.accel_bias_rw_m_s2_sqrt_s**2,
            q_hb=(c.baro_drift_m_sqrt_h / 60.0) ** 2,
        )

    def w_ie_project(self, st: FilterState) -> np.ndarray:
        """The earth rate in the project frame of state ``st`` (its heading ``psi`` in ENU).  Before the
        heading is known (no compass yet) only its vertical part is: the horizontal part points anywhere
        (see :meth:`w_ie_unknown`), and a guessed direction would be up to twice its size wrong - into
        the gyro bias and the carried tilt, where a linearisation about a 100-degree heading sigma cannot
        take it back."""
        if not (st.psi_init or st.psi_coarse):
            return np.array([0.0, 0.0, self.w_ie_enu[2]])
        return Rz(-st.psi) @ self.w_ie_enu

    def w_ie_unknown(self, st: FilterState) -> float:
        """The size (rad/s) of the earth rate's part :meth:`w_ie_project` does not know: its horizontal
        part before the heading is known (times the compass's error with a coarse compass heading), else 0."""
        if st.psi_init:
            return 0.0
        w_h = float(np.hypot(self.w_ie_enu[0], self.w_ie_enu[1]))
        # with a coarse compass heading: its error (the compass sigma) times the horizontal rate
        return w_h * (math.radians(self.cfg.compass_heading_sigma_deg) if st.psi_coarse else 1.0)
