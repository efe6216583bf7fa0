"""The filter chain: which filter removes each point of a scan (the first in order that removes it),
the filtered scan and its report.

Filters 1-4 (invalid, range gate, reflectance, deviation) are per point, in one chunked pass; the grid
filters (mixed pixels, flying points) work on the range image of the points left in the range gate;
the moving-object filter needs the registered neighbours.  A point removed by one filter is never
tested by a later one.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import parallel
from ..scan import Scan
from .config import (
    CODE_DEVIATION,
    CODE_INVALID,
    CODE_MIXED,
    CODE_MOVING,
    CODE_RANGE_GATE,
    CODE_REFLECTANCE,
    FILTER_NAMES,
    FilterConfig,
)
from .deviation import deviation_mask
from .flying_points import flying_filter
from .mixed_pixels import mixed_image
from .moving_objects import free_space_mixed, moving_mask
from .point_cells import context_image, grid_remove
from .points import alive_finite, cols64, range_xyz
from .range_gate import invalid_mask, range_gate_mask
from .reflectance import reflectance_mask


def filter_codes(
    scan: Scan, config: FilterConfig | dict | None = None, registered_neighbours=None, bad: np.ndarray | None = None
) -> tuple[np.ndarray, dict[str, int]]:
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
    ctx, r32, all_finite = point_filters(pts, bad, cfg, scan.attributes, code, spans, grid)
    # mixed-pixel suspects kept by the vetoes, confirmed by a neighbour's free space (below): the
    # range image's cells of the points and the suspect image are kept until then
    suspects = None
    if grid:
        cell, img = context_image(scan, pts, ctx, bad, spans, r32)
        del ctx, r32
        if img is not None and cfg.mixed_pixels:
            if cfg.mixed_free_space and cfg.moving_objects and registered_neighbours:
                mixed, sus = mixed_image(img, cfg, suspects=True)
                suspects = (cell, sus)
            else:
                mixed = mixed_image(img, cfg)
            grid_remove(code, cell, mixed, CODE_MIXED, spans)
            del mixed
        if cfg.flying_points:
            flying_filter(pts, bad, cfg, code, cell, img, spans, all_finite)
        del cell, img
    if cfg.moving_objects and registered_neighbours:
        _remove_moving(pts, bad, code, spans, all_finite, cfg, registered_neighbours, suspects, extra)
    return code, extra


def _remove_moving(
    pts, bad, code, spans, all_finite: bool, cfg: FilterConfig, registered_neighbours, suspects, extra: dict
) -> None:
    """Filter 7 into ``code``: the kept points in a registered neighbour's free space are moving objects,
    or mixed pixels where ``suspects`` ((cell, suspect image) of the mixed-pixel test) says so."""
    idx = np.flatnonzero(alive_finite(pts, bad, code, spans, all_finite))
    p_this = np.asarray(pts[idx], dtype=np.float64)
    m_any, ignored = moving_mask(p_this, registered_neighbours, cfg)
    sel = idx[m_any]
    sel = sel[code[sel] == 0]
    if suspects is not None:
        mx = free_space_mixed(sel, *suspects)
        code[sel[mx]] = CODE_MIXED
        extra["mixed_pixels_free_space"] = int(np.count_nonzero(mx))
        sel = sel[~mx]
    code[sel] = CODE_MOVING
    extra["moving_neighbours_ignored"] = ignored


def point_filters(pts, bad, cfg: FilterConfig, attributes: dict, code, spans, grid: bool):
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
        x, y, z = cols64(pts, i0, i1, bad)
        finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        r = range_xyz(x, y, z)
        del x, y, z
        c = code[i0:i1]
        if cfg.invalid:
            c[invalid_mask(finite, r, cfg)] = CODE_INVALID
        r_ok = np.where(np.isfinite(r), r, 0.0)
        if r32 is not None:
            r32[i0:i1] = r_ok
        if cfg.range_gate:
            c[(c == 0) & range_gate_mask(r_ok, cfg) & finite] = CODE_RANGE_GATE
        ctx[i0:i1] = (c == 0) & finite
        with np.errstate(invalid="ignore"):
            if refl is not None:
                c[(c == 0) & reflectance_mask(refl[i0:i1], cfg)] = CODE_REFLECTANCE
            if dev is not None:
                c[(c == 0) & deviation_mask(dev[i0:i1], cfg)] = CODE_DEVIATION
        return bool(finite.all())

    all_finite = all(parallel.run(cheap, spans))
    return ctx, r32, all_finite


def filter_masks(
    scan: Scan, config: FilterConfig | dict | None = None, registered_neighbours=None
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Per-filter removal masks over the *input* points (each point removed by at most one filter:
    the first in order that removes it), plus extra report entries (see :func:`filter_codes`)."""
    code, extra = filter_codes(scan, config, registered_neighbours)
    return {name: code == k + 1 for k, name in enumerate(FILTER_NAMES)}, extra


def apply_filters(scan: Scan, config: FilterConfig | dict | None = None, registered_neighbours=None) -> Scan:
    """Filtered copy of ``scan`` (attributes follow, grid_shape kept) with ``filter_report`` filled.

    registered_neighbours: optional list of ``(T_this_other, other_points)``: a 4x4 mapping the
    other scan's coordinates into this scan's frame and the other scan's (N, 3) points in its own
    frame; used by the moving-object filter only.
    """
    pts = np.asarray(scan.points if scan.points is not None else np.zeros((0, 3))).reshape(-1, 3)
    code, extra = filter_codes(dataclasses.replace(scan, points=pts), config, registered_neighbours)
    keep = code == 0
    out = Scan(
        index=scan.index,
        stamp_ns=scan.stamp_ns,
        points=np.asarray(pts[keep], dtype=np.float64),
        frame_id=scan.frame_id,
        attributes=kept_attributes(scan.attributes, keep),
        status=scan.status,
        reason=scan.reason,
        grid_shape=scan.grid_shape,
    )
    out.filter_report = filter_report(scan.filter_report, code, extra)
    return check_filtered(out, len(pts), len(out))


def kept_attributes(attributes: dict, keep: np.ndarray) -> dict:
    """The per-point attributes (arrays of one value per input point) of the kept points."""
    n = len(keep)
    return {k: np.asarray(v)[keep] for k, v in attributes.items() if np.ndim(v) >= 1 and len(v) == n}


def filter_report(report: dict, code: np.ndarray, extra: dict) -> dict:
    """``report`` + {filter name: points removed} + ``extra``."""
    # per chunk: np.bincount converts its input to int64 (a 20 M-point scan: 160 MB at once)
    counts = sum(
        parallel.run(lambda a, b: np.bincount(code[a:b], minlength=len(FILTER_NAMES) + 1), parallel.spans(len(code))),
        np.zeros(len(FILTER_NAMES) + 1, dtype=np.int64),
    )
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
