"""The ICP start of a new scan against a reference and the covariance of that start: from the prior
relative to the scan it was carried from composed with the network's relative pose
(:func:`composed_start_cov`), or from the absolute prior and the reference's pose covariance
(:func:`relative_start_cov`); the coarse search reach that follows from it (:func:`coarse_config`).
All covariances are 6x6, (x y z rx ry rz), left perturbation with additive translation
(core/transforms.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.linalg

from .. import icp
from ..transforms import rotate_cov, skew
from ..voxels import VoxelCloud


def relative_start_cov(cov_b: np.ndarray, cov_a: np.ndarray | None, T_a_b: np.ndarray) -> np.ndarray:
    """Covariance of the start T_a_b = inv(T_a) T_b prior, in the reference scan a's axes.

    ``cov_b`` is the new scan's prior (project axes), ``cov_a`` the reference's pose covariance
    (project axes: its stationing accuracy, or its prior while it is placed by its prior only), None
    when unknown.  The two are not independent: a prior carried from the reference's pose already
    contains the reference's uncertainty, so adding both would count it twice.  But where the new
    prior is far *more* certain than the reference (a heading given by GNSS fixes after a first scan
    whose heading nobody knew), the prior cannot have come from the reference there, and the start is
    only as good as the reference.  So the start's covariance is the larger of the two in every
    direction: B + the positive part of (A - B) in the metric of B, A = the reference's error
    propagated to the relative pose (its rotation moves the new scan by the lever arm), B = the new
    prior in a's axes (generalised eigenvectors of A against B; exact for A <= B: B unchanged)."""
    B = np.where(np.isfinite(cov_b), cov_b, 1e12)
    if cov_a is None or not np.all(np.isfinite(cov_a)):
        return B
    J = -np.eye(6)
    J[:3, 3:] = skew(T_a_b[:3, 3])  # the reference's rotation moves the new scan by the lever arm
    A = J @ cov_a @ J.T
    Bs = 0.5 * (B + B.T) + np.eye(6) * 1e-18
    try:
        lam, V = scipy.linalg.eigh(0.5 * (A + A.T), Bs)
    except (np.linalg.LinAlgError, ValueError):
        return B
    if not np.any(lam > 1.0):
        return B
    Vinv = np.linalg.inv(V)
    return B + Vinv.T @ np.diag(np.maximum(lam - 1.0, 0.0)) @ Vinv


def composed_start_cov(cov_ap: np.ndarray | None, T_ap: np.ndarray, cov_pb: np.ndarray, T_pb: np.ndarray) -> np.ndarray:
    """Covariance of the start T_a_b = T_a_p T_p_b (in a's axes) from the network's relative pose of the
    predecessor p to the reference a (``cov_ap``, a's axes; None or zero for a = p) and the prior
    relative to p (``cov_pb``, p's axes).  Both are left perturbations with additive translation
    (T_true = [Exp(dth) R, t + dt]); composed:  dt = dt_ap - [R_ap t_pb]x dth_ap + R_ap dt_pb,
    dth = dth_ap + R_ap dth_pb.  The two errors are taken as independent: the carry (IMU between the
    setups) knows nothing of the network; where absolute sensors at the new setup (GNSS in the ENU
    frame) moved the prior, cov_pb holds p's uncertainty and the sum over-states the start (safe side)."""
    R = T_ap[:3, :3]
    C = rotate_cov(np.where(np.isfinite(cov_pb), cov_pb, 1e12), R)
    if cov_ap is not None:
        J1 = np.eye(6)
        J1[:3, 3:] = -skew(R @ T_pb[:3, 3])
        C = C + J1 @ cov_ap @ J1.T
    return 0.5 * (C + C.T)


def coarse_config(config: icp.ICPConfig, fine: VoxelCloud, prior_cov: np.ndarray) -> icp.ICPConfig:
    """The coarse stage's first correspondence distance follows the start's uncertainty (``prior_cov``:
    the start's covariance against the reference, see ``RegistrationStage.start``; 3 sigma of
    position plus rotation x the scan's 90th-percentile range), never above the configured value: a
    wide search around a good prior only invites wrong partners (columns, repeated facades)."""
    C = np.where(np.isfinite(prior_cov), prior_cov, 1e12)
    s_t = float(np.sqrt(max(np.linalg.eigvalsh(C[:3, :3]).max(), 0.0)))
    s_r = float(np.sqrt(max(np.linalg.eigvalsh(C[3:, 3:]).max(), 0.0)))
    r90 = float(np.percentile(np.linalg.norm(fine.centroids, axis=1), 90)) if len(fine) else 10.0
    reach = 3.0 * (s_t + s_r * r90)
    lo = 4.0 * config.voxel_size
    d = float(np.clip(reach, lo, config.coarse_max_distance))
    return replace(config, coarse_max_distance=d)


def finite_cov(C: np.ndarray) -> np.ndarray:
    """Unknown components (huge or non-finite variance) are capped for the overlap dilation."""
    C = np.where(np.isfinite(C), C, 0.0)
    d = np.minimum(np.diag(C), np.r_[np.full(3, 100.0), np.full(3, 1.0)])
    return np.diag(d)


def level_of(T: np.ndarray) -> np.ndarray:
    """The levelling rotation of a pose (its roll and pitch, yaw removed): levelled <- scan."""
    R = np.asarray(T, float)[:3, :3]
    yaw = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rz.T @ R
