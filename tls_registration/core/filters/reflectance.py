"""Filter 3 (the guide's 3.3, Fig. 10): reflectance, the backscattered amplitude normalised to the
distance (dB).  Very low values are particles in the air, distant or poorly reflecting targets; the
floor is kept low so that dark surfaces survive.  Above 0 dB is usually a retro-reflective target (or
total reflection at glass): no upper limit by default, so targets are kept."""

from __future__ import annotations

import numpy as np

from .config import FilterConfig


def reflectance_mask(refl: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    """Points below ``reflectance_min_db`` or above ``reflectance_max_db`` (a NaN reflectance is unknown: kept)."""
    v = np.asarray(refl, dtype=np.float32)
    m = np.zeros(len(v), dtype=bool)
    if cfg.reflectance_min_db is not None:
        m |= v < cfg.reflectance_min_db  # NaN reflectance: unknown, kept
    if cfg.reflectance_max_db is not None:
        m |= v > cfg.reflectance_max_db
    return m
