"""Voxel reduction of point clouds (the guide's 5.5 and Table 2).

A cloud is cut into cubes of edge ``voxel_size``; every occupied voxel keeps the centroid, the
number of points, the 3x3 covariance of its points and what follows from it: the normal (eigenvector
of the smallest eigenvalue), the eigenvalues and the *planarity* measure ``lambda_min / sum(lambda)``
(the "surface variation": 0 for points on a perfect plane, 1/3 for an isotropic blob).

Voxel keys are int64 numbers that pack the three integer cell indices (21 bits each, offset 2**20),
so the same cell has the same key in every cloud expressed in the same frame with the same voxel
size; key sets are what :mod:`tls_registration.core.overlap` intersects.

Everything is vectorised numpy in chunks on two threads (a dense occupancy grid numbers the voxels,
indexed adds in point order sum their moments).

Modules: :mod:`.sizes` (Table 2 presets), :mod:`.choice` (``scene_preset: auto``: the voxel from a scan's
extent, spacing and noise), :mod:`.keys` (packed keys), :mod:`.cloud` (:class:`VoxelCloud` and its coarser
levels), :mod:`.reduction` (:func:`reduce`), :mod:`.moments` (per-voxel moments and the eigen-solve).
"""

from .choice import VoxelChoice, choose_voxel, sampling_of
from .cloud import VoxelCloud
from .keys import pack_keys, packable_extent_m, unpack_keys, voxel_indices, voxel_keys
from .moments import voxel_eig
from .reduction import reduce
from .sizes import PRESETS, VoxelSizes, auto_voxel_size, extent_preset, preset_voxel_size, scan_extent

__all__ = [
    "VoxelSizes",
    "PRESETS",
    "preset_voxel_size",
    "auto_voxel_size",
    "scan_extent",
    "extent_preset",
    "VoxelChoice",
    "choose_voxel",
    "sampling_of",
    "voxel_indices",
    "pack_keys",
    "unpack_keys",
    "voxel_keys",
    "VoxelCloud",
    "reduce",
    "packable_extent_m",
    "voxel_eig",
]
