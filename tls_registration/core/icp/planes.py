"""The sample / plane model: local planes of voxels, the target's plane levels and k-d tree
(:class:`ReferenceModel`), and the source's samples with normal-space sampling."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .. import parallel
from ..noise import ScanNoise, estimate_noise
from ..voxels import VoxelCloud, pack_keys, reduce, voxel_indices
from .config import ICPConfig
from .freespace import min_range_image


def voxel_planes(
    vc: VoxelCloud, min_points: int, max_planarity: float, parent: bool, spread: bool = False
) -> tuple[np.ndarray, ...]:
    """Centroids and normals of the usable voxels of ``vc`` (voxel size v).

    A voxel is used when it is planar with >= min_points points (own normal), or - with ``parent`` -
    when its parent voxel (2v), or else the 4v or 8v ancestor, is planar with >= min_points points
    and the voxel's centroid lies on that plane (within 3 sigma of its thickness); the normal then
    comes from that ancestor.  A sparse scan has only a few points per fine voxel, too few for a
    stable normal, and a voxel centroid on a plane is a good sample even when it holds a single point.
    Ancestors are merged from the voxel moments (:meth:`VoxelCloud.coarsen`), not from the points.

    The third array is the standard deviation of each centroid along its normal, ``sqrt(lambda_min
    / count)`` with lambda_min the point variance across the plane (the ancestor's for a borrowed
    normal): a single far point at grazing incidence is much noisier than the centroid of a dense
    voxel nearby, and the solver weights (and scales its robust kernel) by it.
    """
    use = vc.planar(min_points, max_planarity)
    normals = vc.normals.copy()
    lam = vc.eigenvalues[:, 0].copy()
    if parent:
        for level in (2, 4, 8):
            todo = ~use
            if not todo.any():
                break
            vp = vc.coarsen(level)
            ti = np.flatnonzero(todo)
            j = vc.parent_rows(level)[ti]  # the row of cell floor(i / level) among vp's keys
            pl = vp.planar(min_points, max_planarity)[j]
            ti, j = ti[pl], j[pl]
            # (rows gathered once each, by index: np.take)
            nj = np.take(vp.normals, j, axis=0)
            lj = vp.eigenvalues[j, 0]
            off = np.abs(
                np.einsum("ij,ij->i", nj, np.take(vc.centroids, ti, axis=0) - np.take(vp.centroids, j, axis=0))
            )
            good = off <= 3.0 * np.sqrt(lj) + 1e-4
            ti = ti[good]
            normals[ti] = nj[good]
            lam[ti] = lj[good]
            use[ti] = True
    sel = np.flatnonzero(use)
    lam_u = np.take(lam, sel)
    sig = np.sqrt(np.maximum(lam_u, (2e-4) ** 2) / np.maximum(np.take(vc.counts, sel), 1))
    c, n = np.take(vc.centroids, sel, axis=0), np.take(normals, sel, axis=0)  # (contiguous)
    if spread:
        return c, n, sig, np.sqrt(np.maximum(lam_u, 0.0))
    return c, n, sig


@dataclass
class PlaneLevel:
    """One level of the target's planes (fine or coarse voxel size), in the target frame."""

    voxel_size: float
    centroids: np.ndarray  # (n, 3) plane centroids
    normals: np.ndarray  # (n, 3) unit normals, oriented towards the scanner
    tree: cKDTree  # k-d tree on the centroids
    sigmas: np.ndarray | None = None  # (n,) each centroid's sigma along its normal (m)
    spreads: np.ndarray | None = None  # (n,) each plane's own thickness sqrt(lambda_min) (m)

    @classmethod
    def build(cls, vc: VoxelCloud, min_points: int, max_planarity: float, parent: bool) -> PlaneLevel:
        """The planes of ``vc`` (:func:`voxel_planes`) with their k-d tree (no thicknesses)."""
        c, n, sg = voxel_planes(vc, min_points, max_planarity, parent)
        return cls(vc.voxel_size, c, n, kdtree(c), sg)


def kdtree(c: np.ndarray) -> cKDTree:
    """The plane centroids' k-d tree (32 points a leaf, no shrunk node boxes: less build time
    for the same query time on the ICP's look-ups; the same nearest neighbours)."""
    return cKDTree(c, leafsize=32, balanced_tree=False, compact_nodes=False)


@dataclass
class ReferenceModel:
    """The registered target scan as local planes (fine and coarse level) in its own frame.

    keys: voxel keys (fine voxel size) of all target points - for overlap bookkeeping.
    sensor_origin: scanner position in this frame (None: a merged map, no free-space test).
    min_range_image: (720*360,) nearest return per 0.5 deg direction bin seen from sensor_origin.
    """

    voxel_size: float
    fine: PlaneLevel
    coarse: PlaneLevel | None
    keys: np.ndarray
    sensor_origin: np.ndarray | None
    min_range_image: np.ndarray | None
    n_points: int = 0
    noise: ScanNoise | None = None  # the target scan's measured noise (core/noise.py)

    @classmethod
    def build(
        cls,
        points: np.ndarray,
        voxel_size: float = 0.05,
        sensor_origin=(0.0, 0.0, 0.0),
        coarse_factor: float = 4.0,
        min_points: int = 4,
        max_planarity: float = 0.04,
        config: ICPConfig | None = None,
    ) -> ReferenceModel:
        """Build from the target's points (its own frame).  With ``config`` its voxel size, coarse
        factor and plane thresholds override the keyword values."""
        if config is not None:
            voxel_size = config.voxel_size
        pts = np.asarray(points, dtype=np.float64)
        vp = np.zeros(3) if sensor_origin is None else np.asarray(sensor_origin, float)
        return cls.from_voxels(
            reduce(pts, voxel_size, viewpoint=vp),
            sensor_origin=sensor_origin,
            coarse_factor=coarse_factor,
            min_points=min_points,
            max_planarity=max_planarity,
            config=config,
            free_space_points=pts,
        )

    @classmethod
    def from_voxels(
        cls,
        vc: VoxelCloud,
        sensor_origin=(0.0, 0.0, 0.0),
        coarse_factor: float = 4.0,
        min_points: int = 4,
        max_planarity: float = 0.04,
        config: ICPConfig | None = None,
        free_space_points: np.ndarray | None = None,
    ) -> ReferenceModel:
        """Build from the target's voxel-reduced scan (what ``/tls/scans`` carries).  The free-space
        image is made from ``free_space_points`` if given, else from the voxel centroids."""
        if config is not None:
            coarse_factor = config.coarse_factor
            min_points, max_planarity = config.min_target_points, config.max_planarity
        voxel_size = vc.voxel_size
        origin = None if sensor_origin is None else np.asarray(sensor_origin, float)
        pts = vc.centroids if free_space_points is None else free_space_points
        # the free-space image (a pass over all target points) on the second core while this one
        # makes the planes
        img = None if origin is None else parallel.submit(min_range_image, pts, origin)
        c, n, sg, sp = voxel_planes(vc, min_points, max_planarity, True, spread=True)
        # the fine level's k-d tree on the pool while this thread makes the coarse level
        tree = parallel.submit(kdtree, c)
        coarse = None
        if coarse_factor and coarse_factor > 0:
            coarse = PlaneLevel.build(
                vc.coarsen(int(round(coarse_factor))), min_points, max(max_planarity, 0.06), parent=False
            )
        fine = PlaneLevel(vc.voxel_size, c, n, tree.result(), sg, sp)
        img = None if img is None else img.result()
        noise = estimate_noise(vc) if config is not None and config.noise_m is None else None
        vc.drop_coarser()
        return cls(float(voxel_size), fine, coarse, vc.keys, origin, img, int(vc.counts.sum()), noise)


#: the grazing-angle floor of the area weight (sin 6 deg): a voxel at a shallower angle counts as at 6 deg
MIN_SIN_GRAZING = 0.1


def area_weights(vc: VoxelCloud, c: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The surface area the returns of each usable voxel of ``vc`` stand for (centroids ``c``, normals
    ``n`` of :func:`voxel_planes`, in the scanner's frame), relative units.

    A scanner samples a surface at range r and grazing angle g with a spacing of about ``r dtheta /
    sqrt(sin g)`` (dtheta its angular step): near surfaces fill every voxel with many returns, far ones
    leave most voxels empty and hold one return in the others.  Each voxel's returns stand for the area
    they were shot at, ``count r^2 dtheta^2 / sin g``; dtheta is the same for every voxel of one scan and
    cancels in a fraction, so the weight is ``count r^2 / max(sin g, MIN_SIN_GRAZING)`` (the floor
    bounds the weight of a voxel seen at a grazing angle, whose normal is least certain)."""
    if len(c) == 0:
        return np.zeros(0)
    rows = np.clip(np.searchsorted(vc.keys, pack_keys(voxel_indices(c, vc.voxel_size))), 0, len(vc.keys) - 1)
    counts = np.asarray(vc.counts, float)[rows]
    r = np.linalg.norm(c, axis=1)
    sin_g = np.abs(np.einsum("ij,ij->i", n, c)) / np.maximum(r, 1e-12)
    return counts * r**2 / np.maximum(sin_g, MIN_SIN_GRAZING)


@dataclass
class Samples:
    """The source samples (the centroids of its usable voxels), in the source frame."""

    p: np.ndarray  # (n, 3) source-frame sample positions
    n: np.ndarray  # (n, 3) source-frame normals
    s: np.ndarray | None = None  # (n,) sigma of each sample along its normal (m)
    spread: np.ndarray | None = None  # (n,) the sample plane's own thickness sqrt(lambda_min) (m)
    area: np.ndarray | None = None  # (n,) the surface area each sample's returns stand for (area_weights)
    nn: dict = field(default_factory=dict, repr=False)  # id(plane level) -> its NearestCache


def source_samples(vc: VoxelCloud, min_points: int, max_planarity: float, max_n: int, rng, parent: bool) -> Samples:
    """The samples of a source cloud: its usable voxels (:func:`voxel_planes`), at most ``max_n`` of them
    by normal-space sampling (:func:`normal_space_sample`, drawing from ``rng``), each with the surface
    area it stands for (:func:`area_weights`: the overlap test counts area as well as voxels)."""
    c, n, sg, sp = voxel_planes(vc, min_points, max_planarity, parent, spread=True)
    if max_n and len(c) > max_n:
        idx = normal_space_sample(n, max_n, rng)
        c, n, sg, sp = c[idx], n[idx], sg[idx], sp[idx]
    return Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg, spread=sp, area=area_weights(vc, c, n))


def coarse_source_planes(vc_coarse: VoxelCloud, cfg: ICPConfig) -> tuple[np.ndarray, ...]:
    """(centroids, normals, sigmas) of the coarse stage's source samples at the coarse level: own
    normals only (no ancestors above a coarse voxel) and a planarity of at least 0.06 (a coarse voxel
    spans more of a surface's curvature)."""
    return voxel_planes(vc_coarse, cfg.min_source_points, max(cfg.max_source_planarity, 0.06), False)


def normal_space_sample(n: np.ndarray, max_n: int, rng) -> np.ndarray:
    """Normal-space sampling (Rusinkiewicz & Levoy 2001): the samples are shared equally between
    normal-direction buckets (12 azimuth x 6 elevation sectors of the unit sphere), so that the few
    planes that fix a weak direction (the far walls of a hall, the end walls of a corridor) are not
    drowned by the floor and the ceiling. Sorted indices; deterministic for the rng."""
    az = np.arctan2(n[:, 1], n[:, 0])
    el = np.arcsin(np.clip(n[:, 2], -1.0, 1.0))
    b = np.clip(((az + np.pi) / (2 * np.pi) * 12).astype(int), 0, 11) * 6 + np.clip(
        ((el + np.pi / 2) / np.pi * 6).astype(int), 0, 5
    )
    order = np.argsort(b, kind="stable")
    counts = np.bincount(b, minlength=72)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    # water-filling: every bucket gets min(its size, level); the level uses up max_n
    sizes = np.sort(counts[counts > 0])
    left, k_left, level = max_n, len(sizes), 0
    for sz in sizes:
        share = left / k_left
        if sz <= share:
            left -= sz
            k_left -= 1
        else:
            level = int(share)
            break
    else:
        level = int(sizes[-1])
    out = []
    for k in np.flatnonzero(counts):
        members = order[starts[k] : starts[k] + counts[k]]
        if counts[k] <= level:
            out.append(members)
        else:
            out.append(rng.choice(members, level, replace=False))
    return np.sort(np.concatenate(out))
