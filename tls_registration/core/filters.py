"""Scan ingest filters (the guide's section 3.3), ROS-free and vectorised.

``apply_filters(scan, config, registered_neighbours)`` runs, in this order, each filter
individually enable-able in :class:`FilterConfig`:

1. ``invalid``        NaN / inf coordinates and zero-range points.
2. ``range_gate``     points nearer than ``min_range_m`` (default 0.5 m; 1.8 m removes a robot
                      carriage, guide Fig. 13) or farther than ``max_range_m`` (off by default).
3. ``reflectance``    points below ``reflectance_min_db`` (default -25 dB: deliberately low so that
                      black surfaces survive, guide Fig. 10); an upper threshold is off by default so
                      retro-reflective targets (> 0 dB) are kept.  Needs the ``reflectance`` attribute.
4. ``deviation``      pulse-shape deviation above ``deviation_max`` (mixed signals).  Needs the
                      ``deviation`` attribute.
5. ``mixed_pixels``   mixed pixels found by geometry (for scans without a deviation field, or in
                      addition to it): along a row, a column or a diagonal of the range image a
                      run of 1..``mixed_max_run`` pixels lies strictly *between* the ranges of its
                      two neighbours (by ``mixed_between_k`` x the range noise, at least
                      ``mixed_between_m``) and off the continuation (linear in inverse range, exact
                      for a plane at any incidence) of the surface on either side; narrow grazing
                      faces and smooth continuations (also past one flagged pixel, or to within
                      range noise) are kept.  Organised scans use ``ring``/``column``; an
                      unorganised scan is re-gridded from its azimuth / elevation (angular step
                      estimated from the point count over the covered angular area).
6. ``flying_points``  isolated returns on the range image: a pixel in front of every return of its
                      5 x 5 window (``flying_radius`` 2) by ``flying_gap_m`` or ``flying_gap_rel`` x
                      its range, and enclosed (every one of the 8 grid directions has a return
                      within the radius), or a lone return with nothing in the window; once more
                      around each flagged pixel with the flagged ones ignored (neighbouring flying
                      points).  O(N), vectorised on a candidate set.  The range-normalised SOR
                      confirmation (cKDTree, ``flying_sor``, off by default) only lowered recall.
7. ``moving_objects`` points lying in the free space of an overlapping registered scan: that scan saw
                      *through* the place (its range image, binned in azimuth / elevation with a 3x3
                      minimum for conservativeness, holds a clearly longer range in the same
                      direction), or had a beam there that came back with nothing
                      (``moving_no_return``: a 3x3 block of bins without a return above the skyline,
                      i.e. above the highest return of its azimuth column and of both beside it).  Other empty bins are
                      "unknown" and never remove anything.  A neighbour
                      that would remove more than ``moving_max_fraction`` of the scan is ignored
                      (probably misregistered) and counted in ``filter_report['moving_neighbours_ignored']``.
                      A free-space point whose pixel the mixed-pixel test found between its sides but
                      kept by a veto, in a patch of free-space pixels that are all such suspects, is
                      counted as a mixed pixel instead (``mixed_free_space``; how many:
                      ``filter_report['mixed_pixels_free_space']``): the free space says there is no
                      surface there, and it is no moving body (see :func:`_free_space_mixed`).

``scan.filter_report`` gets ``{filter name: points removed}`` for every filter (0 when disabled or
when the needed attribute is missing).  A scan with no point left is marked FAILED with the reason.

Speed: filters 1-5 are a few vector operations each (20 M points in a few seconds on 2 cores).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from . import parallel
from .config import load_section
from .config_ranges import FILTER_RANGES
from .scan import Scan

__all__ = ["FilterConfig", "FILTER_NAMES", "apply_filters", "filter_masks", "filter_codes", "range_image_from_grid",
           "regrid_unorganised"]

FILTER_NAMES = ("invalid", "range_gate", "reflectance", "deviation", "mixed_pixels", "flying_points",
                "moving_objects")


@dataclass
class FilterConfig:
    """Settings of the ingest filters (all lengths in metres, angles in degrees).

    Defaults are chosen to remove little that is real: a low reflectance floor, no upper
    reflectance limit, a range gate of 0.5 m (set ``min_range_m=1.8`` for a robot carriage).
    """

    # 1. invalid
    invalid: bool = True
    min_valid_range_m: float = 1e-6          # below this a point is "zero range"
    # 2. range gate
    range_gate: bool = True
    min_range_m: float = 0.5
    max_range_m: float | None = None         # None: no far limit
    # 3. reflectance (dB)
    reflectance: bool = True
    reflectance_min_db: float | None = -25.0  # careful: dark surfaces reach about -20 dB
    reflectance_max_db: float | None = None  # None keeps retro-reflectors / glass (> 0 dB)
    # 4. pulse-shape deviation
    deviation: bool = True
    deviation_max: float = 10.0              # larger deviation -> mixed signal (scanner units)
    # 5. mixed pixels by geometry
    mixed_pixels: bool = True
    mixed_noise_m: float = 0.0015            # 1-sigma range noise of the scanner: a + b x range ...
    mixed_noise_ppm: float = 15.0            # ... (b in ppm of the range)
    mixed_between_k: float = 5.0             # a mixed point lies between its two sides by > k sigma ...
    mixed_between_m: float = 0.03            # ... and by at least this (the limb of a small sphere)
    mixed_gap_m: float = 0.015               # min distance of a mixed point to each side's continuation
    mixed_gap_rel: float = 0.0008            # ... or this fraction of the range, whichever is larger
    mixed_smooth_ratio: float = 1.0          # miss of each side's extrapolation > ratio x its curvature
    mixed_quadratic: bool = True             # ... or off each side's second-order continuation by the gap
    mixed_limb: bool = True                  # keep a pixel flagged only by that second-order test ...
    mixed_limb_lines: int = 2                # ... that has, on this many lines, an unflagged neighbour
    mixed_limb_m: float = 0.0                # ... nearer by at most the between threshold or this
    mixed_max_run: int = 2                   # runs of up to this many mixed pixels between surfaces
    mixed_diagonals: bool = True             # also test along both diagonals of the grid
    mixed_strip: bool = True                 # keep a pixel continuing smoothly along the perpendicular
    mixed_strip_frac: float = 0.25           # ... collinear to within this fraction of the gap
    mixed_continuation: bool = True          # keep a pixel that continues a smooth surface on any line
    mixed_continuation_frac: float = 0.5     # ... to within this fraction of the gap
    mixed_continuation_k: float = 5.0        # ... or to within k sigma of range noise (two pixels suffice;
                                             # ~2 sd of pixel - linear prediction, sqrt(6) sigma)
    mixed_skip: bool = True                  # ... also continued past one flagged pixel
    mixed_flat: bool = True                  # ... also a flat run of three pixels (narrow face edge-on)
    mixed_row_pair_k: float = 2.0            # keep a pixel with a row neighbour within k sigma (a
                                             # horizontal face seen edge-on: constant range along a row)
    mixed_free_space: bool = True            # a suspect kept by those vetoes that lies in a neighbour's
                                             # free space (moving-object test) is a mixed pixel
    # 6. flying points
    flying_points: bool = True
    flying_gap_m: float = 0.03               # in front of every return in the window by this ...
    flying_gap_rel: float = 0.01             # ... or this fraction of the range
    flying_radius: int = 2                   # window half-size in grid steps (2: 5 x 5; 1..4)
    flying_min_directions: int = 8           # of the 8 grid directions, with a return within the radius
    flying_sor: bool = False                 # also confirm with range-normalised SOR (cKDTree)
    flying_k: int = 8                        # SOR: neighbours
    flying_factor: float = 5.0               # SOR: x median of (mean k-NN distance / range)
    flying_max_points: int = 3_000_000       # SOR: above this many points not run (cost gate)
    # 7. moving objects
    moving_objects: bool = True
    moving_bin_deg: float = 0.25             # range-image bin of the other scan
    moving_margin_m: float = 0.15            # other scan's range must be longer by this ...
    moving_margin_rel: float = 0.02          # ... or this fraction of the range
    moving_max_range_m: float | None = None  # ignore neighbour returns beyond (None: no limit)
    moving_max_fraction: float = 0.2         # a neighbour removing more is ignored
    moving_no_return: bool = True            # a beam of the other scan without any return is free space
    moving_max_other_points: int = 4_000_000  # other scans are randomly thinned to this
    seed: int = 0

    @classmethod
    def from_dict(cls, d: dict | None) -> "FilterConfig":
        """Build from a (YAML) dict; unknown keys, wrong types and values out of range raise
        :class:`~tls_registration.core.config.ConfigError` naming them."""
        return load_section(cls, d, "filters", rules=FILTER_RANGES)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------------------------- grid

def range_image_from_grid(ring: np.ndarray, column: np.ndarray, values: np.ndarray,
                          shape: tuple[int, int] | None = None, fill=np.nan) -> np.ndarray:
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


_PAD = 4


def _padded_image(shape) -> np.ndarray:
    """(rows, cols) float32 NaN image that is the interior of a buffer with a NaN border of _PAD
    cells: :func:`_padded` then uses that buffer as it is instead of copying the image."""
    rows, cols = shape
    P = np.full((rows + 2 * _PAD, cols + 2 * _PAD), np.nan, dtype=np.float32)
    return P[_PAD:_PAD + rows, _PAD:_PAD + cols]


def _padded(R: np.ndarray) -> tuple[np.ndarray, int]:
    """Flat float32 image with a NaN border of _PAD cells (so index arithmetic never wraps) and its
    row width. For an image made by :func:`_padded_image` (border still NaN) its own buffer, read-only
    (a 20 M pixel image is 80 MB: no second copy per grid filter), else a padded copy of R."""
    rows, cols = R.shape
    width = cols + 2 * _PAD
    P = R.base
    if (isinstance(P, np.ndarray) and P.dtype == np.float32 and P.shape == (rows + 2 * _PAD, width)
            and P.flags.c_contiguous and R.strides == P.strides
            and R.__array_interface__["data"][0] - P.__array_interface__["data"][0] == 4 * (_PAD * width + _PAD)
            and np.isnan(P[:_PAD]).all() and np.isnan(P[-_PAD:]).all()
            and np.isnan(P[:, :_PAD]).all() and np.isnan(P[:, -_PAD:]).all()):
        flat = P.reshape(-1).view()
        flat.flags.writeable = False
        return flat, width
    P = np.full((rows + 2 * _PAD, width), np.nan, dtype=np.float32)
    P[_PAD:_PAD + rows, _PAD:_PAD + cols] = R
    return P.reshape(-1), width


def _unpad(flat: np.ndarray, shape, width: int) -> np.ndarray:
    rows, cols = shape
    return flat.reshape(-1, width)[_PAD:_PAD + rows, _PAD:_PAD + cols]



def _jump_candidates(P: np.ndarray, stride: int, min_jump: float, inverse: np.ndarray | None = None) -> np.ndarray:
    """Flat indices k with |P[k] - P[k - stride]| > min_jump (NaN never qualifies), in order.

    With ``inverse`` (= 1 / P) only those also off the continuation of their two predecessors:
    |P[k] - 1/up| > min_jump with up = 2/P[k - stride] - 1/P[k - 2 stride] (the inverse-range
    extrapolation of :func:`_side_prediction`), written without a division: |1/U - 1/up| =
    |U - up| P / up for up > 0, and up <= 0 is a continuation running off to infinity.  This
    whole-image pass is what keeps the candidate set small on steep smooth surfaces (a floor at
    grazing incidence jumps by more than the gap from pixel to pixel but is continued exactly).
    In chunks on two threads: no image-sized temporaries."""
    s2 = 2 * stride

    def plain(a, b):
        with np.errstate(invalid="ignore"):
            d = np.abs(P[stride + a:stride + b] - P[a:b]) > min_jump
        return np.flatnonzero(d) + (stride + a)

    def continued(a, b):
        k0, k1 = a + s2, b + s2
        U = inverse
        with np.errstate(invalid="ignore"):
            up = U[k0 - stride:k1 - stride] * 2
            up -= U[k0 - s2:k1 - s2]
            d = U[k0:k1] - up
            np.abs(d, out=d)
            d *= P[k0:k1]
            up *= min_jump
            c = np.flatnonzero((d > up) | (up <= 0)) + k0
            return c[np.abs(P[c] - P[c - stride]) > min_jump]

    if inverse is None:
        parts = parallel.run(plain, parallel.spans(max(P.size - stride, 0)))
    else:
        parts = parallel.run(continued, parallel.spans(max(P.size - s2, 0)))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)


def _side_prediction(a, a2, steps):
    """Range that a surface side (``a`` next to the run, ``a2`` beyond it) predicts ``steps``
    pixels past ``a``: linear in inverse range.  Along a scan line the rays of a planar fan meet a
    plane in a line, and 1/r of a line is linear in the ray angle (exactly sinusoidal; the cosine
    of one angular step is 1 to 1e-5), so a plane at any incidence angle, however steep its range
    gradient, is extrapolated without bias.  inf where the plane runs off to infinity first."""
    with np.errstate(divide="ignore", invalid="ignore"):
        up = (1.0 + steps) / a - steps / a2
        return np.where(up > 0, 1.0 / up, np.inf)


def _side_prediction2(a, a2, a3, steps):
    """Second-order continuation (in inverse range) of a side's three pixels ``a`` (next to the
    run), ``a2``, ``a3``, ``steps`` pixels past ``a``; inf where it runs off to infinity."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ua, ub, uc = 1.0 / a, 1.0 / a2, 1.0 / a3
        up = ua + steps * (ua - ub) + 0.5 * steps * (steps + 1) * (ua - 2 * ub + uc)
        return np.where(up > 0, 1.0 / up, np.inf)


def _sigma(r, cfg: FilterConfig):
    """1-sigma range noise of the scanner at range r (``mixed_noise_m`` + ``mixed_noise_ppm`` x r)."""
    return cfg.mixed_noise_m + cfg.mixed_noise_ppm * 1e-6 * r


def _mixed_image(R: np.ndarray, cfg: FilterConfig, suspects: bool = False):
    """Boolean image of mixed pixels in range image R (NaN = no return); with ``suspects`` also the
    image of the pixels that pass tests (1) and (2) below (between both sides and off both sides'
    continuations) but that a later test or veto kept: (mixed, suspect).

    A mixed pixel (a footprint straddling a range discontinuity, its range a blend of foreground
    and background) lies strictly between the ranges on either side along a grid line (row,
    column and, with ``mixed_diagonals``, both diagonals; by more than ``mixed_between_k`` x the
    range noise sigma = ``mixed_noise_m`` + ``mixed_noise_ppm`` x r, and at least
    ``mixed_between_m``: without that floor the limb pixel of a 6-point sphere target, 26 mm
    behind its neighbour on the sphere, was taken for a mixed pixel), off the continuation of
    *both* sides: each side's surface, extrapolated across the run in inverse range from its
    nearest pixels, misses the pixel by more than the gap and the side's curvature allow (so a
    steep but smooth side, a floor at grazing incidence, does not hide the edge).  (The second
    difference in inverse range as the curvature, what the extrapolation is linear in, gained
    0.4 % recall outdoors but removed the edge points of two 6-point sphere targets.)  Where a
    side's curvature hides the miss because its three pixels are no surface (one pixel of a pole
    or a railing before a jump, the mixed pixel beside it 1 m behind), ``mixed_quadratic`` flags
    the pixel if it is also off that side's second-order continuation (in inverse range) by the
    gap: a pixel on a curved profile continues it, a mixed pixel fits neither side's line nor
    its parabola.  Such a pixel is kept again (``mixed_limb``) when, on ``mixed_limb_lines``
    grid lines, an unflagged neighbour lies in front of it by at most the between threshold
    (or ``mixed_limb_m``): the limb pixel of a small sphere target is off the parabola of a
    one-pixel side along one line, but the sphere's own surface continues it on the others (a
    disc on the image, where a mixed pixel lies on a line-like edge).  Courtyard seed 0 (chosen
    on): recall 88.9 -> 91.4 %, precision 90.4 -> 90.8 % with ``mixed_continuation_k`` 2.5 -> 5
    (2 sd of a pixel minus its two-pixel prediction, sqrt(6) sigma); without the limb rule one
    point of a 6-point sphere target in test_targets_graph's scan was removed (with a 1-line
    rule, or ``mixed_limb_m`` = the 72.5 mm target radius, recall fell to 85.7 / 90.0 %).
    Runs of up to ``mixed_max_run`` such pixels (both sides of an edge mixed) are flagged.  A
    pixel that also continues smoothly along the perpendicular grid line (``mixed_strip``: both
    perpendicular neighbours within half its distance to the nearer side, collinear to within
    ``mixed_strip_frac`` x the gap) is a narrow
    surface at grazing incidence (a door jamb, the top of a low wall seen edge-on), not a mixed
    pixel, and is kept; so is a flagged pixel that continues a smooth surface along any grid line
    (``mixed_continuation``: two pixels on one side extrapolate it to within
    ``mixed_continuation_frac`` x the gap, a third confirms the line; or two pixels to within
    ``mixed_continuation_k`` sigma of range noise; or, ``mixed_flat``, a flat run of three pixels
    within the gap of each other, too short for a third; or, ``mixed_skip``, the line continues
    past one flagged pixel: a real mixed pixel next to a one-pixel strip of surface breaks the
    strip's own line), e.g. a grazing floor seen across a diagonal, or the crease where it meets a
    wall.  With ``mixed_row_pair_k`` a flagged pixel with a row neighbour at its range to within
    that many sigma is kept too: a horizontal face (a sill, the edge of a slab, the ground) has
    constant range along a row of a levelled scanner, and at grazing incidence its band on the
    image is one pixel tall and a few long (precision on the courtyard's facades).

    Only pixels with a range jump to their predecessor along a line are examined (vectorised on
    that candidate set), which keeps a 20 M pixel image at a few vector passes."""
    P, width = _padded(R)
    flag = np.zeros(P.size, dtype=bool)
    weak = np.zeros(P.size, dtype=bool)          # flagged only by the second-order test
    sus = np.zeros(P.size, dtype=bool) if suspects else None
    max_run = max(1, min(int(cfg.mixed_max_run), _PAD - 2))
    rows, cols = R.shape
    # (stride, perpendicular lines for the strip test, length); a diagonal's perpendicular test
    # uses the row and the column (a strip along a grid line crosses both diagonals)
    lines = [(1, (width,), cols), (width, (1,), rows)]
    if cfg.mixed_diagonals:
        lines += [(width + 1, (1, width), min(rows, cols)), (width - 1, (1, width), min(rows, cols))]
    with np.errstate(invalid="ignore", divide="ignore"):
        U = np.reciprocal(P)                       # inverse range, NaN where no return
        for stride, perp, length in lines:
            if length < 3:
                continue
            # first pixel of a run: a jump from, and off the continuation of, its predecessors
            # (necessary for tests (1) and (2) below)
            c_all = _jump_candidates(P, stride, cfg.mixed_gap_m, inverse=U)
            if c_all.size == 0:
                continue
            left_all = P[c_all - stride]
            for L in range(1, max_run + 1):
                # cheapest test first, then keep only the survivors for the next one
                # (1) strictly between the two sides, by more than the gap (NaN -> False)
                c, left = c_all, left_all
                right = P[c + L * stride]
                lo, hi = np.minimum(left, right), np.maximum(left, right)
                ok = np.ones(c.size, dtype=bool)
                for j in range(L):
                    rj = P[c + j * stride]
                    bj = np.maximum(cfg.mixed_between_k * _sigma(rj, cfg), cfg.mixed_between_m)
                    ok &= (rj - lo > bj) & (hi - rj > bj)
                sel = np.flatnonzero(ok)
                c, left, right = c[sel], left[sel], right[sel]
                if c.size == 0:
                    continue
                # (2) off each side's continuation by more than the gap
                left2, right2 = P[c - 2 * stride], P[c + (L + 1) * stride]
                inner = [P[c + j * stride] for j in range(L)]
                gaps = [np.maximum(cfg.mixed_gap_m, cfg.mixed_gap_rel * rj) for rj in inner]
                miss = []
                ok = np.ones(c.size, dtype=bool)
                for j in range(L):
                    ml = np.abs(inner[j] - _side_prediction(left, left2, j + 1))
                    mr = np.abs(inner[j] - _side_prediction(right, right2, L - j))
                    ok &= (ml > gaps[j]) & (mr > gaps[j])
                    miss.append((ml, mr))
                sel = np.flatnonzero(ok)
                if sel.size == 0:
                    continue
                c = c[sel]
                if sus is not None:
                    for j in range(L):
                        sus[c + j * stride] = True
                left, left2, right, right2 = left[sel], left2[sel], right[sel], right2[sel]
                inner = [x[sel] for x in inner]
                gaps = [x[sel] for x in gaps]
                miss = [(ml[sel], mr[sel]) for ml, mr in miss]
                # (3) ... and by more than the side's curvature allows; both sides must show their
                # surface (three pixels each): a hole is no evidence (NaN -> False)
                left3, right3 = P[c - 3 * stride], P[c + (L + 2) * stride]
                tl = cfg.mixed_smooth_ratio * np.abs(left - 2 * left2 + left3)
                tr = cfg.mixed_smooth_ratio * np.abs(right - 2 * right2 + right3)
                ok = np.isfinite(tl) & np.isfinite(tr)
                curved = np.zeros(c.size, dtype=bool)
                for j in range(L):
                    cj = (miss[j][0] > tl) & (miss[j][1] > tr)
                    if cfg.mixed_quadratic:
                        # where a side's curvature hides the miss (its three pixels are no surface,
                        # e.g. one pixel of a pole before a jump), off its second-order continuation
                        ql = _side_prediction2(left, left2, left3, j + 1)
                        qr = _side_prediction2(right, right2, right3, L - j)
                        qj = (np.abs(inner[j] - ql) > gaps[j]) & (np.abs(inner[j] - qr) > gaps[j])
                        curved |= qj & ~cj
                        cj |= qj
                    ok &= cj
                    if cfg.mixed_strip:
                        # a narrow surface at grazing incidence continues along the perpendicular
                        rj = inner[j]
                        dmin = np.minimum(rj - np.minimum(left, right), np.maximum(left, right) - rj)
                        t = np.maximum(0.5 * dmin, gaps[j])
                        for q in perp:
                            a, b = P[c + j * stride + q], P[c + j * stride - q]
                            ok &= ~((np.abs(a - rj) < t) & (np.abs(b - rj) < t)
                                    & (np.abs(a + b - 2 * rj) < cfg.mixed_strip_frac * gaps[j]))
                hit = c[ok]
                for j in range(L):
                    flag[hit + j * stride] = True
                    weak[c[ok & curved] + j * stride] = True
        if cfg.mixed_continuation:
            # a flagged pixel that continues a smooth surface along any grid line (from either
            # end: two pixels extrapolate it to within the gap, a third confirms the line) is a
            # surface point (a floor at grazing incidence seen across a diagonal), not a mixed pixel
            k = np.flatnonzero(flag)
            rk = P[k]
            gk = np.maximum(cfg.mixed_gap_m, cfg.mixed_gap_rel * rk)
            sk = _sigma(rk, cfg)
            tk = cfg.mixed_continuation_frac * gk
            veto = np.zeros(k.size, dtype=bool)
            for q in (1, width, width + 1, width - 1):
                for sgn in (1, -1):
                    a, a2, a3 = P[k + sgn * q], P[k + 2 * sgn * q], P[k + 3 * sgn * q]
                    mk = np.abs(rk - _side_prediction(a, a2, 1))
                    # two pixels predict it, a third confirms the line ...
                    veto |= (mk < tk) & (np.abs(a - 2 * a2 + a3) < gk)
                    # ... or two pixels predict it to within range noise
                    veto |= mk < cfg.mixed_continuation_k * sk
                    if cfg.mixed_flat:
                        # ... or a flat run of three (a narrow face edge-on, too short for a third)
                        veto |= (mk < tk) & (np.abs(a - rk) < gk) & (np.abs(a2 - a) < gk)
                    if cfg.mixed_skip:
                        # ... or the surface continues past one flagged pixel (a real mixed pixel
                        # beside a one-pixel strip of surface breaks the line next to it)
                        b, b2, b3 = P[k + 2 * sgn * q], P[k + 3 * sgn * q], P[k + 4 * sgn * q]
                        veto |= (flag[k + sgn * q] & (np.abs(rk - _side_prediction(b, b2, 2)) < tk)
                                 & (np.abs(b - 2 * b2 + b3) < gk))
            if cfg.mixed_row_pair_k > 0:
                # a horizontal face (a sill, a slab edge, the ground) has constant range along a row
                # of a levelled scanner: a row neighbour at the same range within range noise
                rp = cfg.mixed_row_pair_k * sk
                veto |= (np.abs(P[k + 1] - rk) < rp) | (np.abs(P[k - 1] - rk) < rp)
            if cfg.mixed_quadratic and cfg.mixed_limb:
                # the limb of a small convex object (a sphere target): its edge pixel is off the
                # second-order continuation of a side that is a single pixel along one line, but
                # along another line it lies within the between threshold of an unflagged
                # neighbour (its own surface); a mixed pixel is between its sides on every line
                bk = np.maximum(cfg.mixed_between_k * sk, max(cfg.mixed_between_m, cfg.mixed_limb_m))
                nlines = np.zeros(k.size, dtype=np.int8)
                for q in (1, width, width + 1, width - 1):
                    near = np.zeros(k.size, dtype=bool)
                    for sgn in (1, -1):
                        kn = k + sgn * q
                        near |= (P[kn] < rk) & (rk - P[kn] <= bk) & ~flag[kn]
                    nlines += near
                veto |= weak[k] & (nlines >= cfg.mixed_limb_lines)
            flag[k[veto]] = False
    if sus is None:
        return _unpad(flag, R.shape, width)
    sus &= ~flag
    return _unpad(flag, R.shape, width), _unpad(sus, R.shape, width)


def _spike_image(R: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    """Flying points on the range image: a pixel clearly *in front of* every return within
    ``flying_radius`` grid steps (the (2 r + 1)^2 window), and enclosed by returns: each of the 8
    grid directions shows a return within ``flying_radius`` steps (at least
    ``flying_min_directions`` of them); or a lone return with no other return in the window.

    Why the window and the enclosure: a thin real structure (pole, cable) has returns along itself
    at its own range, so it is never a spike; a mixed pixel lies between its neighbours, but where
    the pixels next to it are mixed too (pushed towards the background) it is in front of all 8 of
    them, not of the foreground surface one step further, which the 5 x 5 window sees.  A pixel at
    the edge of a region without returns (the object nearer than the minimum range that a scanner
    in a doorway has beside it, a mixed pixel between that object and the background) is in front
    of every return it has, but not provably in front of what lies in the empty direction, so it is
    not judged; an isolated missing return (a dropout) still leaves the direction enclosed two
    steps out.  (Where the near object's own edge pixels return too, blended and behind, they
    enclose the pixel beside them: that one can still be taken for a flying point.)  A second pass
    over the windows of the flagged pixels, with those taken as no return, finds a flying point
    that another one next to it hid."""
    P, width = _padded(R)
    rad = max(1, min(int(cfg.flying_radius), _PAD))
    flag = np.zeros(P.size, dtype=bool)
    def candidates(a, b):
        # pixel k not close to k + 1 (shorter, or k + 1 without a return); in chunks on two threads
        with np.errstate(invalid="ignore"):
            return np.flatnonzero(np.isfinite(P[a:b]) & ~(P[a + 1:b + 1] - P[a:b] <= cfg.flying_gap_m)) + a
    parts = parallel.run(candidates, parallel.spans(P.size - 1))
    c = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
    flag[c[_spike_test(P, width, c, rad, cfg)]] = True
    if flag.any():
        # a flying point does not hide another: the pixels in the window of a flagged pixel once
        # more, with the flagged pixels taken as no return
        k = np.flatnonzero(flag)
        near = np.unique((k[:, None] + np.array([dr * width + dc for dr in range(-rad, rad + 1)
                                                  for dc in range(-rad, rad + 1)])[None, :]).reshape(-1))
        c2 = near[np.isfinite(P[near]) & ~flag[near]]
        if c2.size:
            flag[c2[_spike_test(P, width, c2, rad, cfg, ignore=flag.copy())]] = True
    return _unpad(flag, R.shape, width)


def _spike_test(P, width, c, rad, cfg, ignore=None):
    """The test of :func:`_spike_image` for the flat candidate pixels ``c`` of the padded image P
    (``ignore``: pixels taken as no return).  Cheapest test first, each on the survivors."""
    out = np.zeros(c.size, dtype=bool)
    idx = np.arange(c.size)

    def value(k):
        v = P[k]
        return v if ignore is None else np.where(ignore[k], np.nan, v)

    with np.errstate(invalid="ignore"):
        r0 = P[c]
        thr = r0 + np.maximum(cfg.flying_gap_m, cfg.flying_gap_rel * r0)
        # behind (or no return) at the 8 neighbours, then the rest of the window
        ring1 = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
        outer = [(dr, dc) for dr in range(-rad, rad + 1) for dc in range(-rad, rad + 1)
                 if max(abs(dr), abs(dc)) > 1]
        for offs in (ring1, outer):
            behind = np.ones(c.size, dtype=bool)
            for dr, dc in offs:
                behind &= ~(value(c + dr * width + dc) <= thr)      # NaN (no return) -> behind
            sel = np.flatnonzero(behind)
            c, thr, idx = c[sel], thr[sel], idx[sel]
            if c.size == 0:
                return out
        # enclosure: directions with a return within rad steps (a dropout next to the pixel does
        # not matter); a lone return has no other return in the window
        dirs = np.zeros(c.size, dtype=np.int32)
        for dr, dc in ring1:
            seen = np.zeros(c.size, dtype=bool)
            for s in range(1, rad + 1):
                seen |= np.isfinite(value(c + s * (dr * width + dc)))
            dirs += seen
        lone = dirs == 0
        for dr, dc in outer:
            if not lone.any():
                break
            if abs(dr) != abs(dc) and 0 not in (dr, dc):             # the cells off the 8 rays
                lone &= ~np.isfinite(value(c + dr * width + dc))
        out[idx[(dirs >= cfg.flying_min_directions) | lone]] = True
    return out


# ------------------------------------------------------------------------------------------ filters

def _flying_tree(pts: np.ndarray, r: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    from scipy.spatial import cKDTree

    n = len(pts)
    k = min(cfg.flying_k, n - 1)
    if k < 1:
        return np.zeros(n, dtype=bool)
    tree = cKDTree(pts)
    d, _ = tree.query(pts, k=k + 1, workers=-1)
    score = d[:, 1:].mean(axis=1) / np.maximum(r, 1e-3)
    med = float(np.median(score))
    if not np.isfinite(med) or med <= 0:
        return np.zeros(n, dtype=bool)
    return score > cfg.flying_factor * med


def _sph(pts: np.ndarray):
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    rxy = np.hypot(x, y)
    r = np.hypot(rxy, z)
    az = np.degrees(np.arctan2(y, x)) + 180.0           # [0, 360]
    el = np.degrees(np.arctan2(z, rxy)) + 90.0          # [0, 180]
    return r, az, el


def _moving_one(pts_this: np.ndarray, T_this_other: np.ndarray, other: np.ndarray,
                cfg: FilterConfig, rng: np.random.Generator) -> np.ndarray:
    """Points of this scan in the free space seen by the other scan."""
    from scipy.ndimage import minimum_filter

    other = np.asarray(other, dtype=np.float64)
    other = other[np.isfinite(other).all(axis=1)]
    if len(other) == 0 or len(pts_this) == 0:
        return np.zeros(len(pts_this), dtype=bool)
    if len(other) > cfg.moving_max_other_points:
        other = other[rng.choice(len(other), cfg.moving_max_other_points, replace=False)]
    ro, azo, elo = _sph(other)
    keep = ro > 1e-6
    if cfg.moving_max_range_m is not None:
        keep &= ro <= cfg.moving_max_range_m
    ro, azo, elo = ro[keep], azo[keep], elo[keep]
    if ro.size == 0:
        return np.zeros(len(pts_this), dtype=bool)
    # bins no finer than 1.5 x the other scan's angular step (area covered / points), so that
    # a bin without a return means "not seen", not "between two beams"
    covered = np.unique(np.floor(elo).astype(np.int64) * 361 + np.floor(azo).astype(np.int64)).size
    b = max(float(cfg.moving_bin_deg), 1.5 * np.sqrt(covered / ro.size))
    # a whole number of azimuth bins over 360 deg (the last bin meets the first one), so that the
    # wrapped 3x3 minimum below joins az 359.9 and az 0.1 (with ceil(360 / b) + 1 bins the seam had
    # a partial and an always-empty column: points at az ~ 360 of this scan never saw the other
    # scan's returns at az ~ 0 and were removed next to a surface the other scan hit)
    na, ne = max(1, int(round(360.0 / b))), int(np.ceil(180.0 / b)) + 1
    ba = 360.0 / na
    img = np.full(ne * na, np.inf)
    np.minimum.at(img, (elo / b).astype(np.int64) * na + (azo / ba).astype(np.int64) % na, ro)
    img = img.reshape(ne, na)
    known = np.isfinite(img)
    # 3x3 minimum (azimuth wraps) so an edge of the other scan's view never reports free space
    mn = minimum_filter(img, size=3, mode=("nearest", "wrap"))
    # this scan's points in the other scan's frame
    R = T_this_other[:3, :3]
    t = T_this_other[:3, 3]
    p_o = (pts_this - t) @ R                              # = R^T (p - t)
    rp, azp, elp = _sph(p_o)
    ie = np.clip((elp / b).astype(np.int64), 0, ne - 1)
    ia = (azp / ba).astype(np.int64) % na
    seen = mn[ie, ia]
    margin = np.maximum(cfg.moving_margin_m, cfg.moving_margin_rel * rp)
    out = known[ie, ia] & np.isfinite(seen) & (seen > rp + margin)
    if cfg.moving_no_return:
        # the other scan's beams that came back with nothing (the sky over a wall): free space along
        # their whole length.  Only where the whole 3x3 neighbourhood of bins is without a return
        # (not a dropout, a removed pixel or the edge of a surface), in azimuth columns the other
        # scan measured, above their highest return (not its tripod shadow below)
        # above the skyline only: higher than the highest return of its azimuth column and of both
        # columns beside it (a surface nearer than the other scanner's minimum range leaves a hole
        # *below* returns, e.g. a ceiling; it is not taken for sky)
        rows_idx = np.arange(ne)[:, None]
        top = np.where(known, rows_idx, -1).max(axis=0)
        top3 = np.maximum(top, np.maximum(np.roll(top, 1), np.roll(top, -1)))
        empty = ~np.isfinite(mn)
        out |= empty[ie, ia] & (top3[ia] >= 0) & (ie > top3[ia] + 1) & (np.roll(top, 1) >= 0)[ia] \
            & (np.roll(top, -1) >= 0)[ia] & (top[ia] >= 0)
    return out


def _cols64(pts: np.ndarray, a: int, b: int, bad: np.ndarray | None = None) -> list[np.ndarray]:
    """float64 x, y, z of points a:b (NaN where ``bad``): contiguous copies of one chunk."""
    cols = parallel.columns(pts, a, b, np.float64)
    if bad is not None:
        for c in cols:
            c[bad[a:b]] = np.nan
    return cols


def _finite_rows(p: np.ndarray) -> np.ndarray:
    return np.isfinite(p[:, 0]) & np.isfinite(p[:, 1]) & np.isfinite(p[:, 2])


def _range64(p: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        return np.sqrt(np.einsum("ij,ij->i", p, p))


def _range_xyz(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """|p| from float64 columns, summed as ``(x x + z z) + y y``: the order numpy's einsum uses in
    :func:`_range64`, so both give the same bits (the range decides the gates and fills the image)."""
    with np.errstate(invalid="ignore", over="ignore"):
        s = x * x
        s += z * z
        s += y * y
        return np.sqrt(s, out=s)


def filter_codes(scan: Scan, config: FilterConfig | dict | None = None, registered_neighbours=None,
                 bad: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, int]]:
    """Which filter removes each input point: uint8 code, 0 = kept, ``k + 1`` = ``FILTER_NAMES[k]``
    (the first filter in order that removes it), plus extra report entries.

    ``bad``: optional mask of points to treat as non-finite (the ingest's implausible coordinates).
    Works on float32 or float64 points (also strided views into a message buffer) in chunks on two
    threads: the only full-length arrays are the code, the context mask, the range (float32) and the
    range-image cell of each point, and the range image.
    """
    cfg = config if isinstance(config, FilterConfig) else FilterConfig.from_dict(config)
    pts = np.asarray(scan.points)
    if pts.ndim != 2 or pts.shape[-1:] != (3,):
        pts = pts.reshape(-1, 3)
    n = len(pts)
    code = np.zeros(n, dtype=np.uint8)
    extra: dict[str, int] = {}
    if n == 0:
        return code, extra
    spans = parallel.spans(n)
    grid = cfg.mixed_pixels or cfg.flying_points
    ctx, r32, all_finite = _cheap_filters(pts, bad, cfg, scan.attributes, code, spans, grid)
    # mixed-pixel suspects kept by the vetoes, confirmed by a neighbour's free space (below): the
    # range image's cells of the points and the suspect image are kept until then
    suspects = None
    if grid:
        cell, img = _context_image(scan, pts, ctx, bad, spans, r32)
        del ctx, r32
        if img is not None and cfg.mixed_pixels:
            if cfg.mixed_free_space and cfg.moving_objects and registered_neighbours:
                mixed, sus = _mixed_image(img, cfg, suspects=True)
                suspects = (cell, sus)
            else:
                mixed = _mixed_image(img, cfg)
            _grid_remove(code, cell, mixed, _MX, spans)
            del mixed
        if cfg.flying_points:
            _flying_filter(pts, bad, cfg, code, cell, img, spans, all_finite)
        del cell, img
    if cfg.moving_objects and registered_neighbours:
        idx = np.flatnonzero(_alive_finite(pts, bad, code, spans, all_finite))
        p_this = np.asarray(pts[idx], dtype=np.float64)
        rng = np.random.default_rng(cfg.seed)
        m_any = np.zeros(idx.size, dtype=bool)
        ignored = 0
        for T_this_other, other_points in registered_neighbours:
            f = _moving_one(p_this, np.asarray(T_this_other, dtype=np.float64), other_points, cfg, rng)
            if idx.size and f.mean() > cfg.moving_max_fraction:
                ignored += 1
                continue
            m_any |= f
        sel = idx[m_any]
        sel = sel[code[sel] == 0]
        if suspects is not None:
            mx = _free_space_mixed(sel, *suspects)
            code[sel[mx]] = _MX
            extra["mixed_pixels_free_space"] = int(np.count_nonzero(mx))
            sel = sel[~mx]
        code[sel] = _MV
        extra["moving_neighbours_ignored"] = ignored
    return code, extra


_IV, _RG, _RF, _DV, _MX, _FL, _MV = range(1, 8)     # codes: 1 + index in FILTER_NAMES


def _cheap_filters(pts, bad, cfg: FilterConfig, attributes: dict, code, spans, grid: bool):
    """Filters 1-4 (invalid, range gate, reflectance, deviation) into ``code``, one pass over the
    points. Returns (ctx, r32, all_finite): the grid filters' context (valid and inside the range
    gate), the float32 range of every point (0 where not finite: the range image's values; None
    without grid filters) and whether every point is finite."""
    n = len(pts)
    refl = np.asarray(attributes["reflectance"]) if cfg.reflectance and "reflectance" in attributes else None
    dev = np.asarray(attributes["deviation"]) if cfg.deviation and "deviation" in attributes else None
    ctx = np.zeros(n, dtype=bool)
    r32 = np.empty(n, dtype=np.float32) if grid else None

    def cheap(i0, i1):
        x, y, z = _cols64(pts, i0, i1, bad)
        finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        r = _range_xyz(x, y, z)
        del x, y, z
        c = code[i0:i1]
        if cfg.invalid:
            c[~finite | ~(r > cfg.min_valid_range_m)] = _IV
        r_ok = np.where(np.isfinite(r), r, 0.0)
        if r32 is not None:
            r32[i0:i1] = r_ok
        if cfg.range_gate:
            m = r_ok < cfg.min_range_m
            if cfg.max_range_m is not None:
                m |= r_ok > cfg.max_range_m
            c[(c == 0) & m & finite] = _RG
        ctx[i0:i1] = (c == 0) & finite
        with np.errstate(invalid="ignore"):
            if refl is not None:
                v = np.asarray(refl[i0:i1], dtype=np.float32)
                m = np.zeros(i1 - i0, dtype=bool)
                if cfg.reflectance_min_db is not None:
                    m |= v < cfg.reflectance_min_db      # NaN reflectance: unknown, kept
                if cfg.reflectance_max_db is not None:
                    m |= v > cfg.reflectance_max_db
                c[(c == 0) & m] = _RF
            if dev is not None:
                c[(c == 0) & (np.asarray(dev[i0:i1], dtype=np.float32) > cfg.deviation_max)] = _DV
        return bool(finite.all())

    all_finite = all(parallel.run(cheap, spans))
    return ctx, r32, all_finite


def _alive_finite(pts, bad, code, spans, all_finite: bool) -> np.ndarray:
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


def _flying_filter(pts, bad, cfg: FilterConfig, code, cell, img, spans, all_finite: bool) -> None:
    """Filter 6: spikes on the range image, confirmed by range-normalised SOR when the scan is small
    enough (``flying_max_points``); flagged points get the flying code."""
    n = len(code)
    if not all_finite or bad is not None:
        n_af = int(_alive_finite(pts, bad, code, spans, all_finite).sum())
    else:
        n_af = sum(parallel.run(lambda i0, i1: int(np.count_nonzero(code[i0:i1] == 0)), spans))
    if n_af <= cfg.flying_k + 1:      # too few to judge otherwise
        return
    m = np.zeros(n, dtype=bool)
    if img is not None:
        flag = _spike_image(img, cfg).reshape(-1)

        def spikes(i0, i1):
            cc = cell[i0:i1]
            w = cc >= 0
            m[i0:i1][w] = flag[cc[w]]
        parallel.run(spikes, spans)
        del flag
        # a flagged cell that several points share (an unorganised scan re-gridded: the same range
        # in the same direction, twice) is confirmed by them, not flying
        hit = np.flatnonzero(m)
        if hit.size:
            _, inv, cnt = np.unique(cell[hit], return_inverse=True, return_counts=True)
            m[hit[cnt[inv] > 1]] = False
    if cfg.flying_sor and 1 < n_af <= cfg.flying_max_points:
        idx = np.flatnonzero(_alive_finite(pts, bad, code, spans, all_finite))
        p = np.asarray(pts[idx], dtype=np.float64)
        if bad is not None:
            p[bad[idx]] = np.nan
        r = _range64(p)
        sor = np.zeros(n, dtype=bool)
        sor[idx[_flying_tree(p, np.where(np.isfinite(r), r, 0.0), cfg)]] = True
        m &= sor

    def mark(i0, i1):
        c = code[i0:i1]
        c[(c == 0) & m[i0:i1]] = _FL
    parallel.run(mark, spans)


def _free_space_mixed(sel: np.ndarray, cell: np.ndarray, sus: np.ndarray) -> np.ndarray:
    """Of the points ``sel`` found in a neighbour's free space, those that are mixed pixels: their
    pixel is a mixed-pixel suspect (between its two sides and off both sides' continuations on a grid
    line, kept only by a veto for surfaces at grazing incidence or curved ones: the free space says
    there is no surface there), and its 8-connected patch of free-space pixels holds suspects only.
    A patch with a pixel that is no suspect is the body of a moving object, whose curved flanks are
    suspects too (a person's limb pixels lie between its nearer pixels and the wall behind). Measured
    on interior_50 seed 0 without deviation and reflectance: 350 of the moving-object filter's 359
    false positives were such mixed pixels of the static scene (none within 0.3 m of a moving point)."""
    c = cell[sel]
    on = c >= 0
    flat = sus.reshape(-1)
    is_sus = np.zeros(sel.size, dtype=bool)
    is_sus[on] = flat[c[on]]
    if not is_sus.any():
        return is_sus
    free = np.zeros(sus.shape, dtype=bool)
    free.reshape(-1)[c[on]] = True
    lab, n_lab = scipy.ndimage.label(free, structure=np.ones((3, 3), dtype=bool))
    lab = lab.reshape(-1)
    body = np.zeros(n_lab + 1, dtype=bool)
    body[lab[c[on & ~is_sus]]] = True
    out = is_sus.copy()
    out[is_sus] = ~body[lab[c[is_sus]]]
    return out


def _grid_remove(code, cell, flag_img, value, spans):
    """Points whose cell is flagged in ``flag_img`` and that are still kept get code ``value``."""
    flag = flag_img.reshape(-1)

    def part(i0, i1):
        cc = cell[i0:i1]
        c = code[i0:i1]
        w = cc >= 0
        hit = np.zeros(i1 - i0, dtype=bool)
        hit[w] = flag[cc[w]]
        c[hit & (c == 0)] = value
    parallel.run(part, spans)


def _context_image(scan: Scan, pts: np.ndarray, ctx: np.ndarray, bad, spans, r32: np.ndarray):
    """(cell, image): the range image of the context points (built once, float32, NaN = no return)
    and each point's flat cell in it, -1 for a point outside the context or not the one written
    in its cell (several points in one cell: only the last written is tested, as before).
    ``r32``: the points' float32 ranges (0 where not finite), from :func:`_cheap_filters`."""
    n = len(pts)
    n_ctx = int(sum(parallel.run(lambda i0, i1: int(np.count_nonzero(ctx[i0:i1])), spans)))
    a = scan.attributes
    organised = "ring" in a and "column" in a
    if n_ctx == 0:
        return np.full(n, -1, dtype=np.int32), None
    if organised:
        cell, shape = _grid_cells(scan, ctx, spans)
    else:
        cell, shape = _regrid_cells(pts, ctx, n_ctx, bad, spans)
    if not (shape[0] and shape[1]):
        return np.full(n, -1, dtype=np.int32), None
    img = _padded_image(shape)           # filled through its padded buffer (img is a view of it)
    pflat = img.base.reshape(-1)
    cols, width = shape[1], shape[1] + 2 * _PAD

    idt = np.int32 if pflat.size < 2 ** 31 else np.int64

    def padded(cc):
        # flat cell of the image -> flat index into the padded buffer: cc + 2 PAD row + PAD (width + 1)
        cc = cc.astype(idt, copy=False)
        k = cc // cols
        k *= 2 * _PAD
        k += cc
        k += _PAD * width + _PAD
        return k

    def ranges(i0, i1, m):
        return r32[i0:i1][m]

    # in point order (the last point written in a cell wins, as with one fancy assignment)
    for i0, i1 in spans:
        m = ctx[i0:i1]
        pflat[padded(cell[i0:i1][m])] = ranges(i0, i1, m)

    def check(i0, i1):
        m = ctx[i0:i1]
        cc = cell[i0:i1]
        sub = cc[m]
        sub[pflat[padded(sub)] != ranges(i0, i1, m)] = -1        # not the point written in its cell: never flagged
        cc[m] = sub
    parallel.run(check, spans)
    return cell, img


def _grid_cells(scan: Scan, ctx: np.ndarray, spans):
    """(flat cell per point, -1 outside the context; shape) of an organised scan from its
    ``ring`` / ``column`` attributes."""
    a = scan.attributes
    n = len(ctx)
    ring_a, col_a = np.asarray(a["ring"]), np.asarray(a["column"])

    def ext(i0, i1):
        m = ctx[i0:i1]
        rr = ring_a[i0:i1][m].astype(np.int64)
        cc = col_a[i0:i1][m].astype(np.int64)
        if rr.size == 0:
            return None
        return rr.min(), rr.max(), cc.min(), cc.max()

    e = [x for x in parallel.run(ext, spans) if x is not None]
    rmin, rmax = min(x[0] for x in e), max(x[1] for x in e)
    cmin, cmax = min(x[2] for x in e), max(x[3] for x in e)
    shape = scan.grid_shape
    if shape is None or rmax >= shape[0] or cmax >= shape[1]:
        shape = (int(rmax) + 1, int(cmax) + 1)
    r0 = c0 = 0
    if rmin < 0 or cmin < 0:
        r0, c0 = int(rmin), int(cmin)
        shape = (int(rmax - rmin) + 1, int(cmax - cmin) + 1)
    width = shape[1]
    cdt = np.int32 if shape[0] * shape[1] < 2 ** 31 else np.int64
    cell = np.empty(n, dtype=cdt)

    def cells(i0, i1):
        m = ctx[i0:i1]
        out = np.full(i1 - i0, -1, dtype=cdt)
        out[m] = (ring_a[i0:i1][m].astype(np.int64) - r0) * width + (col_a[i0:i1][m].astype(np.int64) - c0)
        cell[i0:i1] = out
    parallel.run(cells, spans)
    return cell, shape


_ANG_EPS = 5e-4   # deg: bound on |angle in float32 - angle in float64| (measured <= 5e-5, see tests)


def _angles_xyz(x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """(az, el) in degrees as in :func:`regrid_unorganised`, in the dtype of the columns."""
    az = np.degrees(np.arctan2(y, x)) + 180.0
    el = np.degrees(np.arctan2(z, np.hypot(x, y))) + 90.0
    return az, el


def _angles(p: np.ndarray):
    """(az, el) in degrees as in :func:`regrid_unorganised`, in the dtype of ``p`` (N, 3)."""
    return _angles_xyz(p[:, 0], p[:, 1], p[:, 2])


_DEG32 = np.float32(180.0 / np.pi)


def _angles32_xyz(x, y, z):
    """float32 (az, el) and the rows whose float32 angles cannot be trusted to ``_ANG_EPS``
    (non-finite, or coordinates that lose range in float32): those are always recomputed.

    Only ever used with that margin, so the cheapest float32 arithmetic does: sqrt(x x + y y)
    instead of hypot and a multiply instead of np.degrees (both several times slower in float32;
    the error stays below 1e-4 deg, see the tests; ``weird`` rows cover overflow / underflow)."""
    c = [np.asarray(v, dtype=np.float32) for v in (x, y, z)]
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        rxy = c[0] * c[0]
        rxy += c[1] * c[1]
        np.sqrt(rxy, out=rxy)
        az = np.arctan2(c[1], c[0])
        az *= _DEG32
        az += np.float32(180.0)
        el = np.arctan2(c[2], rxy)
        el *= _DEG32
        el += np.float32(90.0)
        big = np.abs(c[0])
        np.maximum(big, np.abs(c[1]), out=big)
        np.maximum(big, np.abs(c[2]), out=big)
        weird = ~(np.isfinite(az) & np.isfinite(el)) | (big > 1e15) | (big < 1e-10)
    return az, el, weird


def _angles32(p: np.ndarray):
    """:func:`_angles32_xyz` of (N, 3) points."""
    return _angles32_xyz(p[:, 0], p[:, 1], p[:, 2])


def _near_half(u: np.ndarray, rounded: np.ndarray, tol: float) -> np.ndarray:
    """Where rounding u could go either way within tol: |u - round(u)| > 0.5 - tol (= |frac(u) -
    0.5| < tol; rows right at the margin are safe either way, they are only recomputed exactly)."""
    d = np.subtract(u, rounded)
    np.abs(d, out=d)
    return d > 0.5 - tol


def _regrid_cells(pts, ctx, n_ctx, bad, spans):
    """Chunked :func:`regrid_unorganised` of the context points: (flat cell per point, shape).

    The grid is exactly that of the float64 arithmetic of :func:`regrid_unorganised`; the angles are
    computed in float32 (arctan2 / hypot are about 10x cheaper) and recomputed in float64 for every
    point where the float32 value is within ``_ANG_EPS`` of a decision (a degree boundary, a rounding
    half-way point, the extreme angles)."""
    n = len(pts)
    stride = max(1, n_ctx // 200_000)
    counts = parallel.run(lambda i0, i1: int(np.count_nonzero(ctx[i0:i1])), spans)
    offsets = np.cumsum([0] + counts[:-1])
    first_of = {i0: int(o) for (i0, _), o in zip(spans, offsets)}
    E = _ANG_EPS

    def ctx_cols(i0, i1):
        return parallel.columns(pts, i0, i1, mask=ctx[i0:i1])   # finite, never ``bad``

    def exact(cols, rows):
        return _angles_xyz(*(np.asarray(c[rows], dtype=np.float64) for c in cols))

    def scan_pass(i0, i1):
        cols = ctx_cols(i0, i1)
        if len(cols[0]) == 0:
            return None
        az, el, weird = _angles32_xyz(*cols)
        occ = np.zeros(181 * 361 + 361, dtype=bool)
        with np.errstate(invalid="ignore"):
            fa, fe = np.floor(az), np.floor(el)
            near = weird | (az - fa < E) | (fa + 1 - az < E) | (el - fe < E) | (fe + 1 - el < E)
        ok = ~near
        occ[fe[ok].astype(np.int64) * 361 + fa[ok].astype(np.int64)] = True
        # rows whose angles are taken in float64: near a degree boundary, and those within 2 eps of
        # a float32 extreme (the exact extreme lies among them, or among the weird rows)
        good = ~weird
        sets = [near]
        for v in (az, el):
            lo_c = hi_c = weird
            if good.any():
                lo_c = weird | (v <= np.min(v, where=good, initial=np.inf) + 2 * E)
                hi_c = weird | (v >= np.max(v, where=good, initial=-np.inf) - 2 * E)
            sets += [lo_c, hi_c]
        rows = np.flatnonzero(np.logical_or.reduce(sets))
        az64, el64 = exact(cols, rows)
        sel = [s[rows] for s in sets]
        occ[np.floor(el64[sel[0]]).astype(np.int64) * 361 + np.floor(az64[sel[0]]).astype(np.int64)] = True
        ext = [(az64[sel[1]].min(), az64[sel[2]].max()), (el64[sel[3]].min(), el64[sel[4]].max())]
        first = (-first_of[i0]) % stride             # ranks (over the context points) ::stride
        sa, se = _angles_xyz(*(np.asarray(c[first::stride], dtype=np.float64) for c in cols))
        return occ, sa, se, ext[0][0], ext[0][1], ext[1][0], ext[1][1]

    res = [x for x in parallel.run(scan_pass, spans) if x is not None]
    occ = np.logical_or.reduce([x[0] for x in res])
    area = float(occ.sum())
    step = max(np.sqrt(area / n_ctx), 1e-4)

    def phase(s):
        f = s / step
        ang = 2 * np.pi * (f - np.floor(f))
        return np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) / (2 * np.pi)

    ph_az = phase(np.concatenate([x[1] for x in res]))
    ph_el = phase(np.concatenate([x[2] for x in res]))
    # round() is monotone: the extreme cells come from the extreme angles
    cmin = int(np.round(min(x[3] for x in res) / step - ph_az))
    cmax = int(np.round(max(x[4] for x in res) / step - ph_az))
    rmin = int(np.round(min(x[5] for x in res) / step - ph_el))
    rmax = int(np.round(max(x[6] for x in res) / step - ph_el))
    shape = (rmax - rmin + 1, cmax - cmin + 1)
    width = shape[1]
    cdt = np.int32 if shape[0] * shape[1] < 2 ** 31 else np.int64
    cell = np.empty(n, dtype=cdt)
    tol = E / step + 1e-9

    def cells(i0, i1):
        m = ctx[i0:i1]
        out = cell[i0:i1]
        out[~m] = -1
        cols = ctx_cols(i0, i1)
        if len(cols[0]):
            az, el, weird = _angles32_xyz(*cols)
            with np.errstate(invalid="ignore"):
                u = az / np.float64(step)          # a float64 scalar: float64 arithmetic
                u -= ph_az
                w = el / np.float64(step)
                w -= ph_el
                col, row = np.round(u), np.round(w)
                amb = weird | _near_half(u, col, tol) | _near_half(w, row, tol)
            if amb.any():
                a64, e64 = exact(cols, amb)
                col[amb] = np.round(a64 / step - ph_az)
                row[amb] = np.round(e64 / step - ph_el)
            out[m] = (row.astype(np.int64) - rmin) * width + (col.astype(np.int64) - cmin)
    parallel.run(cells, spans)
    return cell, shape


def filter_masks(scan: Scan, config: FilterConfig | dict | None = None,
                 registered_neighbours=None) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Per-filter removal masks over the *input* points (each point removed by at most one filter:
    the first in order that removes it), plus extra report entries (see :func:`filter_codes`)."""
    code, extra = filter_codes(scan, config, registered_neighbours)
    return {name: code == k + 1 for k, name in enumerate(FILTER_NAMES)}, extra


def apply_filters(scan: Scan, config: FilterConfig | dict | None = None,
                  registered_neighbours=None) -> Scan:
    """Filtered copy of ``scan`` (attributes follow, grid_shape kept) with ``filter_report`` filled.

    registered_neighbours: optional list of ``(T_this_other, other_points)``: a 4x4 mapping the
    other scan's coordinates into this scan's frame and the other scan's (N, 3) points in its own
    frame; used by the moving-object filter only.
    """
    pts = np.asarray(scan.points if scan.points is not None else np.zeros((0, 3))).reshape(-1, 3)
    code, extra = filter_codes(dataclasses.replace(scan, points=pts), config, registered_neighbours)
    keep = code == 0
    out = Scan(index=scan.index, stamp_ns=scan.stamp_ns, points=np.asarray(pts[keep], dtype=np.float64),
               frame_id=scan.frame_id, attributes=kept_attributes(scan.attributes, keep),
               status=scan.status, reason=scan.reason, grid_shape=scan.grid_shape)
    out.filter_report = filter_report(scan.filter_report, code, extra)
    return check_filtered(out, len(pts), len(out))


def kept_attributes(attributes: dict, keep: np.ndarray) -> dict:
    n = len(keep)
    return {k: np.asarray(v)[keep] for k, v in attributes.items() if np.ndim(v) >= 1 and len(v) == n}


def filter_report(report: dict, code: np.ndarray, extra: dict) -> dict:
    """``report`` + {filter name: points removed} + ``extra``."""
    # per chunk: np.bincount converts its input to int64 (a 20 M-point scan: 160 MB at once)
    counts = sum(parallel.run(lambda a, b: np.bincount(code[a:b], minlength=len(FILTER_NAMES) + 1),
                              parallel.spans(len(code))), np.zeros(len(FILTER_NAMES) + 1, dtype=np.int64))
    out = dict(report)
    out.update({name: int(counts[k + 1]) for k, name in enumerate(FILTER_NAMES)})
    out.update(extra)
    return out


def check_filtered(out: Scan, n_in: int, n_kept: int) -> Scan:
    """Marks ``out`` FAILED when the scan was empty or nothing is left."""
    if n_in == 0:
        out.fail("empty scan: no points received")
    elif n_kept == 0:
        parts = ", ".join(f"{k} {v}" for k, v in out.filter_report.items() if v and k in FILTER_NAMES)
        out.fail(f"all {n_in} points removed by the filters ({parts})")
    return out
