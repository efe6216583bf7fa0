"""Voxel reduction of point clouds (the guide's 5.5 and Table 2).

A cloud is cut into cubes of edge ``voxel_size``; every occupied voxel keeps the centroid, the
number of points, the 3x3 covariance of its points and what follows from it: the normal (eigenvector
of the smallest eigenvalue), the eigenvalues and the *planarity* measure ``lambda_min / sum(lambda)``
(the "surface variation": 0 for points on a perfect plane, 1/3 for an isotropic blob).

Voxel keys are int64 numbers that pack the three integer cell indices (21 bits each, offset 2**20),
so the same cell has the same key in every cloud expressed in the same frame with the same voxel
size; key sets are what :mod:`tls_registration.core.overlap` intersects.

Everything is vectorised numpy in chunks on two threads (a dense occupancy grid numbers the voxels,
indexed adds in point order sum their moments).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import parallel

__all__ = [
    "VoxelSizes", "PRESETS", "preset_voxel_size", "auto_voxel_size", "voxel_indices", "pack_keys",
    "unpack_keys", "voxel_keys", "VoxelCloud", "reduce", "packable_extent_m",
]

_BITS = 21
_OFF = 1 << (_BITS - 1)          # indices in [-2**20, 2**20): +-52 km at 5 cm, +-524 km at 0.5 m
_MASK = (1 << _BITS) - 1


class VoxelSizes:
    """Voxel edge lengths (m) of the guide's Table 2 ("proven useful in practice")."""

    small_interior = 0.05
    large_interior = 0.10
    urban_outdoor = 0.25
    outer_urban = 0.50


PRESETS: dict[str, float] = {
    "small_interior": VoxelSizes.small_interior,
    "large_interior": VoxelSizes.large_interior,
    "urban_outdoor": VoxelSizes.urban_outdoor,
    "outer_urban": VoxelSizes.outer_urban,
}


def preset_voxel_size(name: str) -> float:
    """Voxel size of a Table 2 scene preset (``small_interior``, ``large_interior``, ...)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown scene preset {name!r}; known: {', '.join(PRESETS)}") from None


def auto_voxel_size(points: np.ndarray, origin: np.ndarray | None = None) -> float:
    """Pick a Table 2 voxel size from the extent of a scan.

    The extent is the 90th percentile of the horizontal distance of the points from the scanner
    (``origin``, default the frame origin, i.e. a scan in its own frame).  Up to 8 m: small interior
    (5 cm); up to 25 m: large interior (10 cm); up to 80 m: urban outdoor (25 cm); beyond: outer
    urban (50 cm).  These breakpoints are ours (the guide only says sizes depend "roughly on the
    laser scan range").
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) == 0:
        return VoxelSizes.small_interior
    if len(pts) > 200_000:
        pts = pts[:: len(pts) // 100_000]
    o = np.zeros(3) if origin is None else np.asarray(origin, float)
    d = np.hypot(pts[:, 0] - o[0], pts[:, 1] - o[1])
    r90 = float(np.percentile(d, 90))
    if r90 <= 8.0:
        return VoxelSizes.small_interior
    if r90 <= 25.0:
        return VoxelSizes.large_interior
    if r90 <= 80.0:
        return VoxelSizes.urban_outdoor
    return VoxelSizes.outer_urban


def voxel_indices(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """(N, 3) int64 cell indices ``floor(p / voxel_size)``."""
    return np.floor(np.asarray(points, dtype=float) / float(voxel_size)).astype(np.int64)


def packable_extent_m(voxel_size: float) -> float:
    """The largest |coordinate| (m) whose cell index :func:`pack_keys` can hold: 2**20 cells of
    ``voxel_size`` (52 km at 5 cm, 524 km at 0.5 m)."""
    return float(voxel_size) * _OFF


def pack_keys(idx: np.ndarray) -> np.ndarray:
    """Pack (N, 3) int cell indices into int64 keys."""
    idx = np.asarray(idx, dtype=np.int64) + _OFF
    if idx.size and (idx.min() < 0 or idx.max() > _MASK):
        raise ValueError("voxel index out of the packable range (+-2**20 cells); use a larger voxel size")
    return (idx[:, 0] << (2 * _BITS)) | (idx[:, 1] << _BITS) | idx[:, 2]


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_keys`: (N, 3) int64 cell indices."""
    k = np.asarray(keys, dtype=np.int64)
    out = np.empty((len(k), 3), dtype=np.int64)
    out[:, 0] = (k >> (2 * _BITS)) & _MASK
    out[:, 1] = (k >> _BITS) & _MASK
    out[:, 2] = k & _MASK
    return out - _OFF


def voxel_keys(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Unique sorted int64 keys of the voxels occupied by ``points``."""
    if len(points) == 0:
        return np.empty(0, dtype=np.int64)
    return _sorted_unique(pack_keys(voxel_indices(points, voxel_size)))


@dataclass
class VoxelCloud:
    """A voxel-reduced cloud; all arrays have one row per occupied voxel, sorted by key.

    keys: int64 packed cell keys.  centroids: (M, 3) mean of the points.  counts: (M,) points per voxel.
    covariances: (M, 3, 3) point covariance (population, /n).  eigenvalues: (M, 3) ascending.
    normals: (M, 3) unit eigenvector of the smallest eigenvalue (sign: towards ``viewpoint`` if one was
    given, else arbitrary; coarser levels keep that orientation).  planarity: (M,) lambda_min / sum(lambda) (0 = planar; NaN-free, 1/3 for
    voxels with fewer than 3 points, which have no defined normal).
    """

    voxel_size: float
    keys: np.ndarray
    centroids: np.ndarray
    counts: np.ndarray
    covariances: np.ndarray
    eigenvalues: np.ndarray
    normals: np.ndarray
    planarity: np.ndarray
    viewpoint: np.ndarray | None = None   # the scanner origin the normals face (kept by coarsen)

    def __len__(self) -> int:
        return int(len(self.keys))

    def select(self, mask: np.ndarray) -> "VoxelCloud":
        """The voxels where ``mask`` is true."""
        return VoxelCloud(self.voxel_size, self.keys[mask], self.centroids[mask], self.counts[mask],
                          self.covariances[mask], self.eigenvalues[mask], self.normals[mask],
                          self.planarity[mask], self.viewpoint)

    def coarsen(self, factor: int) -> "VoxelCloud":
        """The same cloud at voxel size ``factor x voxel_size`` (integer factor), merged from the voxel
        moments (exact up to rounding: the same centroids, counts and covariances as reducing the
        points again, at a fraction of the cost).  Powers of two are merged level by level (4 = 2 x 2:
        each level has about a quarter of the voxels of the one below), and every level is kept on the
        cloud, so the ancestors of the plane test and the coarse ICP level are computed once."""
        f = int(factor)
        if f < 1:
            raise ValueError("factor must be a positive integer")
        if f == 1 or len(self) == 0:
            return self
        cache = self.__dict__.setdefault("_coarser", {})
        if f not in cache:
            if f % 2 == 0 and f > 2:
                cache[f] = self.coarsen(2).coarsen(f // 2)
            else:
                out = self._merge(f)
                self.__dict__.setdefault("_up", {})[f] = out.__dict__.pop("_child_rows")
                cache[f] = out
        return cache[f]

    def parent_rows(self, factor: int) -> np.ndarray:
        """The row of every voxel's parent in :meth:`coarsen` ``(factor)`` (merged if not kept yet): the
        row of the key of cell ``floor(i / factor)`` there, as the merge found it (no search)."""
        f = int(factor)
        if f < 1:
            raise ValueError("factor must be a positive integer")
        if f == 1 or len(self) == 0:
            return np.arange(len(self))
        if f % 2 == 0 and f > 2:
            return self.coarsen(2).parent_rows(f // 2)[self.parent_rows(2)]
        self.coarsen(f)
        return self.__dict__["_up"][f]

    def drop_coarser(self) -> None:
        """Forget the coarser levels kept by :meth:`coarsen` (their memory: about half the cloud's) and
        the cell index columns of :meth:`cell_columns`."""
        self.__dict__.pop("_coarser", None)
        self.__dict__.pop("_up", None)
        self.__dict__.pop("_cells", None)

    def cell_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The integer cell indices (ix, iy, iz) of the voxels as three contiguous int64 columns
        (:func:`unpack_keys` of the keys; kept on the cloud)."""
        cols = self.__dict__.get("_cells")
        if cols is None:
            idx = unpack_keys(self.keys)
            cols = self.__dict__["_cells"] = tuple(np.ascontiguousarray(idx[:, a]) for a in range(3))
        return cols

    def _merge(self, f: int) -> "VoxelCloud":
        sh = f.bit_length() - 1
        # parent cell of every child: floor(i / f) (an arithmetic shift for a power of two: the same)
        pc = [c >> sh if f == 1 << sh else np.floor_divide(c, f) for c in self.cell_columns()]
        nc = len(pc[0])
        if nc >= _MERGE_SPLIT and parallel.threads() >= 2:
            # two halves on the two threads: the children below and from the parent column x = s on
            # (the children are sorted by key, x leading: their parents' x ascend), each merged alone;
            # the parents of the two halves are distinct and in key order one after the other, and
            # every parent is computed from its own children in their order: the same numbers
            px = pc[0]
            cut = int(np.searchsorted(px, px[nc // 2]))
            if cut == 0:
                cut = int(np.searchsorted(px, px[nc // 2], side="right"))
            if 0 < cut < nc:
                upper = parallel.submit(self._merge_part, f, [c[cut:] for c in pc], cut, nc)
                with parallel.serial():
                    lo = self._merge_part(f, [c[:cut] for c in pc], 0, cut)
                hi = upper.result()
                cat = lambda a, b: np.concatenate([a, b])
                out = VoxelCloud(lo.voxel_size, cat(lo.keys, hi.keys), cat(lo.centroids, hi.centroids),
                                 cat(lo.counts, hi.counts), cat(lo.covariances, hi.covariances),
                                 cat(lo.eigenvalues, hi.eigenvalues), cat(lo.normals, hi.normals),
                                 cat(lo.planarity, hi.planarity), self.viewpoint)
                out.__dict__["_cells"] = tuple(cat(a, b) for a, b in zip(lo.cell_columns(), hi.cell_columns()))
                out.__dict__["_child_rows"] = cat(lo.__dict__.pop("_child_rows"),
                                                  hi.__dict__.pop("_child_rows") + len(lo.keys))
                return out
        return self._merge_part(f, pc, 0, nc)

    def _merge_part(self, f: int, pc: list[np.ndarray], r0: int, r1: int) -> "VoxelCloud":
        """The parents of children r0:r1 (all their children), ``pc`` the children's parent cells."""
        v = self.voxel_size * f
        centroids_c, counts_c, cov_c = self.centroids[r0:r1], self.counts[r0:r1], self.covariances[r0:r1]
        # parent of every child: sorted distinct parent keys and each child's row among them - from a
        # sort of the parents' cell numbers in their bounding box (ordered as the packed keys) with the
        # child's row in the low bits of one int64, or an argsort of the packed keys.  The children are
        # sorted by key, so their (and their parents') x indices ascend
        plo = [int(pc[0][0]), int(pc[1].min()), int(pc[2].min())]
        psz = [int(pc[0][-1]) - plo[0] + 1, int(pc[1].max()) - plo[1] + 1, int(pc[2].max()) - plo[2] + 1]
        nc = len(pc[0])
        bits = max(int(nc - 1).bit_length(), 1)
        if (psz[0] * psz[1] * psz[2] - 1).bit_length() + bits <= 62:
            comb = (pc[0] - plo[0]) * (psz[1] * psz[2])
            comb += (pc[1] - plo[1]) * psz[2]
            comb += pc[2] - plo[2]
            comb <<= bits
            comb |= np.arange(nc, dtype=np.int64)
            comb.sort()
            ks = comb >> bits
            comb &= (1 << bits) - 1
            order = comb
        else:
            ks = pack_keys(np.stack(pc, axis=1))
            order = np.argsort(ks)
            ks = ks[order]
        new = np.empty(len(ks), dtype=bool)
        new[:1] = True
        np.not_equal(ks[1:], ks[:-1], out=new[1:])
        first = order[new]
        parent_cells = tuple(c[first] for c in pc)
        pidx_u = np.stack(parent_cells, axis=1)
        uk = pack_keys(pidx_u)
        group = np.empty(len(ks), dtype=np.intp)
        g = np.cumsum(new, dtype=np.intp)
        g -= 1
        group[order] = g
        m = len(uk)
        n_i = counts_c.astype(np.float64)
        counts = np.bincount(group, weights=n_i, minlength=m)
        # contiguous columns (the same values, read once): child means in parent-local coordinates,
        # parent means, the six distinct covariance entries
        mu = [centroids_c[:, a] - pc[a] * v for a in range(3)]
        mean = [np.bincount(group, weights=n_i * mu[a], minlength=m) / counts for a in range(3)]
        c9 = cov_c.reshape(-1, 9)
        c6 = [c9[:, i].copy() for i in (0, 1, 2, 4, 5, 8)]      # contiguous columns
        ent = {}
        for e, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            second = c6[e] + mu[a] * mu[b]
            val = np.bincount(group, weights=n_i * second, minlength=m) / counts
            ent[a, b] = val - mean[a] * mean[b]
        cov = _sym_stack(ent[0, 0], ent[0, 1], ent[0, 2], ent[1, 1], ent[1, 2], ent[2, 2])
        centroids = pidx_u * v + np.stack(mean, axis=1)
        cnt = counts.astype(np.int64)
        evals, normals = voxel_eig(cov, cnt, [ent[0, 0], ent[1, 1], ent[2, 2], ent[0, 1], ent[0, 2], ent[1, 2]])
        # keep the children's orientation (towards the viewpoint, if they had one): the parent normal
        # points the way of their count-weighted sum
        if self.viewpoint is not None:
            normals *= _signs(np.einsum("ij,ij->i", normals, self.viewpoint - centroids) < 0)
        tot = evals[:, 0] + evals[:, 1] + evals[:, 2]      # = evals.sum(axis=1), bit for bit
        planarity = np.where(tot > 0, evals[:, 0] / np.where(tot > 0, tot, 1.0), 1.0 / 3.0)
        planarity[cnt < 3] = 1.0 / 3.0
        out = VoxelCloud(v, uk, centroids, cnt, cov, evals, normals, planarity, self.viewpoint)
        out.__dict__["_cells"] = parent_cells
        out.__dict__["_child_rows"] = group        # each child's row among these parents
        return out

    def planar(self, min_count: int = 5, max_planarity: float = 0.05, min_spread: float = 0.05,
               min_incidence_cos: float = 0.1) -> np.ndarray:
        """Mask of voxels that represent a plane well enough to serve as a point-to-plane target:
        enough points, thin (planarity <= max_planarity) and two-dimensional (middle eigenvalue >=
        ``min_spread`` x largest: points along one scan line are thin too, but their normal is
        undetermined about the line). With a viewpoint, the line of sight must not lie in the plane
        (|cos incidence| >= ``min_incidence_cos``, i.e. incidence below about 84 deg): a sparse vertical
        scan profile crossing a corner puts its points in one plane through the scanner - a "plane"
        that is no surface - and a surface seen that grazingly is too noisy to use anyway."""
        ev = self.eigenvalues
        ok = ((self.counts >= max(int(min_count), 3)) & (self.planarity <= max_planarity)
              & (ev[:, 1] >= min_spread * ev[:, 2]))
        if self.viewpoint is not None and min_incidence_cos > 0:
            los = self.centroids - self.viewpoint
            lx, ly, lz = los[:, 0], los[:, 1], los[:, 2]
            # sqrt(x^2 + y^2 + z^2) per column: np.linalg.norm(axis=1) bit for bit, at a third of its cost
            cos = np.abs(np.einsum("ij,ij->i", self.normals, los)) / np.maximum(np.sqrt(lx * lx + ly * ly + lz * lz), 1e-9)
            ok &= cos >= min_incidence_cos
        return ok


def reduce(points: np.ndarray, voxel_size: float, viewpoint: np.ndarray | None = None,
           keep: np.ndarray | None = None) -> VoxelCloud:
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
        # every column copy and makes numpy's indexed adds ~20 x slower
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
        return VoxelCloud(v, np.empty(0, np.int64), z3, np.empty(0, np.int64), np.empty((0, 3, 3)),
                          z3.copy(), z3.copy(), np.empty(0))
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
    return None if s is None or abs(s) > 2 * _OFF else int(s)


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
                if np.isnan(q).any():      # in neither half: the extent test below raises for inf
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
    cat = lambda a, b: np.concatenate([a, b])
    return VoxelCloud(v, cat(c0.keys, c1.keys), cat(c0.centroids, c1.centroids), cat(c0.counts, c1.counts),
                      cat(c0.covariances, c1.covariances), cat(c0.eigenvalues, c1.eigenvalues),
                      cat(c0.normals, c1.normals), cat(c0.planarity, c1.planarity), c0.viewpoint)


def _reduce(pts, keep, v, viewpoint, chunks, lo, hi, n: int) -> VoxelCloud:
    """:func:`reduce` of the kept points (``n`` of them, cells ``lo``..``hi``), pass by pass."""
    size = hi - lo + 1
    ncells = int(size[0]) * int(size[1]) * int(size[2])
    local_of = None
    if ncells <= max(2 * n, 1 << 22):
        ukeys, group_of = _dense_groups(pts, keep, v, lo, size, chunks)
    else:
        ukeys, group_of, local_of = _sparse_groups(pts, keep, v, chunks, lo, size, keep_local=n <= _KEEP_LOCAL)
    counts, S = _moment_sums(pts, keep, v, chunks, group_of, len(ukeys), local_of)
    del group_of      # frees the dense look-up table
    mean, cov, cols = _mean_cov(counts, S)
    del S
    return _voxel_cloud(v, ukeys, counts, mean, cov, viewpoint, cols)


def _kept(pts: np.ndarray, keep: np.ndarray | None, a: int, b: int) -> list[np.ndarray]:
    """float64 x, y, z of the kept points of chunk a:b (contiguous copies)."""
    return parallel.columns(pts, a, b, np.float64, None if keep is None else keep[a:b])


def _cell_index(cols: list[np.ndarray], v: float) -> list[np.ndarray]:
    """Cell index floor(c / v) of each float64 column, as float64 (whole numbers, exact below 2**53:
    the dense cell and the local coordinates are computed from them without int conversions)."""
    out = []
    for c in cols:
        q = c / v
        out.append(np.floor(q, out=q))      # (in place: one temporary a column)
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
    if lo.min() + _OFF < 0 or hi.max() + _OFF > _MASK:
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
    cdt = np.int32 if ncells < 2 ** 31 else np.int64

    lo_f, size_f = lo.astype(np.float64), size.astype(np.float64)

    def dense_cell(idx):
        # ncells is bounded by the dense test: below 2**53
        return _box_cells(idx, lo_f, size_f, cdt)

    def mark(occ, a, b):
        occ[dense_cell(_cell_index(_kept(pts, keep, a, b), v))] = True   # only ever sets True: safe on two threads

    occ = np.zeros(ncells, dtype=bool)
    parallel.run(functools.partial(mark, occ), chunks)
    cells = np.flatnonzero(occ)
    del occ
    m = len(cells)
    lut = np.empty(ncells, dtype=np.int32 if m < 2 ** 31 else np.int64)   # only occupied cells are read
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
    use_cells = ncells is not None and ncells <= 2 ** 53 and int(ncells - 1).bit_length() + bits <= 62
    if use_cells:
        lo_f, size_f = lo.astype(np.float64), size.astype(np.float64)

    def cell_numbers(idx):
        return _box_cells(idx, lo_f, size_f, np.int64)     # ncells <= 2**53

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
        inv = np.empty(len(ks), dtype=np.int32 if len(ks) < 2 ** 31 else np.int64)
        g = np.cumsum(new, dtype=inv.dtype)       # (in inv's type: no int64 temporaries to cast)
        g -= 1
        inv[order] = g
        memo[a] = (ks[new], inv)
        return memo[a][0]
    ucells = _sorted_unique(np.concatenate(parallel.run(distinct, chunks)))
    if use_cells:
        ix, rem = np.divmod(ucells, int(size[1]) * int(size[2]))
        iy, iz = np.divmod(rem, int(size[2]))
        ukeys = pack_keys(np.stack([ix + lo[0], iy + lo[1], iz + lo[2]], axis=1))
    else:
        ukeys = ucells

    def group_of(idx, a):
        uk, inv = memo.pop(a)
        return np.take(np.searchsorted(ucells, uk), inv)     # (a[inv], without converting inv to intp)
    return ukeys, group_of, ((lambda a: local.pop(a)) if keep_local else None)


def _sorted_unique(a: np.ndarray) -> np.ndarray:
    """np.unique(a) by a sort (numpy 2's np.unique hashes integers first: several times slower)."""
    s = np.sort(a)
    return s[np.concatenate([[True], s[1:] != s[:-1]])] if len(s) else s


def _moment_sums(pts, keep, v, chunks, group_of, m: int, local_of=None):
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
            _local(cols, idx, v)     # local coordinates c - i v, in place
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


def _mean_cov(counts, S):
    """(mean (m, 3), population covariance (m, 3, 3), its entry columns for :func:`voxel_eig`) in
    voxel-local coordinates from the sums of :func:`_moment_sums` (``S`` is divided in place)."""
    nf = counts.astype(np.float64)
    S /= nf
    mean = np.stack([S[0], S[1], S[2]], axis=1)
    # (S[a] holds the same values as mean[:, a], contiguous)
    c00 = S[3] - S[0] ** 2
    c01 = S[4] - S[0] * S[1]
    c02 = S[5] - S[0] * S[2]
    c11 = S[6] - S[1] ** 2
    c12 = S[7] - S[1] * S[2]
    c22 = S[8] - S[2] ** 2
    return mean, _sym_stack(c00, c01, c02, c11, c12, c22), [c00, c11, c22, c01, c02, c12]


def _sym_stack(c00, c01, c02, c11, c12, c22) -> np.ndarray:
    """The (m, 3, 3) symmetric matrices of the six entry columns: written as nine contiguous rows and
    transposed in one copy (the same array as nine strided column writes, at less than half their cost)."""
    m = len(c00)
    t = np.empty((9, m))
    t[0] = c00
    t[1] = t[3] = c01
    t[2] = t[6] = c02
    t[4] = c11
    t[5] = t[7] = c12
    t[8] = c22
    return np.ascontiguousarray(t.T).reshape(m, 3, 3)


def _voxel_cloud(v: float, ukeys, counts, mean, cov, viewpoint, cols=None) -> VoxelCloud:
    """The VoxelCloud from the voxel-local means and covariances: centroids, eigen-decomposition,
    normals (towards ``viewpoint`` if given) and planarity (``cols``: see :func:`voxel_eig`)."""
    centroids = unpack_keys(ukeys) * v + mean
    del mean
    evals, normals = voxel_eig(cov, counts, cols)
    tot = evals[:, 0] + evals[:, 1] + evals[:, 2]      # = evals.sum(axis=1), bit for bit
    planarity = np.where(tot > 0, evals[:, 0] / np.where(tot > 0, tot, 1.0), 1.0 / 3.0)
    planarity[counts < 3] = 1.0 / 3.0
    vp = None
    if viewpoint is not None:
        vp = np.asarray(viewpoint, float)
        normals *= _signs(np.einsum("ij,ij->i", normals, vp - centroids) < 0)
    return VoxelCloud(v, ukeys, centroids, counts, cov, evals, normals, planarity, vp)


def _signs(flip: np.ndarray) -> np.ndarray:
    """(m, 1) factors -1 where ``flip``, else 1: ``normals *= _signs(flip)`` is ``normals[flip] *= -1``
    (x * 1 = x), without the boolean gather and scatter."""
    return np.where(flip, -1.0, 1.0)[:, None]


def voxel_eig(cov: np.ndarray, counts: np.ndarray, cols=None) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and normal (eigenvector of the smallest) of each voxel's covariance, for
    voxels of at least 3 points; a voxel of 1 or 2 points has no plane: its eigenvalues are (0, 0,
    trace) (exact for a covariance of rank <= 1) and its normal is a placeholder, +z, that nothing uses
    (:meth:`VoxelCloud.planar` needs >= 3 points; its planarity is 1/3).  Half the voxels of a scan at
    5 cm hold fewer than 3 points; the others get exactly :func:`_sym3_eig_min`'s values (row-wise
    arithmetic).  Shared by :func:`reduce`, :meth:`VoxelCloud.coarsen` and io/reduced.py's rebuild.
    ``cols``: optional contiguous columns (c00, c11, c22, c01, c02, c12) of ``cov`` (the same values; the
    entries are read from them instead of gathered from the stack)."""
    cols = _cov_columns(cov) if cols is None else cols
    big = np.asarray(counts) >= 3
    if big.all():
        return _sym3_eig_min_chunked(cols)
    m = len(cov)
    evals = np.zeros((m, 3))
    normals = np.zeros((m, 3))
    normals[:, 2] = 1.0
    idx = np.flatnonzero(big)
    if len(idx):
        e, n = _sym3_eig_min_chunked([np.take(c, idx) for c in cols])
        evals[idx], normals[idx] = e, n
    small = np.flatnonzero(~big)
    evals[small, 2] = np.maximum(np.take(cols[0], small) + np.take(cols[1], small) + np.take(cols[2], small), 0.0)
    return evals, normals


def _cov_columns(A: np.ndarray) -> list[np.ndarray]:
    """The six distinct entries (a00, a11, a22, a01, a02, a12) of a stack of symmetric 3x3 matrices (views)."""
    return [A[:, 0, 0], A[:, 1, 1], A[:, 2, 2], A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]]


def _sym3_eig_min_chunked(cols: list[np.ndarray], size: int = 1 << 17) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_sym3_eig_min` of the matrices given by their entry columns (:func:`_cov_columns`) on the
    two threads, each on one half of the matrices (row-wise arithmetic: the same result), in spans of
    at most ``size`` matrices (bounded temporaries)."""
    m = len(cols[0])
    evals = np.empty((m, 3))
    vecs = np.empty((m, 3))
    if m <= 2 * _EIG_BLOCK or parallel.threads() < 2:
        _sym3_eig_min_cols(cols, 0, m, evals, vecs)
        return evals, vecs

    def block(a, b):
        _sym3_eig_min_cols(cols, a, b, evals[a:b], vecs[a:b])
    parallel.run(block, parallel.spans(m, min(size, -(-m // 2))))
    return evals, vecs


#: from this many children, :meth:`VoxelCloud.coarsen` merges two halves on the two threads
_MERGE_SPLIT = 1 << 14

#: matrices per block of :func:`_sym3_eig_min`: its two dozen temporaries of a block stay in the cache
_EIG_BLOCK = 8192


def _sym3_eig_min(A: np.ndarray, evals: np.ndarray | None = None,
                  vecs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and the eigenvector of the smallest eigenvalue of many symmetric 3x3
    matrices, closed form (trigonometric solution; ~10x faster than ``np.linalg.eigh`` on stacks),
    in blocks of :data:`_EIG_BLOCK` matrices (row-wise arithmetic: the result does not depend on the
    blocks).  ``evals`` / ``vecs``: optional (m, 3) outputs."""
    m = len(A)
    evals = np.empty((m, 3)) if evals is None else evals
    vecs = np.empty((m, 3)) if vecs is None else vecs
    _sym3_eig_min_cols(_cov_columns(A), 0, m, evals, vecs)
    return evals, vecs


def _sym3_eig_min_cols(cols: list[np.ndarray], r0: int, r1: int, evals: np.ndarray, vecs: np.ndarray) -> None:
    """:func:`_sym3_eig_min` of the matrices r0:r1 of the entry columns ``cols``, into ``evals`` and
    ``vecs`` (r1 - r0 rows), in blocks of :data:`_EIG_BLOCK`."""
    for a in range(r0, r1, _EIG_BLOCK):
        b = min(a + _EIG_BLOCK, r1)
        _sym3_eig_min_block([np.ascontiguousarray(c[a:b]) for c in cols], evals[a - r0:b - r0], vecs[a - r0:b - r0])


def _sym3_eig_min_block(cols: list[np.ndarray], evals: np.ndarray, vec: np.ndarray) -> None:
    """:func:`_sym3_eig_min` of one block (its entry columns, contiguous), into ``evals`` and ``vec``."""
    a00, a11, a22, a01, a02, a12 = cols
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    ok = p > 1e-300
    ps = np.where(ok, p, 1.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
    r = np.clip(det / (2.0 * ps ** 3), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    l_max = q + 2.0 * p * np.cos(phi)
    l_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    l_mid = 3.0 * q - l_max - l_min
    evals[:, 0] = np.where(ok, l_min, q)
    evals[:, 1] = np.where(ok, l_mid, q)
    evals[:, 2] = np.where(ok, l_max, q)
    np.maximum(evals, 0.0, out=evals)
    # null vector of A - l_min I: the largest cross product of two of its rows, r0 x r1, r0 x r2,
    # r1 x r2 (component by component: no (m, 3, 3) stacks)
    d0, d1, d2 = a00 - l_min, a11 - l_min, a22 - l_min
    c01 = (a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01)
    c02 = (a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02)
    c12 = (d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02)
    n01, n02, n12 = (x * x + y * y + z * z for x, y, z in (c01, c02, c12))
    b02 = n02 > n01                  # argmax, first of equals
    best = np.where(b02, n02, n01)
    b12 = n12 > best
    best = np.where(b12, n12, best)
    norm = np.sqrt(best)
    good = norm > 0
    norm = np.where(good, norm, 1.0)
    for i in range(3):
        vec[:, i] = np.where(b12, c12[i], np.where(b02, c02[i], c01[i])) / norm
    vec[~good] = (0.0, 0.0, 1.0)
