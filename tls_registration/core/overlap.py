"""Candidate neighbours of a new scan: which registered scans share space with it (guide 3.1, 5.5).

Each scan is summarised by the set of coarse voxels (0.5-1 m) its reduced points occupy in the
project frame.  The new scan's set comes from its *prior* pose; when the prior's position sigma is
large the set is dilated by that many cells, so a true neighbour is not missed because the prior is
off.  Candidates are ranked by the number of shared voxels (and report the shared fraction of the
new scan's voxels).  This is a cheap necessary condition for overlap, not a proof of it (the guide's
3.1: overlap alone does not say which degrees of freedom are determined - ICP tells).

The ranking does not look at every registered scan: a :class:`FootprintIndex` (tiles of 16 x 16 x 16
coarse voxels -> the scans with a voxel in them) gives the scans that share a tile with the new scan's
dilated voxels, and only those are intersected.  A scan sharing a voxel shares its tile, so the ranking is
the one over all scans, at a cost that follows the new scan's footprint, not the campaign's length.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from .transforms import apply
from .voxels import pack_keys, reduce, unpack_keys, voxel_indices
from .voxels.keys import BITS

__all__ = [
    "scan_keys",
    "dilation_cells",
    "dilate_keys",
    "OverlapBudgetError",
    "MAX_DILATED_KEYS",
    "candidate_neighbours",
    "FootprintIndex",
    "TILE_BITS",
    "freespace_violations",
    "freespace_masks",
]


def scan_keys(
    points: np.ndarray,
    T_project_scan: np.ndarray,
    voxel_size: float = 0.5,
    prior_cov: np.ndarray | None = None,
    presample: float | None = None,
    max_dilation: int = 3,
) -> np.ndarray:
    """Sorted int64 keys of the project-frame voxels (edge ``voxel_size``) occupied by a scan.

    points: the scan in its own frame (raw or already reduced).  presample: reduce at this voxel
    size first (default voxel_size / 2) so a 20 M point scan costs little.  prior_cov: 6x6 covariance
    of T_project_scan; if the largest position sigma (including rotation sigma x the 90th percentile
    range) exceeds half a voxel, the key set is dilated by ceil(2 sigma / voxel_size) cells (at most
    ``max_dilation``).
    """
    pts = np.asarray(points, float)
    if len(pts) == 0:
        return np.empty(0, np.int64)
    ps = presample if presample is not None else voxel_size / 2.0
    if ps and ps > 0 and len(pts) > 1000:
        pts = reduce(pts, ps).centroids
    q = apply(np.asarray(T_project_scan, float), pts)
    keys = np.unique(pack_keys(voxel_indices(q, voxel_size)))
    if prior_cov is not None:
        n = dilation_cells(pts, prior_cov, voxel_size, max_dilation)
        if n > 0:
            keys = dilate_keys(keys, n)
    return keys


def dilation_cells(points: np.ndarray, prior_cov: np.ndarray, voxel_size: float = 0.5, max_dilation: int = 3) -> int:
    """Cells by which :func:`scan_keys` dilates a scan's keys for its prior's uncertainty: 0 when the
    largest position sigma (incl. rotation sigma x the 90th percentile range) is below half a voxel,
    else ceil(2 sigma / voxel_size), at most ``max_dilation``."""
    pts = np.asarray(points, float)
    if len(pts) == 0:
        return 0
    C = np.asarray(prior_cov, float)
    s_t = float(np.sqrt(max(np.linalg.eigvalsh(C[:3, :3]).max(), 0.0)))
    s_r = float(np.sqrt(max(np.linalg.eigvalsh(C[3:, 3:]).max(), 0.0)))
    r90 = float(np.percentile(np.linalg.norm(pts, axis=1), 90))
    sigma = s_t + s_r * r90
    if sigma > 0.5 * voxel_size:
        return int(min(max_dilation, np.ceil(2.0 * sigma / voxel_size)))
    return 0


#: the most keys :func:`dilate_keys` makes (160 MB of int64): a scan's coarse voxels grown by its prior's
#: uncertainty beyond this is no scan of a site (a corrupt cloud spread over tens of km, e.g. an ``x``
#: field declared INT16 over float32 bytes), and it fails with this reason instead of running for minutes
MAX_DILATED_KEYS = 20_000_000


class OverlapBudgetError(ValueError):
    """A scan's coarse voxels, dilated by its prior's uncertainty, exceed the work budget."""


def dilate_keys(keys: np.ndarray, n: int, max_keys: int = MAX_DILATED_KEYS) -> np.ndarray:
    """All keys within n cells (Chebyshev distance) of the given ones, sorted and unique.

    The Chebyshev ball is a box, and a box dilation is separable: one pass of 2n+1 shifts along each
    axis in turn (3 (2n+1) shifts, each set made unique once) instead of (2n+1)^3 unions of a growing
    set. Raises :class:`OverlapBudgetError` when the result would hold more than ``max_keys`` keys
    (checked before each pass allocates its shifted copies)."""
    keys = np.unique(np.asarray(keys, np.int64))
    if n <= 0 or len(keys) == 0:
        return keys
    r = np.arange(-n, n + 1)
    out = keys
    for axis in range(3):
        if len(out) * len(r) > max_keys:
            raise OverlapBudgetError(
                f"overlap search over budget: {len(keys)} coarse voxels dilated by {n} cells for the prior's "
                f"uncertainty would make more than {max_keys} keys (a scan spread over "
                "far more space than a site: corrupt coordinates or field types?)"
            )
        # a shift along one axis is an addition to that axis' bit field of the packed key, valid while
        # the field neither over- nor underflows (pack_keys' range check, once per axis)
        col = unpack_keys(out[[0, -1]] if axis == 0 else out)[:, axis]
        pack_keys(np.array([[int(col.min()) - n] * 3, [int(col.max()) + n] * 3]))
        stride = np.int64(1) << np.int64(BITS * (2 - axis))
        out = np.unique((out[:, None] + r[None, :] * stride).ravel())
    return out


def _near(keys: np.ndarray, ref_sorted: np.ndarray, n: int) -> np.ndarray:
    """Mask of ``keys`` with a key of ``ref_sorted`` (sorted, unique) within n cells (Chebyshev)."""
    idx = unpack_keys(keys)
    hit = np.zeros(len(keys), bool)
    r = np.arange(-n, n + 1)
    for o in np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3):
        q = pack_keys(idx + o)
        j = np.minimum(np.searchsorted(ref_sorted, q), len(ref_sorted) - 1)
        hit |= ref_sorted[j] == q
    return hit


def candidate_neighbours(
    new_keys: Iterable[int] | np.ndarray,
    registered: Mapping[int, np.ndarray],
    k: int = 5,
    min_count: int = 1,
    base_keys: np.ndarray | None = None,
    dilation: int = 0,
) -> list[tuple[int, int, float]]:
    """Rank registered scans by shared coarse voxels with the new scan.

    new_keys: voxel keys of the new scan in the project frame (from :func:`scan_keys` with its prior).
    registered: scan index -> its voxel keys (same voxel size, project frame).
    Returns up to ``k`` tuples ``(index, overlap_count, overlap_fraction)``, most shared first;
    overlap_fraction = shared / number of the new scan's keys.  Scans with fewer than ``min_count``
    shared voxels are left out.

    base_keys, dilation: ``new_keys`` is ``base_keys`` (the new scan's keys at its prior, undilated)
    dilated by ``dilation`` cells for the prior's uncertainty.  Then the count and fraction are those
    of the *undilated* voxels that lie within ``dilation`` cells of the registered scan: dividing by
    the dilated set (each voxel grown to up to 7^3 cells) would make a well-overlapping scan with a
    0.5 m prior look like a 2 % neighbour and drop it below any minimum fraction.
    """
    nk = np.unique(
        np.fromiter(new_keys, dtype=np.int64) if not isinstance(new_keys, np.ndarray) else new_keys.astype(np.int64)
    )
    if len(nk) == 0:
        return []
    base = None if base_keys is None or dilation <= 0 else np.unique(np.asarray(base_keys, np.int64))
    out = []
    for idx, keys in registered.items():
        rk = np.asarray(list(keys) if isinstance(keys, (set, frozenset)) else keys, dtype=np.int64)
        common = np.intersect1d(nk, rk, assume_unique=False)
        c = int(common.size)
        if base is not None and c > 0:
            # the registered voxels within reach, grown back by the dilation: which base voxels they reach
            c = int(_near(base, common, dilation).sum())
            if c >= min_count:
                out.append((idx, c, c / len(base)))
            continue
        if c >= min_count:
            out.append((idx, c, c / len(nk)))
    out.sort(key=lambda x: (-x[1], x[0]))
    return out[:k]


#: a footprint tile holds 2**TILE_BITS coarse voxels along each axis (16: 8 m at the 0.5 m overlap voxel)
TILE_BITS = 4


def tiles_of(keys: np.ndarray, bits: int = TILE_BITS) -> np.ndarray:
    """Sorted unique packed keys of the tiles (2**bits coarse voxels per axis) the voxel ``keys`` lie in."""
    keys = np.asarray(keys, np.int64)
    if len(keys) == 0:
        return np.empty(0, np.int64)
    return np.unique(pack_keys(unpack_keys(keys) >> bits))  # >>: floor division, negative indices too


class FootprintIndex:
    """Which scans occupy which tiles of coarse voxels: the spatial index of the overlap ranking.

    ``set(scan, keys)`` (again when the scan's pose changed) and ``remove(scan)`` keep it; ``near(keys)``
    gives, sorted, every scan with a voxel in a tile of ``keys`` - a superset of the scans that share a voxel
    with them (the exact count is :func:`candidate_neighbours`' over those only).  Its cost follows the
    number of tiles of ``keys`` and the scans in them, not the number of scans indexed."""

    def __init__(self, bits: int = TILE_BITS):
        self.bits = int(bits)
        self._tiles: dict[int, set[int]] = {}
        self._of: dict[int, np.ndarray] = {}

    def set(self, scan: int, keys: np.ndarray) -> None:
        self.remove(scan)
        t = tiles_of(keys, self.bits)
        self._of[scan] = t
        for k in t.tolist():
            self._tiles.setdefault(k, set()).add(scan)

    def remove(self, scan: int) -> None:
        for k in self._of.pop(scan, np.empty(0, np.int64)).tolist():
            m = self._tiles[k]
            m.discard(scan)
            if not m:
                del self._tiles[k]

    def near(self, keys: np.ndarray) -> list[int]:
        out: set[int] = set()
        for k in tiles_of(keys, self.bits).tolist():
            out |= self._tiles.get(k, set())
        return sorted(out)

    def __contains__(self, scan) -> bool:
        return scan in self._of

    def __len__(self) -> int:
        return len(self._of)


#: angular reach (deg) of a free-space image bin's nearest return: 0.5 deg bins with the 3 x 3 minimum
#: filter, so the return that sets a bin's range may lie up to two bins (1 deg) from a point's direction
FREESPACE_REACH_DEG = 1.0


def freespace_violations(
    q: np.ndarray, n: np.ndarray | None, rt: np.ndarray, margin_m: float, reach_deg: float = FREESPACE_REACH_DEG
) -> tuple[int, int]:
    """(violations, tested) of the free-space test of points ``q`` (in the frame of the scanner that
    made the image, its origin at 0) with plane normals ``n`` against that scanner's nearest return
    ``rt`` in each point's image bin (inf: no return near that direction, not tested).

    A point violates when it lies more than the margin before the nearest return: that scanner saw
    through it.  The nearest return of a bin is that of a direction up to ``reach_deg`` away; on a
    surface the ray meets at a grazing angle g (between the ray and the plane) a direction that much
    away meets the same plane ``r tan(reach) / tan(g)`` farther or nearer along the ray.  So the margin
    of each point is ``margin_m`` + that length, and a point whose plane contains the ray within the
    reach (g <= reach: a wall in the plane of the scanner, e.g. the inner face of a wall whose doorway
    the scanner stands in, which it sees at 0 deg and so never returns from) is not testable at all:
    at the true pose every such point would be a "violation"."""
    viol, seen = freespace_masks(q, n, rt, margin_m, reach_deg)
    return int(viol.sum()), int(seen.sum())


def freespace_masks(
    q: np.ndarray, n: np.ndarray | None, rt: np.ndarray, margin_m: float, reach_deg: float = FREESPACE_REACH_DEG
) -> tuple[np.ndarray, np.ndarray]:
    """The per-point masks (violates, tested) of :func:`freespace_violations`, for a weighted count."""
    q = np.asarray(q, float)
    r = np.linalg.norm(q, axis=1)
    seen = np.isfinite(rt)
    extra = np.zeros(len(q))
    if n is not None and len(q):
        sin_g = np.abs(np.einsum("ij,ij->i", np.asarray(n, float), q)) / np.maximum(r, 1e-12)
        tan_reach = np.tan(np.radians(reach_deg))
        sin_reach = np.sin(np.radians(reach_deg))
        seen &= sin_g > sin_reach
        cos_g = np.sqrt(np.maximum(1.0 - sin_g**2, 0.0))
        extra = r * tan_reach * cos_g / np.maximum(sin_g, sin_reach)
    viol = seen & (r < rt - margin_m - extra)
    return viol, seen
