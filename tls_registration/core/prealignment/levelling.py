"""Levelling in the still window of a setup: the scanner stands still while it scans, so the mean
specific force measures its tilt (and the accelerometer bias), the mean angular rate the gyro bias,
and its velocity is zero."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2

from tls_registration.core.transforms import exp_so3, skew

from .carry import static_time
from .inputs import SampleBuffer
from .kalman import ErrorStateKalman
from .model import SensorModel
from .state import DEG, IBA, IBG, IP, IPSI, ITH, IV, N_STATES, FilterState, Rz, Z, yaw_of

#: the states a failed arrival test inflates: for the zero velocity the carry's (position, velocity,
#: attitude, and the biases it rests on), for the specific force the levelling's (attitude, accelerometer bias)
CARRY_IDX = np.r_[IP, IV, ITH, IBG, IBA]
LEVEL_IDX = np.r_[ITH, IBA]


def inflate_on_failed_test(
    kf: ErrorStateKalman, st: FilterState, y, H, Rm, idx, prob: float, what: str, size: str, notes
) -> float:
    """The innovation test of a measurement (NIS against chi-square(``prob``, dof)); when it fails, the
    model behind the prediction was wrong (a bias beyond its sigma, a gap or a stamp error the carry
    did not see): the covariance block of the states ``idx`` is added ``k - 1 = NIS / dof - 1`` times
    (:meth:`~.kalman.ErrorStateKalman.inflate`: added, not scaled, so that no combination with the
    states left out - the project heading - becomes known) so that the prediction covers what was
    measured, instead of the update pulling an over-confident state.  Returns k (1: passed) and notes it."""
    nis = kf.nis(st, np.asarray(y, float), H, Rm)
    dof = len(y)
    if not np.isfinite(nis) or nis <= chi2.ppf(prob, dof):
        return 1.0
    k = nis / dof
    kf.inflate(st, idx, k)
    notes.append(f"{what} test failed ({size} off, NIS {nis:.0f}): covariance inflated x{k:.1f}")
    st.inflation = max(st.inflation, k)
    return k


def still_window(
    kf: ErrorStateKalman,
    model: SensorModel,
    imu: SampleBuffer,
    st: FilterState,
    t0: int,
    t1: int,
    notes,
    sources,
    first: bool,
) -> None:
    """The still window t0..t1 (arrival .. scan end): coarse levelling when the tilt is not known to
    1 deg (or at the first scan), then the zero-velocity update, the mean specific force (tilt and
    accelerometer bias: f = R^T g z + ba) and the mean angular rate (gyro bias: w = bg + (1 + sf)
    R^T w_ie); skipped when the window is too short or the scanner was not still.  ``first``: the
    first scan, whose yaw is 0 by definition in the ``first_scan`` frame."""
    c = model.cfg
    t, x = imu.window(t0, t1)
    if not _usable_window(t, x, st, c, notes):
        return
    T = (t[-1] - t[0]) * 1e-9
    f_mean = x[:, 3:].mean(axis=0)
    w_mean = x[:, :3].mean(axis=0)
    if first or st.P[6, 6] > (1.0 * DEG) ** 2 or st.P[7, 7] > (1.0 * DEG) ** 2:
        _coarse_level(st, f_mean, first)
    _zero_velocity(kf, st, c, notes)
    _specific_force(kf, model, st, f_mean, T, c, notes)
    _angular_rate(kf, model, st, w_mean, T, c)
    # the whole window elapsed at rest
    static_time(model, st, T)
    sources.append("accelerometer")


def _usable_window(t, x, st: FilterState, c, notes) -> bool:
    """Whether the window's IMU samples can level the scanner: at least two spanning ``still_min_s``, and
    the scanner still (the 95th percentile of the gyro's deviation from its bias within 5 times the
    still threshold); else the note saying why roll and pitch are not measured."""
    if len(t) < 2 or (t[-1] - t[0]) * 1e-9 < c.still_min_s:
        if len(t) == 0:
            notes.append("no IMU: roll and pitch not measured")
        else:
            notes.append("IMU still window too short: roll and pitch not measured")
        return False
    dev_w = np.linalg.norm(x[:, :3] - st.bg, axis=1)
    if np.percentile(dev_w, 95) > 5.0 * c.still_gyro_rad_s:
        notes.append("scanner not still during the scan: levelling skipped")
        return False
    return True


def _coarse_level(st: FilterState, f_mean: np.ndarray, first: bool) -> None:
    """Coarse levelling (keeps the heading): rotate the nominal attitude by the smallest rotation that
    turns the mean specific force (bias removed, in the project frame) onto z; at the first scan in the
    ``first_scan`` frame the yaw is then set to 0 (the project frame's definition)."""
    f_w = st.R @ (f_mean - st.ba)
    axis = np.cross(f_w / np.linalg.norm(f_w), Z)
    sa = np.linalg.norm(axis)
    if sa > 1e-12:
        ang = math.asin(min(1.0, sa))
        st.R = exp_so3(axis / sa * ang) @ st.R
    if first and not st.enu:  # yaw of the first scan is 0 by definition of the project frame
        st.R = Rz(-yaw_of(st.R)) @ st.R


def _gauge_at_rest(st: FilterState) -> None:
    """Before the zero velocity: the covariance's heading gauge (:func:`~.state.heading_gauge`: a turn of the
    project frame, which none of the setup's sensors sees) moved from the carry's end velocity ``v`` to
    the velocity at rest, 0.  The carry propagated the gauge at its nominal velocity, ``dv = -[z]x v`` per
    radian of psi; at rest the true velocity is 0 in every frame and the turn moves no velocity.  Left
    as it is, the zero velocity (0.1 mm/s) would read the carry's velocity error ``v`` (0.03-0.3 m/s)
    as a turn of the frame and pin psi down to 0.1 mm/s / |v| (~0.05 deg) at every arrival - psi
    claimed known from no heading measurement at all.  The change of error coordinates
    ``dv' = dv + [z]x v dpsi`` (P <- T P T^T, the clone's cross-covariance X <- T X) makes the gauge
    that of the state at rest (a first-estimates Jacobian: the zero velocity's own linearisation
    point)."""
    if not st.psi_init:  # no heading yet: psi is coupled to nothing (its variance a placeholder)
        return
    T = np.eye(N_STATES)
    T[IV, IPSI] = np.cross(Z, st.v)
    st.P = T @ st.P @ T.T
    st.P = 0.5 * (st.P + st.P.T)
    if st.X is not None:
        st.X = T @ st.X


def _zero_velocity(kf: ErrorStateKalman, st: FilterState, c, notes) -> None:
    """The zero-velocity update (y = -v, H on the velocity error), after the arrival's test of the carry:
    its velocity error against the carry's covariance (a failed test inflates the carry's states)."""
    _gauge_at_rest(st)
    H = np.zeros((3, N_STATES))
    H[:, IV] = np.eye(3)
    Rm = np.eye(3) * c.zupt_sigma_m_s**2
    inflate_on_failed_test(
        kf,
        st,
        -st.v,
        H,
        Rm,
        CARRY_IDX,
        c.innovation_gate_prob,
        "zero velocity",
        f"{np.linalg.norm(st.v):.3f} m/s",
        notes,
    )
    kf.update(st, -st.v, H, Rm)


def _specific_force(kf: ErrorStateKalman, model: SensorModel, st: FilterState, f_mean, T: float, c, notes) -> None:
    """The mean specific force update: f = R^T g z + ba, its noise the accelerometer's white noise over
    the window (q_a / T) plus a floor; a failed test means the tilt and the accelerometer bias are not
    what the filter believes - both inflated first."""
    g_p = model.g * Z
    H = np.zeros((3, N_STATES))
    H[:, ITH] = st.R.T @ skew(g_p)
    H[:, IBA] = np.eye(3)
    y = f_mean - (st.R.T @ g_p + st.ba)
    Rm = np.eye(3) * (model.q_a / T + c.static_accel_floor_m_s2**2)
    inflate_on_failed_test(
        kf,
        st,
        y,
        H,
        Rm,
        LEVEL_IDX,
        c.innovation_gate_prob,
        "specific force",
        f"{np.linalg.norm(y) * 1e3:.1f} mm/s^2",
        notes,
    )
    kf.update(st, y, H, Rm)


def _angular_rate(kf: ErrorStateKalman, model: SensorModel, st: FilterState, w_mean, T: float, c) -> None:
    """The mean angular rate update: w = bg + (1 + sf) R^T w_ie (the earth's rate in the project frame),
    its noise the gyro's white noise over the window (q_g / T), a floor, and the earth rate's own
    part not known before the heading is (:meth:`~.model.SensorModel.w_ie_unknown`)."""
    w_ie_p = model.w_ie_project(st)
    H = np.zeros((3, N_STATES))
    H[:, IBG] = np.eye(3)
    H[:, ITH] = st.R.T @ skew(w_ie_p)
    H[:, IPSI] = -st.R.T @ skew(Z) @ w_ie_p
    y = w_mean - (st.bg + (1.0 + st.sf) * (st.R.T @ w_ie_p))
    Rm = np.eye(3) * (model.q_g / T + c.static_gyro_floor_rad_s**2 + model.w_ie_unknown(st) ** 2)
    kf.update(st, y, H, Rm)
