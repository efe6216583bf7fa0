"""Per-voxel moments and their eigen-decomposition: the mean and population covariance of a voxel's
points from their sums, the eigenvalues (ascending) and the normal (eigenvector of the smallest) in
closed form, and the planarity ``lambda_min / sum(lambda)`` (the "surface variation": 0 for points on a
perfect plane, 1/3 for an isotropic blob)."""

from __future__ import annotations

import numpy as np

from .. import parallel


def mean_cov(counts, S):
    """(mean (m, 3), population covariance (m, 3, 3), its entry columns for :func:`voxel_eig`) in
    voxel-local coordinates from the sums of :func:`~.reduction.moment_sums` (``S`` is divided in place)."""
    nf = counts.astype(np.float64)
    S /= nf
    mean = np.stack([S[0], S[1], S[2]], axis=1)
    # (S[a] holds the same values as mean[:, a], contiguous)
    c00 = S[3] - S[0] ** 2
    c01 = S[4] - S[0] * S[1]
    c02 = S[5] - S[0] * S[2]
    c11 = S[6] - S[1] ** 2
    c12 = S[7] - S[1] * S[2]
    c22 = S[8] - S[2] ** 2
    return mean, sym_stack(c00, c01, c02, c11, c12, c22), [c00, c11, c22, c01, c02, c12]


def sym_stack(c00, c01, c02, c11, c12, c22) -> np.ndarray:
    """The (m, 3, 3) symmetric matrices of the six entry columns: written as nine contiguous rows and
    transposed in one copy (the same array as nine strided column writes, at a fraction of their cost)."""
    m = len(c00)
    t = np.empty((9, m))
    t[0] = c00
    t[1] = t[3] = c01
    t[2] = t[6] = c02
    t[4] = c11
    t[5] = t[7] = c12
    t[8] = c22
    return np.ascontiguousarray(t.T).reshape(m, 3, 3)


def planarity(evals: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """lambda_min / sum(lambda) of each voxel's eigenvalues, 1/3 for a voxel of fewer than 3 points
    (no defined normal) or without spread."""
    tot = evals[:, 0] + evals[:, 1] + evals[:, 2]  # = evals.sum(axis=1), bit for bit
    out = np.where(tot > 0, evals[:, 0] / np.where(tot > 0, tot, 1.0), 1.0 / 3.0)
    out[counts < 3] = 1.0 / 3.0
    return out


def signs(flip: np.ndarray) -> np.ndarray:
    """(m, 1) factors -1 where ``flip``, else 1: ``normals *= signs(flip)`` is ``normals[flip] *= -1``
    (x * 1 = x), without the boolean gather and scatter."""
    return np.where(flip, -1.0, 1.0)[:, None]


def voxel_eig(cov: np.ndarray, counts: np.ndarray, cols=None) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and normal (eigenvector of the smallest) of each voxel's covariance, for
    voxels of at least 3 points; a voxel of 1 or 2 points has no plane: its eigenvalues are (0, 0,
    trace) (exact for a covariance of rank <= 1) and its normal is a placeholder, +z, that nothing uses
    (:meth:`~.cloud.VoxelCloud.planar` needs >= 3 points; its planarity is 1/3); at fine voxel sizes
    many voxels of a scan are that small.  The others get exactly :func:`sym3_eig_min`'s values
    (row-wise arithmetic).  Shared by :func:`~.reduction.reduce`, :meth:`~.cloud.VoxelCloud.coarsen`
    and io/reduced.py's rebuild.
    ``cols``: optional contiguous columns (c00, c11, c22, c01, c02, c12) of ``cov`` (the same values; the
    entries are read from them instead of gathered from the stack)."""
    cols = _cov_columns(cov) if cols is None else cols
    big = np.asarray(counts) >= 3
    if big.all():
        return _sym3_eig_min_chunked(cols)
    m = len(cov)
    evals = np.zeros((m, 3))
    normals = np.zeros((m, 3))
    normals[:, 2] = 1.0
    idx = np.flatnonzero(big)
    if len(idx):
        e, n = _sym3_eig_min_chunked([np.take(c, idx) for c in cols])
        evals[idx], normals[idx] = e, n
    small = np.flatnonzero(~big)
    evals[small, 2] = np.maximum(np.take(cols[0], small) + np.take(cols[1], small) + np.take(cols[2], small), 0.0)
    return evals, normals


def _cov_columns(A: np.ndarray) -> list[np.ndarray]:
    """The six distinct entries (a00, a11, a22, a01, a02, a12) of a stack of symmetric 3x3 matrices (views)."""
    return [A[:, 0, 0], A[:, 1, 1], A[:, 2, 2], A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]]


def _sym3_eig_min_chunked(cols: list[np.ndarray], size: int = 1 << 17) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sym3_eig_min` of the matrices given by their entry columns (:func:`_cov_columns`) on the
    two threads, each on one half of the matrices (row-wise arithmetic: the same result), in spans of
    at most ``size`` matrices (bounded temporaries)."""
    m = len(cols[0])
    evals = np.empty((m, 3))
    vecs = np.empty((m, 3))
    if m <= 2 * _EIG_BLOCK or parallel.threads() < 2:
        _sym3_eig_min_cols(cols, 0, m, evals, vecs)
        return evals, vecs

    def block(a, b):
        _sym3_eig_min_cols(cols, a, b, evals[a:b], vecs[a:b])

    parallel.run(block, parallel.spans(m, min(size, -(-m // 2))))
    return evals, vecs


#: matrices per block of :func:`sym3_eig_min`: its two dozen temporaries of a block stay in the cache
_EIG_BLOCK = 8192


def sym3_eig_min(
    A: np.ndarray, evals: np.ndarray | None = None, vecs: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and the eigenvector of the smallest eigenvalue of many symmetric 3x3
    matrices, closed form (trigonometric solution; much cheaper than ``np.linalg.eigh`` on stacks),
    in blocks of :data:`_EIG_BLOCK` matrices (row-wise arithmetic: the result does not depend on the
    blocks).  ``evals`` / ``vecs``: optional (m, 3) outputs."""
    m = len(A)
    evals = np.empty((m, 3)) if evals is None else evals
    vecs = np.empty((m, 3)) if vecs is None else vecs
    _sym3_eig_min_cols(_cov_columns(A), 0, m, evals, vecs)
    return evals, vecs


def _sym3_eig_min_cols(cols: list[np.ndarray], r0: int, r1: int, evals: np.ndarray, vecs: np.ndarray) -> None:
    """:func:`sym3_eig_min` of the matrices r0:r1 of the entry columns ``cols``, into ``evals`` and
    ``vecs`` (r1 - r0 rows), in blocks of :data:`_EIG_BLOCK`."""
    for a in range(r0, r1, _EIG_BLOCK):
        b = min(a + _EIG_BLOCK, r1)
        _sym3_eig_min_block([np.ascontiguousarray(c[a:b]) for c in cols], evals[a - r0 : b - r0], vecs[a - r0 : b - r0])


def _sym3_eig_min_block(cols: list[np.ndarray], evals: np.ndarray, vec: np.ndarray) -> None:
    """:func:`sym3_eig_min` of one block (its entry columns, contiguous), into ``evals`` and ``vec``."""
    a00, a11, a22, a01, a02, a12 = cols
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    ok = p > 1e-300
    ps = np.where(ok, p, 1.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
    r = np.clip(det / (2.0 * ps**3), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    l_max = q + 2.0 * p * np.cos(phi)
    l_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    l_mid = 3.0 * q - l_max - l_min
    evals[:, 0] = np.where(ok, l_min, q)
    evals[:, 1] = np.where(ok, l_mid, q)
    evals[:, 2] = np.where(ok, l_max, q)
    np.maximum(evals, 0.0, out=evals)
    # null vector of A - l_min I: the largest cross product of two of its rows, r0 x r1, r0 x r2,
    # r1 x r2 (component by component: no (m, 3, 3) stacks)
    d0, d1, d2 = a00 - l_min, a11 - l_min, a22 - l_min
    c01 = (a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01)
    c02 = (a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02)
    c12 = (d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02)
    n01, n02, n12 = (x * x + y * y + z * z for x, y, z in (c01, c02, c12))
    b02 = n02 > n01  # argmax, first of equals
    best = np.where(b02, n02, n01)
    b12 = n12 > best
    best = np.where(b12, n12, best)
    norm = np.sqrt(best)
    good = norm > 0
    norm = np.where(good, norm, 1.0)
    for i in range(3):
        vec[:, i] = np.where(b12, c12[i], np.where(b02, c02[i], c01[i])) / norm
    vec[~good] = (0.0, 0.0, 1.0)
