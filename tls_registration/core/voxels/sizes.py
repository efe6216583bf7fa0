"""Voxel sizes of the guide's Table 2 (scene presets) and the automatic choice from a scan's extent."""

from __future__ import annotations

import numpy as np


class VoxelSizes:
    """Voxel edge lengths (m) of the guide's Table 2 ("proven useful in practice")."""

    small_interior = 0.05
    large_interior = 0.10
    urban_outdoor = 0.25
    outer_urban = 0.50


PRESETS: dict[str, float] = {
    "small_interior": VoxelSizes.small_interior,
    "large_interior": VoxelSizes.large_interior,
    "urban_outdoor": VoxelSizes.urban_outdoor,
    "outer_urban": VoxelSizes.outer_urban,
}


def preset_voxel_size(name: str) -> float:
    """Voxel size of a Table 2 scene preset (``small_interior``, ``large_interior``, ...)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown scene preset {name!r}; known: {', '.join(PRESETS)}") from None


def auto_voxel_size(points: np.ndarray, origin: np.ndarray | None = None) -> float:
    """Pick a Table 2 voxel size from the extent of a scan.

    The extent is the 90th percentile of the horizontal distance of the points from the scanner
    (``origin``, default the frame origin, i.e. a scan in its own frame).  Up to 8 m: small interior
    (5 cm); up to 25 m: large interior (10 cm); up to 80 m: urban outdoor (25 cm); beyond: outer
    urban (50 cm).  These breakpoints are ours (the guide only says sizes depend "roughly on the
    laser scan range").
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) == 0:
        return VoxelSizes.small_interior
    if len(pts) > 200_000:
        pts = pts[:: len(pts) // 100_000]
    o = np.zeros(3) if origin is None else np.asarray(origin, float)
    d = np.hypot(pts[:, 0] - o[0], pts[:, 1] - o[1])
    r90 = float(np.percentile(d, 90))
    if r90 <= 8.0:
        return VoxelSizes.small_interior
    if r90 <= 25.0:
        return VoxelSizes.large_interior
    if r90 <= 80.0:
        return VoxelSizes.urban_outdoor
    return VoxelSizes.outer_urban
