"""Pairwise fine registration (the guide's 5.4): robust point-to-plane ICP on voxel-reduced scans,
with a realistic covariance, per-DOF determinability and failure tests that say why.

Method
------
*Target* (:class:`ReferenceModel`): the already registered scan A, in its own frame, reduced to
voxels; every voxel with enough points that is planar (surface variation <= ``max_planarity``)
becomes a local plane (centroid, normal), stored in a ``cKDTree``.  A second, coarser level
(``coarse_factor`` x voxel) serves the coarse stage.  The scanner origin (default: the frame origin)
and a spherical min-range image are kept for the free-space test.

*Source*: scan B reduced at the same voxel size; the centroids of its planar-enough voxels are the
samples (at most ``max_samples``, a random subset).  A voxel centroid averages the range noise of its
points, so few samples still give sub-millimetre registrations.

*Solver*: Gauss-Newton on the point-to-plane residual ``r = n . (R p + t - c)``, linearised directly
in the project's parent-frame convention (``R <- Exp(dphi) R, t <- t + dt``, see
:mod:`tls_registration.core.transforms`): ``dr/ddt = n``, ``dr/ddphi = (R p) x n``.  Weights are the
Geman-McClure kernel ``w = (k^2 / (k^2 + r^2))^2`` with ``k = kernel_sigmas x 1.4826 MAD(r)`` (never
below half the noise level); the kernel starts wide and shrinks at most by half per iteration.  Every
match carries its own noise along the normal (the spread of the voxel's points across the plane over
their count, an ancestor's for a borrowed normal): matches noisier than the median are scaled to the
median noise before the kernel and weighted by 1/sigma^2, so far, sparse samples - often the only ones
that fix a weak direction, like a corridor's end walls - are down-weighted but never discarded as
outliers.  Correspondences are the nearest plane centroid within a distance that shrinks from
``max_correspondence_distance`` towards ``1.5 x voxel`` + a few kernel scales, and whose normal agrees
with the sample's normal (cos >= ``normal_cos_min``; normals are oriented towards their scanner, so the
far face of a thin wall is no match).  Support rule: along a translation direction that fewer than
``min_support_solve`` matched planes face, the solver does not move (with a prior covariance, the prior
enters there and the result says so); fewer than ``min_support`` makes the direction weak in the
report.  A tiny Levenberg damping keeps undetermined directions (a flat floor's x, y, yaw) at their
start values.  Two stages: coarse (voxel x ``coarse_factor``, wide distance) then fine.  Nearest planes are kept between iterations
and re-queried only for the samples that moved more than their margin to the second-nearest plane
(:class:`_NearestCache`: the same correspondences as a fresh k-d tree query).

Covariance
----------
``covariance_model`` selects one of two models; both start from the textbook ``s0^2 H^-1`` with
``H = J^T W J`` at the solution and ``s0^2 = sum(w r^2) / (sum(w) - 6)`` the a-posteriori variance of
unit weight, and neither changes the solution.

``surface_bias`` (default) and ``inflation``, below; measured with bench/adjustment_nees.py (two_rooms,
small_interior, courtyard, corridor at 80k points, seeds 1 and 2; docs/BENCHMARKS.md) with the current
code (the rotation Jacobian fixed, the incidence of the surface-bias offsets, the prealignment fed back
less each scan's own inclination): mean pair NEES/dof of ``surface_bias`` 0.52-1.31 per campaign
(0.79 over all), of ``inflation`` 0.05-0.22; the registrations' variance component in the adjustment
0.33-0.91 and 0.06-0.61; the adjustment's global test passed in 5 and 1 of 8; mean pose NEES/dof 1.58
and 0.58 over all (the issue's band [0.5, 2]; their own 95 % range [0.73, 1.34]: too narrow and too
wide), each campaign inside its own range in 4 and 5 of 8 (``surface_bias``: two_rooms_s1 and the two
courtyards too narrow - a bridge pair with what the filters left of moving objects, and the
courtyards' tilt, whose inclinations share the filter's accelerometer bias - small_interior_s2 too
wide).

``inflation``: ``C = f s0^2 H^-1``, ``f = n / n_eff`` with n_eff the number of cells of edge
``correlation_length`` (0.5 m at 5 cm voxels) holding a correspondence (the "effective number of
observations").  f is 13-30 on the campaigns: C is 3-20 x too wide (in variance) in every direction.

``surface_bias``: ``C = s0^2 H^-1 + C_bias``.  The textbook term is right for the random part of the
error (Monte Carlo over noise draws of one pair with a fixed voxel grid: spread 1-1.5 x its sigma).
What it misses is a systematic error the residuals do not show: a voxel centroid is offset from its
surface along the normal where the voxel faces cut the range noise (floors and ceilings of a levelled
scanner always run parallel to the z faces), coherently over a surface patch, and the fit absorbs it
into the pose.  Measured on two_rooms pairs: noise-free scans register to 0.01 mm; with noise the
error of a pair repeats over noise draws (up to 3 mdeg of roll from the ceiling) and changes sign
when the grid is shifted, with a spread 1.5-3 x the textbook sigma.  ``C_bias``
(:func:`surface_bias_covariance`) gives every surface patch (``bias_patches=strips``: a strip of one
plane along which the plane's level in the voxel grid is constant - a wall's full height - of width
at least ``correlation_length`` across it, per signed normal direction) an offset of RMS
``sigma_n sqrt(2 I sigma_n / v)`` (truncated-normal mean over a uniform grid position, ``I = 0.320``, sigma_n = ``noise_m``: 0.32 mm at 5 cm voxels and 2 mm
noise; patches as large as the surface stays at one distance from the grid: a levelled floor is one)
and propagates it through the normal equations, ``sigma_b^2 H^-1 (sum_s a_s a_s^T) H^-1``
with ``a_s = sum_(i in s) w_i J_i``.  No constant is fitted to a benchmark.  What it does not model:
offsets of curved or edged patches (trunks, poles, box corners: up to several mm on a few dozen
samples), which make the heavy tail of the pair NEES (docs/BENCHMARKS.md).

Measured with bench/adjustment_nees.py (two_rooms, small_interior, courtyard, corridor at 80k points;
the model chosen on seeds 1, 2 and checked on seeds 3, 4), ``inflation`` -> ``surface_bias`` (strips):
mean pair NEES/dof 0.12-0.69 -> 0.76-1.73 on the rooms and the courtyard (in [0.5, 2] in 12 of 12
against 2), 1.6-11.3 -> 2.1-13.5 on the corridors; mean pose NEES/dof in [0.5, 2] in 8 of 16 campaigns
against 5; variance factor 0.11-0.36 -> 0.44-0.84 (rooms, courtyard), global test passed in 6 of
16 against 3.  Per direction (the error on
the eigenvectors of C, mean share of the chi-square, 1 if honest) ``inflation`` gives 0.02-0.23 in
translation, 0.1-0.75 in roll / pitch and 0.35-1.4 in yaw on the rooms and the courtyard (seeds 3, 4);
``surface_bias`` is about right in horizontal translation and roll / pitch, still too wide in z (the
floor is one patch), and too narrow along yaw-like directions (a rotation about a point away from the
scanner, mixed with the lateral translation): their mean share of the chi-square is 2-5.6 instead of 1
on the rooms and the courtyard, 7-73 on the corridors.  (All figures of this paragraph were measured
with a wrong rotation Jacobian, since fixed: ``q x n``, a turn about the target origin, instead of
``(q - t) x n = (R p) x n``, a turn about the source origin as ``boxplus`` applies it; H and C then
belonged to the parameters ``(dt - dphi x t, dphi)``, and every stated covariance put the rotation's
uncertainty into the wrong translation by the baseline |t|.  That was the "systematic y-yaw error" of
the corridors: corridor_s1 0->1 (7 m baseline) had pair NEES/dof 19.3 with the inflated covariance and
197 with the textbook one, 0.36 and 3.7 after the fix.  After it, on seeds 1, 2 of the four
campaigns: mean pair NEES/dof of the textbook covariance 1.4-3.3 (was 3.6-126), of ``surface_bias``
0.38-0.98 (was 0.76-12.0), of ``inflation`` 0.05-0.33 (was 0.14-9.0): bench/adjustment_nees.py,
docs/BENCHMARKS.md.)  It became the default once two things the pipeline decides on the stated
sigmas no longer failed at its smaller sigmas: (1) along a *weakly determined* direction (see
Determinability) the surface-bias term, an average over the many patches that face a direction, does
not hold - a few patches or a short lever fix it - and large_hall 0->1 was 82 mdeg off in yaw at 24
mdeg stated; there C is raised to the correlation-inflated textbook covariance (:func:`_raise_along`:
100 mdeg); (2) the relative priors, whose roll and pitch were over-confident while the prealignment
took the adjusted tilt back as an independent measurement (core/prealignment.py
``registered_tilt_feedback``), rejected correct registrations in the prior's chi-square test
(corridor_s1 1->2, 143 mm / 16 mdeg roll from the prior: 2 of 9 scans placed).  With both: large_hall
22.2 -> 0.69 mm RMS, corridor_s1 9 of 9 (bench/run_campaigns.py, bench/adjustment_nees.py).  The weak-direction
floor ``weak_min_sigma_m``, set on the inflated sigmas, is applied to the correlation-inflated
textbook covariance whichever model states C (:func:`_determinability`: a corridor's axis held to
0.3 mm by its end walls is still its weakest direction, 2.5 x the median by the information shape).
The GNSS-datum test of test_enu_frame and data snooping on the courtyards (which removed the honest
1->2 for the over-confident yaw of 1->3), which had also kept it from being the default, came from
the wrong Jacobian: they pass / remove nothing now.  Still too narrow with it: a bridge pair whose
error is mostly what the filters left of moving objects and mixed pixels (two_rooms_s1 0->1: 0.65 mm
off at 0.16 mm stated, and every pose after it).

Both models add ``C_edge`` (:func:`edge_covariance`): a correspondence whose source and target normals
differ by theta (two faces of an edge or corner in one voxel) is ambiguous by ``(v / 2) sin(theta)``
along the normal, independently of the others and of the point count; negligible where many planes
fix a direction, it is what a direction faced only by a couple of such voxels is worth (large_hall
1->3: two corner voxels 17 deg apart fix y; sigma there 3.8 mm -> 15 mm, the solution is 13 mm off).

C is 6x6 in the order (x, y, z, rx, ry, rz), metres and radians, in the TARGET frame, in the
parent-frame perturbation convention of ``transforms.py``, for ``T_target_source``.  ``inflation``
reports f, or for ``surface_bias`` ``tr(C_t) / tr(C_t textbook)`` of the translation block.

Determinability
---------------
From the marginal covariance blocks (Schur complements of H, i.e. each block with the other block's
parameters free): eigen-decomposition of the 3x3 translation block and of the 3x3 rotation block.
Rotation sigmas are scaled to a metric displacement by the lever arm L (RMS distance of the matched
samples from their centroid).  A direction is *weakly determined* when its metric sigma exceeds
``weak_ratio`` x the lower median of all six metric sigmas (and ``weak_min_sigma_m``).  The
information eigenvalues and condition number are those of the scaled information matrix
(rotations in metres of arc at L).

Failure tests (``reasons`` in plain words with numbers)
-------------------------------------------------------
rejected: too few correspondences; overlap fraction (matched / all source samples) below
``min_overlap``; RMS above the largest of ``max_rms_factor`` x ``noise_m``, the thickness a voxel may
have as a plane (``voxel_size x sqrt(max_planarity / 6)``: 20 mm at 0.25 m) and the RMS thickness of
the matched planes themselves (what it is at the true pose, see :func:`_expected_rms`: 33 mm on a
courtyard pair at 0.25 m voxels whose RMS at the truth is 21 mm); no convergence; free-space violation
(more than ``max_freespace_fraction`` of the matched source samples lie where the target scanner saw
through, i.e. closer to the target origin than the target's nearest return in that direction, by
``freespace_margin_m``).  flagged (accepted, but check): disagreement with the prior (chi-square,
6 dof, on ``delta(T, T_init)`` with ``prior_cov + C``); a jump when re-run from perturbed starts
(``perturb_check``); weakly determined directions.
"""
from __future__ import annotations

import threading
import time
from concurrent.futures import Future
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from . import parallel
from .config import check_choice, load_section, section_dict
from .config_ranges import ICP_RANGES
from .transforms import boxplus, delta
from .voxels import PRESETS, VoxelCloud, reduce, voxel_keys

__all__ = ["ICPConfig", "ReferenceModel", "RegistrationResult", "register", "register_pair", "CHI2_6DOF_999"]

CHI2_6DOF_999 = 22.4577  # chi-square 6 dof, p = 0.999


@dataclass
class ICPConfig:
    """Settings of :func:`register`.  Defaults are the small interior preset (5 cm voxels);
    :meth:`preset` scales every length with the Table 2 voxel size.

    voxel_size: fine voxel (m) of source samples and target planes.
    coarse_factor: coarse stage voxel = coarse_factor x voxel_size (0 = no coarse stage).
    coarse_max_distance: first correspondence distance of the coarse stage (m) - must exceed the
        expected start error (translation + rotation x range).
    coarse_iterations, max_iterations: Gauss-Newton iterations per stage.
    max_correspondence_distance: first correspondence distance of the fine stage (m).
    noise_m: 1-sigma range noise of the scanner (m); reference for the RMS test and kernel floor.
    max_samples: source samples used (random subset of the planar source voxels).
    min_target_points, max_planarity: a target voxel becomes a plane with >= this many points and
        surface variation <= this.  min_source_points, max_source_planarity: same for samples.
    normal_cos_min: minimum cos between the (scanner-oriented) sample and plane normals of a
        correspondence; opposite normals (the far face of a thin wall) never match.
    kernel_sigmas: Geman-McClure scale in robust sigmas (1.4826 MAD).
    tol_translation_m, tol_rotation_rad: convergence when a step is below both.
    correlation_length: cell edge (m): ``inflation`` counts the cells holding a correspondence as the
        effective number of observations; ``surface_bias`` takes the centroid offsets within one cell
        (and normal direction) as common (0.5 m = 10 voxels at 5 cm).
    min_correspondences, min_overlap, max_rms_factor, max_freespace_fraction, freespace_margin_m,
        prior_chi2: failure thresholds (see module docstring).
    prior_reject: a result that disagrees with the prior beyond its covariance is rejected (True:
        the prior's covariance is honest, so the ICP slid into a wrong minimum) or only flagged.
    prior_in_solution: with a ``prior_cov``, the prior enters the Gauss-Newton and the covariance as
        an observation (a direction the data do not determine keeps the prior and its sigma).
    min_support: a translation direction determined by fewer matched planes facing it
        (``|n.u| >= 0.5``) is reported as weakly determined (e.g. one corridor end wall).
    min_support_solve: with fewer than this many, the solver does not move along that direction
        at all (it keeps the start / the prior) and the data give it no information.
    perturb_check, perturb_translation_m, perturb_rotation_deg, perturb_runs: re-run test.
    weak_ratio, weak_min_sigma_m: weak-direction test: the ratio on the textbook (information) shape,
        the floor (0.5 mm at 5 cm voxels) on the correlation-inflated textbook sigma (the ``inflation``
        model's, whichever model states the covariance: what counts as weak does not change with it).
    covariance_model: ``surface_bias`` (default: textbook + the derived surface-bias term,
        :func:`surface_bias_covariance`, raised to the inflated one along weak directions: the honest
        one on the simulated campaigns, see the module docstring) or ``inflation`` (``n / n_eff`` x the
        textbook covariance, n_eff = cells of ``correlation_length`` holding a correspondence; 3-20 x
        too wide); see docs/BENCHMARKS.md for what each gives.  Neither changes a solution.
    bias_patches: the surface-bias term's patches (a common offset each): ``strips`` (default: a
        strip of the surface along which its level in the voxel grid is constant, e.g. a wall's
        full height) or ``cells`` (the former cubes of edge >= ``correlation_length``, for comparison).
    seed: random seed of the sample subset and the perturbations.
    """

    voxel_size: float = 0.05
    coarse_factor: float = 4.0
    coarse_max_distance: float = 1.5
    coarse_iterations: int = 25
    max_iterations: int = 25
    max_correspondence_distance: float = 0.2
    noise_m: float = 0.002
    max_samples: int = 20000
    min_target_points: int = 4
    max_planarity: float = 0.04
    min_source_points: int = 4
    max_source_planarity: float = 0.04
    normal_cos_min: float = 0.8
    kernel_sigmas: float = 3.0
    tol_translation_m: float = 5e-5
    tol_rotation_rad: float = 5e-6
    correlation_length: float = 0.5
    min_correspondences: int = 100
    min_overlap: float = 0.1
    max_rms_factor: float = 3.0
    max_freespace_fraction: float = 0.05
    freespace_margin_m: float = 0.15
    prior_chi2: float = CHI2_6DOF_999
    prior_reject: bool = True
    prior_in_solution: bool = True
    min_support: int = 30
    min_support_solve: int = 10
    perturb_check: bool = False
    perturb_translation_m: float = 0.03
    perturb_rotation_deg: float = 0.5
    perturb_runs: int = 2
    weak_ratio: float = 2.5
    weak_min_sigma_m: float = 0.0005
    covariance_model: str = "surface_bias"
    bias_patches: str = "strips"
    seed: int = 0

    @classmethod
    def preset(cls, name: str, **overrides) -> "ICPConfig":
        """Config for a Table 2 scene preset; every length scales with the voxel size."""
        v = PRESETS[name]
        s = v / 0.05
        base = cls()
        cfg = cls(voxel_size=v, coarse_max_distance=base.coarse_max_distance * s,
                  max_correspondence_distance=base.max_correspondence_distance * s,
                  noise_m=base.noise_m * (1.0 if s <= 2 else 1.5),
                  correlation_length=base.correlation_length * s,
                  freespace_margin_m=base.freespace_margin_m * s,
                  perturb_translation_m=base.perturb_translation_m * s,
                  weak_min_sigma_m=base.weak_min_sigma_m * s)
        for k, val in overrides.items():
            setattr(cfg, k, val)
        return cfg

    @classmethod
    def from_dict(cls, d: dict | None) -> "ICPConfig":
        """From a dict (e.g. YAML); an optional ``preset`` key selects the base preset. Unknown keys,
        wrong types and values out of range raise :class:`~tls_registration.core.config.ConfigError`."""
        d = section_dict(d, "icp")
        name = d.pop("preset", None)
        if name:
            check_choice("icp.preset", name, tuple(PRESETS))
        return load_section(cls, d, "icp", base=cls.preset(name) if name else None, rules=ICP_RANGES,
                            extra_keys=("preset",))

    def to_dict(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------------------------------
# target model


def _planes(vc: VoxelCloud, min_points: int, max_planarity: float,
            parent: bool, spread: bool = False) -> tuple[np.ndarray, ...]:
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
            j = vc.parent_rows(level)[ti]     # the row of cell floor(i / level) among vp's keys
            pl = vp.planar(min_points, max_planarity)[j]
            ti, j = ti[pl], j[pl]
            # (rows gathered once each, by index: np.take)
            nj = np.take(vp.normals, j, axis=0)
            lj = vp.eigenvalues[j, 0]
            off = np.abs(np.einsum("ij,ij->i", nj, np.take(vc.centroids, ti, axis=0) - np.take(vp.centroids, j, axis=0)))
            good = off <= 3.0 * np.sqrt(lj) + 1e-4
            ti = ti[good]
            normals[ti] = nj[good]
            lam[ti] = lj[good]
            use[ti] = True
    sel = np.flatnonzero(use)
    lam_u = np.take(lam, sel)
    sig = np.sqrt(np.maximum(lam_u, (2e-4) ** 2) / np.maximum(np.take(vc.counts, sel), 1))
    c, n = np.take(vc.centroids, sel, axis=0), np.take(normals, sel, axis=0)      # (contiguous)
    if spread:
        return c, n, sig, np.sqrt(np.maximum(lam_u, 0.0))
    return c, n, sig


@dataclass
class _PlaneLevel:
    voxel_size: float
    centroids: np.ndarray
    normals: np.ndarray
    tree: cKDTree
    sigmas: np.ndarray | None = None
    spreads: np.ndarray | None = None   # (n,) each plane's own thickness sqrt(lambda_min) (m)

    @classmethod
    def build(cls, vc: VoxelCloud, min_points: int, max_planarity: float, parent: bool) -> "_PlaneLevel":
        c, n, sg = _planes(vc, min_points, max_planarity, parent)
        return cls(vc.voxel_size, c, n, _kdtree(c), sg)


def _kdtree(c: np.ndarray) -> cKDTree:
    """The plane centroids' k-d tree (32 points a leaf, no shrunk node boxes: a third less build time
    for the same query time on the ICP's look-ups; the same nearest neighbours)."""
    return cKDTree(c, leafsize=32, balanced_tree=False, compact_nodes=False)


_AZ_BINS, _EL_BINS = 720, 360   # 0.5 deg spherical bins of the free-space image


def _sph_bins(p: np.ndarray, origin: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Direction bin and range of every row of ``p`` seen from ``origin`` (default 0), column by
    column (contiguous copies; ``sqrt(x^2 + y^2 + z^2)`` is ``np.linalg.norm(axis=1)``, bit for bit,
    at a third of its cost; the steps in place, in the order of the plain expressions)."""
    if origin is None or not np.any(origin):
        x, y, z = (np.array(p[:, i], dtype=np.float64) for i in range(3))     # (c - 0 = c)
    else:
        x, y, z = (p[:, i] - origin[i] for i in range(3))
    r = x * x
    r += y * y
    r += z * z
    np.sqrt(r, out=r)
    az = np.arctan2(y, x)
    np.maximum(r, 1e-12, out=x)
    np.divide(z, x, out=z)
    np.clip(z, -1, 1, out=z)
    el = np.arcsin(z, out=z)
    az += np.pi                      # ia = clip(int((az + pi) / (2 pi) * AZ), 0, AZ - 1)
    az /= 2 * np.pi
    az *= _AZ_BINS
    ia = az.astype(np.int64)
    np.clip(ia, 0, _AZ_BINS - 1, out=ia)
    el += np.pi / 2                  # ie = clip(int((el + pi / 2) / pi * EL), 0, EL - 1)
    el /= np.pi
    el *= _EL_BINS
    ie = el.astype(np.int64)
    np.clip(ie, 0, _EL_BINS - 1, out=ie)
    ia *= _EL_BINS
    ia += ie
    return ia, r


@dataclass
class ReferenceModel:
    """The registered target scan as local planes (fine and coarse level) in its own frame.

    keys: voxel keys (fine voxel size) of all target points - for overlap bookkeeping.
    sensor_origin: scanner position in this frame (None: a merged map, no free-space test).
    min_range_image: (720*360,) nearest return per 0.5 deg direction bin seen from sensor_origin.
    """

    voxel_size: float
    fine: _PlaneLevel
    coarse: _PlaneLevel | None
    keys: np.ndarray
    sensor_origin: np.ndarray | None
    min_range_image: np.ndarray | None
    n_points: int = 0

    @classmethod
    def build(cls, points: np.ndarray, voxel_size: float = 0.05, sensor_origin=(0.0, 0.0, 0.0),
              coarse_factor: float = 4.0, min_points: int = 4, max_planarity: float = 0.04,
              config: ICPConfig | None = None) -> "ReferenceModel":
        """Build from the target's points (its own frame).  With ``config`` its voxel size, coarse
        factor and plane thresholds override the keyword values."""
        if config is not None:
            voxel_size = config.voxel_size
        pts = np.asarray(points, dtype=np.float64)
        vp = np.zeros(3) if sensor_origin is None else np.asarray(sensor_origin, float)
        return cls.from_voxels(reduce(pts, voxel_size, viewpoint=vp), sensor_origin=sensor_origin, coarse_factor=coarse_factor,
                               min_points=min_points, max_planarity=max_planarity, config=config,
                               free_space_points=pts)

    @classmethod
    def from_voxels(cls, vc: VoxelCloud, sensor_origin=(0.0, 0.0, 0.0), coarse_factor: float = 4.0,
                    min_points: int = 4, max_planarity: float = 0.04, config: ICPConfig | None = None,
                    free_space_points: np.ndarray | None = None) -> "ReferenceModel":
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
        img = None if origin is None else parallel.submit(_min_range_image, pts, origin)
        c, n, sg, sp = _planes(vc, min_points, max_planarity, True, spread=True)
        # the fine level's k-d tree on the pool while this thread makes the coarse level
        tree = parallel.submit(_kdtree, c)
        coarse = None
        if coarse_factor and coarse_factor > 0:
            coarse = _PlaneLevel.build(vc.coarsen(int(round(coarse_factor))), min_points,
                                       max(max_planarity, 0.06), parent=False)
        fine = _PlaneLevel(vc.voxel_size, c, n, tree.result(), sg, sp)
        img = None if img is None else img.result()
        vc.drop_coarser()
        return cls(float(voxel_size), fine, coarse, vc.keys, origin, img, int(vc.counts.sum()))


def _min_range_image(pts: np.ndarray, origin: np.ndarray, block: int = 1 << 15) -> np.ndarray:
    """(720*360,) nearest return per 0.5 deg direction bin of ``pts`` seen from ``origin`` (in blocks
    of points: cache-sized temporaries; a minimum does not depend on the order)."""
    img = np.full(_AZ_BINS * _EL_BINS, np.inf)
    for a in range(0, len(pts), block):
        b, r = _sph_bins(pts[a:a + block], origin)
        np.minimum.at(img, b, r)
    # nearest return over the 3x3 neighbouring bins (azimuth wraps): a sparse target and
    # grazing incidence must not make a source point look as if it were in free space
    return _min3x3(img.reshape(_AZ_BINS, _EL_BINS)).ravel()


def _min3x3(a: np.ndarray) -> np.ndarray:
    """``scipy.ndimage.minimum_filter(a, size=3, mode=("wrap", "nearest"))`` (exactly: a minimum is
    exact) as two separable passes of shifted minima, at a quarter of its cost."""
    m = np.minimum(a, np.roll(a, 1, axis=0))
    np.minimum(m, np.roll(a, -1, axis=0), out=m)
    out = m.copy()
    np.minimum(out[:, 1:], m[:, :-1], out=out[:, 1:])
    np.minimum(out[:, :-1], m[:, 1:], out=out[:, :-1])
    return out


# --------------------------------------------------------------------------------------------
# result


@dataclass
class RegistrationResult:
    """Outcome of :func:`register`.

    T: 4x4 ``T_target_source`` (x_target = T x_source).  covariance: 6x6 (x, y, z, rx, ry, rz; m, rad)
    parent-frame perturbation in the target frame.  status: 'accepted' | 'flagged' | 'rejected'
    (accepted is False only for 'rejected').  reasons: plain-words findings with numbers.
    overlap_fraction: matched / all source samples.  rms_m: RMS point-to-plane residual of the
    matched samples (voxel centroids).  information_eigenvalues: of the scaled information matrix
    (1/m^2, rotations as arc at lever_arm_m).  weak_directions: dicts with axis, kind, sigma (m or
    rad), sigma_metric_m, text.  sigmas: sqrt(diag(covariance)).
    """

    T: np.ndarray
    covariance: np.ndarray
    accepted: bool
    status: str
    reasons: list[str] = field(default_factory=list)
    overlap_fraction: float = 0.0
    n_correspondences: int = 0
    n_samples: int = 0
    rms_m: float = float("nan")
    iterations: int = 0
    converged: bool = False
    information_eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(6))
    weak_directions: list[dict] = field(default_factory=list)
    condition_number: float = float("inf")
    lever_arm_m: float = 0.0
    inflation: float = 1.0
    covariance_textbook: np.ndarray | None = None
    covariance_variants: dict | None = None
    freespace_fraction: float = float("nan")
    prior_chi2: float | None = None
    perturb_jumps: list[dict] = field(default_factory=list)
    time_s: float = 0.0

    @property
    def sigmas(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def summary(self) -> str:
        s = self.sigmas
        return (f"{self.status}: overlap {self.overlap_fraction:.0%}, {self.n_correspondences} corr, "
                f"rms {self.rms_m * 1e3:.2f} mm, sigma t ({s[0]*1e3:.2f}, {s[1]*1e3:.2f}, {s[2]*1e3:.2f}) mm, "
                f"r ({np.degrees(s[3]):.4f}, {np.degrees(s[4]):.4f}, {np.degrees(s[5]):.4f}) deg, "
                f"{self.iterations} it" + ("" if not self.reasons else "; " + "; ".join(self.reasons)))


# --------------------------------------------------------------------------------------------
# solver


@dataclass
class _Samples:
    p: np.ndarray        # (n, 3) source-frame sample positions
    n: np.ndarray        # (n, 3) source-frame normals
    s: np.ndarray | None = None   # (n,) sigma of each sample along its normal (m)
    spread: np.ndarray | None = None   # (n,) the sample plane's own thickness sqrt(lambda_min) (m)
    nn: dict = field(default_factory=dict, repr=False)   # id(plane level) -> its _NearestCache


def _samples(vc: VoxelCloud, min_points: int, max_planarity: float, max_n: int, rng,
             parent: bool) -> _Samples:
    c, n, sg, sp = _planes(vc, min_points, max_planarity, parent, spread=True)
    if max_n and len(c) > max_n:
        idx = _normal_space_sample(n, max_n, rng)
        c, n, sg, sp = c[idx], n[idx], sg[idx], sp[idx]
    return _Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg, spread=sp)


def _normal_space_sample(n: np.ndarray, max_n: int, rng) -> np.ndarray:
    """Normal-space sampling (Rusinkiewicz & Levoy 2001): the samples are shared equally between
    normal-direction buckets (12 azimuth x 6 elevation sectors of the unit sphere), so that the few
    planes that fix a weak direction (the far walls of a hall, the end walls of a corridor) are not
    drowned by the floor and the ceiling. Sorted indices; deterministic for the rng."""
    az = np.arctan2(n[:, 1], n[:, 0])
    el = np.arcsin(np.clip(n[:, 2], -1.0, 1.0))
    b = (np.clip(((az + np.pi) / (2 * np.pi) * 12).astype(int), 0, 11) * 6
         + np.clip(((el + np.pi / 2) / np.pi * 6).astype(int), 0, 5))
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
        members = order[starts[k]:starts[k] + counts[k]]
        if counts[k] <= level:
            out.append(members)
        else:
            out.append(rng.choice(members, level, replace=False))
    return np.sort(np.concatenate(out))


@dataclass
class _Corr:
    ok: np.ndarray
    q: np.ndarray
    r: np.ndarray
    w: np.ndarray
    nt: np.ndarray
    k: float
    z: np.ndarray | None = None   # residuals scaled to the median sample noise (r for most samples)
    j: np.ndarray | None = None   # index of each sample's target plane (valid where ok)
    scale: np.ndarray | None = None   # z / r
    t: np.ndarray | None = None   # the pose's translation: the source origin in the target frame


def _nearest(tree: cKDTree, q: np.ndarray, dmax: float, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest neighbours of every row of ``q`` within ``dmax`` (distance inf and index n
    beyond): the two halves on the two threads of :mod:`parallel` (a query with ``workers=-1`` starts
    and joins new threads every call: on the ICP's 20 000 samples that costs as much as the search)."""
    n = len(q)
    if n < 2048 or parallel.WORKERS < 2:
        return tree.query(q, k=k, distance_upper_bound=dmax)
    parts = parallel.run(lambda a, b: tree.query(q[a:b], k=k, distance_upper_bound=dmax),
                         parallel.spans(n, (n + 1) // 2))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


class _NearestCache:
    """Nearest plane centroid of every sample of one sample set in one plane level, kept between the
    Gauss-Newton iterations: the same answers as a k-d tree query at every iteration (up to exact
    ties), at a fraction of the cost once the pose moves little.

    A query (two nearest within ``dub``) remembers, per sample, the query position q0, its nearest
    centroid j and a lower bound ``lb`` on the distance from q0 of every other centroid (the second
    distance, or ``dub`` when there is none; for a sample without any centroid within ``dub``, a bound
    on all of them).  A sample now at q, ``delta = |q - q0|`` away, still has j as its nearest when
    ``|q - c_j| <= lb - delta`` (triangle inequality: every other centroid is at least ``lb - delta``
    from q), and still has none within ``dmax`` when ``dmax <= lb - delta``.  The samples for which
    this does not hold are queried again.  ``dub`` is the first (largest) search distance of the
    stage; a larger one queries everything again."""

    #: safety margin (m) on the reuse test: a sample this close to a tie is queried again
    EPS = 1e-9

    def __init__(self, L: "_PlaneLevel"):
        self.L = L
        self.dub = -1.0
        self.q0 = self.j = self.lb = self.has = None

    def _query(self, q: np.ndarray):
        d, j = _nearest(self.L.tree, q, self.dub, k=2)
        has = np.isfinite(d[:, 0])
        lb = np.where(np.isfinite(d[:, 1]), d[:, 1], self.dub)
        lb = np.where(has, lb, self.dub)
        return d[:, 0], np.where(has, j[:, 0], 0), lb, has

    def query(self, q: np.ndarray, dmax: float) -> tuple[np.ndarray, np.ndarray]:
        """(distance, index) of the nearest centroid within ``dmax`` of every row of ``q`` (inf and
        n_centroids beyond), as ``tree.query(q, k=1, distance_upper_bound=dmax)``."""
        n_c = len(self.L.centroids)
        if self.q0 is None or dmax > self.dub or len(q) != len(self.q0):
            self.dub = float(dmax)
            d1, self.j, self.lb, self.has = self._query(q)
            self.q0 = q.copy()
        else:
            dq0 = q - self.q0
            delta = np.sqrt(np.einsum("ij,ij->i", dq0, dq0))
            dq = q - np.take(self.L.centroids, self.j, axis=0)
            d1 = np.sqrt(np.einsum("ij,ij->i", dq, dq))
            lim = self.lb - delta - self.EPS
            again = np.where(self.has, d1 > lim, dmax > lim)
            if again.any():
                ia = np.flatnonzero(again)
                da, ja, lba, hasa = self._query(q[ia])
                d1[ia] = da
                self.j[ia], self.lb[ia], self.has[ia] = ja, lba, hasa
                self.q0[ia] = q[ia]
        ok = self.has & (d1 < dmax)
        return np.where(ok, d1, np.inf), np.where(ok, self.j, n_c)


def _median(a: np.ndarray) -> float:
    """``np.median(a)`` of a non-empty 1-D float array without NaNs, the same value: one selection at
    the upper middle and the maximum below it (a partition at two ranks, as ``np.median`` makes, costs
    several times more)."""
    h = len(a) // 2
    part = np.partition(a, h)
    if len(a) % 2:
        return float(part[h])
    return float(np.mean([part[:h].max(), part[h]]))


def _correspond(S: _Samples, L: _PlaneLevel, T: np.ndarray, dmax: float, cfg: ICPConfig,
                k_prev: float | None) -> _Corr:
    # (np.take: a row gather of an (n, 3) array at a quarter of the cost of fancy indexing, the same
    # values; R.T contiguous: the product's faster kernel, the same values)
    R, t = T[:3, :3], T[:3, 3]
    q = S.p @ np.ascontiguousarray(R.T) + t
    nn = S.nn.get(id(L))
    if nn is None or nn.L is not L:
        nn = S.nn[id(L)] = _NearestCache(L)
    d, j = nn.query(q, dmax)
    ok = np.isfinite(d)
    jj = np.where(ok, j, 0)
    nt = np.take(L.normals, jj, axis=0)
    r = np.einsum("ij,ij->i", nt, q - np.take(L.centroids, jj, axis=0))
    ns = S.n @ np.ascontiguousarray(R.T)
    # oriented normals (towards each scanner): the two faces of a thin wall never match
    ok &= np.einsum("ij,ij->i", nt, ns) >= cfg.normal_cos_min
    ok &= np.abs(r) <= dmax
    # per-correspondence noise (source centroid + target plane along the normal): a sample noisier
    # than the median (a single far point, e.g. on a corridor's end wall 20 m away) is scaled down
    # to the median's noise, so the robust kernel - set by the MAD of the dense majority - does not
    # discard it as an outlier, and it is weighted by 1/sigma^2 instead
    scale = np.ones(len(r))
    if S.s is not None and L.sigmas is not None and ok.sum() >= 6:
        sig = np.sqrt(S.s ** 2 + np.take(L.sigmas, jj) ** 2)
        sig_med = _median(sig[ok])
        scale = sig_med / np.maximum(sig, sig_med)
    z = r * scale
    if ok.sum() >= 6:
        ro = z[ok]
        mad = 1.4826 * _median(np.abs(ro - _median(ro)))
        k = max(cfg.kernel_sigmas * mad, 0.5 * cfg.noise_m)
        if k_prev is not None:
            k = max(k, 0.5 * k_prev)   # anneal: shrink at most by 2 per iteration
    else:
        k = dmax
    w = np.where(ok, (k * k / (k * k + z * z)) ** 2 * scale ** 2, 0.0)
    return _Corr(ok, q, r, w, nt, k, z, jj, scale, t.copy())


#: a plane whose normal makes |cos| below this with a weakly determined translation direction u
#: (i.e. is within ~75 deg of parallel to u's plane) carries no usable information along u
GRAZING_COS = 0.25


def _informative_normals(nt: np.ndarray, w: np.ndarray, inl: np.ndarray | None = None,
                         min_support: int = 0) -> tuple[np.ndarray, list[np.ndarray]]:
    """The translation Jacobian rows (normals) with the *spurious* information removed.

    Along a weakly determined translation direction u (a corridor's axis) the information
    ``sum w (n.u)^2`` of the many planes parallel to u (the long walls, floor and ceiling) comes only
    from the noise of their normals (a few-point voxel at grazing incidence, an ancestor's normal) and
    from the small tilts between source and target voxels - and their residuals are biased along u
    (the voxel centroids of a grazing wall shift with the sampling pattern).  Together they pull the
    solution tens of millimetres along u and claim a few millimetres of sigma there (measured on the
    60 m corridor).  So for each of the two least informed translation directions u: if less than
    half of its information comes from planes that face it (``|n.u| >= GRAZING_COS``, the end walls),
    the u-component of the other planes' normals is dropped.  Then only the planes that really see
    u move the solution along u and count in its covariance; with none, u stays undetermined (its
    start value, or the prior when one is given).  Returns the cleaned normals and the directions u
    that were cleaned.

    With ``min_support``: a direction u faced by fewer than that many inlier planes (``|n.u| >= 0.5``;
    e.g. no end wall matched, or a handful of odd voxels on clutter) is taken out of all normals:
    the data do not determine it, and a few wrong matches must not move the solution along it (on
    the corridor the coarse stage slid 0.3 m on 14 such correspondences)."""
    if len(nt) < 6:
        return nt, []
    out = nt
    cleaned = []
    Htt = (out * w[:, None]).T @ out
    _, V = np.linalg.eigh(Htt)
    for i in range(2):
        u = V[:, i]
        a = out @ u
        if min_support and inl is not None and int(np.sum(inl & (np.abs(a) >= 0.5))) < min_support:
            out = out - np.outer(a, u)
            cleaned.append(u)
            continue
        graz = np.abs(a) < GRAZING_COS
        waa = w * a * a
        raw = float(np.sum(waa))
        clean = float(np.sum(waa[~graz]))
        if raw > 0 and clean < 0.5 * raw:
            out = out - np.outer(np.where(graz, a, 0.0), u)
            cleaned.append(u)
    return out, cleaned


def _normal_eq(c: _Corr, clean: bool = True, min_support: int = 0, dirs: list | None = None):
    """H, g, J; with ``dirs`` (a list) it receives the translation directions taken out for lack of
    support (see :func:`_informative_normals`)."""
    sel = np.flatnonzero(c.ok)     # (row gathers by index: a third of the cost of a boolean mask)
    nt, q, r, w = (np.take(c.nt, sel, axis=0), np.take(c.q, sel, axis=0), np.take(c.r, sel),
                   np.take(c.w, sel))
    J = np.empty((len(r), 6))
    inl = np.abs(np.take(c.z, sel)) <= 3.0 * c.k if c.z is not None else None
    if clean:
        J[:, :3], cl = _informative_normals(nt, w, inl, min_support)
        if dirs is not None:
            dirs.extend(u for u in cl if np.sum(inl & (np.abs(nt @ u) >= 0.5)) < min_support)
    else:
        J[:, :3] = nt
    # the rotation's moment arm is R p = q - t, not q: the pose is perturbed as R <- Exp(dphi) R,
    # t <- t + dt (transforms.boxplus, the covariance convention), which turns the source about its own
    # origin; with q (a turn about the target origin, the translation turning with it) H, the steps and
    # the covariance belonged to the parameters (dt - dphi x t, dphi), and the stated covariance put a
    # yaw's uncertainty into the wrong lateral translation by the baseline |t| (corridor_s1 0->1: 7 m)
    if c.t is not None:
        q = q - c.t
    # np.cross(q, nt), the same products and differences, without its copies and axis moves
    J[:, 3] = q[:, 1] * nt[:, 2] - q[:, 2] * nt[:, 1]
    J[:, 4] = q[:, 2] * nt[:, 0] - q[:, 0] * nt[:, 2]
    J[:, 5] = q[:, 0] * nt[:, 1] - q[:, 1] * nt[:, 0]
    Jw = J * w[:, None]
    return Jw.T @ J, Jw.T @ r, J


def _prior_on(dirs: list, Pinv: np.ndarray) -> np.ndarray:
    """The prior's information restricted to the translation directions the data do not determine."""
    out = np.zeros((6, 6))
    for u in dirs:
        out[:3, :3] += float(u @ Pinv[:3, :3] @ u) * np.outer(u, u)
    return out


def _prior_information(prior_cov: np.ndarray | None) -> np.ndarray | None:
    """Inverse of the prior covariance (unknown / non-finite components carry no information)."""
    if prior_cov is None:
        return None
    P = np.asarray(prior_cov, float)
    bad = ~np.isfinite(np.diag(P))
    P = np.where(np.isfinite(P), P, 0.0)
    P[bad, :] = 0.0
    P[:, bad] = 0.0
    P[bad, bad] = 1e30
    e, V = np.linalg.eigh(0.5 * (P + P.T))
    info = np.where(e > 1e-30, 1.0 / np.maximum(e, 1e-300), 0.0)
    info = np.where(e > 1e20, 0.0, info)
    return (V * info) @ V.T


def _unit_variance(c: _Corr) -> float:
    ok = c.ok
    return max(float(np.sum(c.w[ok] * c.r[ok] ** 2) / max(c.w[ok].sum() - 6.0, 1.0)), 1e-12)


def _expected_rms(S: _Samples, L: _PlaneLevel, c: _Corr, ok: np.ndarray, inl: np.ndarray,
                  T: np.ndarray) -> float:
    """The residual RMS (scaled residuals ``z`` of the inliers, as the test measures it) expected at
    the true pose from the matched planes themselves: ``sqrt(mean(scale^2 (t_s^2 + t_t^2 + (d sin
    theta)^2)))`` with t_s, t_t the source sample's and the target plane's thickness ``sqrt(lambda_min)``
    (range noise included), theta the angle between the two planes' normals and d the distance of the
    sample from the target centroid along the target plane (two scans' voxel grids differ: the nearest
    target centroid is up to a voxel away, and a normal tilted by theta moves the plane there by
    d sin theta), and ``scale`` the residual's scaling to the median noise (see :func:`_correspond`).
    0 when the thicknesses are not known (the test then falls back to the noise)."""
    if S.spread is None or L.spreads is None or c.j is None or not inl.any():
        return 0.0
    sel = np.flatnonzero(ok)[inl]
    sc = c.scale[sel] if c.scale is not None else 1.0
    jt = c.j[sel]
    nt = c.nt[sel]
    d = c.q[sel] - L.centroids[jt]
    dn = np.einsum("ij,ij->i", d, nt)
    d_lat2 = np.maximum(np.einsum("ij,ij->i", d, d) - dn * dn, 0.0)
    cos = np.clip(np.einsum("ij,ij->i", S.n[sel] @ T[:3, :3].T, nt), -1.0, 1.0)
    tilt2 = d_lat2 * np.maximum(1.0 - cos * cos, 0.0)
    return float(np.sqrt(np.mean(sc ** 2 * (S.spread[sel] ** 2 + L.spreads[jt] ** 2 + tilt2))))


def _inflation(c: _Corr, cfg: ICPConfig) -> float:
    ok = c.ok
    inl = ok & (np.abs(c.z) <= 3.0 * c.k)
    n = int(inl.sum())
    if n <= 6:
        return 1.0
    return max(n / max(_effective_count(c.q[inl], cfg.correlation_length), 1), 1.0)


def _gauss_newton(S: _Samples, L: _PlaneLevel, T: np.ndarray, d0: float, dmin: float, iters: int,
                  cfg: ICPConfig, k0: float | None = None,
                  prior: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, int, bool, float, float]:
    """Returns T, iterations, converged, final dmax, final kernel scale.

    The robust kernel starts wide (``k0``, default half the first search distance) and shrinks at most
    by half per iteration towards its MAD-based value: a kernel scaled from the start by the MAD of the
    well-determined majority would down-weight as outliers exactly the few planes that fix a weak
    direction (the end walls of a corridor), and the solution would stay where the prior put it.

    ``prior`` = (T_prior, information matrix): the prior pose enters as an observation
    ``delta(T, T_prior) ~ N(0, P)``, weighted against the data with the current variance of unit
    weight (x the correlation inflation): a direction the scan data do not determine keeps the
    prior instead of wandering."""
    T = T.copy()
    dmax = d0
    k = 0.5 * d0 if k0 is None else k0
    converged = False
    it = 0
    for it in range(1, iters + 1):
        c = _correspond(S, L, T, dmax, cfg, k)
        k = c.k
        if c.ok.sum() < 12:
            break
        dirs: list = []
        H, g, _ = _normal_eq(c, min_support=cfg.min_support_solve, dirs=dirs)
        lam = 1e-9 * np.trace(H) / 6.0 + 1e-12
        if prior is not None and dirs:
            # (the solver's weight of the prior along undetermined directions keeps the n / n_eff
            # scaling of the data it always had: the solutions do not change with the covariance model)
            sig2 = _unit_variance(c) * _inflation(c, cfg)
            Pu = _prior_on(dirs, prior[1])
            Hs = H + sig2 * Pu
            gs = g + sig2 * Pu @ delta(T, prior[0])
        else:
            Hs, gs = H, g
        dx = -np.linalg.solve(Hs + lam * np.eye(6), gs)
        T = boxplus(T, dx)
        new_d = max(dmin, min(dmax, 3.0 * k + 1.5 * L.voxel_size))
        # converged: a step below the tolerances, or (weakly determined directions wander by
        # noise) a step far below its own textbook sigma
        s0sq = max(float(np.sum(c.w[c.ok] * c.r[c.ok] ** 2) / max(c.w.sum() - 6.0, 1.0)), 1e-12)
        step_small = ((np.linalg.norm(dx[:3]) < cfg.tol_translation_m
                       and np.linalg.norm(dx[3:]) < cfg.tol_rotation_rad)
                      or float(dx @ H @ dx) / s0sq < 0.01)
        if step_small and new_d >= dmax * 0.999:
            converged = True
            dmax = new_d
            break
        dmax = new_d
    return T, it, converged, dmax, (k if k is not None else dmax)


def _coarse_stage(S_coarse: _Samples | None, coarse: _PlaneLevel | None, T0: np.ndarray, cfg: ICPConfig,
                  prior: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, int]:
    """The coarse stage of :func:`_solve` (none without coarse samples or level): (T, iterations)."""
    T = np.asarray(T0, float).copy()
    if S_coarse is None or coarse is None:
        return T, 0
    T, n, _, _, _ = _gauss_newton(S_coarse, coarse, T, cfg.coarse_max_distance, 1.5 * coarse.voxel_size,
                                  cfg.coarse_iterations, cfg, prior=prior)
    return T, n


def _solve(S_fine: _Samples, S_coarse: _Samples | None, target: ReferenceModel, T0: np.ndarray,
           cfg: ICPConfig, prior: tuple[np.ndarray, np.ndarray] | None = None,
           coarse_done: tuple[np.ndarray, int] | None = None):
    """Coarse then fine stage: (T, iterations, converged, final dmax, final kernel scale).
    ``coarse_done``: the coarse stage's (T, iterations) if already run (:func:`register_pair`)."""
    T, iters = (_coarse_stage(S_coarse, target.coarse, T0, cfg, prior) if coarse_done is None
                else coarse_done)
    v = target.voxel_size
    if hasattr(S_fine, "result"):         # made on the other core during the coarse stage
        S_fine = S_fine.result()
    if len(S_fine.p) < cfg.min_correspondences:
        return T, iters, False, cfg.max_correspondence_distance, cfg.max_correspondence_distance
    T, n, conv, dmax, k = _gauss_newton(S_fine, target.fine, T, cfg.max_correspondence_distance,
                                        1.5 * v, cfg.max_iterations, cfg,
                                        k0=None, prior=prior)
    return T, iters + n, conv, dmax, k


# --------------------------------------------------------------------------------------------
# covariance and determinability


def _fmt_axis(a: np.ndarray) -> str:
    a = a if a[np.argmax(np.abs(a))] >= 0 else -a
    return "(" + ", ".join(f"{x:.2f}" for x in a + 0.0) + ")"


def _determinability(C: np.ndarray, lever: float, cfg: ICPConfig, C_shape: np.ndarray | None = None,
                     C_floor: np.ndarray | None = None):
    """Weak directions: axes and ratios from ``C_shape`` (the information geometry, the textbook
    covariance: the surface-bias term adds a floor to every direction and would hide a weak one),
    sigmas from the stated covariance ``C``; the absolute minimum ``weak_min_sigma_m`` is applied to
    ``C_floor`` (default ``C``): with ``surface_bias`` the correlation-inflated textbook covariance, so
    that what counts as weak is the same whichever model states the covariance (the floor was set on
    the inflated sigmas; a corridor's axis held by its end walls to 0.3 mm stated is still its weak
    direction, 2.5 x the median by the information shape)."""
    Cs = C if C_shape is None else C_shape
    et, vt = np.linalg.eigh(Cs[:3, :3])
    er, vr = np.linalg.eigh(Cs[3:, 3:])
    st0 = np.sqrt(np.maximum(et, 0))
    sr0 = np.sqrt(np.maximum(er, 0))
    metric0 = np.r_[st0, sr0 * lever]
    ref0 = float(np.sort(metric0)[2])
    if C_shape is None:
        st, sr = st0, sr0
    else:
        st = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vt, C[:3, :3], vt), 0))
        sr = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vr, C[3:, 3:], vr), 0))
    metric = np.r_[st, sr * lever]
    ref = float(np.sort(metric)[2])
    if C_floor is None:
        sf_t, sf_r = st, sr
    else:
        sf_t = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vt, C_floor[:3, :3], vt), 0))
        sf_r = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vr, C_floor[3:, 3:], vr), 0))
    weak = []
    for i in range(3):
        for kind, s, sm, sm0, sf, ax in (("translation", st[i], st[i], st0[i], sf_t[i], vt[:, i]),
                                         ("rotation", sr[i], sr[i] * lever, sr0[i] * lever, sf_r[i] * lever,
                                          vr[:, i])):
            if sm0 > cfg.weak_ratio * ref0 and sf > cfg.weak_min_sigma_m:
                if kind == "translation":
                    txt = (f"translation along {_fmt_axis(ax)} weakly determined: sigma "
                           f"{_fmt_len(s)} vs {_fmt_len(ref)} median")
                else:
                    txt = (f"rotation about {_fmt_axis(ax)} weakly determined: sigma "
                           f"{np.degrees(s):.4f} deg ({_fmt_len(sm)} at {lever:.1f} m) vs {_fmt_len(ref)} median")
                weak.append({"axis": (ax if ax[np.argmax(np.abs(ax))] >= 0 else -ax).tolist(), "kind": kind,
                             "sigma": float(s), "sigma_metric_m": float(sm), "reference_m": ref, "text": txt})
    weak.sort(key=lambda d: -d["sigma_metric_m"])
    return weak


def _raise_along(C: np.ndarray, C_floor: np.ndarray, weak: list[dict]) -> np.ndarray:
    """``C`` with its variance along each weak direction (``axis`` of kind translation or rotation, a
    6-vector e zero in the other block) raised to ``C_floor``'s where it is smaller: the rank-one update
    ``C + a (C e)(C e)^T`` with ``a = (e^T C_floor e - e^T C e) / (e^T C e)^2``, which leaves the other
    parameters' distribution given e's functional unchanged (the information along e is lowered)."""
    C = np.array(C, float)
    for wd in weak:
        e = np.zeros(6)
        ax = np.asarray(wd["axis"], float)
        if wd["kind"] == "translation":
            e[:3] = ax
        else:
            e[3:] = ax
        Ce = C @ e
        s, t = float(e @ Ce), float(e @ C_floor @ e)
        if s > 0 and t > s:
            C = C + ((t - s) / (s * s)) * np.outer(Ce, Ce)
    return 0.5 * (C + C.T)


def _support(c: _Corr, ok: np.ndarray, C: np.ndarray, cfg: ICPConfig, known: set,
             C_shape: np.ndarray | None = None) -> list[dict]:
    """Translation directions of the covariance whose information rests on few planes facing them
    (fewer than ``min_support`` matched samples with ``|n.u| >= 0.5``): one end wall of a corridor
    far away determines the axis with a small sigma, but on a handful of voxels - a weak direction."""
    out = []
    nt = c.nt[ok]
    inl = np.abs(c.z[ok]) <= 3.0 * c.k
    et, vt = np.linalg.eigh((C if C_shape is None else C_shape)[:3, :3])   # axes: as _determinability
    for i in (2, 1, 0):
        u = vt[:, i]
        u = u if u[np.argmax(np.abs(u))] >= 0 else -u
        n_sup = int(np.sum(inl & (np.abs(nt @ u) >= 0.5)))
        if n_sup < cfg.min_support and tuple(np.round(u, 6)) not in known:
            s = float(np.sqrt(max(et[i] if C_shape is None else u @ C[:3, :3] @ u, 0.0)))
            out.append({"axis": u.tolist(), "kind": "translation", "sigma": s, "sigma_metric_m": s,
                        "reference_m": float("nan"), "support": n_sup,
                        "text": f"translation along {_fmt_axis(u)} weakly determined: only {n_sup} matched planes "
                                f"face it (minimum {cfg.min_support}); sigma {_fmt_len(s)}"})
    return out


def _fmt_len(x: float) -> str:
    if x >= 1.0:
        return f"{x:.2f} m" if x < 1e3 else "> 1 km (undetermined)"
    if x >= 0.01:
        return f"{x * 1e3:.0f} mm"
    return f"{x * 1e3:.2f} mm"


#: set by bench/adjustment_nees.py: every result also carries ``covariance_variants`` (study only)
COVARIANCE_DIAGNOSTICS = False


def _sandwich_diagnostics(c: _Corr, J: np.ndarray, w: np.ndarray, r: np.ndarray, Hinv: np.ndarray,
                          cfg_L: float = 0.5, C_bias: np.ndarray | None = None, extra: dict | None = None) -> dict:
    """Covariance variants for the NEES study (bench/adjustment_nees.py), not used by the pipeline:
    the cluster-robust sandwich H^-1 M H^-1, M = sum over cells of edge L of g g^T with g the sum of the
    score vectors w r J of the cell's correspondences (L = 0: every correspondence its own cluster, the
    heteroscedasticity-consistent estimate).  It allows any correlation of the residuals within a cell
    and any error in the weights; what it cannot see is an error that leaves no trace in the residuals.
    Also the delete-one-patch jackknife (:func:`patch_jackknife_covariance`) and, with the surface-bias
    term ``C_bias``, the 0.5 m cluster sandwich and the jackknife each plus ``C_bias``."""
    from .voxels import pack_keys, voxel_indices
    gsc = J * (w * r)[:, None]
    q = c.q[c.ok]
    out = {}
    for L in (0.0, 0.1, 0.25, 0.5):
        if L == 0.0:
            G = gsc
        else:
            _, inv_ = np.unique(pack_keys(voxel_indices(q, L)), return_inverse=True)
            G = np.zeros((inv_.max() + 1, 6))
            np.add.at(G, inv_.ravel(), gsc)
        M = G.T @ G
        out[f"cluster_{L:g}"] = Hinv @ M @ Hinv
    H = (J * w[:, None]).T @ J
    out["jackknife"] = patch_jackknife_covariance(q, c.nt[c.ok], J, w, r, H, cfg_L)
    if C_bias is not None:
        for kk in [k for k in out if k.startswith("jackknife")]:
            out[kk + "+bias"] = out[kk] + C_bias
        out["cluster_0.5+bias"] = out["cluster_0.5"] + C_bias
    out.update(extra or {})
    return out


def _patch_index(q: np.ndarray, nt: np.ndarray, length: float) -> np.ndarray:
    """Patch of every correspondence: its cell of edge ``length`` x the signed grid axis nearest its normal."""
    from .voxels import pack_keys
    ax = np.argmax(np.abs(nt), axis=1)
    sgn = nt[np.arange(len(nt)), ax] > 0
    key = pack_keys(np.floor(q / length).astype(np.int64)) * 6 + ax * 2 + sgn
    return np.unique(key, return_inverse=True)[1].ravel()


def patch_jackknife_covariance(q: np.ndarray, nt: np.ndarray, J: np.ndarray, w: np.ndarray, r: np.ndarray,
                               H: np.ndarray, length: float) -> np.ndarray:
    """Delete-one-patch jackknife of the weighted least-squares solution (cluster-robust, CR3 type):
    ``sum_s d_s d_s^T`` with ``d_s = (H - H_s)^-1 g_s`` the exact change of the linearised solution when
    patch s (a cell of edge ``length`` x one signed normal direction) is left out, ``H_s = sum_{i in s}
    w_i J_i J_i^T``, ``g_s = sum_{i in s} w_i J_i r_i``.  Unlike the plain cluster sandwich it undoes the
    part of a patch's common offset that the fit absorbed into the pose (the patch's leverage): a curved
    or edged object (a post, a trunk, a box corner, a person) whose centroids sit millimetres off the
    other scan's planes, coherently over the object, moves the pose by d_s.  No residual-free error (the
    voxel-face truncation offset of a surface that alone fixes a direction) can show here; that is
    :func:`surface_bias_covariance`.

    Study only (a variant of :func:`_sandwich_diagnostics`).  Measured (bench/adjustment_nees.py, 8
    campaigns, surface_bias run): the jackknife is within 10 % of the plain 0.5 m cluster sandwich
    on the rooms (pair NEES/dof 4.7-10.3; courtyard 7.9-8.2), and jackknife + the surface-bias term
    gives pair NEES/dof 1.34-3.14 on the rooms and the courtyard against 0.88-2.94 for textbook +
    surface-bias: what the residuals show of the patches' offsets is not the missing part.  Larger
    patches (4 and 16 x correlation_length, 2 m and 8 m in the rooms) came close on one pair
    (two_rooms 0->1, 8 grid shifts, bench/icp_error_sources.py --variants: y sigma 0.13-0.19 mm
    against an observed spread of 0.22-0.24 mm, textbook 0.08) but not on the campaigns (pair NEES/dof
    two_rooms_s1 10.2 / 38.0 mean, small_interior 6.8-11.2): with few patches the jackknife is noisy."""
    if len(q) == 0:
        return np.zeros((6, 6))
    inv_ = _patch_index(q, nt, length)
    G = int(inv_.max()) + 1
    Jw = J * w[:, None]
    Hs = np.zeros((G, 6, 6))
    np.add.at(Hs, inv_, Jw[:, :, None] * J[:, None, :])
    gs = np.zeros((G, 6))
    np.add.at(gs, inv_, Jw * r[:, None])
    Hm = H[None, :, :] - Hs
    e, V = np.linalg.eigh(0.5 * (Hm + np.transpose(Hm, (0, 2, 1))))
    eH, vH = np.linalg.eigh(H)
    emax = max(float(eH.max()), 1e-300)
    e = np.maximum(e, emax * 1e-14)
    d = np.einsum("gij,gj->gi", V, np.einsum("gji,gj->gi", V, gs) / e)
    # on the directions the data determine (leaving out the one patch that fixes a direction, e.g. a
    # corridor's far end wall, would make it undetermined: that patch's d is not an error estimate)
    Vd = vH[:, eH > emax * 1e-10]
    d = (d @ Vd) @ Vd.T
    return d.T @ d


#: I = int_0^inf (phi(u) / Phi(u))^2 du (phi, Phi: standard normal density and distribution), see
#: :func:`surface_bias_covariance`
TRUNCATION_INTEGRAL = 0.32035


def surface_bias_sigma(noise_m: float, voxel_size: float) -> float:
    """RMS offset along the normal of a voxel centroid from its surface, caused by the voxel faces
    cutting the range noise: ``sigma_n * sqrt(2 I sigma_n / v)`` (see :func:`surface_bias_covariance`);
    0.32 mm for 2 mm noise at 5 cm voxels, 0.26 mm for 3 mm at 0.25 m."""
    return float(noise_m * np.sqrt(2.0 * TRUNCATION_INTEGRAL * noise_m / voxel_size))


def surface_bias_covariance(q: np.ndarray, nt: np.ndarray, J: np.ndarray, w: np.ndarray, Hinv: np.ndarray,
                            cfg: ICPConfig, patches: str = "cells", origin: np.ndarray | None = None) -> np.ndarray:
    """The part of the registration covariance that the residuals cannot show: a systematic offset of
    the voxel centroids along their surface normal, common to the correspondences of one surface patch.

    Physical model.  The voxel grid cuts each surface; where a surface runs (nearly) parallel to a voxel
    face at a distance delta, the range noise (sigma_n along the normal) moves the points with
    noise < -delta into the neighbouring voxel, which then often holds too few points to be a plane of
    its own: the centroid of the points kept is the mean of a truncated normal, ``sigma_n phi(u) /
    Phi(u)`` (u = delta / sigma_n) off the surface.  The surface's distance to the nearest face is
    uniform in [0, v/2] (the grid is placed by the scanner's position, not by the scene), so the mean
    square offset is ``(2 / v) int_0^(v/2) sigma_n^2 (phi / Phi)^2 d delta = 2 I sigma_n^3 / v`` with
    ``I = int_0^inf (phi / Phi)^2 du = 0.320`` (:data:`TRUNCATION_INTEGRAL`).  Floors and ceilings are
    always parallel to the z faces (the scanner is levelled), so the offset is coherent over large
    patches: it does not average out over the many voxels, and the fit absorbs it into the pose (it
    leaves no trace in the residuals; measured on two_rooms: with the voxel grid shifted at random the
    systematic error of a pair changes sign and its spread over grid offsets is 1.5-3 x the textbook
    sigma, with noise-free scans it vanishes).  sigma_n is the configured scanner noise ``noise_m``
    along the ray, so ``noise_m |cos(incidence)|`` along the normal; with ``origin`` (the source
    scanner in the target frame) each correspondence's offset is scaled by
    :func:`incidence_bias_factor`: both scans' centroids, each at its own incidence (a floor seen at
    grazing incidence has a few times less than a wall faced squarely; without it the model was 5 x too
    wide in z, roll and pitch - bench/icp_error_sources.py - and the registrations' variance
    component of the campaigns' adjustments 0.23-0.74; with it 0.33-0.91 and pair NEES/dof 0.52-1.31,
    bench/adjustment_nees.py).  Without ``origin``: one centroid at normal incidence.

    Patches: the offset is common to the correspondences of one patch and independent between patches.
    The surface's distance to the face changes by a voxel over ``v / sin(beta)`` along the surface
    (beta: angle between its normal and the nearest grid axis), so that is the patch size, never below
    ``correlation_length`` (0.5 m at 5 cm), in octaves of it up to 2^8 x: a levelled floor (beta a few
    hundredths of a degree) is one patch, a wall at 10 deg to the grid axes has 0.5 m patches.  Each of
    the six signed normal directions has its own patches (a wall and the floor in one cell are two).
    Across that direction the offset does not change at all: the surface's level along the grid axis e
    nearest its normal changes only along ``g = (e - (e.n) n) / sin(beta)`` and is constant along
    ``h = n x g`` (on a wall of a levelled scanner: its whole height, the wall's level along e moves by
    height x tilt, a millimetre at most).  So with ``patches="strips"`` (default) a patch is a strip
    of the plane (bins of ``n.q`` of ``correlation_length``), of width L along g and unbounded along h;
    ``"cells"`` cuts it into cubes of edge L as before, which splits one wall strip into
    height / L patches with independent offsets and so undercounts what the walls' offsets do to the
    directions the walls fix (horizontal translation, yaw): on seeds 1 and 2 of two_rooms,
    small_interior, courtyard and corridor (bench/adjustment_nees.py, both patch shapes on the same
    correspondences) the mean pair NEES/dof drops from 1.17-2.67 (cells) to 0.80-1.88 (strips) on the
    rooms and the courtyard, 33.3 / 4.0 -> 19.0 / 2.7 on the corridors.  (Strips with the width
    ``noise_m / sin(beta)`` - the distance over which the level changes by one sigma of noise - were
    worse than ``v / sin(beta)``: 0.97-2.01.)
    Checked with 4, 10 and 40 x ``correlation_length`` for the grid-parallel surfaces (within
    atan(sigma_n / v) of an axis) on two_rooms / small_interior seeds 1 and 2: the pair NEES hardly
    changes between them, while 0.5 m patches for the floor too leave it over-confident (mean pair
    NEES/dof 2.4-4.4 against 1.7-2.4).

    Propagation through the normal equations: the estimate responds to an offset b_s of patch s by
    ``-H^-1 a_s b_s`` with ``a_s = sum_{i in s} w_i J_i``, so ``C_bias = sigma_b^2 H^-1 (sum_s a_s
    a_s^T) H^-1``.  Unlike the residual-based cluster sandwich it needs no residuals, so an offset the
    fit absorbed entirely (the floor's height) still counts.
    """
    from .voxels import pack_keys
    if len(q) == 0:
        return np.zeros((6, 6))
    sb = surface_bias_sigma(cfg.noise_m, cfg.voxel_size)
    ax = np.argmax(np.abs(nt), axis=1)
    nax = nt[np.arange(len(nt)), ax]
    sgn = nax > 0
    # coherence length of the offset along the surface: the surface's distance to the voxel face
    # changes by one voxel over v / sin(beta), beta the angle between its normal and the nearest
    # grid axis (a levelled floor: beta ~ 0.03 deg, hundreds of metres: the whole floor is one patch);
    # never below correlation_length; in octaves of it (at most 2^8 x)
    sin_b = np.sqrt(np.maximum(1.0 - nax * nax, 0.0))
    if patches not in ("strips", "cells"):
        raise ValueError(f"unknown bias_patches {patches!r} (strips | cells)")
    strips = patches == "strips"
    ell = cfg.voxel_size / np.maximum(sin_b, 1e-9)
    lev = np.clip(np.floor(np.log2(np.maximum(ell / cfg.correlation_length, 1.0))), 0, 8).astype(np.int64)
    L = cfg.correlation_length * 2.0 ** lev
    if strips:
        # the offset depends only on the surface's level along the grid axis e nearest its normal, and
        # within the surface that level changes only along g = (e - (e.n) n) / sin(beta); along
        # h = n x g it is constant: a patch is a strip of width L along g, as long as the surface is
        # along h (a wall's whole height: the scanner is levelled, so a wall's level along its grid
        # axis changes by height x tilt, a millimetre), one per plane (bins of n.q of
        # correlation_length); a floor (sin(beta) ~ 0, L = 2^8 x correlation_length) stays one patch
        e = np.zeros_like(nt)
        e[np.arange(len(nt)), ax] = 1.0
        gr = e - nax[:, None] * nt
        gn = np.linalg.norm(gr, axis=1)
        flat = gn < 1e-9
        gr[flat] = np.where(ax[flat, None] == 0, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
        gr = gr - np.einsum("ij,ij->i", gr, nt)[:, None] * nt
        g = gr / np.linalg.norm(gr, axis=1)[:, None]
        u = np.einsum("ij,ij->i", q, g)
        dn = np.einsum("ij,ij->i", q, nt)
        # (bins centred on the scanner: a floor around it, L = 2^8 x correlation_length, is one patch
        # and not four quadrants)
        cell = np.stack([np.floor(u / L + 0.5), np.floor(dn / cfg.correlation_length), np.zeros(len(q))], axis=1)
        cell = cell.astype(np.int64)
    else:
        cell = np.floor(q / L[:, None]).astype(np.int64)
    key = (pack_keys(cell) * 6 + ax * 2 + sgn) * 9 + lev
    _, inv_ = np.unique(key, return_inverse=True)
    inv_ = inv_.ravel()
    G = int(inv_.max()) + 1
    f = np.ones(len(q)) if origin is None else incidence_bias_factor(q, nt, origin)
    Jw = J * (w * f)[:, None]
    A = np.stack([np.bincount(inv_, weights=Jw[:, c], minlength=G) for c in range(6)], axis=1)
    B = Hinv @ A.T
    return sb * sb * (B @ B.T)


def incidence_bias_factor(q: np.ndarray, nt: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Per correspondence, the surface-bias offset's RMS relative to :func:`surface_bias_sigma` (one
    centroid at normal incidence): ``sqrt(c_s^3 + c_t^3)``, c = |cos| of the angle between a scanner's
    ray and the normal - the source scanner at ``origin``, the target's at 0 (``q``, ``nt`` and ``origin``
    in the target frame).  The range noise lies along the ray, so along the normal it is
    ``noise_m c`` and the offset ``~ sigma_n^(3/2)``; both the source centroid and the target plane
    (through the target's centroids) are offset, each by its own grid: the variances add."""
    r_s = q - np.asarray(origin, float)[None, :]
    c_s = np.abs(np.einsum("ij,ij->i", r_s, nt)) / np.maximum(np.linalg.norm(r_s, axis=1), 1e-12)
    c_t = np.abs(np.einsum("ij,ij->i", q, nt)) / np.maximum(np.linalg.norm(q, axis=1), 1e-12)
    return np.sqrt(c_s ** 3 + c_t ** 3)


def edge_covariance(c: _Corr, ok: np.ndarray, S: _Samples, T: np.ndarray, J: np.ndarray, w: np.ndarray,
                    Hinv: np.ndarray, voxel_size: float) -> np.ndarray:
    """Covariance of the pose from the correspondences whose source and target normals disagree: with an
    angle theta between them the two planes meet within the voxel, and the distance of one centroid
    from the other plane is ambiguous by ``e = (v / 2) sin(theta)`` (v the voxel size) - an error of
    each such correspondence on its own, not of the range noise, so it does not shrink with the point
    count.  The residuals show the part ``1 - h_i`` of it (h_i the correspondence's leverage, ``w_i
    J_i H^-1 J_i^T``), which s0^2 already holds; the part the fit absorbed is propagated through the
    normal equations: ``H^-1 (sum_i w_i^2 h_i e_i^2 J_i J_i^T) H^-1`` (``Hinv``: on the determined
    directions).  Nil where many planes fix a direction (h_i ~ 0); large along a direction that only a
    couple of edge voxels face (h_i ~ 1/2)."""
    if not ok.any():
        return np.zeros((6, 6))
    ns = S.n[ok] @ T[:3, :3].T
    cos = np.clip(np.einsum("ij,ij->i", ns, c.nt[ok]), -1.0, 1.0)
    e = 0.5 * voxel_size * np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    # only the part of each error the fit absorbed (leverage h_i = w_i J_i H^-1 J_i^T): the rest is in
    # the residuals and so already in s0^2 (where many planes share a direction h_i ~ 0)
    h = np.clip(np.einsum("ij,jk,ik->i", J, Hinv, J) * w, 0.0, 1.0)
    A = J * (w * e * np.sqrt(h))[:, None]
    # (A.T as a contiguous copy: the same product; OpenBLAS's threaded kernel for the transposed operand
    # costs up to 50 x more on a busy machine)
    B = Hinv @ np.ascontiguousarray(A.T)
    return B @ B.T


def _freespace_counts(S: _Samples, T: np.ndarray, target: ReferenceModel, cfg: ICPConfig) -> tuple[int, int]:
    """(violations, tested) of the free-space test of the samples at pose T against the target's image."""
    from .overlap import freespace_violations
    qa = S.p @ T[:3, :3].T + T[:3, 3] - target.sensor_origin
    b, rs = _sph_bins(qa)
    return freespace_violations(qa, S.n @ T[:3, :3].T, target.min_range_image[b], cfg.freespace_margin_m)


def _effective_count(q: np.ndarray, length: float) -> int:
    if len(q) == 0:
        return 0
    return int(len(voxel_keys(q, length)))


# --------------------------------------------------------------------------------------------
# main entry


def register(source_points: np.ndarray, target: ReferenceModel, T_init: np.ndarray,
             config: ICPConfig | None = None, prior_cov: np.ndarray | None = None) -> RegistrationResult:
    """Register source scan B (points in its own frame) to the target model A.

    T_init: start value of ``T_target_source``.  prior_cov: 6x6 covariance of T_init (our
    convention); enables the prior-consistency test.  Returns a :class:`RegistrationResult`; never
    raises on bad data (a failure is a rejected result with reasons).
    """
    return register_voxels(reduce(np.asarray(source_points, float), target.voxel_size, viewpoint=np.zeros(3)),
                           target, T_init,
                           config, prior_cov)


def register_pair(points_a: np.ndarray, points_b: np.ndarray, T_init: np.ndarray,
                  config: ICPConfig | None = None, prior_cov: np.ndarray | None = None,
                  T_prior: np.ndarray | None = None, sensor_origin=(0.0, 0.0, 0.0),
                  source_viewpoint=(0.0, 0.0, 0.0)) -> RegistrationResult:
    """Register scan B to scan A from the raw points of both (each in its own scanner frame): the
    same result, bit for bit, as ``register_voxels(reduce(points_b, v, viewpoint=source_viewpoint),
    ReferenceModel.build(points_a, sensor_origin=sensor_origin, config=config), ...)``, with the
    independent work of the two scans on the two cores side by side.

    Two threads, each running its tasks alone, one hand-over each way (:func:`_pair_source_side`):
    this one reduces A and makes A's coarse level, the pool reduces B and makes B's coarse samples;
    then this thread runs the coarse stage (it needs nothing else) while the pool makes B's fine
    samples and A's fine planes and their k-d tree, and A's free-space image is made by whichever is
    free first (the pool while it waits for A's cloud or after A's planes, this thread after the coarse
    stage); the
    fine stage and the tests follow as in :func:`register_voxels`.  (The coarse stage runs before it is known whether A has
    the 10 fine planes a registration needs; without them its result is dropped, as
    :func:`register_voxels` would not have run it.)
    ``sensor_origin``: A's scanner position in A's frame (None: no free-space test, as in
    :meth:`ReferenceModel.build`); ``source_viewpoint``: the point B's normals face (its scanner)."""
    import dataclasses
    t0 = time.perf_counter()
    cfg = config or ICPConfig()
    v = cfg.voxel_size
    pts_a = np.asarray(points_a, dtype=np.float64)
    origin = None if sensor_origin is None else np.asarray(sensor_origin, float)
    vp_b = None if source_viewpoint is None else np.asarray(source_viewpoint, float)

    if parallel.WORKERS < 2 or parallel.is_serial():
        vcs = reduce(np.asarray(points_b, float), v, viewpoint=vp_b)
        for f in (2, 4, 8):        # the levels the samples' plane test and the coarse stage read
            vcs.coarsen(f)
        img = None if origin is None else _min_range_image(pts_a, origin)
        va = reduce(pts_a, v, viewpoint=np.zeros(3) if origin is None else origin)
        target = ReferenceModel.from_voxels(va, sensor_origin=None, config=cfg)
        target = dataclasses.replace(target, sensor_origin=origin, min_range_image=img)
        return register_voxels(vcs, target, T_init, cfg, prior_cov, T_prior)

    T_init = np.asarray(T_init, float)
    rng = np.random.default_rng(cfg.seed)
    # A's coarse level: as ReferenceModel.from_voxels makes it
    fac = int(round(cfg.coarse_factor)) if cfg.coarse_factor and cfg.coarse_factor > 0 else 0
    a_ready: Future = Future()       # A's cloud with its coarse level merged (this thread -> the pool)
    coarse_src: Future = Future()    # B's coarse samples (the pool -> this thread)
    # A's free-space image: made by the thread free first (the pool, if A's cloud is not ready when it
    # has B's samples; else this one after the coarse stage)
    img_task = None if origin is None else _Once(_min_range_image, pts_a, origin)
    fut = parallel.submit(_pair_source_side, points_b, vp_b, cfg, fac, rng, a_ready, coarse_src, img_task)
    try:
        with parallel.serial():
            va = reduce(pts_a, v, viewpoint=np.zeros(3) if origin is None else origin)
            coarse = None
            if fac:
                coarse = _PlaneLevel.build(va.coarsen(fac), cfg.min_target_points, max(cfg.max_planarity, 0.06),
                                           parent=False)
            a_ready.set_result(va)
            Sc = coarse_src.result()
            # the coarse stage as _solve runs it (the source's coarse factor is the target level's)
            coarse_done: tuple | BaseException | None = None
            if Sc is not None and coarse is not None:
                try:
                    _, _, prior = _prior_of(cfg, prior_cov, T_init, T_prior)
                    coarse_done = _coarse_stage(Sc, coarse, T_init, cfg, prior)
                except Exception as e:       # raised below only if register_voxels would have run it
                    coarse_done = e
            img = None if img_task is None else img_task.result()
    except BaseException as e:
        if not a_ready.done():
            a_ready.set_exception(e)
        raise
    finally:
        S, fine = fut.result()          # (re-raises the pool's error)
    target = ReferenceModel(float(va.voxel_size), fine, coarse, va.keys, origin, img, int(va.counts.sum()))
    va.drop_coarser()
    if isinstance(coarse_done, BaseException) and len(fine.centroids) >= 10:
        raise coarse_done
    return _register_samples(S, Sc, target, T_init, cfg, prior_cov, T_prior, rng, t0,
                             None if Sc is None or coarse is None else coarse_done)


class _Once:
    """``fn(*args)`` run once, by the first thread that calls :meth:`run` or :meth:`result`; the
    others get its result (or its exception) from :meth:`result`."""

    def __init__(self, fn, *args):
        self._call = (fn, args)
        self._lock = threading.Lock()
        self._claimed = False
        self._fut: Future = Future()

    def run(self) -> None:
        with self._lock:
            if self._claimed:
                return
            self._claimed = True
        fn, args = self._call
        try:
            self._fut.set_result(fn(*args))
        except BaseException as e:      # (handed to result())
            self._fut.set_exception(e)

    def result(self):
        self.run()
        return self._fut.result()


def _pair_source_side(points_b, vp_b, cfg: ICPConfig, fac: int, rng, a_ready: Future, coarse_src: Future,
                      img_task: "_Once | None" = None):
    """The pool's part of :func:`register_pair`: B's reduction, its coarse samples (handed over as soon
    as they exist, unless they need a random subset: the fine samples draw from ``rng`` first), its fine
    samples, A's free-space image (``img_task``) if A's cloud is not ready then, and - once the other
    thread has A's cloud and coarse level - A's fine planes and k-d tree (as
    :meth:`ReferenceModel.from_voxels` makes them), then the image if the other thread has not taken it.  Returns (fine samples, A's fine level)."""
    v = cfg.voxel_size
    try:
        vcs = reduce(np.asarray(points_b, float), v, viewpoint=vp_b)
        cn = None
        sub = False
        if fac:
            # the source's coarse factor: the target's coarse level size over v (1 for an empty A,
            # whose registration is rejected before any stage runs: any samples serve)
            c, n, sg = _planes(vcs.coarsen(fac), cfg.min_source_points, max(cfg.max_source_planarity, 0.06), False)
            sub = bool(cfg.max_samples and len(c) > cfg.max_samples)
            cn = (c, n, sg)
            if not sub:
                coarse_src.set_result(_Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg))
        else:
            coarse_src.set_result(None)
        S = _samples(vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples, rng, True)
        if sub:
            c, n, sg = cn
            idx = _normal_space_sample(n, cfg.max_samples, rng)
            c, n, sg = c[idx], n[idx], sg[idx]
            coarse_src.set_result(_Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg))
        if img_task is not None and not a_ready.done():
            img_task.run()               # (A's cloud is not ready yet: the image meanwhile)
        va = a_ready.result()
        c, n, sg, sp = _planes(va, cfg.min_target_points, cfg.max_planarity, True, spread=True)
        fine = _PlaneLevel(va.voxel_size, c, n, _kdtree(c), sg, sp)
        if img_task is not None:
            img_task.run()               # (unless the other thread has made it, or is making it)
        return S, fine
    except BaseException as e:
        if not coarse_src.done():
            coarse_src.set_exception(e)
        raise


def register_voxels(vcs: VoxelCloud, target: ReferenceModel, T_init: np.ndarray,
                    config: ICPConfig | None = None, prior_cov: np.ndarray | None = None,
                    T_prior: np.ndarray | None = None) -> RegistrationResult:
    """:func:`register` for a source already reduced at the target's voxel size (``/tls/scans``).

    T_prior: the prior's mean when the start ``T_init`` is not the prior itself (a restart from an
    offset start): the prior observation and the prior test use ``T_prior`` (default ``T_init``)."""
    try:
        return _register_voxels(vcs, target, T_init, config, prior_cov, T_prior)
    finally:
        vcs.drop_coarser()


def _register_voxels(vcs: VoxelCloud, target: ReferenceModel, T_init: np.ndarray,
                     config: ICPConfig | None, prior_cov: np.ndarray | None,
                     T_prior: np.ndarray | None) -> RegistrationResult:
    t0 = time.perf_counter()
    cfg = config or ICPConfig()
    rng = np.random.default_rng(cfg.seed)
    T_init = np.asarray(T_init, float)
    v = target.voxel_size
    if abs(vcs.voxel_size - v) > 1e-12:
        raise ValueError(f"source voxel size {vcs.voxel_size} differs from the target's {v}")
    Sc = None
    if target.coarse is not None and cfg.coarse_factor > 0:
        # the fine samples (planes with their ancestors, normal-space subset) on the second core
        # while this one makes the coarse samples and runs the coarse stage; the coarse level (and the
        # levels below it) is merged first (kept on the cloud, so the two threads share it instead of
        # both merging); the 8x ancestors, which only the fine samples need, are merged there
        fac = int(round(target.coarse.voxel_size / v))
        vcc = vcs.coarsen(fac)
        S = parallel.submit(_samples, vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples,
                            rng, True)
        c, n, sg = _planes(vcc, cfg.min_source_points, max(cfg.max_source_planarity, 0.06), False)
        if cfg.max_samples and len(c) > cfg.max_samples:
            S.result()                    # the random subsets in the same order: fine first
            idx = _normal_space_sample(n, cfg.max_samples, rng)
            c, n, sg = c[idx], n[idx], sg[idx]
        Sc = _Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg)
    else:
        S = _samples(vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples, rng, True)
    return _register_samples(S, Sc, target, T_init, cfg, prior_cov, T_prior, rng, t0)


def _prior_of(cfg: ICPConfig, prior_cov: np.ndarray | None, T_init: np.ndarray, T_prior: np.ndarray | None):
    """(the prior's mean, its information or None, the solver's prior observation or None)."""
    T_pr = T_init if T_prior is None else np.asarray(T_prior, float)
    Pinv = _prior_information(prior_cov) if cfg.prior_in_solution else None
    return T_pr, Pinv, (None if Pinv is None else (T_pr, Pinv))


def _register_samples(S, Sc: _Samples | None, target: ReferenceModel, T_init: np.ndarray, cfg: ICPConfig,
                      prior_cov: np.ndarray | None, T_prior: np.ndarray | None, rng, t0: float,
                      coarse_done: tuple[np.ndarray, int] | None = None) -> RegistrationResult:
    """:func:`register_voxels` from the source samples on: ``S`` the fine samples (or a future of them),
    ``Sc`` the coarse ones, ``rng`` the generator that made them (the perturbation test draws from it
    next), ``t0`` the start time; ``coarse_done``: the coarse stage already run (:func:`register_pair`)."""
    T_pr, Pinv, prior = _prior_of(cfg, prior_cov, T_init, T_prior)
    v = target.voxel_size
    enough_target = len(target.fine.centroids) >= 10
    if enough_target:
        T, iters, converged, dmax, k = _solve(S, Sc, target, T_init, cfg, prior, coarse_done)
    S = S.result() if hasattr(S, "result") else S
    n_samples = len(S.p)
    bad = np.full((6, 6), np.nan)
    if n_samples < cfg.min_correspondences or not enough_target:
        return RegistrationResult(T_init.copy(), np.eye(6) * 1e6, False, "rejected",
                                  [f"too few planar voxels: {n_samples} source samples, "
                                   f"{len(target.fine.centroids)} target planes (minimum {cfg.min_correspondences})"],
                                  n_samples=n_samples, time_s=time.perf_counter() - t0)

    # the free-space test (the pose and the samples are final) on the second core while this one makes
    # the final correspondences and the covariance
    fs_job = None if target.min_range_image is None else parallel.submit(_freespace_counts, S, T, target, cfg)
    # final correspondences and statistics
    c = _correspond(S, target.fine, T, dmax, cfg, None)
    dirs_final: list = []
    H, g, J = _normal_eq(c, min_support=cfg.min_support_solve, dirs=dirs_final)
    ok = c.ok
    n_corr = int(ok.sum())
    r, w = c.r[ok], c.w[ok]
    inl = np.abs(c.z[ok]) <= 3.0 * c.k
    overlap = float(inl.sum()) / max(n_samples, 1)
    # RMS of the residuals scaled to the median sample noise (a far single point counts as noisy as a
    # dense near voxel would be: the test is about the fit, not about the range mix)
    rms = float(np.sqrt(np.mean(c.z[ok][inl] ** 2))) if inl.any() else float("nan")
    reasons_rej: list[str] = []
    reasons_flag: list[str] = []

    if n_corr < cfg.min_correspondences:
        reasons_rej.append(f"too few correspondences: {n_corr} (minimum {cfg.min_correspondences})")
        return RegistrationResult(T, bad if n_corr < 6 else np.eye(6) * 1e6, False, "rejected", reasons_rej,
                                  overlap_fraction=overlap, n_correspondences=n_corr, n_samples=n_samples,
                                  rms_m=rms, iterations=iters, converged=converged,
                                  time_s=time.perf_counter() - t0)

    sw = float(w.sum())
    s0sq = float(np.sum(w * r * r) / max(sw - 6.0, 1.0))
    qm = c.q[ok][inl] if inl.sum() > 6 else c.q[ok]
    # the correlation factor n / n_eff (cells of correlation_length holding a correspondence): the
    # ``inflation`` model's, and what the weak-direction floor and the study variants take
    f_corr = max(float(inl.sum()) / max(_effective_count(qm, cfg.correlation_length), 1), 1.0)
    # covariance via eigen-decomposition (safe for singular H: undetermined -> huge variance)
    eH, vH = np.linalg.eigh(H)
    eH_floor = max(eH.max(), 1e-300) * 1e-14
    Hinv = (vH / np.maximum(eH, eH_floor)) @ vH.T
    C_text = s0sq * Hinv
    # the surface-bias term on the directions the data determine (an undetermined one keeps its huge
    # textbook variance; squaring its 1/eigenvalue in the sandwich would only make rounding noise)
    det = eH > max(eH.max(), 1e-300) * 1e-10
    Hinv_d = (vH[:, det] / eH[det]) @ vH[:, det].T
    # C_edge (below) on the second core while this one makes the model's covariance and the expected RMS
    edge_job = parallel.submit(edge_covariance, c, ok, S, T, J, w, Hinv_d, v)
    C_bias = None
    if cfg.covariance_model == "surface_bias":
        C_bias = surface_bias_covariance(c.q[ok], c.nt[ok], J, w, Hinv_d, cfg, patches=cfg.bias_patches, origin=T[:3, 3])
        C = C_text + C_bias
        # the factor by which the model widens the textbook translation variance (reported)
        inflation = float(np.trace(C[:3, :3]) / max(np.trace(C_text[:3, :3]), 1e-300))
    elif cfg.covariance_model == "inflation":
        inflation = f_corr
        C = inflation * C_text
    else:
        raise ValueError(f"unknown covariance_model {cfg.covariance_model!r} (inflation | surface_bias)")
    # the error a correspondence carries whatever the noise: a source and a target plane whose normals
    # differ by theta (two faces of an edge or a corner in one voxel, a curved surface) have no common
    # plane: their centroid-to-plane distance is ambiguous by ~ (v / 2) sin(theta), independently per
    # correspondence, and it does not average down with the point count.  A direction that only a
    # few such planes face (large_hall 1->3: two corner voxels 17 deg apart fix it) gets that spread
    rms_exp = _expected_rms(S, target.fine, c, ok, inl, T)      # (for the RMS test below)
    C_edge = edge_job.result()
    C = C + C_edge
    C = 0.5 * (C + C.T)
    lever = float(np.sqrt(np.mean(np.sum((qm - qm.mean(axis=0)) ** 2, axis=1))))
    # weak directions: from the information shape (the textbook covariance) for surface_bias, whose
    # bias term floors every direction; the absolute floor on the correlation-inflated textbook sigma
    C_shape = C_text if cfg.covariance_model == "surface_bias" else None
    C_floor = f_corr * C_text + C_edge if cfg.covariance_model == "surface_bias" else None
    def weak_of(C_):
        w0 = _determinability(C_, max(lever, 1e-3), cfg, C_shape, C_floor)
        return w0 + _support(c, ok, C_, cfg, {tuple(np.round(w_["axis"], 6)) for w_ in w0}, C_shape)

    weak = weak_of(C)
    if C_floor is not None and weak:
        # along a weakly determined direction the surface-bias model (a bias per plane patch, averaged
        # over the many patches that face a direction) does not hold: few patches or a short lever fix
        # it, and their correlated errors are what the correlation-inflated sigma bounds; the same
        # directions again, their sigmas now the raised ones
        C = _raise_along(C, C_floor, weak)
        weak = weak_of(C)
    C_data = C
    diag_cov = None
    if COVARIANCE_DIAGNOSTICS:
        # the models side by side on the same correspondences (study only)
        extra = {"inflation": f_corr * C_text + C_edge}
        for pt in ("cells", "strips"):
            extra["surface_bias_" + pt] = C_text + C_edge + surface_bias_covariance(
                c.q[ok], c.nt[ok], J, w, Hinv_d, cfg, patches=pt, origin=T[:3, 3])
        diag_cov = _sandwich_diagnostics(c, J, w, r, Hinv, cfg.correlation_length, C_bias, extra)
    prior_notes: list[str] = []
    if prior is not None and dirs_final:
        # along the directions the data do not determine the prior is an observation of the
        # solution: C = (C_data^-1 + P_u^-1)^-1
        if cfg.covariance_model == "inflation":
            sig2 = inflation * s0sq
            Hp = H + sig2 * _prior_on(dirs_final, Pinv)
            e2, v2 = np.linalg.eigh(0.5 * (Hp + Hp.T))
            C = sig2 * (v2 / np.maximum(e2, max(e2.max(), 1e-300) * 1e-14)) @ v2.T + C_edge
        else:
            ed, vd = np.linalg.eigh(C_data)
            info = (vd / np.maximum(ed, max(ed.max(), 1e-300) * 1e-14)) @ vd.T
            Hp = info + _prior_on(dirs_final, Pinv)
            e2, v2 = np.linalg.eigh(0.5 * (Hp + Hp.T))
            C = (v2 / np.maximum(e2, max(e2.max(), 1e-300) * 1e-14)) @ v2.T
        C = 0.5 * (C + C.T)
        # where does the prior carry (most of) the information?  report those directions
        ep, vp = np.linalg.eigh(C_data[:3, :3])
        for i in (2, 1, 0):
            u = vp[:, i]
            s_d = float(np.sqrt(max(ep[i], 0.0)))
            s_c = float(np.sqrt(max(u @ C[:3, :3] @ u, 0.0)))
            if s_c < 0.7 * s_d:
                prior_notes.append(
                    f"translation along {_fmt_axis(u)} not determined by the scan data (sigma from the data "
                    f"{_fmt_len(s_d)}): the prior is kept there, sigma {_fmt_len(s_c)} with the prior")
    Sd = np.r_[np.ones(3), np.full(3, max(lever, 1e-3))]
    Cs = C * np.outer(Sd, Sd)
    ec = np.linalg.eigvalsh(Cs)
    info_eig = np.sort(1.0 / np.maximum(ec, 1e-300))
    cond = float(info_eig[-1] / max(info_eig[0], 1e-300))

    # --- failure tests
    if overlap < cfg.min_overlap:
        reasons_rej.append(f"overlap too small: {overlap:.0%} of {n_samples} source voxels found a target "
                           f"plane within {dmax:.3f} m (minimum {cfg.min_overlap:.0%})")
    # what the residual RMS should be at the true pose: each residual is the distance of a source
    # plane's centroid from its target plane, and two scans sample a surface differently (incidence,
    # occlusion, a facade's recesses within a 0.25 m voxel), so the two centroids differ along the
    # normal by up to the planes' own thickness - whatever the range noise (which the thickness
    # includes).  The test asks: are the residuals larger than these matched surfaces allow?
    # (never below the old bounds: the configured noise, and the thickness a fine voxel may have as a
    # plane, v sqrt(max_planarity / 6) - lambda_min <= max_planarity sum(lambda), sum ~ v^2 / 6 - so
    # the expectation only widens the test where the matched planes are thicker than that: ancestor
    # normals of 2-8 v, facades with recesses)
    rms_plane = v * np.sqrt(max(cfg.max_planarity, cfg.max_source_planarity) / 6.0)
    rms_lim = max(cfg.max_rms_factor * cfg.noise_m, rms_plane, rms_exp)
    if not np.isfinite(rms) or rms > rms_lim:
        reasons_rej.append(f"residual RMS {rms * 1e3:.2f} mm is {rms / cfg.noise_m:.1f} x the configured noise "
                           f"{cfg.noise_m * 1e3:.1f} mm (limit {rms_lim * 1e3:.1f} mm: {cfg.max_rms_factor:.1f} x the "
                           f"noise, the thickness a {v:.2f} m voxel may have as a plane ({rms_plane * 1e3:.1f} mm) or the RMS "
                           f"thickness of the matched planes ({rms_exp * 1e3:.1f} mm))")
    if not converged:
        reasons_rej.append(f"did not converge in {iters} iterations")
    fs = float("nan")
    if fs_job is not None:
        n_viol, n_seen = fs_job.result()
        if n_seen:
            fs = n_viol / n_seen
            if fs > cfg.max_freespace_fraction:
                reasons_rej.append(
                    f"free-space conflict: {fs:.0%} of the source voxels lie in space the target "
                    f"scanner saw through (more than {cfg.freespace_margin_m:.2f} m, plus the image's 1 deg "
                    f"reach along the ray, before its nearest return; limit {cfg.max_freespace_fraction:.0%})")
    chi2 = None
    if prior_cov is not None:
        d = delta(T, T_pr)
        Sig = np.asarray(prior_cov, float) + C_data
        try:
            chi2 = float(d @ np.linalg.solve(Sig, d))
        except np.linalg.LinAlgError:
            chi2 = float(d @ np.linalg.pinv(Sig) @ d)
        if chi2 > cfg.prior_chi2:
            (reasons_rej if cfg.prior_reject else reasons_flag).append(
                f"disagrees with the prior: chi-square {chi2:.1f} > {cfg.prior_chi2:.1f} (6 dof, p=0.999); "
                f"moved {np.linalg.norm(d[:3]) * 1e3:.0f} mm and {np.degrees(np.linalg.norm(d[3:])):.2f} deg "
                f"from the prior")
    jumps: list[dict] = []
    if cfg.perturb_check and not reasons_rej:
        Cinv_ok = C + np.diag(np.r_[np.full(3, (0.1 * cfg.noise_m) ** 2), np.full(3, 1e-10)])
        for _ in range(cfg.perturb_runs):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            a = rng.normal(size=3)
            a /= np.linalg.norm(a)
            dp = np.r_[u * cfg.perturb_translation_m, a * np.radians(cfg.perturb_rotation_deg)]
            T2, *_ = _solve(S, Sc, target, boxplus(T, dp), cfg, prior)
            dd = delta(T2, T)
            c2 = float(dd @ np.linalg.solve(2 * Cinv_ok, dd))
            jumps.append({"start_offset": dp.tolist(), "delta": dd.tolist(), "chi2": c2})
            if c2 > cfg.prior_chi2:
                reasons_flag.append(
                    f"jump on re-run from a start perturbed by {cfg.perturb_translation_m * 1e3:.0f} mm / "
                    f"{cfg.perturb_rotation_deg:.1f} deg: converged {np.linalg.norm(dd[:3]) * 1e3:.2f} mm / "
                    f"{np.degrees(np.linalg.norm(dd[3:])):.4f} deg away (chi-square {c2:.1f} > {cfg.prior_chi2:.1f})")
                break
    reasons_flag.extend(wd["text"] for wd in weak)
    reasons_flag.extend(prior_notes)
    if reasons_rej:
        status = "rejected"
    elif reasons_flag:
        status = "flagged"
    else:
        status = "accepted"
    return RegistrationResult(
        T=T, covariance=C, accepted=status != "rejected", status=status, reasons=reasons_rej + reasons_flag,
        overlap_fraction=overlap, n_correspondences=n_corr, n_samples=n_samples, rms_m=rms,
        iterations=iters, converged=converged, information_eigenvalues=info_eig, weak_directions=weak,
        condition_number=cond, lever_arm_m=lever, inflation=inflation, covariance_textbook=C_text,
        freespace_fraction=fs, prior_chi2=chi2, perturb_jumps=jumps, time_s=time.perf_counter() - t0,
        covariance_variants=diag_cov)
