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

from tls_registration.core.transforms import delta, make_T

from .kalman import ErrorStateKalman
from .state import N_STATES, POSE_IDX, FilterState


def inclination_variance(cov: np.ndarray) -> float:
    """The variance of a prior's roll and pitch as one inclination observation (rad^2, the mean of the
    two): what the block adjustment weights a scan's inclination with (core/network/building.py
    ``add_inclination``), and so what the filter takes out of that scan's adjusted pose before it is
    fed back (:func:`pose_measurement`)."""
    cov = np.asarray(cov, float)
    return 0.5 * float(cov[3, 3] + cov[4, 4])


def pose_measurement(
    kf: ErrorStateKalman, st: FilterState, T: np.ndarray, C: np.ndarray, incl_var: float | None = None
) -> None:
    """The registered pose as a measurement of the pose states.  ``incl_var``: the variance of this
    scan's own inclination observation in the adjustment (its prior's roll and pitch, i.e. this
    filter's levelling - already in the state): its information ``diag(0, 0, 0, 1/var, 1/var, 0)``
    is taken out of the adjusted pose's (``C^-1``) so that it is not counted twice; what is left is
    the pose as the other observations (the registrations, the other scans) give it, measured in
    the subspace where it still has information."""
    H = np.zeros((6, N_STATES))
    H[:, POSE_IDX] = np.eye(6)
    y = delta(T, make_T(st.R, st.p))
    if incl_var is None or not (np.isfinite(incl_var) and incl_var > 0):
        kf.update(st, y, H, C)
        return
    try:
        Ia = np.linalg.inv(0.5 * (C + C.T))  # (set_registered_pose floors C's eigenvalues at 1e-12)
    except np.linalg.LinAlgError:
        kf.update(st, y, H, C)
        return
    Ir = Ia.copy()
    Ir[3, 3] -= 1.0 / incl_var
    Ir[4, 4] -= 1.0 / incl_var
    lam, V = np.linalg.eigh(0.5 * (Ir + Ir.T))
    k = lam > 1e-9 * max(float(lam.max()), 1e-300)
    if not np.any(k):
        return
    Vk, lk = V[:, k], lam[k]
    # the estimate of the other observations, x_r = Ir^-1 (Ia y - I_incl 0), in the kept subspace
    # (the inclination's value is the prior's tilt, the state itself: 0 in y's coordinates)
    z = (Vk.T @ (Ia @ y)) / lk
    kf.update(st, z, Vk.T @ H, np.diag(1.0 / lk))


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
