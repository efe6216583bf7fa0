"""The scan's points as the filters read them: float64 columns of one chunk, the range of a point (the
same bits from columns and from rows), and which points are still kept and finite."""

from __future__ import annotations

import numpy as np

from .. import parallel


def cols64(pts: np.ndarray, a: int, b: int, bad: np.ndarray | None = None) -> list[np.ndarray]:
    """float64 x, y, z of points a:b (NaN where ``bad``): contiguous copies of one chunk."""
    cols = parallel.columns(pts, a, b, np.float64)
    if bad is not None:
        for c in cols:
            c[bad[a:b]] = np.nan
    return cols


def range64(p: np.ndarray) -> np.ndarray:
    """|p| of (N, 3) float64 rows (NaN / inf where a coordinate is not finite)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.sqrt(np.einsum("ij,ij->i", p, p))


def range_xyz(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """|p| from float64 columns, summed as ``(x x + z z) + y y``: the order numpy's einsum uses in
    :func:`range64`, so both give the same bits (the range decides the gates and fills the image)."""
    with np.errstate(invalid="ignore", over="ignore"):
        s = x * x
        s += z * z
        s += y * y
        return np.sqrt(s, out=s)


def alive_finite(pts, bad, code, spans, all_finite: bool) -> np.ndarray:
    """Mask of the points not yet removed that have finite (and not ``bad``) coordinates."""
    m = np.empty(len(code), dtype=bool)

    def part(i0, i1):
        m[i0:i1] = code[i0:i1] == 0
        if not all_finite or bad is not None:
            x, y, z = (pts[i0:i1, j] for j in range(3))
            m[i0:i1] &= np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
            if bad is not None:
                m[i0:i1] &= ~bad[i0:i1]

    parallel.run(part, spans)
    return m
