"""The slice view of a link and its cloud-to-cloud figures (ROS-free).

The slice: a vertical section through both scans, so the crew sees by eye whether a wall is doubled.

The section plane is vertical and holds both scan positions (the link's line on the plan); points of each
scan within half the slab thickness (5-10 cm) of it are kept, in section coordinates: ``u`` along the
link from scan A (m), ``z`` the project height (m). Each scan is placed with its adjusted pose (the
registration being checked is what put it there). The clouds are the reduced scans of ``/tls/scans``
(scan frame: voxel centroids with their normals), a bounded random subset of each kept per scan id (the
newest stamp wins).

The cloud-to-cloud figures of a link (:func:`cloud_to_cloud`): every centroid of scan B, placed, is
matched to the nearest centroid of scan A within ``reach_m``; its distance is measured along A's voxel
normal (point to plane, as a surveyor's C2C/M3C2 reads it; A's planar voxels only). Overlap = the share
of B's centroids that have such a match; the distances' median and 95th percentile (of absolute values).
"""

from __future__ import annotations

import threading

import numpy as np

from ..core.cloud_to_cloud import cloud_to_cloud, pca_normals

#: the slab thickness a slice may have (m): thinner shows too few points, thicker blurs a doubled wall
THICKNESS_RANGE = (0.05, 0.10)
#: at most this many points of each scan go to the page
MAX_SLICE_POINTS = 20_000


class ScanClouds:
    """The reduced scans (scan frame), at most ``max_points`` each (an even random subset)."""

    def __init__(self, max_points: int = 200_000, max_scans: int = 500, seed: int = 0):
        self.max_points, self.max_scans = int(max_points), int(max_scans)
        self.clouds: dict[str, tuple[int, np.ndarray, np.ndarray | None]] = {}
        self.c2c_cache: dict[tuple, dict] = {}
        self.normals: dict[tuple, np.ndarray] = {}  # (scan id, stamp) -> normals of its centroids
        self.lock = threading.Lock()
        self.rng = np.random.default_rng(seed)

    def put(self, sid: str, stamp_ns: int, xyz: np.ndarray, normals: np.ndarray | None = None) -> None:
        """A scan's centroids (scan frame) and, where known, the unit normals of its planar voxels (NaN
        rows where a voxel is not planar)."""
        xyz = np.asarray(xyz, np.float32).reshape(-1, 3)
        nrm = None if normals is None else np.asarray(normals, np.float32).reshape(-1, 3)
        ok = np.all(np.isfinite(xyz), axis=1)
        xyz, nrm = xyz[ok], None if nrm is None else nrm[ok]
        if len(xyz) > self.max_points:
            j = self.rng.choice(len(xyz), self.max_points, replace=False)
            xyz, nrm = xyz[j], None if nrm is None else nrm[j]
        with self.lock:
            self.clouds.pop(sid, None)
            self.clouds[sid] = (int(stamp_ns), xyz, nrm)
            while len(self.clouds) > self.max_scans:
                self.clouds.pop(next(iter(self.clouds)))

    def slice(self, a: str, b: str, poses: dict, thickness_m: float = 0.08) -> dict:
        """The section of link a-b (``poses``: scan id -> (stamp, T, C) adjusted, or None). Raises
        ValueError naming what is missing."""
        lo, hi = THICKNESS_RANGE
        if not (lo <= float(thickness_m) <= hi):
            raise ValueError(f"thickness: {thickness_m!r} m is outside [{lo}, {hi}]")
        with self.lock:
            ca, cb = self.clouds.get(a), self.clouds.get(b)
        for sid, c, p in ((a, ca, poses.get(a)), (b, cb, poses.get(b))):
            if c is None:
                raise ValueError(f"{sid}: its points have not arrived (/tls/scans)")
            if p is None:
                raise ValueError(f"{sid}: not placed by the adjustment yet")
        return section(ca[1], poses[a][1], cb[1], poses[b][1], float(thickness_m)) | {"a": a, "b": b}

    def link_figures(self, a: str, b: str, poses: dict) -> dict | None:
        """The cloud-to-cloud figures of link a-b at the current poses (cached per pose pair); None when a
        cloud, its normals or a pose is missing."""
        with self.lock:
            ca, cb = self.clouds.get(a), self.clouds.get(b)
        pa, pb = poses.get(a), poses.get(b)
        if ca is None or cb is None or pa is None or pb is None:
            return None
        key = (a, b, ca[0], cb[0], pa[1].tobytes(), pb[1].tobytes())
        hit = self.c2c_cache.get(key)
        if hit is None:
            hit = cloud_to_cloud(ca[1], self._normals(a, ca), pa[1], cb[1], pb[1], nb=self._normals(b, cb))
            if len(self.c2c_cache) > 4 * self.max_scans:
                self.c2c_cache.clear()
            self.c2c_cache[key] = hit
        return hit

    def _normals(self, sid: str, c: tuple) -> np.ndarray:
        """The scan's normals: given with it, else estimated once from its centroids."""
        if c[2] is not None:
            return c[2]
        key = (sid, c[0])
        if key not in self.normals:
            if len(self.normals) > self.max_scans:
                self.normals.clear()
            self.normals[key] = pca_normals(c[1])
        return self.normals[key]


def section(pa: np.ndarray, Ta: np.ndarray, pb: np.ndarray, Tb: np.ndarray, thickness_m: float, seed: int = 0) -> dict:
    """The points of two scans (scan frames, placed with ``Ta`` / ``Tb``) within ``thickness_m / 2`` of the
    vertical plane through both scan positions, as ``u`` (along the link from A, m) and ``z`` (m)."""
    oa, ob = Ta[:3, 3], Tb[:3, 3]
    d = ob[:2] - oa[:2]
    L = float(np.hypot(*d))
    e = d / L if L > 1e-6 else np.array([1.0, 0.0])
    n = np.array([-e[1], e[0]])
    rng = np.random.default_rng(seed)
    out = {"length_m": L, "thickness_m": thickness_m, "origin": oa[:2].tolist(), "dir": e.tolist()}
    for key, p, T in (("pa", pa, Ta), ("pb", pb, Tb)):
        X = np.asarray(p, float) @ T[:3, :3].T + T[:3, 3]
        rel = X[:, :2] - oa[:2]
        keep = np.abs(rel @ n) <= 0.5 * thickness_m
        u, z = rel[keep] @ e, X[keep, 2]
        if len(u) > MAX_SLICE_POINTS:
            j = rng.choice(len(u), MAX_SLICE_POINTS, replace=False)
            u, z = u[j], z[j]
        out[key] = np.round(np.c_[u, z], 4).reshape(-1).tolist()
        out["n_" + key] = int(len(u))
    return out
