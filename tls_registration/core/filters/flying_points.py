"""Filter 6 (the guide's 3.3): flying points, isolated returns on the range image.

A pixel is a flying point when it lies in front of every return of its (2 r + 1)^2 window
(``flying_radius`` r, default 2: 5 x 5) by ``flying_gap_m`` or ``flying_gap_rel`` x its range, and is
enclosed (at least ``flying_min_directions`` of the 8 grid directions have a return within the radius),
or when it is a lone return with nothing else in the window; then once more around each flagged pixel
with the flagged ones taken as no return (neighbouring flying points).  The range-normalised SOR
confirmation (k-d tree, ``flying_sor``) is off by default.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .. import parallel
from .config import CODE_FLYING, FilterConfig
from .points import alive_finite, range64
from .range_image import PAD, padded, unpad


def spike_image(R: np.ndarray, cfg: FilterConfig) -> np.ndarray:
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
    P, width = padded(R)
    rad = max(1, min(int(cfg.flying_radius), PAD))
    flag = np.zeros(P.size, dtype=bool)

    def candidates(a, b):
        # pixel k not close to k + 1 (shorter, or k + 1 without a return); in chunks on two threads
        with np.errstate(invalid="ignore"):
            return np.flatnonzero(np.isfinite(P[a:b]) & ~(P[a + 1 : b + 1] - P[a:b] <= cfg.flying_gap_m)) + a

    parts = parallel.run(candidates, parallel.spans(P.size - 1))
    c = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
    flag[c[_spike_test(P, width, c, rad, cfg)]] = True
    if flag.any():
        # a flying point does not hide another: the pixels in the window of a flagged pixel once
        # more, with the flagged pixels taken as no return
        k = np.flatnonzero(flag)
        near = np.unique(
            (
                k[:, None]
                + np.array([dr * width + dc for dr in range(-rad, rad + 1) for dc in range(-rad, rad + 1)])[None, :]
            ).reshape(-1)
        )
        c2 = near[np.isfinite(P[near]) & ~flag[near]]
        if c2.size:
            flag[c2[_spike_test(P, width, c2, rad, cfg, ignore=flag.copy())]] = True
    return unpad(flag, R.shape, width)


def _spike_test(P, width, c, rad, cfg, ignore=None):
    """The test of :func:`spike_image` for the flat candidate pixels ``c`` of the padded image P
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
        outer = [(dr, dc) for dr in range(-rad, rad + 1) for dc in range(-rad, rad + 1) if max(abs(dr), abs(dc)) > 1]
        for offs in (ring1, outer):
            behind = np.ones(c.size, dtype=bool)
            for dr, dc in offs:
                behind &= ~(value(c + dr * width + dc) <= thr)  # NaN (no return) -> behind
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
            if abs(dr) != abs(dc) and 0 not in (dr, dc):  # the cells off the 8 rays
                lone &= ~np.isfinite(value(c + dr * width + dc))
        out[idx[(dirs >= cfg.flying_min_directions) | lone]] = True
    return out


def _flying_tree(pts: np.ndarray, r: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    """Range-normalised statistical outlier removal: a point whose mean distance to its ``flying_k``
    nearest neighbours, divided by its range ``r`` (the point spacing grows with the range), exceeds
    ``flying_factor`` x the median of that score."""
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


def flying_filter(pts, bad, cfg: FilterConfig, code, cell, img, spans, all_finite: bool) -> None:
    """Filter 6: spikes on the range image, confirmed by range-normalised SOR when the scan is small
    enough (``flying_max_points``); flagged points get the flying code."""
    n = len(code)
    if not all_finite or bad is not None:
        n_af = int(alive_finite(pts, bad, code, spans, all_finite).sum())
    else:
        n_af = sum(parallel.run(lambda i0, i1: int(np.count_nonzero(code[i0:i1] == 0)), spans))
    if n_af <= cfg.flying_k + 1:  # too few to judge otherwise
        return
    m = np.zeros(n, dtype=bool)
    if img is not None:
        flag = spike_image(img, cfg).reshape(-1)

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
        idx = np.flatnonzero(alive_finite(pts, bad, code, spans, all_finite))
        p = np.asarray(pts[idx], dtype=np.float64)
        if bad is not None:
            p[bad[idx]] = np.nan
        r = range64(p)
        sor = np.zeros(n, dtype=bool)
        sor[idx[_flying_tree(p, np.where(np.isfinite(r), r, 0.0), cfg)]] = True
        m &= sor

    def mark(i0, i1):
        c = code[i0:i1]
        c[(c == 0) & m[i0:i1]] = CODE_FLYING

    parallel.run(mark, spans)
