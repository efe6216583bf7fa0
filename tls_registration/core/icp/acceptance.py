"""The acceptance tests of a registration: the residual RMS expected at the true pose and the
free-space test."""
from __future__ import annotations

import numpy as np

from ..overlap import freespace_violations
from .config import ICPConfig
from .correspondences import Correspondences
from .freespace import spherical_bins
from .planes import PlaneLevel, ReferenceModel, Samples


def expected_rms(S: Samples, L: PlaneLevel, c: Correspondences, ok: np.ndarray, inl: np.ndarray,
                 T: np.ndarray) -> float:
    """The residual RMS (scaled residuals ``z`` of the inliers, as the test measures it) expected at
    the true pose from the matched planes themselves: ``sqrt(mean(scale^2 (t_s^2 + t_t^2 + (d sin
    theta)^2)))`` with t_s, t_t the source sample's and the target plane's thickness ``sqrt(lambda_min)``
    (range noise included), theta the angle between the two planes' normals and d the distance of the
    sample from the target centroid along the target plane (two scans' voxel grids differ: the nearest
    target centroid is up to a voxel away, and a normal tilted by theta moves the plane there by
    d sin theta), and ``scale`` the residual's scaling to the median noise (see :func:`correspond`).
    0 when the thicknesses are not known (the test then falls back to the noise)."""
    if S.spread is None or L.spreads is None or c.j is None or not inl.any():
        return 0.0
    sel = np.flatnonzero(ok)[inl]
    sc = c.scale[sel] if c.scale is not None else 1.0
    jt = c.j[sel]
    nt = c.nt[sel]
    d = c.q[sel] - L.centroids[jt]
    dn = np.einsum("ij,ij->i", d, nt)
    d_lat2 = np.maximum(np.einsum("ij,ij->i", d, d) - dn * dn, 0.0)
    cos = np.clip(np.einsum("ij,ij->i", S.n[sel] @ T[:3, :3].T, nt), -1.0, 1.0)
    tilt2 = d_lat2 * np.maximum(1.0 - cos * cos, 0.0)
    return float(np.sqrt(np.mean(sc ** 2 * (S.spread[sel] ** 2 + L.spreads[jt] ** 2 + tilt2))))


def freespace_counts(S: Samples, T: np.ndarray, target: ReferenceModel, cfg: ICPConfig) -> tuple[int, int]:
    """(violations, tested) of the free-space test of the samples at pose T against the target's image."""
    qa = S.p @ T[:3, :3].T + T[:3, 3] - target.sensor_origin
    b, rs = spherical_bins(qa)
    return freespace_violations(qa, S.n @ T[:3, :3].T, target.min_range_image[b], cfg.freespace_margin_m)
