"""Filter 7 (the guide's 3.3, Fig. 14): moving objects, found with the registered neighbours.

A walking person or a passing car is in one scan and not in its neighbour, which saw *through* the
place.  A point of this scan is removed when it lies in the free space of an overlapping registered
scan: that scan's range image (binned in azimuth / elevation, a 3x3 minimum for conservativeness)
holds a clearly longer range in the same direction (by ``moving_margin_m`` or ``moving_margin_rel`` x
the range), or it had a beam there that came back with nothing (``moving_no_return``: a 3x3 block of
bins without a return above the skyline, i.e. above the highest return of its azimuth column and of
both beside it).  Other empty bins are "unknown" and never remove anything.  A neighbour that would
remove more than ``moving_max_fraction`` of the scan is ignored (probably misregistered) and counted.

A free-space point whose pixel the mixed-pixel test found between its sides but kept by a veto, in a
patch of free-space pixels that are all such suspects, is a mixed pixel instead
(``mixed_free_space``, :func:`free_space_mixed`): the free space says there is no surface there, and
it is no moving body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from .config import FilterConfig


def moving_mask(p_this: np.ndarray, registered_neighbours, cfg: FilterConfig) -> tuple[np.ndarray, int]:
    """The points ``p_this`` (float64, this scan's frame) in the free space of any of the
    ``registered_neighbours`` ((T_this_other, other_points) each), and the number of neighbours ignored
    because they would remove more than ``moving_max_fraction`` of the points."""
    rng = np.random.default_rng(cfg.seed)
    m_any = np.zeros(len(p_this), dtype=bool)
    ignored = 0
    for T_this_other, other_points in registered_neighbours:
        f = free_space_points(p_this, np.asarray(T_this_other, dtype=np.float64), other_points, cfg, rng)
        if len(p_this) and f.mean() > cfg.moving_max_fraction:
            ignored += 1
            continue
        m_any |= f
    return m_any, ignored


def _sph(pts: np.ndarray):
    """(range, azimuth in [0, 360], elevation in [0, 180]) in degrees of (N, 3) points."""
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    rxy = np.hypot(x, y)
    r = np.hypot(rxy, z)
    az = np.degrees(np.arctan2(y, x)) + 180.0  # [0, 360]
    el = np.degrees(np.arctan2(z, rxy)) + 90.0  # [0, 180]
    return r, az, el


@dataclass
class _NeighbourView:
    """What the other scan saw, in its own frame: bins of ``b`` deg in elevation (``ne`` rows) and
    ``ba`` deg in azimuth (``na`` columns); ``known``: bins with a return; ``mn``: the 3x3 minimum
    (azimuth wraps) of the bins' shortest range, inf where the whole block has no return."""

    b: float
    ba: float
    na: int
    ne: int
    known: np.ndarray
    mn: np.ndarray


def _neighbour_view(other: np.ndarray, cfg: FilterConfig, rng: np.random.Generator) -> _NeighbourView | None:
    """The range image of the other scan's points (thinned to ``moving_max_other_points``), None
    without a usable return."""
    other = np.asarray(other, dtype=np.float64)
    other = other[np.isfinite(other).all(axis=1)]
    if len(other) == 0:
        return None
    if len(other) > cfg.moving_max_other_points:
        other = other[rng.choice(len(other), cfg.moving_max_other_points, replace=False)]
    ro, azo, elo = _sph(other)
    keep = ro > 1e-6
    if cfg.moving_max_range_m is not None:
        keep &= ro <= cfg.moving_max_range_m
    ro, azo, elo = ro[keep], azo[keep], elo[keep]
    if ro.size == 0:
        return None
    # bins no finer than 1.5 x the other scan's angular step (area covered / points), so that
    # a bin without a return means "not seen", not "between two beams"
    covered = np.unique(np.floor(elo).astype(np.int64) * 361 + np.floor(azo).astype(np.int64)).size
    b = max(float(cfg.moving_bin_deg), 1.5 * np.sqrt(covered / ro.size))
    # a whole number of azimuth bins over 360 deg (the last bin meets the first one), so that the
    # wrapped 3x3 minimum below joins az 359.9 and az 0.1: a partial column at the seam would be always
    # empty, and this scan's points at az ~ 360 would not see the other scan's returns at az ~ 0
    na, ne = max(1, int(round(360.0 / b))), int(np.ceil(180.0 / b)) + 1
    ba = 360.0 / na
    img = np.full(ne * na, np.inf)
    np.minimum.at(img, (elo / b).astype(np.int64) * na + (azo / ba).astype(np.int64) % na, ro)
    img = img.reshape(ne, na)
    known = np.isfinite(img)
    # 3x3 minimum (azimuth wraps) so an edge of the other scan's view never reports free space
    mn = scipy.ndimage.minimum_filter(img, size=3, mode=("nearest", "wrap"))
    return _NeighbourView(b, ba, na, ne, known, mn)


def free_space_points(
    pts_this: np.ndarray, T_this_other: np.ndarray, other: np.ndarray, cfg: FilterConfig, rng: np.random.Generator
) -> np.ndarray:
    """Points of this scan in the free space seen by the other scan (``T_this_other`` maps the other
    scan's coordinates into this scan's frame, ``other``: its points in its own frame)."""
    if len(pts_this) == 0:
        return np.zeros(len(pts_this), dtype=bool)
    view = _neighbour_view(other, cfg, rng)
    if view is None:
        return np.zeros(len(pts_this), dtype=bool)
    # this scan's points in the other scan's frame
    R = T_this_other[:3, :3]
    t = T_this_other[:3, 3]
    p_o = (pts_this - t) @ R  # = R^T (p - t)
    rp, azp, elp = _sph(p_o)
    ie = np.clip((elp / view.b).astype(np.int64), 0, view.ne - 1)
    ia = (azp / view.ba).astype(np.int64) % view.na
    seen = view.mn[ie, ia]
    margin = np.maximum(cfg.moving_margin_m, cfg.moving_margin_rel * rp)
    out = view.known[ie, ia] & np.isfinite(seen) & (seen > rp + margin)
    if cfg.moving_no_return:
        out |= _no_return(view, ie, ia)
    return out


def _no_return(view: _NeighbourView, ie: np.ndarray, ia: np.ndarray) -> np.ndarray:
    """The bins (ie, ia) on beams of the other scan that came back with nothing (the sky over a wall):
    free space along their whole length.  Only where the whole 3x3 neighbourhood of bins is without a
    return (not a dropout, a removed pixel or the edge of a surface), in azimuth columns the other scan
    measured, above the skyline: higher than the highest return of its azimuth column and of both
    columns beside it (not its tripod shadow below; a surface nearer than the other scanner's minimum
    range leaves a hole *below* returns, e.g. a ceiling: it is not taken for sky)."""
    known, mn = view.known, view.mn
    rows_idx = np.arange(view.ne)[:, None]
    top = np.where(known, rows_idx, -1).max(axis=0)
    top3 = np.maximum(top, np.maximum(np.roll(top, 1), np.roll(top, -1)))
    empty = ~np.isfinite(mn)
    return (
        empty[ie, ia]
        & (top3[ia] >= 0)
        & (ie > top3[ia] + 1)
        & (np.roll(top, 1) >= 0)[ia]
        & (np.roll(top, -1) >= 0)[ia]
        & (top[ia] >= 0)
    )


def free_space_mixed(sel: np.ndarray, cell: np.ndarray, sus: np.ndarray) -> np.ndarray:
    """Of the points ``sel`` found in a neighbour's free space, those that are mixed pixels: their
    pixel is a mixed-pixel suspect (between its two sides and off both sides' continuations on a grid
    line, kept only by a veto for surfaces at grazing incidence or curved ones: the free space says
    there is no surface there), and its 8-connected patch of free-space pixels holds suspects only.
    A patch with a pixel that is no suspect is the body of a moving object, whose curved flanks are
    suspects too (a person's limb pixels lie between its nearer pixels and the wall behind).
    ``cell``: each point's flat cell in the range image (-1: none), ``sus``: the suspect image."""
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
