"""Filter 4 (the guide's 3.3, Figs. 11-12): mixed signals by the pulse shape.  A pulse that hit two
targets in a row (an edge, the spokes of a bicycle) comes back with another shape than a single
reflection; the scanner's deviation value measures that difference, and a point with a large
deviation lies between real targets."""

from __future__ import annotations

import numpy as np

from .config import FilterConfig


def deviation_mask(dev: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    """Points whose pulse-shape deviation exceeds ``deviation_max``."""
    return np.asarray(dev, dtype=np.float32) > cfg.deviation_max
