"""A 1-D search along a weakly determined translation direction (a corridor's axis) within the prior.

An ICP result whose translation along a direction ``u`` is weakly determined (a corridor: walls,
floor and ceiling all run along u) is right in every other direction, but along u it rests wherever
its start put it: the few planes that fix u (a far end wall, a door jamb) lie farther from it than the
fine stage's correspondence distance, and the coarse stage's robust kernel discards them among the
many well-fitting walls.  This module scores offsets ``s`` of the result along u by the planes that
face u, without re-running the ICP for each offset:

every source plane sample whose normal faces u (``|n.u| >= FACE_COS`` in the target frame) is moved
along u over the offset grid (step ``step``); at each grid offset its nearest target plane centroid
(the reference model's k-d tree, one vectorised query over all samples and offsets), if its normal
agrees (``cos >= normal_cos_min``, oriented normals) and it faces u as well, gives the offset at
which the sample would lie exactly on that plane, ``s* = s - r / (n_t . u)`` (r the point-to-plane
residual at s), kept when it lies within the grid cell's reach of s.  These votes - one per sample and
target plane, a sample's votes within the vote half-width ``h`` merged into one - form the profile:
``score(s)`` = the number of samples voting within ``+-h`` of s.  Along a featureless stretch the
votes are scattered (chance matches of corners and edges); at the offset where an end wall meets its
counterpart all its samples vote within the noise of one value.

:func:`axial_profile` returns the profile, its best peak and the best peak farther than ``exclusion``
from it; the caller (core/registration/axial_search.py, ``AxialSearch._axial``) decides whether the peak is
distinct, verifies it by the fine ICP and the prior test, and says so in the result's reasons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import icp
from .voxels import VoxelCloud

#: a sample or a target plane counts as facing u when |n . u| is at least this (60 deg from u)
FACE_COS = 0.5


@dataclass
class AxialProfile:
    u: np.ndarray  # (3,) the direction, target frame
    offsets: np.ndarray  # (k,) grid of the profile (m, along u from the result's position)
    score: np.ndarray  # (k,) samples voting within +-h of each offset
    n_facing: int  # source samples facing u
    n_votes: int  # votes after merging
    peak: float = float("nan")  # offset of the best peak (median of its votes)
    peak_score: int = 0
    second: float = float("nan")  # best offset farther than the exclusion from the peak
    second_score: int = 0
    h: float = 0.0
    step: float = 0.0

    @property
    def ratio(self) -> float:
        """Second peak over the best one (0: a single peak, 1: two equal ones)."""
        return self.second_score / self.peak_score if self.peak_score else 1.0


def facing_samples(fine: VoxelCloud, cfg: icp.ICPConfig) -> tuple[np.ndarray, np.ndarray]:
    """The source's plane samples as the ICP makes them (own or borrowed ancestor normals), source frame."""
    c, n, _ = icp.voxel_planes(fine, cfg.min_source_points, cfg.max_source_planarity, True)
    return c, n


def axial_profile(
    samples: tuple[np.ndarray, np.ndarray],
    model: icp.ReferenceModel,
    T: np.ndarray,
    u: np.ndarray,
    lo: float,
    hi: float,
    step: float,
    h: float,
    exclusion: float,
    normal_cos_min: float = 0.8,
    max_queries: int = 2_000_000,
) -> AxialProfile:
    """Profile of the pose ``T`` (target <- source) shifted by s u, s in [lo, hi] (grid ``step``):
    see the module docstring.  ``samples``: :func:`facing_samples` of the source.  The samples facing
    u are thinned evenly when offsets x samples would exceed ``max_queries``."""
    u = np.asarray(u, float) / np.linalg.norm(u)
    c, n = samples
    R = T[:3, :3]
    q = c @ R.T + T[:3, 3]
    nq = n @ R.T
    face = np.abs(nq @ u) >= FACE_COS
    q, nq = q[face], nq[face]
    offs = np.arange(np.ceil(lo / step), np.floor(hi / step) + 1) * step
    if len(offs) == 0:
        offs = np.array([0.5 * (lo + hi)])
    m = len(q)
    if m * len(offs) > max_queries:
        keep = np.linspace(0, m - 1, max(max_queries // len(offs), 1)).astype(int)
        q, nq, m = q[keep], nq[keep], len(keep)
    grid = np.arange(lo, hi + 0.25 * h, 0.5 * h)
    out = AxialProfile(u, grid, np.zeros(len(grid), int), int(face.sum()), 0, h=h, step=step)
    if m == 0 or len(model.fine.centroids) == 0:
        return out
    L = model.fine
    Q = (q[None, :, :] + offs[:, None, None] * u).reshape(-1, 3)
    d, j = L.tree.query(Q, distance_upper_bound=1.5 * L.voxel_size + step)
    idx = np.flatnonzero(np.isfinite(d))
    jj = j[idx]
    si, oi = idx % m, idx // m
    nt = L.normals[jj]
    nu = nt @ u
    good = (np.einsum("ij,ij->i", nt, nq[si]) >= normal_cos_min) & (np.abs(nu) >= FACE_COS)
    idx, jj, si, oi, nt, nu = idx[good], jj[good], si[good], oi[good], nt[good], nu[good]
    r = np.einsum("ij,ij->i", nt, Q[idx] - L.centroids[jj])
    s_star = offs[oi] - r / nu
    near = np.abs(s_star - offs[oi]) <= step
    si, jj, s_star = si[near], jj[near], s_star[near]
    if not len(si):
        return out
    # one vote per (sample, plane); then a sample's votes within h of each other merged into one
    key = si.astype(np.int64) * (len(L.centroids) + 1) + jj
    _, first = np.unique(key, return_index=True)
    si, s_star = si[first], s_star[first]
    o = np.lexsort((s_star, si))
    si, s_star = si[o], s_star[o]
    new = np.r_[True, (si[1:] != si[:-1]) | (np.diff(s_star) > h)]
    grp = np.cumsum(new) - 1
    v = np.bincount(grp, weights=s_star) / np.bincount(grp)
    v.sort()
    out.n_votes = len(v)
    sc = np.searchsorted(v, grid + h, side="right") - np.searchsorted(v, grid - h, side="left")
    out.score = sc
    i1 = int(np.argmax(sc))
    if sc[i1] == 0:
        return out
    a, b = np.searchsorted(v, grid[i1] - h, side="left"), np.searchsorted(v, grid[i1] + h, side="right")
    out.peak, out.peak_score = float(np.median(v[a:b])), int(sc[i1])
    far = np.abs(grid - out.peak) > exclusion
    if far.any():
        i2 = int(np.flatnonzero(far)[np.argmax(sc[far])])
        out.second, out.second_score = float(grid[i2]), int(sc[i2])
    return out
