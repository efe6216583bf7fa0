"""The reduced scan on ``/tls/scans``: one PointCloud2 point per voxel.

Fields: x, y, z (voxel centroid, float32, scan frame), normal_x/y/z (float32), count (uint32 points in
the voxel), planarity (float32, lambda_min / sum(lambda)). Frame id = the scan id; stamp = the source
PointCloud2's stamp.
"""
from __future__ import annotations

import numpy as np

from ..core.voxels import VoxelCloud, pack_keys, voxel_indices
from . import messages, pointcloud2


def to_msg(stamp_ns: int, scan_id: str, vc: VoxelCloud):
    attrs = {"normal_x": vc.normals[:, 0].astype(np.float32), "normal_y": vc.normals[:, 1].astype(np.float32),
             "normal_z": vc.normals[:, 2].astype(np.float32), "count": vc.counts.astype(np.uint32),
             "planarity": vc.planarity.astype(np.float32)}
    msg = messages.pointcloud(stamp_ns, scan_id, vc.centroids, attrs, xyz_dtype=np.float32)
    return msg


def from_msg(msg, voxel_size: float) -> VoxelCloud:
    """Rebuild a VoxelCloud (covariances are not transmitted: planar-only stand-ins)."""
    f = pointcloud2.decode_fields(msg)
    c = np.stack([f["x"], f["y"], f["z"]], axis=1).astype(np.float64)
    nrm = np.stack([f["normal_x"], f["normal_y"], f["normal_z"]], axis=1).astype(np.float64)
    nn = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = nrm / np.where(nn > 0, nn, 1.0)
    planarity = f["planarity"].astype(np.float64)
    keys = pack_keys(voxel_indices(c, voxel_size))
    m = len(c)
    ev = np.zeros((m, 3))
    cov = np.zeros((m, 3, 3))
    return VoxelCloud(voxel_size, keys, c, f["count"].astype(np.int64), cov, ev, nrm, planarity)
