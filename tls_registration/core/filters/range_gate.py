"""Filters 1 and 2 (the guide's 3.3, Fig. 13): invalid points (NaN / inf coordinates, zero range) and
the range gate (nearer than ``min_range_m``, e.g. 1.8 m for the robot carriage a scanner is mounted on,
or farther than ``max_range_m``).  Each is a mask over one chunk's points from their ranges."""

from __future__ import annotations

import numpy as np

from .config import FilterConfig


def invalid_mask(finite: np.ndarray, r: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    """Points with a non-finite coordinate or a range not above ``min_valid_range_m`` (zero range)."""
    return ~finite | ~(r > cfg.min_valid_range_m)


def range_gate_mask(r_ok: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    """Points outside the range gate [``min_range_m``, ``max_range_m``] (``r_ok``: ranges, 0 where not finite)."""
    m = r_ok < cfg.min_range_m
    if cfg.max_range_m is not None:
        m |= r_ok > cfg.max_range_m
    return m
