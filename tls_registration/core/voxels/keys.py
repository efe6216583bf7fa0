"""Packed voxel keys: int64 numbers that pack the three integer cell indices (21 bits each, offset
2**20), so the same cell has the same key in every cloud expressed in the same frame with the same voxel
size; key sets are what :mod:`tls_registration.core.overlap` intersects."""

from __future__ import annotations

import numpy as np

BITS = 21
OFF = 1 << (BITS - 1)  # indices in [-2**20, 2**20): +-52 km at 5 cm, +-524 km at 0.5 m
MASK = (1 << BITS) - 1


def voxel_indices(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """(N, 3) int64 cell indices ``floor(p / voxel_size)``."""
    return np.floor(np.asarray(points, dtype=float) / float(voxel_size)).astype(np.int64)


def packable_extent_m(voxel_size: float) -> float:
    """The largest |coordinate| (m) whose cell index :func:`pack_keys` can hold: 2**20 cells of
    ``voxel_size`` (52 km at 5 cm, 524 km at 0.5 m)."""
    return float(voxel_size) * OFF


def pack_keys(idx: np.ndarray) -> np.ndarray:
    """Pack (N, 3) int cell indices into int64 keys."""
    idx = np.asarray(idx, dtype=np.int64) + OFF
    if idx.size and (idx.min() < 0 or idx.max() > MASK):
        raise ValueError("voxel index out of the packable range (+-2**20 cells); use a larger voxel size")
    return (idx[:, 0] << (2 * BITS)) | (idx[:, 1] << BITS) | idx[:, 2]


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_keys`: (N, 3) int64 cell indices."""
    k = np.asarray(keys, dtype=np.int64)
    out = np.empty((len(k), 3), dtype=np.int64)
    out[:, 0] = (k >> (2 * BITS)) & MASK
    out[:, 1] = (k >> BITS) & MASK
    out[:, 2] = k & MASK
    return out - OFF


def voxel_keys(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Unique sorted int64 keys of the voxels occupied by ``points``."""
    if len(points) == 0:
        return np.empty(0, dtype=np.int64)
    return sorted_unique(pack_keys(voxel_indices(points, voxel_size)))


def sorted_unique(a: np.ndarray) -> np.ndarray:
    """np.unique(a) by a sort (numpy 2's np.unique hashes integers first: several times slower)."""
    s = np.sort(a)
    return s[np.concatenate([[True], s[1:] != s[:-1]])] if len(s) else s
