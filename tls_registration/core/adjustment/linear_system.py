"""The linear system of a Gauss-Newton step: the unknowns and their 6-blocks, the whitened design matrix, and
the regularised normal matrix with its block pattern.

Unknowns: one 6-block per free scan pose (project-frame perturbation ``(dt, dphi)``), in the order of the
network's scans, then one per free target: its 3 coordinates and 3 padding parameters that no observation
touches (weight 1 on the diagonal of ``N``, so that every block is 6x6 and positive definite), then one per
instrument parameter (an inclinometer's tilt offset: 2 parameters and 4 padding), then one per levelled
transform to the site frame (observations.py ``SiteFrame``: 4 parameters and 2 padding).

Whitened rows: an observation with residual ``v``, Jacobian ``J`` and covariance ``C = L L^T`` gives the
rows ``W J`` and ``W v`` with ``W = L^-1``, so that ``N = A^T A = J^T C^-1 J`` and the step solves
``N dx = -A^T (W v)``.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

__all__ = ["Unknowns", "assemble", "block_pattern", "regularised_normal_matrix"]


@dataclass
class Unknowns:
    """What one solve estimates: the scans it places, those it holds fixed, and the block of every free scan
    and target."""

    used: list  # scans with an active observation (network order)
    fixed: set  # scans held fixed: frozen ones and the 'first' datum's scan
    datum_scan: Hashable | None  # the scan the 'first' datum fixes (None for the other datums)
    blocks_scan: dict  # free scan -> block
    blocks_tgt: dict  # free target -> block (after the scans)
    unconnected: list = field(default_factory=list)  # scans without an active observation, with reason
    blocks_par: dict = field(default_factory=dict)  # instrument parameter (inclinometer offset) -> block
    blocks_frame: dict = field(default_factory=dict)  # levelled transform to the site frame -> block

    @property
    def nblk(self) -> int:
        return len(self.blocks_scan) + len(self.blocks_tgt) + len(self.blocks_par) + len(self.blocks_frame)


def assemble(groups: list, nblk: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """The whitened design matrix A (n x 6 nblk) and residual vector W v of the linearised groups (rows in
    the order of the groups and their observations; columns of fixed unknowns left out)."""
    rows, cols, vals, rw = [], [], [], []
    off = 0
    for g in groups:
        m, d = g.v.shape
        rw.append(np.einsum("mab,mb->ma", g.W, g.v).ravel())
        r0 = off + np.arange(m)[:, None] * d + np.arange(d)[None, :]  # (m, d)
        for bidx, J in g.slots:
            ok = bidx >= 0
            if not np.any(ok):
                continue
            WJ = g.W[ok] @ J[ok]  # (mk, d, 6)
            c0 = bidx[ok][:, None] * 6 + np.arange(6)[None, :]  # (mk, 6)
            rows.append(np.broadcast_to(r0[ok][:, :, None], WJ.shape).ravel())
            cols.append(np.broadcast_to(c0[:, None, :], WJ.shape).ravel())
            vals.append(WJ.ravel())
        off += m * d
    n = off
    if rows:
        A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, nblk * 6))
    else:
        A = sp.csr_matrix((n, nblk * 6))
    return A, (np.concatenate(rw) if rw else np.zeros(0))


def block_pattern(groups: list, nblk: int) -> np.ndarray:
    """The block pattern of N (which the observations fix): sorted keys ``row * nblk + column`` of the
    non-zero 6x6 blocks, the diagonal included."""
    keys = [np.arange(nblk) * (nblk + 1)]
    for g in groups:
        for ba, _ in g.slots:
            for bb, _ in g.slots:
                ok = (ba >= 0) & (bb >= 0)
                keys.append(ba[ok] * nblk + bb[ok])
    return np.unique(np.concatenate(keys))


def regularised_normal_matrix(
    N: sp.spmatrix,
    piv: list,
    blocks_tgt: dict,
    nblk: int,
    blocks_par: dict | None = None,
    blocks_frame: dict | None = None,
) -> sp.csc_matrix:
    """``N`` plus 1 on the padding parameters of the targets, the instrument parameters and the site frames
    and, on the pivot
    parameters of the datum defect (minimal constraints, :mod:`.datum`), the weight ``mean(diag N)``."""
    diagN = N.diagonal()
    reg = np.zeros(nblk * 6)
    for b in blocks_tgt.values():
        reg[b * 6 + 3 : b * 6 + 6] = 1.0
    for b in (blocks_par or {}).values():
        reg[b * 6 + 2 : b * 6 + 6] = 1.0
    for b in (blocks_frame or {}).values():
        reg[b * 6 + 4 : b * 6 + 6] = 1.0
    scale = float(np.mean(diagN[diagN > 0])) if np.any(diagN > 0) else 1.0
    if piv:
        reg[piv] += scale
    return (N + sp.diags(reg)).tocsc()
