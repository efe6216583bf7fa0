"""The range image the grid filters work on: a dense (rows, cols) float32 image of ranges, NaN where
there is no return, built from an organised scan's ``ring`` / ``column`` or re-gridded from an
unorganised scan's azimuth and elevation; and its padded flat form (a NaN border of ``PAD`` cells, so
that the index arithmetic of a neighbour along a grid line never wraps)."""

from __future__ import annotations

import numpy as np


def range_image_from_grid(
    ring: np.ndarray, column: np.ndarray, values: np.ndarray, shape: tuple[int, int] | None = None, fill=np.nan
) -> np.ndarray:
    """Dense (rows, cols) image of ``values`` at (ring, column); missing cells get ``fill``."""
    ring = np.asarray(ring, dtype=np.int64)
    column = np.asarray(column, dtype=np.int64)
    if shape is None:
        shape = (int(ring.max()) + 1 if ring.size else 0, int(column.max()) + 1 if column.size else 0)
    img = np.full(shape, fill, dtype=np.float32)
    img[ring, column] = values
    return img


def regrid_unorganised(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """(ring, column, shape) for an unorganised single-setup scan from its azimuth / elevation.

    The angular step is estimated as sqrt(covered angular area / N) with the area counted in 1 deg
    cells; the lattice phase is the circular mean of the fractional bin positions.  Several points in
    one cell keep their index (the grid filters then see only the last one written, the others are
    simply never flagged by grid tests).
    """
    n = len(points)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), (0, 0)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    az = np.degrees(np.arctan2(y, x)) + 180.0
    el = np.degrees(np.arctan2(z, np.hypot(x, y))) + 90.0
    coarse = np.unique((np.floor(el).astype(np.int64) * 361) + np.floor(az).astype(np.int64))
    area = float(coarse.size)
    step = max(np.sqrt(area / n), 1e-4)

    def phase(a):
        f = a / step
        ang = 2 * np.pi * (f - np.floor(f))
        s = ang[:: max(1, n // 200_000)]
        mean = np.arctan2(np.sin(s).mean(), np.cos(s).mean()) / (2 * np.pi)
        return mean

    col = np.round(az / step - phase(az)).astype(np.int64)
    row = np.round(el / step - phase(el)).astype(np.int64)
    col -= col.min()
    row -= row.min()
    return row, col, (int(row.max()) + 1, int(col.max()) + 1)


PAD = 4  # border cells: the farthest a grid test reads from a pixel (a mixed run's far side, the flying window)


def padded_image(shape) -> np.ndarray:
    """(rows, cols) float32 NaN image that is the interior of a buffer with a NaN border of PAD
    cells: :func:`padded` then uses that buffer as it is instead of copying the image."""
    rows, cols = shape
    P = np.full((rows + 2 * PAD, cols + 2 * PAD), np.nan, dtype=np.float32)
    return P[PAD : PAD + rows, PAD : PAD + cols]


def padded(R: np.ndarray) -> tuple[np.ndarray, int]:
    """Flat float32 image with a NaN border of PAD cells (so index arithmetic never wraps) and its
    row width. For an image made by :func:`padded_image` (border still NaN) its own buffer, read-only
    (a 20 M pixel image is 80 MB: no second copy per grid filter), else a padded copy of R."""
    rows, cols = R.shape
    width = cols + 2 * PAD
    P = R.base
    if (
        isinstance(P, np.ndarray)
        and P.dtype == np.float32
        and P.shape == (rows + 2 * PAD, width)
        and P.flags.c_contiguous
        and R.strides == P.strides
        and R.__array_interface__["data"][0] - P.__array_interface__["data"][0] == 4 * (PAD * width + PAD)
        and np.isnan(P[:PAD]).all()
        and np.isnan(P[-PAD:]).all()
        and np.isnan(P[:, :PAD]).all()
        and np.isnan(P[:, -PAD:]).all()
    ):
        flat = P.reshape(-1).view()
        flat.flags.writeable = False
        return flat, width
    P = np.full((rows + 2 * PAD, width), np.nan, dtype=np.float32)
    P[PAD : PAD + rows, PAD : PAD + cols] = R
    return P.reshape(-1), width


def unpad(flat: np.ndarray, shape, width: int) -> np.ndarray:
    """The (rows, cols) interior of a flat padded image of row width ``width`` (a view)."""
    rows, cols = shape
    return flat.reshape(-1, width)[PAD : PAD + rows, PAD : PAD + cols]
