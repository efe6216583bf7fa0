"""The range image of a scan's points for the grid filters (mixed pixels, flying points): each point's
flat cell in it, the image of the context points' ranges built once, and the removal of the points
whose cell a grid filter flagged.

An organised scan has its cells from ``ring`` / ``column``; an unorganised single-setup scan is
re-gridded from its azimuth / elevation exactly as :func:`~.range_image.regrid_unorganised` does in
float64, with the angles computed in float32 (several times cheaper) and recomputed in float64 for
every point whose float32 angle lies within ``ANG_EPS`` of a decision (a degree boundary, a rounding
half-way point, an extreme angle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import parallel
from ..scan import Scan
from .range_image import PAD, padded_image


def grid_remove(code, cell, flag_img, value, spans):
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


def context_image(scan: Scan, pts: np.ndarray, ctx: np.ndarray, bad, spans, r32: np.ndarray):
    """(cell, image): the range image of the context points (built once, float32, NaN = no return)
    and each point's flat cell in it, -1 for a point outside the context or not the one written
    in its cell (several points in one cell: only the last written is tested).
    ``r32``: the points' float32 ranges (0 where not finite), from :func:`~.chain.point_filters`."""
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
    img = padded_image(shape)  # filled through its padded buffer (img is a view of it)
    pflat = img.base.reshape(-1)
    cols, width = shape[1], shape[1] + 2 * PAD

    idt = np.int32 if pflat.size < 2**31 else np.int64

    def padded(cc):
        # flat cell of the image -> flat index into the padded buffer: cc + 2 PAD row + PAD (width + 1)
        cc = cc.astype(idt, copy=False)
        k = cc // cols
        k *= 2 * PAD
        k += cc
        k += PAD * width + PAD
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
        sub[pflat[padded(sub)] != ranges(i0, i1, m)] = -1  # not the point written in its cell: never flagged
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
    cdt = np.int32 if shape[0] * shape[1] < 2**31 else np.int64
    cell = np.empty(n, dtype=cdt)

    def cells(i0, i1):
        m = ctx[i0:i1]
        out = np.full(i1 - i0, -1, dtype=cdt)
        out[m] = (ring_a[i0:i1][m].astype(np.int64) - r0) * width + (col_a[i0:i1][m].astype(np.int64) - c0)
        cell[i0:i1] = out

    parallel.run(cells, spans)
    return cell, shape


ANG_EPS = 5e-4  # deg: a safe bound on |angle in float32 - angle in float64| (the tests check the error)


def _angles_xyz(x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """(az, el) in degrees as in :func:`~.range_image.regrid_unorganised`, in the dtype of the columns."""
    az = np.degrees(np.arctan2(y, x)) + 180.0
    el = np.degrees(np.arctan2(z, np.hypot(x, y))) + 90.0
    return az, el


def angles(p: np.ndarray):
    """(az, el) in degrees as in :func:`~.range_image.regrid_unorganised`, in the dtype of ``p`` (N, 3)."""
    return _angles_xyz(p[:, 0], p[:, 1], p[:, 2])


_DEG32 = np.float32(180.0 / np.pi)


def _angles32_xyz(x, y, z):
    """float32 (az, el) and the rows whose float32 angles cannot be trusted to ``ANG_EPS``
    (non-finite, or coordinates that lose range in float32): those are always recomputed.

    Only ever used with that margin, so the cheapest float32 arithmetic does: sqrt(x x + y y)
    instead of hypot and a multiply instead of np.degrees (both several times slower in float32;
    the tests check the error against ``ANG_EPS``; ``weird`` rows cover overflow / underflow)."""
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


def angles32(p: np.ndarray):
    """:func:`_angles32_xyz` of (N, 3) points."""
    return _angles32_xyz(p[:, 0], p[:, 1], p[:, 2])


def _near_half(u: np.ndarray, rounded: np.ndarray, tol: float) -> np.ndarray:
    """Where rounding u could go either way within tol: |u - round(u)| > 0.5 - tol (= |frac(u) -
    0.5| < tol; rows right at the margin are safe either way, they are only recomputed exactly)."""
    d = np.subtract(u, rounded)
    np.abs(d, out=d)
    return d > 0.5 - tol


def _regrid_cells(pts, ctx, n_ctx, bad, spans):
    """Chunked :func:`~.range_image.regrid_unorganised` of the context points: (flat cell per point, shape).

    The grid is exactly that of the float64 arithmetic of :func:`~.range_image.regrid_unorganised`: the
    angular step from the covered area (1 deg cells) over the number of points, the lattice phase from
    the circular mean of the fractional positions of every ``stride``-th point, the extent from the
    extreme angles (:func:`_lattice`); then every point's cell (:func:`_lattice_cells`).  The angles
    are computed in float32 and recomputed in float64 for every point where the float32 value is
    within ``ANG_EPS`` of a decision (a degree boundary, a rounding half-way point, the extreme
    angles)."""
    lat = _lattice(_angular_survey(pts, ctx, n_ctx, spans), n_ctx)
    return _lattice_cells(pts, ctx, spans, lat), lat.shape


def _ctx_cols(pts, ctx, i0: int, i1: int) -> list[np.ndarray]:
    """The columns of chunk i0:i1's context points (finite, never ``bad``), in the points' dtype."""
    return parallel.columns(pts, i0, i1, mask=ctx[i0:i1])


def _exact(cols, rows):
    """float64 (az, el) of the rows ``rows`` (indices or a mask) of the columns ``cols``."""
    return _angles_xyz(*(np.asarray(c[rows], dtype=np.float64) for c in cols))


def _angular_survey(pts, ctx, n_ctx: int, spans) -> list[tuple]:
    """Per chunk with context points: (occupied 1 deg cells, float64 az and el of its points among every
    ``stride``-th context point, az min, az max, el min, el max), exact as in float64."""
    stride = max(1, n_ctx // 200_000)
    counts = parallel.run(lambda i0, i1: int(np.count_nonzero(ctx[i0:i1])), spans)
    offsets = np.cumsum([0] + counts[:-1])
    first_of = {i0: int(o) for (i0, _), o in zip(spans, offsets)}
    E = ANG_EPS

    def scan_pass(i0, i1):
        cols = _ctx_cols(pts, ctx, i0, i1)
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
        az64, el64 = _exact(cols, rows)
        sel = [s[rows] for s in sets]
        occ[np.floor(el64[sel[0]]).astype(np.int64) * 361 + np.floor(az64[sel[0]]).astype(np.int64)] = True
        ext = [(az64[sel[1]].min(), az64[sel[2]].max()), (el64[sel[3]].min(), el64[sel[4]].max())]
        first = (-first_of[i0]) % stride  # ranks (over the context points) ::stride
        sa, se = _angles_xyz(*(np.asarray(c[first::stride], dtype=np.float64) for c in cols))
        return occ, sa, se, ext[0][0], ext[0][1], ext[1][0], ext[1][1]

    return [x for x in parallel.run(scan_pass, spans) if x is not None]


@dataclass
class _Lattice:
    """The angular grid of an unorganised scan: step (deg), phases of the azimuth and elevation
    lattices (in steps), the lowest column and row, and the (rows, cols) shape."""

    step: float
    ph_az: float
    ph_el: float
    cmin: int
    rmin: int
    shape: tuple[int, int]


def _lattice(res: list[tuple], n_ctx: int) -> _Lattice:
    """The grid of :func:`~.range_image.regrid_unorganised` from the chunks' surveys (:func:`_angular_survey`)."""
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
    return _Lattice(step, ph_az, ph_el, cmin, rmin, (rmax - rmin + 1, cmax - cmin + 1))


def _lattice_cells(pts, ctx, spans, lat: _Lattice) -> np.ndarray:
    """Every point's flat cell in the lattice (-1 outside the context): rounded from the float32 angles,
    and from the float64 ones where the rounding could go either way within ``ANG_EPS``."""
    n = len(pts)
    step, ph_az, ph_el, cmin, rmin = lat.step, lat.ph_az, lat.ph_el, lat.cmin, lat.rmin
    width = lat.shape[1]
    cdt = np.int32 if lat.shape[0] * lat.shape[1] < 2**31 else np.int64
    cell = np.empty(n, dtype=cdt)
    tol = ANG_EPS / step + 1e-9

    def cells(i0, i1):
        m = ctx[i0:i1]
        out = cell[i0:i1]
        out[~m] = -1
        cols = _ctx_cols(pts, ctx, i0, i1)
        if len(cols[0]):
            az, el, weird = _angles32_xyz(*cols)
            with np.errstate(invalid="ignore"):
                u = az / np.float64(step)  # a float64 scalar: float64 arithmetic
                u -= ph_az
                w = el / np.float64(step)
                w -= ph_el
                col, row = np.round(u), np.round(w)
                amb = weird | _near_half(u, col, tol) | _near_half(w, row, tol)
            if amb.any():
                a64, e64 = _exact(cols, amb)
                col[amb] = np.round(a64 / step - ph_az)
                row[amb] = np.round(e64 / step - ph_el)
            out[m] = (row.astype(np.int64) - rmin) * width + (col.astype(np.int64) - cmin)

    parallel.run(cells, spans)
    return cell
