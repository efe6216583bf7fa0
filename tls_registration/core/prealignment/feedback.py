"""The feedback of registered poses into the prealignment filter.

The registered (block-adjusted) pose of a scan is a measurement of its pose less what the filter already
knows of it: where the filter levelled the setup (a still window), the block adjustment took the prior's
roll and pitch as the scan's inclination observation (:func:`inclination_variance`), so the information
``1 / var`` of that inclination is taken out of the adjusted pose's before it is measured
(:func:`pose_measurement`); what is left is the pose as the registrations and the other scans give it
(position and heading, and the tilt where the network determines it better than the setup's own
levelling).  Taken back whole, the adjusted pose would count that levelling twice and make the relative
priors' tilt over-confident.  Feeding back position and heading only would leave the filter's tilt
resting on its accelerometer bias alone, and a scan whose prior came before its IMU data (tilt unknown)
would turn its tilt by a heading measurement through their correlation.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from tls_registration.core.transforms import delta, make_T

from .kalman import ErrorStateKalman
from .state import IBA, IBG, IP, ISF, ITH, IV, N_STATES, POSE_IDX, FilterState

#: what a registered pose far off the filter's inflates: the pose, velocity and the IMU errors behind it
RESET_IDX = np.r_[IP, IV, ITH, IBG, IBA, ISF]


def inclination_variance(cov: np.ndarray) -> float:
    """The variance of a prior's roll and pitch as one inclination observation (rad^2, the mean of the
    two): what the block adjustment weights a scan's inclination with (core/network/building.py
    ``add_inclination``), and so what the filter takes out of that scan's adjusted pose before it is
    fed back (:func:`pose_measurement`)."""
    cov = np.asarray(cov, float)
    return 0.5 * float(cov[3, 3] + cov[4, 4])


def pose_measurement(
    kf: ErrorStateKalman,
    st: FilterState,
    T: np.ndarray,
    C: np.ndarray,
    incl_var: float | None = None,
    reset_prob: float | None = None,
) -> str | None:
    """The registered pose as a measurement of the pose states.  ``incl_var``: the variance of this
    scan's own inclination observation in the adjustment (its prior's roll and pitch, i.e. this
    filter's levelling - already in the state): its information ``diag(0, 0, 0, 1/var, 1/var, 0)``
    is taken out of the adjusted pose's (``C^-1``) so that it is not counted twice; what is left is
    the pose as the other observations (the registrations, the other scans) give it, measured in
    the subspace where it still has information."""
    H = np.zeros((6, N_STATES))
    H[:, POSE_IDX] = np.eye(6)
    y = delta(T, make_T(st.R, st.p))
    note = None
    if reset_prob is not None:
        # position and heading: what a registration accepted against the prior corrects (a tilt that
        # differs is the inclination's business: the measurement below, less its information).  Beyond
        # the gate the filter's prediction was wrong (a bias, a gap, a disturbed compass): its pose,
        # velocity and biases are inflated by NIS / dof first, so that the registered pose resets the
        # pose and the biases learn from it in proportion, instead of an over-confident state fighting it
        pk = [0, 1, 2, 5]
        nis = kf.nis(st, y[pk], H[pk], C[np.ix_(pk, pk)])
        if not np.isfinite(nis) or nis > chi2.ppf(reset_prob, len(pk)):
            k = nis / len(pk) if np.isfinite(nis) else 1e6
            kf.inflate(st, RESET_IDX, k)
            note = (
                f"registered pose {np.linalg.norm(y[:3]):.2f} m / {np.degrees(np.linalg.norm(y[3:])):.2f} deg "
                f"from the filter's (chi-square {nis:.0f}): a reset, the filter's covariance inflated x{k:.0f}"
            )
    if incl_var is None or not (np.isfinite(incl_var) and incl_var > 0):
        kf.update(st, y, H, C)
        return note
    try:
        Ia = np.linalg.inv(0.5 * (C + C.T))  # (set_registered_pose floors C's eigenvalues at 1e-12)
    except np.linalg.LinAlgError:
        kf.update(st, y, H, C)
        return note
    Ir = Ia.copy()
    Ir[3, 3] -= 1.0 / incl_var
    Ir[4, 4] -= 1.0 / incl_var
    lam, V = np.linalg.eigh(0.5 * (Ir + Ir.T))
    k = lam > 1e-9 * max(float(lam.max()), 1e-300)
    if not np.any(k):
        return note
    Vk, lk = V[:, k], lam[k]
    # the estimate of the other observations, x_r = Ir^-1 (Ia y - I_incl 0), in the kept subspace
    # (the inclination's value is the prior's tilt, the state itself: 0 in y's coordinates)
    z = (Vk.T @ (Ia @ y)) / lk
    kf.update(st, z, Vk.T @ H, np.diag(1.0 / lk))
    return note


def check_pose(T, C):
    """The pose ``T`` (4x4) and its covariance ``C`` (6x6) as copies, ``C`` symmetrised with its eigenvalues
    floored at 1e-12; (None, None) when a shape is wrong or a value not finite."""
    T = np.asarray(T, float)
    C = np.asarray(C, float)
    if T.shape != (4, 4) or C.shape != (6, 6) or not (np.all(np.isfinite(T)) and np.all(np.isfinite(C))):
        return None, None
    C = 0.5 * (C + C.T)
    w, V = np.linalg.eigh(C)
    C = (V * np.maximum(w, 1e-12)) @ V.T
    return T.copy(), C
