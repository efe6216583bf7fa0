"""The plain words of a registration's reasons: an axis and a length as the texts of the weak
directions, the prior notes and the acceptance tests write them."""

from __future__ import annotations

import numpy as np


def format_axis(a: np.ndarray) -> str:
    """A unit axis with its largest component positive, two decimals: ``(0.00, 1.00, 0.00)``."""
    a = a if a[np.argmax(np.abs(a))] >= 0 else -a
    return "(" + ", ".join(f"{x:.2f}" for x in a + 0.0) + ")"


def format_length(x: float) -> str:
    """A length (m) in the unit a reader takes in: mm below 1 m (two decimals below 1 cm), m above,
    and "undetermined" beyond a kilometre (a direction the data do not fix)."""
    if x >= 1.0:
        return f"{x:.2f} m" if x < 1e3 else "> 1 km (undetermined)"
    if x >= 0.01:
        return f"{x * 1e3:.0f} mm"
    return f"{x * 1e3:.2f} mm"
