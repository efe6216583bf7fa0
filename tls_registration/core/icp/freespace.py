"""The target scanner's free space: spherical direction bins and the min-range image (the nearest
return per 0.5 deg direction), against which the free-space test checks the source samples."""

from __future__ import annotations

import numpy as np

AZ_BINS, EL_BINS = 720, 360  # 0.5 deg spherical bins of the free-space image


def spherical_bins(p: np.ndarray, origin: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Direction bin and range of every row of ``p`` seen from ``origin`` (default 0), column by
    column (contiguous copies; ``sqrt(x^2 + y^2 + z^2)`` is ``np.linalg.norm(axis=1)``, bit for bit,
    at a fraction of its cost; the steps in place, in the order of the plain expressions)."""
    if origin is None or not np.any(origin):
        x, y, z = (np.array(p[:, i], dtype=np.float64) for i in range(3))  # (c - 0 = c)
    else:
        x, y, z = (p[:, i] - origin[i] for i in range(3))
    r = x * x
    r += y * y
    r += z * z
    np.sqrt(r, out=r)
    az = np.arctan2(y, x)
    np.maximum(r, 1e-12, out=x)
    np.divide(z, x, out=z)
    np.clip(z, -1, 1, out=z)
    el = np.arcsin(z, out=z)
    az += np.pi  # ia = clip(int((az + pi) / (2 pi) * AZ), 0, AZ - 1)
    az /= 2 * np.pi
    az *= AZ_BINS
    ia = az.astype(np.int64)
    np.clip(ia, 0, AZ_BINS - 1, out=ia)
    el += np.pi / 2  # ie = clip(int((el + pi / 2) / pi * EL), 0, EL - 1)
    el /= np.pi
    el *= EL_BINS
    ie = el.astype(np.int64)
    np.clip(ie, 0, EL_BINS - 1, out=ie)
    ia *= EL_BINS
    ia += ie
    return ia, r


def min_range_image(pts: np.ndarray, origin: np.ndarray, block: int = 1 << 15) -> np.ndarray:
    """(720*360,) nearest return per 0.5 deg direction bin of ``pts`` seen from ``origin`` (in blocks
    of points: cache-sized temporaries; a minimum does not depend on the order)."""
    img = np.full(AZ_BINS * EL_BINS, np.inf)
    for a in range(0, len(pts), block):
        b, r = spherical_bins(pts[a : a + block], origin)
        np.minimum.at(img, b, r)
    # nearest return over the 3x3 neighbouring bins (azimuth wraps): a sparse target and
    # grazing incidence must not make a source point look as if it were in free space
    return min3x3(img.reshape(AZ_BINS, EL_BINS)).ravel()


def min3x3(a: np.ndarray) -> np.ndarray:
    """``scipy.ndimage.minimum_filter(a, size=3, mode=("wrap", "nearest"))`` (exactly: a minimum is
    exact) as two separable passes of shifted minima, cheaper than the filter."""
    m = np.minimum(a, np.roll(a, 1, axis=0))
    np.minimum(m, np.roll(a, -1, axis=0), out=m)
    out = m.copy()
    np.minimum(out[:, 1:], m[:, :-1], out=out[:, 1:])
    np.minimum(out[:, :-1], m[:, 1:], out=out[:, :-1])
    return out
