"""The voxel-reduced cloud (:class:`VoxelCloud`): per occupied voxel the centroid, the number of points,
the 3x3 covariance of its points and what follows from it (normal, eigenvalues, planarity); its coarser
levels merged from the voxel moments, and the test of a voxel as a point-to-plane target."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import parallel
from .keys import pack_keys, unpack_keys
from .moments import planarity, signs, sym_stack, voxel_eig

#: from this many children, :meth:`VoxelCloud.coarsen` merges two halves on the two threads
_MERGE_SPLIT = 1 << 14


@dataclass
class VoxelCloud:
    """A voxel-reduced cloud; all arrays have one row per occupied voxel, sorted by key.

    keys: int64 packed cell keys.  centroids: (M, 3) mean of the points.  counts: (M,) points per voxel.
    covariances: (M, 3, 3) point covariance (population, /n).  eigenvalues: (M, 3) ascending.
    normals: (M, 3) unit eigenvector of the smallest eigenvalue (sign: towards ``viewpoint`` if one was
    given, else arbitrary; coarser levels keep that orientation).  planarity: (M,) lambda_min / sum(lambda)
    (0 = planar; NaN-free, 1/3 for voxels with fewer than 3 points, which have no defined normal).
    """

    voxel_size: float
    keys: np.ndarray
    centroids: np.ndarray
    counts: np.ndarray
    covariances: np.ndarray
    eigenvalues: np.ndarray
    normals: np.ndarray
    planarity: np.ndarray
    viewpoint: np.ndarray | None = None  # the scanner origin the normals face (kept by coarsen)

    def __len__(self) -> int:
        return int(len(self.keys))

    def select(self, mask: np.ndarray) -> VoxelCloud:
        """The voxels where ``mask`` is true."""
        return VoxelCloud(
            self.voxel_size,
            self.keys[mask],
            self.centroids[mask],
            self.counts[mask],
            self.covariances[mask],
            self.eigenvalues[mask],
            self.normals[mask],
            self.planarity[mask],
            self.viewpoint,
        )

    @staticmethod
    def concatenated(lo: VoxelCloud, hi: VoxelCloud, viewpoint) -> VoxelCloud:
        """The voxels of ``lo`` followed by those of ``hi``: two halves of one cloud, split at a cell
        column x = s (their keys, x leading, follow each other)."""

        def cat(a, b):
            return np.concatenate([a, b])

        return VoxelCloud(
            lo.voxel_size,
            cat(lo.keys, hi.keys),
            cat(lo.centroids, hi.centroids),
            cat(lo.counts, hi.counts),
            cat(lo.covariances, hi.covariances),
            cat(lo.eigenvalues, hi.eigenvalues),
            cat(lo.normals, hi.normals),
            cat(lo.planarity, hi.planarity),
            viewpoint,
        )

    def coarsen(self, factor: int) -> VoxelCloud:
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

    def _merge(self, f: int) -> VoxelCloud:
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
                out = VoxelCloud.concatenated(lo, hi, self.viewpoint)
                out.__dict__["_cells"] = tuple(
                    np.concatenate([a, b]) for a, b in zip(lo.cell_columns(), hi.cell_columns())
                )
                out.__dict__["_child_rows"] = np.concatenate(
                    [lo.__dict__.pop("_child_rows"), hi.__dict__.pop("_child_rows") + len(lo.keys)]
                )
                return out
        return self._merge_part(f, pc, 0, nc)

    def _merge_part(self, f: int, pc: list[np.ndarray], r0: int, r1: int) -> VoxelCloud:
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
        c6 = [c9[:, i].copy() for i in (0, 1, 2, 4, 5, 8)]  # contiguous columns
        ent = {}
        for e, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            second = c6[e] + mu[a] * mu[b]
            val = np.bincount(group, weights=n_i * second, minlength=m) / counts
            ent[a, b] = val - mean[a] * mean[b]
        cov = sym_stack(ent[0, 0], ent[0, 1], ent[0, 2], ent[1, 1], ent[1, 2], ent[2, 2])
        centroids = pidx_u * v + np.stack(mean, axis=1)
        cnt = counts.astype(np.int64)
        evals, normals = voxel_eig(cov, cnt, [ent[0, 0], ent[1, 1], ent[2, 2], ent[0, 1], ent[0, 2], ent[1, 2]])
        # keep the children's orientation (towards the viewpoint, if they had one): the parent normal
        # points the way of their count-weighted sum
        if self.viewpoint is not None:
            normals *= signs(np.einsum("ij,ij->i", normals, self.viewpoint - centroids) < 0)
        out = VoxelCloud(v, uk, centroids, cnt, cov, evals, normals, planarity(evals, cnt), self.viewpoint)
        out.__dict__["_cells"] = parent_cells
        out.__dict__["_child_rows"] = group  # each child's row among these parents
        return out

    def planar(
        self, min_count: int = 5, max_planarity: float = 0.05, min_spread: float = 0.05, min_incidence_cos: float = 0.1
    ) -> np.ndarray:
        """Mask of voxels that represent a plane well enough to serve as a point-to-plane target:
        enough points, thin (planarity <= max_planarity) and two-dimensional (middle eigenvalue >=
        ``min_spread`` x largest: points along one scan line are thin too, but their normal is
        undetermined about the line). With a viewpoint, the line of sight must not lie in the plane
        (|cos incidence| >= ``min_incidence_cos``, i.e. incidence below about 84 deg): a sparse vertical
        scan profile crossing a corner puts its points in one plane through the scanner - a "plane"
        that is no surface - and a surface seen that grazingly is too noisy to use anyway."""
        ev = self.eigenvalues
        ok = (
            (self.counts >= max(int(min_count), 3))
            & (self.planarity <= max_planarity)
            & (ev[:, 1] >= min_spread * ev[:, 2])
        )
        if self.viewpoint is not None and min_incidence_cos > 0:
            los = self.centroids - self.viewpoint
            lx, ly, lz = los[:, 0], los[:, 1], los[:, 2]
            # sqrt(x^2 + y^2 + z^2) per column: np.linalg.norm(axis=1) bit for bit, and cheaper
            dist = np.sqrt(lx * lx + ly * ly + lz * lz)
            cos = np.abs(np.einsum("ij,ij->i", self.normals, los)) / np.maximum(dist, 1e-9)
            ok &= cos >= min_incidence_cos
        return ok


def cloud_from_moments(v: float, ukeys, counts, mean, cov, viewpoint, cols=None) -> VoxelCloud:
    """The VoxelCloud from the voxel-local means and covariances: centroids, eigen-decomposition,
    normals (towards ``viewpoint`` if given) and planarity (``cols``: see :func:`voxel_eig`)."""
    centroids = unpack_keys(ukeys) * v + mean
    del mean
    evals, normals = voxel_eig(cov, counts, cols)
    vp = None
    if viewpoint is not None:
        vp = np.asarray(viewpoint, float)
        normals *= signs(np.einsum("ij,ij->i", normals, vp - centroids) < 0)
    return VoxelCloud(v, ukeys, centroids, counts, cov, evals, normals, planarity(evals, counts), vp)
