"""Cloud-to-cloud distance of a link: how well two registered scans lie on each other, as a surveyor
reads it (Cyclone's cloud-to-cloud error, a point-to-plane M3C2-like measure). I/O-free.

Every point of scan B (placed with its pose) is matched to the nearest point of scan A (placed) within
``reach_m`` whose surface faces the same way (normals within ``max_angle_deg``: a point of B on a wall
is not compared with A's floor next to it); the distance is measured along A's surface normal there (the
voxel normal when known, else the normal of the 10 nearest points by PCA, as for B's), so a sampled
surface's spacing does not count as an error.
Overlap = the share of B's points with such a match (B's non-planar points count as not matched); the
figures are the median and the 95th percentile of the absolute distances (mm).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["cloud_to_cloud", "pca_normals"]


def pca_normals(X: np.ndarray, k: int = 10) -> np.ndarray:
    """Unit normals of points X (n, 3) from their k nearest neighbours (smallest eigenvector); NaN where the
    neighbourhood is not planar (smallest eigenvalue above 10 % of the sum)."""
    X = np.asarray(X, float)
    if len(X) < k:
        return np.full_like(X, np.nan)
    _, idx = cKDTree(X).query(X, k=k)
    P = X[idx] - X[idx].mean(axis=1, keepdims=True)
    C = np.einsum("nki,nkj->nij", P, P) / k
    w, v = np.linalg.eigh(C)
    n = v[:, :, 0]
    flat = w[:, 0] <= 0.1 * np.maximum(w.sum(axis=1), 1e-18)
    n[~flat] = np.nan
    return n


def cloud_to_cloud(
    pa,
    na,
    Ta,
    pb,
    Tb,
    reach_m: float = 0.10,
    max_points: int = 30_000,
    seed: int = 0,
    max_angle_deg: float = 25.0,
    nb=None,
) -> dict:
    """Overlap and point-to-plane distances of scan B's points to scan A's surfaces (module docstring):
    ``overlap`` (0..1), ``median_mm``, ``p95_mm``, ``n`` matched. ``pa``/``pb`` in their scan frames,
    ``na``/``nb`` their normals in their frames (None: estimated, :func:`pca_normals`; pass them when a
    scan is in several links), ``Ta``/``Tb`` the poses in the project frame."""
    pa = np.asarray(pa, float)
    if na is None:
        na = pca_normals(pa)
    ok = np.all(np.isfinite(na), axis=1)
    A = pa[ok] @ Ta[:3, :3].T + Ta[:3, 3]
    N = np.asarray(na, float)[ok] @ Ta[:3, :3].T
    B = np.asarray(pb, float)
    nb = pca_normals(B) if nb is None else np.asarray(nb, float)  # of the full cloud, before thinning
    if len(B) > max_points:
        k = np.random.default_rng(seed).choice(len(B), max_points, replace=False)
        B, nb = B[k], nb[k]
    B = B @ Tb[:3, :3].T + Tb[:3, 3]
    nb = nb @ Tb[:3, :3].T
    empty = {"overlap": 0.0, "median_mm": None, "p95_mm": None, "n": 0}
    if len(A) < 10 or len(B) == 0:
        return empty
    dist, j = cKDTree(A).query(B, distance_upper_bound=reach_m)
    hit = np.isfinite(dist)
    same = np.zeros(len(B), bool)
    jj = np.where(hit, j, 0)
    cos = np.abs(np.einsum("ij,ij->i", nb, N[jj]))
    same[hit] = np.nan_to_num(cos[hit], nan=0.0) >= np.cos(np.radians(max_angle_deg))
    hit &= same
    d = np.abs(np.einsum("ij,ij->i", B[hit] - A[j[hit]], N[j[hit]]))
    if len(d) == 0:
        return empty
    return {
        "overlap": float(hit.mean()),
        "median_mm": float(1000 * np.median(d)),
        "p95_mm": float(1000 * np.percentile(d, 95)),
        "n": int(len(d)),
    }
