"""The compass of the prealignment (guide Table 1: the 3-axis magnetic field, rotation about z): the
heading from the mean field direction of a setup's still window, unless the field is disturbed."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2

from tls_registration.core.transforms import skew

from .inputs import SampleBuffer
from .kalman import ErrorStateKalman
from .model import SensorModel
from .state import DEG, IPSI, ITH, N_STATES, FilterState, Rz, Z


def compass_update(
    kf: ErrorStateKalman, model: SensorModel, mag: SampleBuffer, st: FilterState, t0: int, t1: int, notes, sources
) -> None:
    """The compass: the mean field direction of the window t0..t1 as a measurement of the heading (and
    tilt) against the site's field ``B_enu`` in the project frame, after the disturbance tests (field
    magnitude and, with the tilt known, dip against the :class:`SiteReference`) and the innovation
    gate.  The first usable compass initialises the project heading ``psi``; with a large heading
    uncertainty of the scanner the linearisation point is moved to the measured heading first."""
    c = model.cfg
    t, m = mag.window(t0, t1)
    if len(t) == 0:
        return
    m_mean = m.mean(axis=0)
    mag = float(np.linalg.norm(m_mean))
    if mag < 1e-9:
        notes.append("compass rejected: zero mean field")
        return
    ref = model.site_ref.mag_total_T
    if abs(mag - ref) > c.mag_magnitude_gate_T:
        notes.append(f"compass rejected: field magnitude {mag * 1e6:.1f} uT vs {ref * 1e6:.1f} expected")
        return
    tilt_known = st.P[6, 6] < (1.0 * DEG) ** 2 and st.P[7, 7] < (1.0 * DEG) ** 2
    m_p = st.R @ (m_mean / mag)
    dip = math.degrees(math.atan2(-m_p[2], math.hypot(m_p[0], m_p[1])))
    if tilt_known and abs(dip - model.site_ref.mag_dip_deg) > c.mag_dip_gate_deg:
        notes.append(f"compass rejected: dip {dip:.1f} deg vs {model.site_ref.mag_dip_deg:.1f} expected")
        return
    # heading of the horizontal field in the project frame (azimuth, clockwise from +y)
    az_p = math.atan2(m_p[0], m_p[1])
    dec = model.site_ref.mag_declination_deg * DEG
    sig_deg = c.compass_heading_sigma_deg
    if not st.psi_init:
        st.psi = float(az_p - dec)
        st.psi_init = True
    else:
        # large heading uncertainty of the scanner (no gyro): move the linearisation point
        var_yaw = st.P[8, 8]
        pred = st.psi + dec
        innov = (az_p - pred + math.pi) % (2 * math.pi) - math.pi
        if var_yaw > (20 * DEG) ** 2 and var_yaw > st.P[IPSI, IPSI]:
            st.R = Rz(innov) @ st.R
        # the innovation gate cannot see a disturbance of the unverified sigma when the scanner's own
        # heading is this loose (lost in a carry without IMU, then gyrocompassed to ~10 deg at best):
        # weighted as unverified (not at the first scan, whose compass is the frame's heading)
        if st.clone is not None and var_yaw > (0.5 * c.compass_unverified_sigma_deg * DEG) ** 2:
            sig_deg = max(sig_deg, c.compass_unverified_sigma_deg)
            notes.append(
                f"compass unverified (heading {math.degrees(math.sqrt(var_yaw)):.0f} deg uncertain before it): "
                f"weighted at {sig_deg:.0f} deg"
            )
    b_p = Rz(-st.psi) @ model.B_enu
    h = st.R.T @ b_p
    H = np.zeros((3, N_STATES))
    H[:, ITH] = st.R.T @ skew(b_p)
    H[:, IPSI] = -st.R.T @ skew(Z) @ b_p
    sig = sig_deg * DEG * math.cos(model.site_ref.mag_dip_deg * DEG)
    Rm = np.eye(3) * sig**2
    y = m_mean / mag - h
    nis = kf.nis(st, y, H, Rm)
    if nis > chi2.ppf(c.mag_gate_prob, 2):
        hp = st.R @ h
        yaw_off = math.degrees(
            (math.atan2(m_p[0], m_p[1]) - math.atan2(hp[0], hp[1]) + math.pi) % (2 * math.pi) - math.pi
        )
        notes.append(f"compass rejected: heading {yaw_off:+.1f} deg off the prediction (NIS {nis:.0f})")
        return
    kf.update(st, y, H, Rm)
    sources.append("compass")
