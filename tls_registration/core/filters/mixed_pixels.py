"""Filter 5 (the guide's 3.3, Fig. 12): mixed pixels found by the geometry of the range image, for
scans without a deviation value or in addition to it.

A mixed pixel (a footprint straddling a range discontinuity, its range a blend of foreground and
background) lies strictly between the ranges on either side along a grid line (row, column and, with
``mixed_diagonals``, both diagonals) and off the continuation of both sides.  A run of
1..``mixed_max_run`` such pixels (both sides of an edge mixed) along a line is flagged when it passes,
cheapest test first, each on the survivors of the one before:

1. *between*: every pixel of the run lies between the two sides by more than ``mixed_between_k`` x
   the range noise sigma = ``mixed_noise_m`` + ``mixed_noise_ppm`` x r, and by at least
   ``mixed_between_m`` (the floor keeps the limb pixel of a small sphere target, which lies a few
   centimetres behind its neighbour on the sphere);
2. *off both continuations*: each side's surface, extrapolated across the run from its two nearest
   pixels linearly in inverse range (exact for a plane at any incidence, :func:`_side_prediction`),
   misses the pixel by more than the gap (``mixed_gap_m``, or ``mixed_gap_rel`` x r);
3. *beyond the curvature*: ... and by more than the side's curvature allows (``mixed_smooth_ratio`` x
   the second difference of its three pixels, in range; both sides must show three pixels: a hole is
   no evidence), so that a steep but smooth side (a floor at grazing incidence) does not hide the
   edge.  Where a side's curvature hides the miss because its three pixels are no surface (one pixel
   of a pole or a railing before a jump, the mixed pixel beside it far behind), ``mixed_quadratic``
   flags the pixel if it is also off that side's second-order continuation (in inverse range) by the
   gap: a pixel on a curved profile continues it, a mixed pixel fits neither side's line nor its
   parabola;
4. *no strip*: a pixel that also continues smoothly along the perpendicular grid line
   (``mixed_strip``: both perpendicular neighbours within half its distance to the nearer side,
   collinear to within ``mixed_strip_frac`` x the gap) is a narrow surface at grazing incidence (a
   door jamb, the top of a low wall seen edge-on), not a mixed pixel, and is kept.

A flagged pixel is kept again when it continues a surface (``mixed_continuation``, :func:`_surface_veto`):

- along any grid line, two pixels on one side extrapolate it to within ``mixed_continuation_frac`` x
  the gap and a third confirms the line; or two pixels to within ``mixed_continuation_k`` sigma of
  range noise (about 2 sd of a pixel minus its two-pixel prediction, sqrt(6) sigma); or
  (``mixed_flat``) a flat run of three pixels within the gap of each other, too short for a third; or
  (``mixed_skip``) the line continues past one flagged pixel (a real mixed pixel next to a one-pixel
  strip of surface breaks the strip's own line).  E.g. a grazing floor seen across a diagonal, or the
  crease where it meets a wall;
- (``mixed_row_pair_k``) a row neighbour at its range to within that many sigma: a horizontal face (a
  sill, the edge of a slab, the ground) has constant range along a row of a levelled scanner, and at
  grazing incidence its band on the image is one pixel tall and a few long;
- (``mixed_limb``) a pixel flagged only by the second-order test that has, on ``mixed_limb_lines``
  grid lines, an unflagged neighbour in front of it by at most the between threshold (or
  ``mixed_limb_m``): the limb pixel of a small sphere target is off the parabola of a one-pixel side
  along one line, but the sphere's own surface continues it on the others (a disc on the image, where
  a mixed pixel lies on a line-like edge).

Only pixels with a range jump to their predecessor along a line, off its continuation, are examined
(:func:`_jump_candidates`; the tests are vectorised on that candidate set), which keeps the filter at a
few vector passes over the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import parallel
from .config import FilterConfig
from .range_image import PAD, padded, unpad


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
            d = np.abs(P[stride + a : stride + b] - P[a:b]) > min_jump
        return np.flatnonzero(d) + (stride + a)

    def continued(a, b):
        k0, k1 = a + s2, b + s2
        U = inverse
        with np.errstate(invalid="ignore"):
            up = U[k0 - stride : k1 - stride] * 2
            up -= U[k0 - s2 : k1 - s2]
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


def mixed_image(R: np.ndarray, cfg: FilterConfig, suspects: bool = False):
    """Boolean image of the mixed pixels in range image R (NaN = no return; see the module docstring);
    with ``suspects`` also the image of the pixels that pass tests 1 and 2 (between both sides and off
    both sides' continuations) but that a later test or veto kept: (mixed, suspect)."""
    P, width = padded(R)
    flag = np.zeros(P.size, dtype=bool)
    weak = np.zeros(P.size, dtype=bool)  # flagged only by the second-order test
    sus = np.zeros(P.size, dtype=bool) if suspects else None
    max_run = max(1, min(int(cfg.mixed_max_run), PAD - 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        U = np.reciprocal(P)  # inverse range, NaN where no return
        for stride, perp, length in _grid_lines(R.shape, width, cfg):
            if length < 3:
                continue
            # first pixel of a run: a jump from, and off the continuation of, its predecessors
            # (necessary for tests 1 and 2)
            c_all = _jump_candidates(P, stride, cfg.mixed_gap_m, inverse=U)
            if c_all.size == 0:
                continue
            left_all = P[c_all - stride]
            for L in range(1, max_run + 1):
                _flag_runs(P, c_all, left_all, stride, perp, L, cfg, flag, weak, sus)
        if cfg.mixed_continuation:
            k = np.flatnonzero(flag)
            flag[k[_surface_veto(P, k, flag, weak, width, cfg)]] = False
    if sus is None:
        return unpad(flag, R.shape, width)
    sus &= ~flag
    return unpad(flag, R.shape, width), unpad(sus, R.shape, width)


def _grid_lines(shape, width: int, cfg: FilterConfig) -> list[tuple[int, tuple[int, ...], int]]:
    """(stride in the padded flat image, the perpendicular strides of the strip test, line length) of
    the rows, the columns and, with ``mixed_diagonals``, both diagonals; a diagonal's strip test uses
    the row and the column (a strip along a grid line crosses both diagonals)."""
    rows, cols = shape
    lines = [(1, (width,), cols), (width, (1,), rows)]
    if cfg.mixed_diagonals:
        lines += [(width + 1, (1, width), min(rows, cols)), (width - 1, (1, width), min(rows, cols))]
    return lines


@dataclass
class _Runs:
    """Candidate runs of L pixels from the flat indices ``c`` along a line: the side before the run
    (``left`` next to it, ``left2`` beyond), the side after it (``right``, ``right2``), the run's
    ranges ``inner``, their gaps and their misses (left, right) of each side's linear continuation."""

    c: np.ndarray
    left: np.ndarray
    left2: np.ndarray
    right: np.ndarray
    right2: np.ndarray
    inner: list
    gaps: list
    miss: list


def _flag_runs(P, c_all, left_all, stride: int, perp, L: int, cfg: FilterConfig, flag, weak, sus) -> None:
    """Tests 1-4 on the runs of ``L`` pixels from the candidates ``c_all`` along the line ``stride``;
    flags the runs that pass (``weak`` where only the second-order test found them) and marks the
    suspects (the runs that pass tests 1 and 2) in ``sus``."""
    c, left, right = _between(P, c_all, left_all, stride, L, cfg)
    if c.size == 0:
        return
    runs = _off_continuations(P, c, left, right, stride, L, cfg)
    if runs is None:
        return
    if sus is not None:
        for j in range(L):
            sus[runs.c + j * stride] = True
    ok, curved = _beyond_curvature(P, runs, stride, perp, L, cfg)
    hit = runs.c[ok]
    for j in range(L):
        flag[hit + j * stride] = True
        weak[runs.c[ok & curved] + j * stride] = True


def _between(P, c_all, left_all, stride: int, L: int, cfg: FilterConfig):
    """Test 1: every pixel of the run strictly between the two sides, by more than the between
    threshold (NaN -> False); the surviving (c, left, right)."""
    c, left = c_all, left_all
    right = P[c + L * stride]
    lo, hi = np.minimum(left, right), np.maximum(left, right)
    ok = np.ones(c.size, dtype=bool)
    for j in range(L):
        rj = P[c + j * stride]
        bj = np.maximum(cfg.mixed_between_k * _sigma(rj, cfg), cfg.mixed_between_m)
        ok &= (rj - lo > bj) & (hi - rj > bj)
    sel = np.flatnonzero(ok)
    return c[sel], left[sel], right[sel]


def _off_continuations(P, c, left, right, stride: int, L: int, cfg: FilterConfig) -> _Runs | None:
    """Test 2: every pixel of the run off each side's linear continuation by more than the gap; the
    surviving runs (None if none)."""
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
        return None
    return _Runs(
        c[sel],
        left[sel],
        left2[sel],
        right[sel],
        right2[sel],
        [x[sel] for x in inner],
        [x[sel] for x in gaps],
        [(ml[sel], mr[sel]) for ml, mr in miss],
    )


def _beyond_curvature(P, runs: _Runs, stride: int, perp, L: int, cfg: FilterConfig):
    """Tests 3 and 4: (ok, curved) over the runs: off both sides' continuations by more than their
    curvature allows (or, ``mixed_quadratic``, off their second-order continuations: ``curved``), and
    no narrow strip along the perpendicular (``mixed_strip``)."""
    c, left, left2, right, right2 = runs.c, runs.left, runs.left2, runs.right, runs.right2
    # both sides must show their surface (three pixels each): a hole is no evidence (NaN -> False)
    left3, right3 = P[c - 3 * stride], P[c + (L + 2) * stride]
    tl = cfg.mixed_smooth_ratio * np.abs(left - 2 * left2 + left3)
    tr = cfg.mixed_smooth_ratio * np.abs(right - 2 * right2 + right3)
    ok = np.isfinite(tl) & np.isfinite(tr)
    curved = np.zeros(c.size, dtype=bool)
    for j in range(L):
        cj = (runs.miss[j][0] > tl) & (runs.miss[j][1] > tr)
        if cfg.mixed_quadratic:
            # where a side's curvature hides the miss (its three pixels are no surface, e.g. one pixel
            # of a pole before a jump), off its second-order continuation
            ql = _side_prediction2(left, left2, left3, j + 1)
            qr = _side_prediction2(right, right2, right3, L - j)
            qj = (np.abs(runs.inner[j] - ql) > runs.gaps[j]) & (np.abs(runs.inner[j] - qr) > runs.gaps[j])
            curved |= qj & ~cj
            cj |= qj
        ok &= cj
        if cfg.mixed_strip:
            ok &= ~_strip(P, c + j * stride, runs.inner[j], left, right, runs.gaps[j], perp, cfg)
    return ok, curved


def _strip(P, k, rk, left, right, gap, perp, cfg: FilterConfig) -> np.ndarray:
    """Test 4: the pixels ``k`` (ranges ``rk``) continue smoothly along a perpendicular grid line: both
    neighbours there within half the distance to the nearer side (at least the gap) and collinear to
    within ``mixed_strip_frac`` x the gap - a narrow surface at grazing incidence."""
    dmin = np.minimum(rk - np.minimum(left, right), np.maximum(left, right) - rk)
    t = np.maximum(0.5 * dmin, gap)
    strip = np.zeros(k.size, dtype=bool)
    for q in perp:
        a, b = P[k + q], P[k - q]
        strip |= (np.abs(a - rk) < t) & (np.abs(b - rk) < t) & (np.abs(a + b - 2 * rk) < cfg.mixed_strip_frac * gap)
    return strip


def _surface_veto(P, k, flag, weak, width: int, cfg: FilterConfig) -> np.ndarray:
    """Of the flagged pixels ``k``, those that continue a surface and are kept (the vetoes of the module
    docstring: a smooth line on any grid line, a row neighbour at the same range, a sphere's limb)."""
    rk = P[k]
    gk = np.maximum(cfg.mixed_gap_m, cfg.mixed_gap_rel * rk)
    sk = _sigma(rk, cfg)
    tk = cfg.mixed_continuation_frac * gk
    veto = np.zeros(k.size, dtype=bool)
    for q in (1, width, width + 1, width - 1):
        for sgn in (1, -1):
            veto |= _continues_line(P, flag, k, rk, gk, sk, tk, sgn * q, cfg)
    if cfg.mixed_row_pair_k > 0:
        # a horizontal face (a sill, a slab edge, the ground) has constant range along a row of a
        # levelled scanner: a row neighbour at the same range within range noise
        rp = cfg.mixed_row_pair_k * sk
        veto |= (np.abs(P[k + 1] - rk) < rp) | (np.abs(P[k - 1] - rk) < rp)
    if cfg.mixed_quadratic and cfg.mixed_limb:
        veto |= weak[k] & (_limb_lines(P, flag, k, rk, sk, width, cfg) >= cfg.mixed_limb_lines)
    return veto


def _continues_line(P, flag, k, rk, gk, sk, tk, s: int, cfg: FilterConfig) -> np.ndarray:
    """The flagged pixels ``k`` that continue the surface on their side ``s`` (a signed stride) of a
    grid line: two pixels predict it to within ``tk`` and a third confirms the line, or two predict it
    to within range noise, or a flat run of three, or the line continues past one flagged pixel."""
    a, a2, a3 = P[k + s], P[k + 2 * s], P[k + 3 * s]
    mk = np.abs(rk - _side_prediction(a, a2, 1))
    # two pixels predict it, a third confirms the line ...
    out = (mk < tk) & (np.abs(a - 2 * a2 + a3) < gk)
    # ... or two pixels predict it to within range noise
    out |= mk < cfg.mixed_continuation_k * sk
    if cfg.mixed_flat:
        # ... or a flat run of three (a narrow face edge-on, too short for a third)
        out |= (mk < tk) & (np.abs(a - rk) < gk) & (np.abs(a2 - a) < gk)
    if cfg.mixed_skip:
        # ... or the surface continues past one flagged pixel (a real mixed pixel beside a one-pixel
        # strip of surface breaks the line next to it)
        b, b2, b3 = P[k + 2 * s], P[k + 3 * s], P[k + 4 * s]
        out |= flag[k + s] & (np.abs(rk - _side_prediction(b, b2, 2)) < tk) & (np.abs(b - 2 * b2 + b3) < gk)
    return out


def _limb_lines(P, flag, k, rk, sk, width: int, cfg: FilterConfig) -> np.ndarray:
    """For each flagged pixel ``k``: on how many of the four grid lines an unflagged neighbour lies in
    front of it by at most the between threshold (or ``mixed_limb_m``) - its own surface, where the
    pixel is the limb of a small convex object (a sphere target), not a mixed pixel between its sides."""
    bk = np.maximum(cfg.mixed_between_k * sk, max(cfg.mixed_between_m, cfg.mixed_limb_m))
    nlines = np.zeros(k.size, dtype=np.int8)
    for q in (1, width, width + 1, width - 1):
        near = np.zeros(k.size, dtype=bool)
        for sgn in (1, -1):
            kn = k + sgn * q
            near |= (P[kn] < rk) & (rk - P[kn] <= bk) & ~flag[kn]
        nlines += near
    return nlines
