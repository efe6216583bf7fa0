"""The carry: the scanner's motion from the previous setup to this one.  Still parts are found from the
IMU (gyro / specific-force deviation over a 0.5 s moving average) and skipped; the moving part (with
``still_margin_s`` before and after) is integrated strapdown, earth rate compensated, with the error
covariance propagated in 0.1 s blocks.  Without IMU data (or with a gap in it) the motion is unknown:
``unknown_*`` process noise, the position stays at the previous pose."""

from __future__ import annotations

import numpy as np

from tls_registration.core.transforms import skew, skew_batch

from .inputs import SampleBuffer
from .kalman import ErrorStateKalman
from .model import SensorModel
from .state import DEG, IBA, IBG, IHB, IP, IPSI, ISF, ITH, IV, N_STATES, FilterState, Z


def static_time(model: SensorModel, st: FilterState, dt_s: float) -> None:
    """The time ``dt_s`` at rest: only the biases (and the barometer's drift) random-walk."""
    if dt_s <= 0:
        return
    Q = np.zeros((N_STATES, N_STATES))
    Q[IBG, IBG] = np.eye(3) * model.q_bg * dt_s
    Q[IBA, IBA] = np.eye(3) * model.q_ba * dt_s
    if st.hb_init:
        Q[IHB, IHB] = model.q_hb * dt_s
    st.P = st.P + Q


def unknown_motion(model: SensorModel, st: FilterState, dt_s: float) -> None:
    """A carry without IMU data: the motion is unknown (``unknown_*`` process noise on position and
    attitude; the position marked unknown, see :func:`~.gnss.gnss_update`), the velocity zero, then
    ``dt_s`` at rest."""
    c = model.cfg
    Q = np.zeros((N_STATES, N_STATES))
    Q[IP, IP] = np.eye(3) * c.unknown_position_sigma_m**2
    tilt = (c.tilt_prior_sigma_deg * DEG) ** 2
    Q[ITH, ITH] = np.diag([tilt, tilt, (c.unknown_yaw_sigma_deg * DEG) ** 2])
    st.P = st.P + Q
    st.v = np.zeros(3)
    st.p_init = False  # the next GNSS fix is the position (gnss.py), not a measurement linearised here
    static_time(model, st, dt_s)


def carry(
    kf: ErrorStateKalman,
    model: SensorModel,
    imu: SampleBuffer,
    st: FilterState,
    t_from: int | None,
    start: int,
    end: int,
    notes,
    sources,
) -> int:
    """Propagate from the previous scan's end to this scan; returns the arrival time (still from then)."""
    if t_from is None:
        return start
    t, x = imu.window(t_from, start)
    gap_s = (start - t_from) * 1e-9
    if (
        len(t) < 2
        or (t[0] - t_from) * 1e-9 > model.cfg.imu_max_gap_s
        or (start - t[-1]) * 1e-9 > model.cfg.imu_max_gap_s
    ):
        unknown_motion(model, st, gap_s)
        notes.append("no IMU data for the carry: position and heading from other sensors only")
        return start
    dts = np.diff(t) * 1e-9
    # stillness detection
    gyro, acc = x[:, :3], x[:, 3:]
    dev_w = np.linalg.norm(gyro - st.bg, axis=1)
    dev_a = np.abs(np.linalg.norm(acc - st.ba, axis=1) - model.g)
    nwin = max(1, int(round(0.5 / max(float(np.median(dts)), 1e-4))))
    ker = np.ones(nwin) / nwin
    dev_w = np.convolve(dev_w, ker, "same")
    dev_a = np.convolve(dev_a, ker, "same")
    moving = (dev_w > model.cfg.still_gyro_rad_s) | (dev_a > model.cfg.still_accel_m_s2)
    if not np.any(moving):
        static_time(model, st, gap_s)
        notes.append("no motion detected since the previous scan")
        return t_from
    margin = int(model.cfg.still_margin_s * 1e9)
    i_mv = np.flatnonzero(moving)
    t0 = max(int(t[i_mv[0]]) - margin, int(t[0]))
    t1 = min(int(t[i_mv[-1]]) + margin, int(t[-1]))
    k0, k1 = int(np.searchsorted(t, t0)), int(np.searchsorted(t, t1, "right"))
    seg_dt = dts[k0 : k1 - 1] if k1 - 1 > k0 else np.zeros(0)
    if len(seg_dt) and seg_dt.max() > model.cfg.imu_max_gap_s:
        unknown_motion(model, st, gap_s)
        notes.append(f"IMU gap of {seg_dt.max():.1f} s during the carry: motion unknown")
        return t1
    static_time(model, st, (t0 - t_from) * 1e-9)
    strapdown(kf, model, st, gyro[k0:k1], acc[k0:k1], seg_dt)
    st.carry_s = float(t[i_mv[-1]] - t[i_mv[0]]) * 1e-9  # the detected motion (the floor's duration)
    sources.append("imu")
    return t1


def strapdown(
    kf: ErrorStateKalman, model: SensorModel, st: FilterState, gyro: np.ndarray, acc: np.ndarray, dts: np.ndarray
) -> None:
    """The strapdown integration of the moving part of a carry (earth rate compensated): the nominal
    pose and velocity from the IMU samples (``dts``: their intervals), the error covariance predicted
    by the carry's transition (:func:`_carry_transition`)."""
    n = len(dts)
    if n == 0:
        return
    g_vec = np.array([0.0, 0.0, model.g])
    w_hat = (gyro[:n] - st.bg) / (1.0 + st.sf)
    f_hat = acc[:n] - st.ba
    w_ie_p = model.w_ie_project(st)
    # pass 1 without earth rate to get the attitude history, pass 2 with it
    R_hist = None
    for _pass in range(2):
        w_rel = w_hat.copy()
        if R_hist is not None:
            w_rel -= np.einsum("nji,j->ni", R_hist[:-1], w_ie_p)
        R_hist = np.empty((n + 1, 3, 3))
        R_hist[0] = st.R
        R_hist[1:] = st.R @ _cumprod_rot(_exp_batch(w_rel * dts[:, None]))
    Rm = np.einsum("nij,njk->nik", R_hist[:-1], _exp_batch(w_rel * dts[:, None] * 0.5))
    a = np.einsum("nij,nj->ni", Rm, f_hat) - g_vec
    dv = a * dts[:, None]
    v = st.v + np.vstack([np.zeros(3), np.cumsum(dv, axis=0)])
    dp = v[:-1] * dts[:, None] + 0.5 * a * dts[:, None] ** 2
    st.p = st.p + dp.sum(axis=0)
    st.v = v[-1]
    st.R = R_hist[-1]
    transition = _carry_transition(model, st, Rm, f_hat, w_hat, dts, w_ie_p)
    if transition is not None:
        kf.predict(st, *transition)
    # the earth rate's unknown part (heading not known yet) turns the attitude by up to its size x the
    # carry's time, the same way all along (one systematic term, not a random walk)
    w_u = model.w_ie_unknown(st)
    if w_u > 0.0:
        st.P[ITH, ITH] += np.eye(3) * (w_u * float(dts.sum())) ** 2


def _carry_transition(
    model: SensorModel,
    st: FilterState,
    Rm: np.ndarray,
    f_hat: np.ndarray,
    w_hat: np.ndarray,
    dts: np.ndarray,
    w_ie_p: np.ndarray,
):
    """(Phi, Q) of the whole carry, or None when no block has a duration.  The covariance is propagated
    in blocks of ~0.1 s: the blocks' means of the error dynamics (one vectorised pass), their
    transition matrices and process noise composed into one (Phi, Q) of the whole carry
    (Phi_k ... Phi_1 and sum Phi.. Q_k Phi..^T: the same P as predicting block by block, since no
    block couples the states that are masked while uninitialised).  ``Rm``: the attitude at each
    sample's midpoint, ``f_hat`` / ``w_hat``: the bias-corrected specific force and angular rate."""
    n = len(dts)
    Rf = np.einsum("nij,nj->ni", Rm, f_hat)
    block = max(1, int(round(0.1 / max(np.median(dts), 1e-4))))
    b0 = np.arange(0, n, block)
    Dt = np.add.reduceat(dts, b0)
    ok = Dt > 0
    Dts = np.where(ok, Dt, 1.0)
    A = skew_batch(np.add.reduceat(dts[:, None] * Rf, b0)) / Dts[:, None, None]
    B = np.add.reduceat(dts[:, None, None] * Rm, b0) / Dts[:, None, None]
    C = np.add.reduceat(dts[:, None, None] * Rm * w_hat[:, None, :], b0) / Dts[:, None, None]  # mean R diag(w)
    A, B, C, Dt = A[ok], B[ok], C[ok], Dt[ok]
    nb = len(Dt)
    if nb == 0:
        return None
    F = np.zeros((nb, N_STATES, N_STATES))
    F[:, IP, IV] = np.eye(3)
    F[:, IV, ITH] = -A
    F[:, IV, IBA] = -B
    F[:, ITH, IBG] = -B
    F[:, ITH, ISF] = -C
    F[:, ITH, ITH] = -skew(w_ie_p)
    F[:, ITH, IPSI] = skew(Z) @ w_ie_p
    M = F * Dt[:, None, None]
    Phi = np.eye(N_STATES) + M + 0.5 * (M @ M)
    I3 = np.eye(3)
    Q = np.zeros((nb, N_STATES, N_STATES))
    Q[:, IP, IP] = I3 * (model.q_a * Dt**3 / 3.0)[:, None, None]
    Q[:, IP, IV] = Q[:, IV, IP] = I3 * (model.q_a * Dt**2 / 2.0)[:, None, None]
    Q[:, IV, IV] = I3 * (model.q_a * Dt)[:, None, None]
    Q[:, ITH, ITH] = I3 * (model.q_g * Dt)[:, None, None]
    Q[:, IBG, IBG] = I3 * (model.q_bg * Dt)[:, None, None]
    Q[:, IBA, IBA] = I3 * (model.q_ba * Dt)[:, None, None]
    if st.hb_init:
        Q[:, IHB, IHB] = model.q_hb * Dt
    Phi_c, Q_c = Phi[0], Q[0]
    for k in range(1, nb):
        Phi_c = Phi[k] @ Phi_c
        Q_c = Phi[k] @ Q_c @ Phi[k].T + Q[k]
    return Phi_c, Q_c


def _exp_batch(w: np.ndarray) -> np.ndarray:
    """Rodrigues for an (N, 3) array of rotation vectors."""
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-12
    ths = np.where(small, 1.0, th)
    K = skew_batch(w / ths[:, None])
    s = np.where(small, 0.0, np.sin(th))[:, None, None]
    c = np.where(small, 0.0, 1.0 - np.cos(th))[:, None, None]
    return np.eye(3) + s * K + c * (K @ K)


def _cumprod_rot(dR: np.ndarray) -> np.ndarray:
    """Running products dR[0] @ dR[1] @ ... @ dR[k] of an (N, 3, 3) array, for every k (a parallel
    prefix scan: log2(N) batched products instead of N single ones)."""
    P = dR.copy()
    s = 1
    while s < len(P):
        P[s:] = P[:-s] @ P[s:]
        s *= 2
    return P
