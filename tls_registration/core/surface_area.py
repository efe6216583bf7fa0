"""The free-space test weighted by the surface area each voxel stands for (issue 23).

The free-space test of the ICP counts voxels: the fraction of the tested source voxels that lie where
the other scanner saw through.  A scanner samples a surface at range r and grazing angle g (between the
ray and the plane) with a spacing of about ``r dtheta / sqrt(sin g)`` (dtheta its angular step): near
surfaces fill every voxel with many returns, far ones (beyond ``v / dtheta``: 6 m for a 0.1 m voxel at
50,000 rays per scan) leave most voxels empty and hold one return in the others.  Counted by voxel, a far
wall weighs as little as its few occupied voxels.  A wrong global-search hypothesis in a plain hall -
floor, ceiling and the two near walls matched, turned by 90 deg - then passes the test although the far
walls that contradict it cover a large part of the scene: at the issue's symmetric hall 3 % of the
voxels, 15 % of the area.

Each voxel's returns stand for the surface area they were shot at: ``count r^2 dtheta^2 / sin g``;
dtheta is the same for every voxel of one scan and cancels in a fraction, so the weight is
``count r^2 / max(sin g, MIN_SIN_GRAZING)`` (the floor bounds the weight of a voxel seen at a grazing
angle, whose normal is least certain; core/icp/planes.py ``area_weights``, which the ICP's overlap test
shares).  The test then says what fraction of the *surface* the scanner
saw lies where the other scanner saw through - for near and far surfaces alike.
"""

from __future__ import annotations

import numpy as np

from .icp import spherical_bins, voxel_planes
from .icp.planes import area_weights
from .overlap import freespace_masks
from .voxels import VoxelCloud


def area_samples(vc: VoxelCloud, min_points: int, max_planarity: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroids, normals, weights) of the usable voxels of ``vc`` (own or borrowed ancestor normals, as
    the ICP's samples) in its scanner's frame (origin at the scanner), each weighted by the surface area
    its returns stand for (module docstring; relative units)."""
    c, n, _ = voxel_planes(vc, min_points, max_planarity, True)
    return c, n, area_weights(vc, c, n)


def area_freespace_fraction(
    samples: tuple[np.ndarray, np.ndarray, np.ndarray],
    T: np.ndarray,
    image: np.ndarray,
    origin: np.ndarray | None,
    margin_m: float,
) -> float:
    """The area-weighted fraction of ``samples`` (of :func:`area_samples`, in their scanner's frame) that,
    moved by ``T`` into the other scan's frame, lie where the other scanner (at ``origin`` there, with
    its nearest-return image ``image``) saw through; 0 when nothing is tested."""
    c, n, w = samples
    if len(c) == 0:
        return 0.0
    R, t = T[:3, :3], T[:3, 3]
    q = c @ R.T + t - (np.zeros(3) if origin is None else np.asarray(origin, float))
    b, _ = spherical_bins(q)
    viol, seen = freespace_masks(q, n @ R.T, image[b], margin_m)
    tot = float(w[seen].sum())
    return float(w[viol].sum()) / tot if tot > 0 else 0.0
