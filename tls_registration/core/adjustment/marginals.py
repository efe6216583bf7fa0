"""Covariances of the unknowns from the last factor of an adjustment: one :class:`Marginals` per solve.

The cofactor matrix of the unknowns is ``Q_xx = S N_r^-1 S^T``: ``N_r`` the regularised normal matrix the
last Gauss-Newton step factored (:mod:`.linear_system`) and ``S = I - H (E^T H)^-1 E^T`` the datum's
S-transformation (:mod:`.datum`; ``S = I`` without a defect).  With ``Q = N_r^-1``, ``W = (E^T H)^-1``,
``F = Q E`` and ``M = E^T Q E`` (``Q`` symmetric):

    Q_xx = Q - (H W) F^T - F (H W)^T + (H W) M (H W)^T                         (:meth:`Marginals.s_transform`)

Only blocks are ever formed: ``Q``'s blocks on the pattern of the factor come from the selected inverse
(:class:`.sparse_solver.BlockFactor`), a block's columns from 6 solves; ``F`` costs one solve per defect.
Covariances are ``s^2 Q_xx`` with ``s^2 = s0_prior^2`` (or ``s0_post^2`` when the adjustment is set to use
the a-posteriori variance factor), in the project-frame perturbation convention ``(dt, dphi)``; a fixed scan
has zero covariance.
"""

from __future__ import annotations

import numpy as np

from tls_registration.core.transforms import rotate_cov, skew

from .datum import DatumConstraints
from .sparse_solver import BlockFactor

__all__ = ["Marginals", "joint_pose_covariance", "relative_covariances"]

B = 6


def _T(x: np.ndarray) -> np.ndarray:
    """Transpose of a matrix or of each matrix of a stack."""
    return np.swapaxes(x, -1, -2)


class Marginals:
    """The covariances of the last solve: ``factor`` its last factor, ``datum`` its datum constraints (None
    without a defect), ``blocks_scan`` the block of every free scan, ``fixed`` the fixed scans, ``nblk`` the
    number of blocks and ``scale`` the variance factor ``s^2``."""

    def __init__(
        self,
        factor: BlockFactor,
        datum: DatumConstraints | None,
        blocks_scan: dict,
        fixed: set,
        nblk: int,
        scale: float,
    ):
        self.factor, self.blocks_scan, self.fixed, self.nblk, self.scale = factor, blocks_scan, fixed, nblk, scale
        factor.selected_inverse()
        self.H = self.Wd = self.F = self.M = None
        if datum is not None:
            E = datum.E
            self.H, self.Wd = datum.H, datum.Wd
            self.F = np.column_stack([factor.solve(E[:, c]) for c in range(E.shape[1])])
            self.M = E.T @ self.F

    # ------------------------------------------------------------ the datum S-transformation
    def s_transform(
        self, Q: np.ndarray, HW_a: np.ndarray, F_a: np.ndarray, HW_b: np.ndarray, F_b: np.ndarray
    ) -> np.ndarray:
        """The (a, b) part of ``S Q S^T`` from the (a, b) part of ``Q`` and the rows a and b of ``H W`` and
        ``F`` (matrices, or stacks of blocks)."""
        return Q - HW_a @ _T(F_b) - F_a @ _T(HW_b) + HW_a @ self.M @ _T(HW_b)

    def _rows(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The blocks b of ``H W`` and of ``F`` (stacks of 6 x d)."""
        return self.H.reshape(self.nblk, B, -1)[b] @ self.Wd, self.F.reshape(self.nblk, B, -1)[b]

    # ------------------------------------------------------------ blocks and columns of Q_xx
    def cofactor_blocks(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The 6x6 blocks (a[i], b[i]) of Q_xx (no variance factor); the pairs must lie in the pattern of
        the factor (the diagonal and every pair of unknowns an observation connects)."""
        out = self.factor.blocks(a, b)
        if self.H is not None:
            out = self.s_transform(out, *self._rows(a), *self._rows(b))
        return out

    def covariance_blocks(self, b: np.ndarray) -> np.ndarray:
        """The diagonal blocks b of ``s^2 Q_xx``, symmetrised."""
        Q = self.cofactor_blocks(b, b)
        return self.scale * 0.5 * (Q + _T(Q))

    def covariance_columns(self, bp: int) -> np.ndarray:
        """The 6 columns of ``s^2 Q_xx`` that belong to block ``bp`` (n x 6): 6 solves with the factor."""
        E = np.zeros((self.nblk * B, B))
        E[bp * B : bp * B + B, :] = np.eye(B)
        col = np.column_stack([self.factor.solve(E[:, c]) for c in range(B)])
        if self.H is not None:
            HW = self.H @ self.Wd  # n x d
            col = self.s_transform(col, HW, self.F, HW[bp * B : bp * B + B], self.F[bp * B : bp * B + B])
        return self.scale * col

    # ------------------------------------------------------------ what the results need
    def pose_covariances(self) -> dict:
        """scan -> 6x6 covariance of every free scan, fixed scans -> zeros."""
        bl = np.array(list(self.blocks_scan.values()), int)
        Cd = self.covariance_blocks(bl) if len(bl) else np.zeros((0, B, B))
        out = dict(zip(self.blocks_scan, Cd))
        for k in self.fixed:
            out[k] = np.zeros((B, B))
        return out

    def target_covariances(self, blocks_tgt: dict) -> dict:
        """target -> 3x3 covariance of its coordinates."""
        tl = np.array(list(blocks_tgt.values()), int)
        Qt = self.cofactor_blocks(tl, tl) if len(tl) else np.zeros((0, B, B))
        return {c: self.scale * Q[:3, :3] for c, Q in zip(blocks_tgt, Qt)}

    def relative_covariances(self, poses: dict, p, scans=None) -> dict:
        """Covariance of the relative pose T_a^-1 T_p for every placed scan a (``scans``: only these), in a's
        axes (left perturbation of T_a_p, translation additive: the convention of the registrations).
        From C_ap = cov(e_a, e_p) (project axes, p's columns of Q_xx):
        C_rel = R_a^T (C_pp + K C_aa K^T - C_pa K^T - K C_ap) R_a, K = [[I, -[t_p - t_a]x], [0, I]] (a's
        rotation error moves p by the lever arm).  {} when p was not placed."""
        if p in self.blocks_scan:
            bp = self.blocks_scan[p]
            col = self.covariance_columns(bp)  # s^2 Q[:, p]  (n x 6)
            C_pp = 0.5 * (col[bp * B : bp * B + B] + col[bp * B : bp * B + B].T)
        elif p in self.fixed:
            col, C_pp = None, np.zeros((B, B))
        else:
            return {}
        Tp = poses[p]
        want = [
            a
            for a in (scans if scans is not None else list(self.blocks_scan) + sorted(self.fixed, key=str))
            if a in poses and (a in self.blocks_scan or a in self.fixed)
        ]
        free = [a for a in want if a in self.blocks_scan]
        bl = np.array([self.blocks_scan[a] for a in free], int)
        C_aa = dict(zip(free, self.covariance_blocks(bl))) if len(bl) else {}
        out = {}
        for a in want:
            if a in self.fixed:
                Caa, Cap = np.zeros((B, B)), np.zeros((B, B))
            else:
                b = self.blocks_scan[a]
                Caa = C_aa[a]
                Cap = np.zeros((B, B)) if col is None else col[b * B : b * B + B]
            Ta = poses[a]
            K = np.eye(B)
            K[:3, 3:] = -skew(Tp[:3, 3] - Ta[:3, 3])
            C = rotate_cov(C_pp + K @ Caa @ K.T - Cap.T @ K.T - K @ Cap, Ta[:3, :3].T)
            out[a] = 0.5 * (C + C.T)
        return out

    def joint_pose_covariance(self, scans: list) -> np.ndarray:
        """The joint covariance (6m x 6m, the m ``scans`` in this order) of the poses: the pose covariances
        on the diagonal, the cross-covariances off it; zero rows for a fixed scan.  Raises ``ValueError``
        for a scan the solve did not place."""
        m = len(scans)
        for a in scans:
            if a not in self.blocks_scan and a not in self.fixed:
                raise ValueError(f"scan {a!r} is not in the last solve")
        C = np.zeros((B * m, B * m))
        for j, p in enumerate(scans):
            if p in self.fixed:
                continue
            col = self.covariance_columns(self.blocks_scan[p])
            for i, a in enumerate(scans):
                if a in self.blocks_scan:
                    b = self.blocks_scan[a]
                    C[i * B : i * B + B, j * B : j * B + B] = col[b * B : b * B + B]
        return 0.5 * (C + C.T)


# ------------------------------------------------------------ of the last solve of a BlockAdjustment
def relative_covariances(ba, p, scans=None) -> dict:
    """Covariance of the relative pose T_a^-1 T_p of the last solve of the adjustment ``ba``, for every
    scan a (``scans``: only these), in a's axes (left perturbation of T_a_p, translation additive: the
    convention of the registrations and of the prealignment's relative prior), from p's columns of Q_xx
    (:meth:`Marginals.relative_covariances`).  A fixed scan has zero covariance.  Scans the last solve did
    not place are left out; {} when there is no factor (nothing adjusted) or p is not in it."""
    if ba.marginals is None or p not in ba.poses:
        return {}
    return ba.marginals.relative_covariances(ba.poses, p, scans)


def joint_pose_covariance(ba, scans: list) -> np.ndarray:
    """The joint covariance (6m x 6m, the m ``scans`` in this order) of the adjusted poses of the last
    solve, in the convention of ``AdjustmentResult.pose_cov`` (project-frame perturbation, s0_prior^2
    Q_xx): its diagonal blocks are the pose covariances, the others the cross-covariances, which are
    far from zero where scans hang on the same registrations (every pose of a chain carries the error of
    its first link).  A fixed scan has zero rows.  For tests of the stated uncertainty over a whole
    network (the spread of a campaign's summed NEES).  O(m) x 6 solves with the last factor.  Raises
    ``ValueError`` when there is no factor or a scan is not in the last solve."""
    if ba.marginals is None:
        raise ValueError("no adjustment solved yet")
    return ba.marginals.joint_pose_covariance(scans)
