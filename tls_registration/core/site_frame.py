"""The site frame of a run whose project frame is the levelled first scan: the levelled transform project ->
site east-north-up frame that the control points determine (guide 6.3.1: the registration block transformed
into the control frame by the control points as datum).

Model. Both frames are levelled - the project frame by the inclinometers (the first scan's roll and pitch,
or all of them with the ``levelled`` datum), the site frame by its definition (the ENU frame of the site
reference, its z the ellipsoid normal there) - so the transform has four parameters:

    X_site = Rz(kappa) X_project + t,        f = (t_x, t_y, t_z, kappa)

(core/adjustment/observations.py ``SiteFrame``; the deflection of the vertical, arcseconds, is left to the
inclinometers' sigma). ``f`` is an unknown of the block adjustment, estimated with the poses from the
control points' coordinates (``ControlCoordinates`` with ``frame``); this module gives its start value
(:func:`levelled_fit`) and the poses in the site frame with their covariance (:func:`site_poses`).

Pose in the site frame: ``R_s = Rz R``, ``t_s = Rz t_p + t``. With the adjustment's project-frame
perturbation of the pose ``(dt, dphi)`` and the frame's ``(dt_f, dkappa)``, the site-frame perturbation is
``dt_s = Rz dt + dt_f + dkappa e_z x (Rz t_p)``, ``dphi_s = Rz dphi + dkappa e_z``:

    C_s = J_p C_pp J_p^T + J_f C_ff J_f^T + J_p C_pf J_f^T + J_f C_fp J_p^T,
    J_p = diag(Rz, Rz),   J_f = [[I, e_z x (Rz t_p)], [0, e_z]]

with ``C_pf`` the cross-covariance of the pose and the frame (one block column of ``Q_xx``,
core/adjustment/marginals.py): every pose carries the frame's uncertainty, correlated with its own.
"""

from __future__ import annotations

import math

import numpy as np

from .adjustment.observations import SiteFrame

__all__ = ["levelled_fit", "site_poses", "frame_sigmas"]


def levelled_fit(P: np.ndarray, X: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """T_site_project (4x4, rotation about z only) minimising sum w_i |T P_i - X_i|^2: the plane rotation of
    the centred plan coordinates (weighted Procrustes in 2D) and the mean offset; needs two points apart in
    plan."""
    P, X = np.asarray(P, float).reshape(-1, 3), np.asarray(X, float).reshape(-1, 3)
    w = np.ones(len(P)) if w is None else np.asarray(w, float)
    w = w / w.sum()
    mp, mx = w @ P, w @ X
    a, b = P[:, :2] - mp[:2], X[:, :2] - mx[:2]
    s = np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    c = np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    k = math.atan2(s, c)
    T = SiteFrame.matrix([0.0, 0.0, 0.0, k])
    T[:3, 3] = mx - T[:3, :3] @ mp
    return T


def frame_sigmas(C: np.ndarray) -> dict:
    """The sigmas of the frame's parameters (m, and kappa in mgon and deg) from its 4x4 covariance."""
    s = np.sqrt(np.maximum(np.diag(np.asarray(C, float)), 0.0))
    return {"t_m": s[:3].tolist(), "kappa_rad": float(s[3]), "kappa_deg": math.degrees(s[3])}


def site_poses(marginals, poses: dict, frame: dict, scans) -> dict:
    """scan -> (T_site_scan, 6x6 covariance in the site frame) for the ``scans`` of the last solve
    (``marginals`` its core/adjustment/marginals.py Marginals, ``poses`` its adjusted T_project_scan,
    ``frame`` its ``AdjustmentResult.site_frames`` record); the model in the module docstring. A scan the
    solve holds fixed has only the frame's uncertainty."""
    f = np.asarray(frame["value"], float)
    T_sp = SiteFrame.matrix(f)
    Rz = T_sp[:3, :3]
    C_ff = np.asarray(frame["covariance"], float)
    col = marginals.covariance_columns(int(frame["block"])) if marginals is not None else None
    ez = np.array([0.0, 0.0, 1.0])
    out = {}
    for s in scans:
        # a scan the solve did not place (e.g. placed by its prior only) has no covariance with the frame
        if s not in poses or (marginals is not None and s not in marginals.blocks_scan and s not in marginals.fixed):
            continue
        T = poses[s]
        Jp = np.zeros((6, 6))
        Jp[:3, :3] = Jp[3:, 3:] = Rz
        Jf = np.zeros((6, 4))
        Jf[:3, :3] = np.eye(3)
        Jf[:3, 3] = np.cross(ez, Rz @ T[:3, 3])
        Jf[3:, 3] = ez
        C = Jf @ C_ff @ Jf.T
        b = None if marginals is None else marginals.blocks_scan.get(s)
        if b is not None:
            blk = marginals.covariance_blocks(np.array([b]))[0]
            C_pf = col[b * 6 : b * 6 + 6, :4]
            X = Jp @ C_pf @ Jf.T
            C = C + Jp @ blk @ Jp.T + X + X.T
        out[s] = (T_sp @ T, 0.5 * (C + C.T))
    return out
