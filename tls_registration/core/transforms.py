"""Rigid transforms (SE(3)) and the covariance convention used everywhere in this project.

A pose is a 4x4 homogeneous matrix ``T_a_b`` that carries coordinates from frame ``b`` into frame ``a``:
``x_a = t + R x_b`` (the guide's equation 1).  ``T_project_scan`` places a scan in the project frame;
a pairwise registration ``T_a_b`` places scan B in scan A's frame.

Covariance convention (6x6, order x, y, z, rotation about X, Y, Z; metres and radians, the order of
``geometry_msgs/PoseWithCovariance``): the error of a pose ``T_a_b`` is a small vector
``delta = (dt, dphi)`` *expressed in the parent frame a*, such that

    R_true = Exp(dphi) R_est,     t_true = t_est + dt.

So a translation sigma is directly the uncertainty of the scan's origin in the parent frame, and a
rotation sigma is a rotation about the parent's axes (for a levelled scan: roll, pitch, yaw).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "make_T",
    "inv",
    "compose",
    "rot_of",
    "trans_of",
    "exp_so3",
    "log_so3",
    "skew",
    "apply",
    "rpy_of",
    "from_xyz_rpy",
    "delta",
    "boxplus",
    "adjoint_delta",
    "rotation_angle_deg",
    "orthonormalize",
]


def skew(v: np.ndarray) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def skew_batch(v: np.ndarray) -> np.ndarray:
    """:func:`skew` of every vector of a (..., 3) array: (..., 3, 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def rotate_cov(cov: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Express a 6x6 parent-frame pose covariance (translation, rotation) in a frame rotated by R^T:
    B cov B^T with B = diag(R, R)."""
    B = np.zeros((6, 6))
    B[:3, :3] = R
    B[3:, 3:] = R
    return B @ cov @ B.T


def exp_so3(phi: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(phi, dtype=float)).as_matrix()


def log_so3(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def make_T(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def rot_of(T: np.ndarray) -> np.ndarray:
    return T[:3, :3]


def trans_of(T: np.ndarray) -> np.ndarray:
    return T[:3, 3]


def inv(T: np.ndarray) -> np.ndarray:
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def compose(*Ts: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    for T in Ts:
        out = out @ T
    return out


def apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Transform an (N, 3) array of points."""
    return pts @ T[:3, :3].T + T[:3, 3]


def from_xyz_rpy(xyz, rpy) -> np.ndarray:
    """Pose from a position and roll, pitch, yaw (rad; R = Rz(yaw) Ry(pitch) Rx(roll))."""
    return make_T(Rotation.from_euler("ZYX", [rpy[2], rpy[1], rpy[0]]).as_matrix(), np.asarray(xyz, float))


def rpy_of(T: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of a pose, inverse of :func:`from_xyz_rpy`."""
    yaw, pitch, roll = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX")
    return np.array([roll, pitch, yaw])


def boxplus(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Apply a parent-frame perturbation ``d = (dt, dphi)`` to ``T`` (see module docstring)."""
    out = np.eye(4)
    out[:3, :3] = exp_so3(d[3:6]) @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + d[:3]
    return out


def delta(T_true: np.ndarray, T_est: np.ndarray) -> np.ndarray:
    """The perturbation d with ``T_true = boxplus(T_est, d)``."""
    d = np.empty(6)
    d[:3] = T_true[:3, 3] - T_est[:3, 3]
    d[3:] = log_so3(T_true[:3, :3] @ T_est[:3, :3].T)
    return d


def adjoint_delta(T_a_b: np.ndarray, T_b_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of the composed pose ``T_a_c = T_a_b T_b_c`` with respect to the parent-frame
    perturbations of ``T_a_b`` (J1) and of ``T_b_c`` (J2), to first order:
    ``d_ac = J1 d_ab + J2 d_bc``.  Use them to propagate covariances through a chain."""
    R_ab = T_a_b[:3, :3]
    t_bc = T_b_c[:3, 3]
    # t_ac = t_ab + R_ab t_bc ; R_ac = R_ab R_bc
    J1 = np.eye(6)
    J1[:3, 3:] = -skew(R_ab @ t_bc)
    J2 = np.zeros((6, 6))
    J2[:3, :3] = R_ab
    J2[3:, 3:] = R_ab
    return J1, J2


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees (0..180), from ``||R - I||_F = 2 sqrt(2) sin(angle / 2)``.

    Unlike ``arccos((trace R - 1) / 2)`` this is accurate for small angles and is 0 only for R = I: a
    matrix that drifted off SO(3) (trace above 3, e.g. R scaled by 1.01) read as exactly 0 deg with the
    arccos, hiding the error."""
    f = float(np.linalg.norm(np.asarray(R, float) - np.eye(3)))
    return float(np.degrees(2.0 * np.arcsin(min(1.0, f / (2.0 * np.sqrt(2.0))))))


def orthonormalize(T: np.ndarray) -> np.ndarray:
    """The pose (4x4, or a rotation 3x3, or a stack of either) with its rotation replaced by the nearest
    rotation matrix (SVD, determinant +1); the translation is kept.

    Products like ``T_a @ inv(T_a) @ T`` with ``inv`` using ``R^T`` double a rotation's departure from
    orthonormality; chained scan after scan (a registration inherits its reference's, the new pose gets
    twice that) it grows exponentially: 1e-13 at the 5th scan of a chain, 1 % at the 40th.  Poses and
    measurements are projected back where they enter the network (core/adjustment/)."""
    A = np.array(T, dtype=float, copy=True)
    R = A[..., :3, :3]
    U, _, Vt = np.linalg.svd(R)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    A[..., :3, :3] = U @ Vt
    return A
