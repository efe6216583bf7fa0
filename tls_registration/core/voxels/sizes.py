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


#: the extent (m, 90th percentile of the horizontal range) up to which each Table 2 row applies
EXTENT_LIMITS_M: tuple[tuple[str, float], ...] = (
    ("small_interior", 8.0),
    ("large_interior", 25.0),
    ("urban_outdoor", 80.0),
    ("outer_urban", float("inf")),
)


def scan_extent(points: np.ndarray, origin: np.ndarray | None = None) -> float:
    """A scan's extent: the 90th percentile of the horizontal distance of its points from the scanner
    (``origin``, default the frame origin, i.e. a scan in its own frame); 0 for no points."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) > 200_000:
        pts = pts[:: len(pts) // 100_000]
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        return 0.0
    o = np.zeros(3) if origin is None else np.asarray(origin, float)
    return float(np.percentile(np.hypot(pts[:, 0] - o[0], pts[:, 1] - o[1]), 90))


def extent_preset(extent_m: float) -> str:
    """The Table 2 scene preset of a scan's extent: up to 8 m small interior (5 cm), up to 25 m large
    interior (10 cm), up to 80 m urban outdoor (25 cm), beyond outer urban (50 cm). These breakpoints
    are ours (the guide only says sizes depend "roughly on the laser scan range")."""
    return next(name for name, lim in EXTENT_LIMITS_M if extent_m <= lim)


def auto_voxel_size(points: np.ndarray, origin: np.ndarray | None = None) -> float:
    """The Table 2 voxel size of a scan's extent (:func:`scan_extent`, :func:`extent_preset`)."""
    return PRESETS[extent_preset(scan_extent(points, origin))]
