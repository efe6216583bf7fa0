"""The reduced scan on ``/tls/scans``: one PointCloud2 point per voxel, with the voxel's moments.

Fields: x, y, z (voxel centroid, float64, scan frame), count (uint32 points in the voxel), cxx, cxy,
cxz, cyy, cyz, czz (float32, the point covariance of the voxel, m^2), voxel (float32, the voxel edge in
m, the same in every point: under ``scene_preset: auto`` the ingest chose it from the project's first scan,
and the ICP node takes it from here, core/voxels/choice.py). From these the receiver
rebuilds the exact :class:`~tls_registration.core.voxels.VoxelCloud` (normals, planarity, and any
coarser level by merging moments), so ICP downstream works on the same data as in one process.
Frame id = the scan id; stamp = the source PointCloud2's stamp.
"""

from __future__ import annotations

import numpy as np

from ..core.voxels import VoxelCloud, pack_keys, voxel_eig, voxel_indices
from . import messages, pointcloud2

_COV = (("cxx", 0, 0), ("cxy", 0, 1), ("cxz", 0, 2), ("cyy", 1, 1), ("cyz", 1, 2), ("czz", 2, 2))


def to_msg(stamp_ns: int, scan_id: str, vc: VoxelCloud):
    attrs = {"count": vc.counts.astype(np.uint32)}
    for name, a, b in _COV:
        attrs[name] = vc.covariances[:, a, b].astype(np.float32)
    attrs["voxel"] = np.full(len(vc), vc.voxel_size, dtype=np.float32)
    return messages.pointcloud(stamp_ns, scan_id, vc.centroids, attrs, xyz_dtype=np.float64)


def voxel_of(msg, default: float | None = None) -> float | None:
    """The voxel edge (m) a reduced scan message states (its ``voxel`` field, rounded to the micrometre
    its float32 holds), else ``default`` (a message without the field)."""
    f = pointcloud2.decode_fields(msg)
    v = f.get("voxel")
    return round(float(v[0]), 6) if v is not None and len(v) else default


def from_msg(msg, voxel_size: float) -> VoxelCloud:
    """The :class:`VoxelCloud` of a reduced scan message, keyed at the voxel the message states
    (:func:`voxel_of`; ``voxel_size`` for a message without it)."""
    f = pointcloud2.decode_fields(msg)
    v = f.get("voxel")
    voxel_size = round(float(v[0]), 6) if v is not None and len(v) else voxel_size
    c = np.stack([f["x"], f["y"], f["z"]], axis=1).astype(np.float64)
    m = len(c)
    cov = np.empty((m, 3, 3))
    for name, a, b in _COV:
        cov[:, a, b] = cov[:, b, a] = f[name]
    counts = f["count"].astype(np.int64)
    keys = pack_keys(voxel_indices(c, voxel_size))
    evals, normals = voxel_eig(cov, counts)
    tot = evals.sum(axis=1)
    planarity = np.where(tot > 0, evals[:, 0] / np.where(tot > 0, tot, 1.0), 1.0 / 3.0)
    planarity[counts < 3] = 1.0 / 3.0
    flip = np.einsum("ij,ij->i", normals, -c) < 0  # towards the scanner, as core.voxels.reduce does
    normals[flip] *= -1.0
    order = np.argsort(keys, kind="stable")
    return VoxelCloud(
        voxel_size,
        keys[order],
        c[order],
        counts[order],
        cov[order],
        evals[order],
        normals[order],
        planarity[order],
        np.zeros(3),
    )
