"""Voxel reduction of a point cloud (the guide's 5.5): :func:`reduce` cuts the cloud into cubes of edge
``voxel_size`` and sums each voxel's moments in point order, in chunks on two threads.

Voxels are numbered without sorting the points: through a dense occupancy grid over the bounding box
of the occupied cells when it is small enough (:func:`_dense_groups`), else from the sorted union of each
chunk's distinct keys (:func:`_sparse_groups`); indexed adds in point order then sum every voxel's
moments relative to its corner (:func:`moment_sums`), and :mod:`.moments` turns them into the mean,
covariance, normal and planarity.
"""

from __future__ import annotations

import functools

import numpy as np

from .. import parallel
from .cloud import VoxelCloud, cloud_from_moments
from .keys import MASK, OFF, pack_keys, sorted_unique
from .moments import mean_cov


def reduce(
    points: np.ndarray, voxel_size: float, viewpoint: np.ndarray | None = None, keep: np.ndarray | None = None
) -> VoxelCloud:
    """Voxel-reduce ``points`` (N, 3) at ``voxel_size`` (m): per voxel centroid, count, covariance,
    normal and planarity (see :class:`VoxelCloud`).

    Second moments are accumulated relative to each voxel's corner, so there is no cancellation even
    for coordinates of kilometres.  ``viewpoint`` (e.g. the scanner origin) orients the normals
    towards it.  ``keep``: optional (N,) mask, only those points are reduced (no filtered copy).

    ``points`` may be float32 (also a strided view into a message buffer): it is read in chunks
    (:mod:`parallel`), one float64 column at a time, so the moments are float64 sums per voxel and
    the result is the same as for the float64 points.  The sums are taken in point order (the chunks'
    terms are computed on two threads, added in order), so the result does not depend on the chunking.
    Voxels are numbered without sorting the points: through a dense occupancy grid when the occupied
    bounding box has at most ``max(2 N, 4 M)`` cells, else from the sorted union of each chunk's keys.
    """
    pts = np.asarray(points)
    if pts.dtype not in (np.float32, np.float64):
        pts = pts.astype(np.float64)
    elif pts.dtype.isnative and pts.dtype.kind == "f":
        # the canonical dtype object: an equal but distinct one (e.g. from a pickle) is carried into
        # every column copy and makes numpy's indexed adds many times slower
        pts = pts.view(np.float64 if pts.dtype == np.float64 else np.float32)
    pts = pts.reshape(-1, 3)
    v = float(voxel_size)
    if v <= 0:
        raise ValueError("voxel_size must be positive")
    if keep is not None:
        keep = np.asarray(keep, dtype=bool)
    n = len(pts) if keep is None else int(keep.sum())
    if n == 0:
        z3 = np.empty((0, 3))
        return VoxelCloud(
            v, np.empty(0, np.int64), z3, np.empty(0, np.int64), np.empty((0, 3, 3)), z3.copy(), z3.copy(), np.empty(0)
        )
    chunks = parallel.spans(len(pts))
    if _SPLIT_MIN <= n and len(pts) <= _SPLIT_MAX and parallel.threads() >= 2:
        s = _split_cell(pts, keep, v)
        if s is not None:
            return _reduce_halves(pts, keep, v, viewpoint, s)
    lo, hi = _cell_extent(pts, keep, v, chunks)
    return _reduce(pts, keep, v, viewpoint, chunks, lo, hi, n)


#: from ``_SPLIT_MIN`` to ``_SPLIT_MAX`` points, :func:`reduce` runs as two independent halves on the two
#: threads (the voxels below and from a cell column ``x = s`` on), one synchronisation instead of one
#: per pass; larger clouds are reduced pass by pass in chunks on both threads (bounded temporaries)
_SPLIT_MIN, _SPLIT_MAX = 1 << 15, 1 << 23


def _split_cell(pts, keep, v) -> int | None:
    """The cell column ``s`` (x index) at the median of the x cells of a strided subset of the kept
    points; None when that subset does not spread over two columns (or is not finite)."""
    step = max(len(pts) // 32768, 1)
    x = pts[::step, 0]
    if keep is not None:
        x = x[keep[::step]]
    ix = np.floor(np.divide(x, v, dtype=np.float64))
    if len(ix) < 2 or not np.isfinite(ix).all():
        return None
    ix.sort()
    s = ix[len(ix) // 2]
    if s <= ix[0]:
        s = ix[np.searchsorted(ix, s, side="right")] if ix[-1] > s else None
    return None if s is None or abs(s) > 2 * OFF else int(s)


def _reduce_halves(pts, keep, v, viewpoint, s: int) -> VoxelCloud:
    """:func:`reduce` as the voxels with x cell below ``s`` (this thread) and from ``s`` on (the pool),
    each half pass by pass in its own thread; their keys are sorted with x as the leading index, so
    the result is the two halves one after the other - the same numbers as one reduction (every
    voxel's sums are taken over its points in point order, the rest is per voxel)."""

    def half(upper: bool):
        with parallel.serial():

            def part(a, b):
                # floor(x / v) < s  <=>  x / v < s (s a whole number); x / v as float64, as
                # _cell_index computes it
                q = np.divide(pts[a:b, 0], v, dtype=np.float64)
                if np.isnan(q).any():  # in neither half: the extent test below raises for inf
                    raise ValueError("voxel index out of the packable range (+-2**20 cells): non-finite points")
                m = q >= s if upper else q < s
                if keep is not None:
                    m &= keep[a:b]
                return m

            chunks = parallel.spans(len(pts))
            k = np.concatenate([part(a, b) for a, b in chunks])
            n = int(np.count_nonzero(k))
            if n == 0:
                return None
            lo, hi = _cell_extent(pts, k, v, chunks)
            return _reduce(pts, k, v, viewpoint, chunks, lo, hi, n)

    other = parallel.submit(half, True)
    c0 = half(False)
    c1 = other.result()
    if c0 is None or c1 is None:
        return c1 if c0 is None else c0
    return VoxelCloud.concatenated(c0, c1, c0.viewpoint)


def _reduce(pts, keep, v, viewpoint, chunks, lo, hi, n: int) -> VoxelCloud:
    """:func:`reduce` of the kept points (``n`` of them, cells ``lo``..``hi``), pass by pass."""
    size = hi - lo + 1
    ncells = int(size[0]) * int(size[1]) * int(size[2])
    local_of = None
    if ncells <= max(2 * n, 1 << 22):
        ukeys, group_of = _dense_groups(pts, keep, v, lo, size, chunks)
    else:
        ukeys, group_of, local_of = _sparse_groups(pts, keep, v, chunks, lo, size, keep_local=n <= _KEEP_LOCAL)
    counts, S = moment_sums(pts, keep, v, chunks, group_of, len(ukeys), local_of)
    del group_of  # frees the dense look-up table
    mean, cov, cols = mean_cov(counts, S)
    del S
    return cloud_from_moments(v, ukeys, counts, mean, cov, viewpoint, cols)


def _kept(pts: np.ndarray, keep: np.ndarray | None, a: int, b: int) -> list[np.ndarray]:
    """float64 x, y, z of the kept points of chunk a:b (contiguous copies)."""
    return parallel.columns(pts, a, b, np.float64, None if keep is None else keep[a:b])


def _cell_index(cols: list[np.ndarray], v: float) -> list[np.ndarray]:
    """Cell index floor(c / v) of each float64 column, as float64 (whole numbers, exact below 2**53:
    the dense cell and the local coordinates are computed from them without int conversions)."""
    out = []
    for c in cols:
        q = c / v
        out.append(np.floor(q, out=q))  # (in place: one temporary a column)
    return out


def _packed(idx: list[np.ndarray]) -> np.ndarray:
    """Packed keys of float cell indices from :func:`_cell_index`."""
    return pack_keys(np.stack([i.astype(np.int64) for i in idx], axis=1))


def _cell_extent(pts, keep, v, chunks) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest cell index (int64, per axis) of the kept points; raises ValueError when they
    do not fit the packed keys (also for non-finite points)."""

    def extent(a, b):
        # min / max of the coordinates in their own type: converting to float64 and floor(p / v) are
        # monotone, so the extreme cells are those of the extreme coordinates
        m = None if keep is None else keep[a:b]
        if m is not None and not m.any():
            return None
        cols = [parallel.column(pts, j, a, b, mask=m) if m is not None else pts[a:b, j] for j in range(3)]
        return [float(c.min()) for c in cols], [float(c.max()) for c in cols]

    ext = [e for e in parallel.run(extent, chunks) if e is not None]
    lo = np.min([e[0] for e in ext], axis=0)
    hi = np.max([e[1] for e in ext], axis=0)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError("voxel index out of the packable range (+-2**20 cells): non-finite points")
    lo = np.floor(lo / v).astype(np.int64)
    hi = np.floor(hi / v).astype(np.int64)
    if lo.min() + OFF < 0 or hi.max() + OFF > MASK:
        raise ValueError("voxel index out of the packable range (+-2**20 cells); use a larger voxel size")
    return lo, hi


def _box_cells(idx, lo_f: np.ndarray, size_f: np.ndarray, dtype) -> np.ndarray:
    """Cell numbers of the cell indices ``idx`` (three columns) in the box from ``lo_f`` of
    ``size_f`` cells, in (ix, iy, iz) lexicographic order, the order of the packed keys.  Float64
    arithmetic on whole numbers, exact while the box has fewer than 2**53 cells."""
    ix, iy, iz = idx
    c = ix - lo_f[0]
    c *= size_f[1]
    c += iy
    c -= lo_f[1]
    c *= size_f[2]
    c += iz
    c -= lo_f[2]
    return c.astype(dtype)


def _dense_groups(pts, keep, v, lo, size, chunks):
    """(sorted keys, group_of) through a dense occupancy grid over the bounding box of the cells: one
    byte per cell to mark the occupied ones, then an int32 table cell -> voxel row. Dense cells are in
    (ix, iy, iz) lexicographic order, the order of the packed keys."""
    ncells = int(size[0]) * int(size[1]) * int(size[2])
    cdt = np.int32 if ncells < 2**31 else np.int64

    lo_f, size_f = lo.astype(np.float64), size.astype(np.float64)

    def dense_cell(idx):
        # ncells is bounded by the dense test: below 2**53
        return _box_cells(idx, lo_f, size_f, cdt)

    def mark(occ, a, b):
        occ[dense_cell(_cell_index(_kept(pts, keep, a, b), v))] = True  # only ever sets True: safe on two threads

    occ = np.zeros(ncells, dtype=bool)
    parallel.run(functools.partial(mark, occ), chunks)
    cells = np.flatnonzero(occ)
    del occ
    m = len(cells)
    lut = np.empty(ncells, dtype=np.int32 if m < 2**31 else np.int64)  # only occupied cells are read
    lut[cells] = np.arange(m, dtype=lut.dtype)
    ix, rem = np.divmod(cells, size[1] * size[2])
    iy, iz = np.divmod(rem, size[2])
    del rem, cells
    ukeys = pack_keys(np.stack([ix + lo[0], iy + lo[1], iz + lo[2]], axis=1))
    return ukeys, lambda idx, a: lut[dense_cell(idx)]


#: up to this many points, the sparse numbering pass keeps every chunk's voxel-local coordinates for the
#: moment sums (24 bytes a point) instead of reading and flooring the points a second time
_KEEP_LOCAL = 1 << 20


def _local(cols: list[np.ndarray], idx: list[np.ndarray], v: float) -> list[np.ndarray]:
    """Coordinates local to the voxel corner, ``c - i v``, in place of ``cols`` (``idx`` is scaled)."""
    for c, i in zip(cols, idx):
        i *= v
        c -= i
    return cols


def _sparse_groups(pts, keep, v, chunks, lo=None, size=None, keep_local: bool = False):
    """(sorted keys, group_of) for a sparse bounding box: the sorted union of each chunk's distinct
    keys (chunk sorts on two threads instead of one argsort of every point's key).  Each chunk keeps
    its distinct keys and every point's index among them from that sort, so a point's row is one
    binary search per distinct key of its chunk, without packing and sorting the chunk again.

    With the cell box (``lo``, ``size``) small enough, the chunks sort their points' cell numbers in
    the box (ordered as the packed keys) with the point's index in the low bits of one int64: a plain
    sort instead of an argsort, and only the distinct cells are packed into keys.

    Returns (keys, group_of, local_of): ``local_of(a)`` gives chunk a's voxel-local coordinates when
    ``keep_local`` (kept from this pass), else None."""
    memo: dict = {}
    local: dict = {}
    ncells = None if lo is None else int(size[0]) * int(size[1]) * int(size[2])
    bits = max(int(max(b - a for a, b in chunks) - 1).bit_length(), 1)
    use_cells = ncells is not None and ncells <= 2**53 and int(ncells - 1).bit_length() + bits <= 62
    if use_cells:
        lo_f, size_f = lo.astype(np.float64), size.astype(np.float64)

    def cell_numbers(idx):
        return _box_cells(idx, lo_f, size_f, np.int64)  # ncells <= 2**53

    def distinct(a, b):
        cols = _kept(pts, keep, a, b)
        idx = _cell_index(cols, v)
        if use_cells:
            comb = cell_numbers(idx)
            comb <<= bits
            comb |= np.arange(len(comb), dtype=np.int64)
            comb.sort()
            ks = comb >> bits
            comb &= (1 << bits) - 1
            order = comb
        else:
            k = _packed(idx)
            order = np.argsort(k)
            ks = k[order]
        if keep_local:
            local[a] = _local(cols, idx, v)
        del cols, idx
        new = np.empty(len(ks), dtype=bool)
        new[:1] = True
        np.not_equal(ks[1:], ks[:-1], out=new[1:])
        inv = np.empty(len(ks), dtype=np.int32 if len(ks) < 2**31 else np.int64)
        g = np.cumsum(new, dtype=inv.dtype)  # (in inv's type: no int64 temporaries to cast)
        g -= 1
        inv[order] = g
        memo[a] = (ks[new], inv)
        return memo[a][0]

    ucells = sorted_unique(np.concatenate(parallel.run(distinct, chunks)))
    if use_cells:
        ix, rem = np.divmod(ucells, int(size[1]) * int(size[2]))
        iy, iz = np.divmod(rem, int(size[2]))
        ukeys = pack_keys(np.stack([ix + lo[0], iy + lo[1], iz + lo[2]], axis=1))
    else:
        ukeys = ucells

    def group_of(idx, a):
        uk, inv = memo.pop(a)
        return np.take(np.searchsorted(ucells, uk), inv)  # (a[inv], without converting inv to intp)

    return ukeys, group_of, ((lambda a: local.pop(a)) if keep_local else None)


def moment_sums(pts, keep, v, chunks, group_of, m: int, local_of=None):
    """Per voxel: number of points and the sums of x, y, z, xx, xy, xz, yy, yz, zz of the points'
    coordinates local to their voxel's corner (0..v: no loss of precision), as (counts, S (9, m)).
    The terms are computed per chunk on the pool, added in point order (the same float64 sums as
    one sequential pass; ``np.add.at`` is numpy 2's fast indexed add, no slower than bincount).
    ``local_of(a)``: chunk a's local coordinates if the numbering pass kept them."""
    counts = np.zeros(m, dtype=np.int64)
    S = np.zeros((9, m))

    def terms(a, b):
        if local_of is not None:
            cols = local_of(a)
            if len(cols[0]) == 0:
                return None
            g = group_of(None, a)
        else:
            cols = _kept(pts, keep, a, b)
            if len(cols[0]) == 0:
                return None
            idx = _cell_index(cols, v)
            g = group_of(idx, a)
            _local(cols, idx, v)  # local coordinates c - i v, in place
            del idx
        x, y, z = cols
        return g, (x, y, z, x * x, x * y, x * z, y * y, y * z, z * z)

    def add_rows(g, ts, rows):
        for i in rows:
            np.add.at(S[i], g, ts[i])

    def add(_, r):
        if r is None:
            return
        g, ts = r
        # the rows are independent sums: five on the pool, the counts and four here; every row is
        # still added chunk after chunk in point order
        other = parallel.submit(add_rows, g, ts, range(4, 9))
        np.add.at(counts, g, 1)
        add_rows(g, ts, range(4))
        other.result()

    parallel.run_ordered(terms, add, chunks)
    return counts, S
