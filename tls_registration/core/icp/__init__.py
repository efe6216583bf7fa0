"""Pairwise fine registration (the guide's 5.4): robust point-to-plane ICP on voxel-reduced scans,
with a realistic covariance, per-DOF determinability and failure tests that say why.

Modules: :mod:`.config` (settings), :mod:`.planes` (target planes, source samples, the reference model),
:mod:`.freespace` (the target's min-range image), :mod:`.correspondences` (nearest planes, robust
weights, informative normals), :mod:`.prior` (the prior pose as an observation), :mod:`.solver` (normal
equations, Gauss-Newton, the two stages, the final fit), :mod:`.covariance` (the covariance models),
:mod:`.determinability` (weak directions), :mod:`.acceptance` (the failure tests), :mod:`.reasons`
(their wording), :mod:`.result` (:class:`RegistrationResult`), :mod:`.pairwise` (:func:`register`,
:func:`register_pair`, :func:`register_voxels`: the driver).

Model
-----
*Target* (:class:`ReferenceModel`): the already registered scan A, in its own frame, reduced to
voxels; every voxel with enough points that is planar (surface variation <= ``max_planarity``)
becomes a local plane (centroid c, normal n), stored in a k-d tree.  A second, coarser level
(``coarse_factor`` x voxel) serves the coarse stage.  The scanner origin and a spherical min-range
image are kept for the free-space test.

*Source*: scan B reduced at the same voxel size; the centroids p of its planar-enough voxels are the
samples (at most ``max_samples``, shared equally between normal directions).  A voxel centroid
averages the range noise of its points.

*Minimised*: ``sum_i rho(z_i)`` over the matched samples, with the point-to-plane residual
``r_i = n_i . (R p_i + t - c_i)``, ``z_i = s_i r_i`` scaled to the median match noise (``s_i = min(1,
sigma_med / sigma_i)``, sigma_i the noise of source centroid and target plane along the normal) and the
Geman-McClure kernel, solved by iteratively reweighted Gauss-Newton with weights ``w_i = (k^2 / (k^2 +
z_i^2))^2 s_i^2``, ``k = kernel_sigmas x 1.4826 MAD(z)`` (never below half the noise level, shrinking at
most by half per iteration).  The linearisation is in the parent-frame convention of
:mod:`tls_registration.core.transforms` (``R <- Exp(dphi) R, t <- t + dt``): ``dr/ddt = n``,
``dr/ddphi = (R p) x n``.  A match is the nearest plane centroid within a distance that shrinks from
``max_correspondence_distance`` towards ``1.5 x voxel`` + a few kernel scales, whose (scanner-oriented)
normal agrees with the sample's (cos >= ``normal_cos_min``).  Along a translation direction that fewer
than ``min_support_solve`` matched planes face, and along one whose information comes mostly from
planes grazing it, those planes' normals lose their component along it; with a prior covariance the
prior enters there as an observation ``delta(T, T_prior) ~ N(0, P)``.  A tiny Levenberg damping keeps
undetermined directions at their start values.  Two stages: coarse (voxel x ``coarse_factor``, wide
distance) then fine.

Covariance
----------
C is 6x6 in the order (x, y, z, rx, ry, rz), metres and radians, in the TARGET frame, in the
parent-frame perturbation convention of ``transforms.py``, for ``T_target_source``.  Every model starts
from the textbook ``s0^2 H^-1``, ``H = J^T W J`` at the solution and ``s0^2 = sum(w r^2) / (sum(w) - 6)``
the a-posteriori variance of unit weight; none changes the solution.  ``covariance_model``:

* ``surface_bias`` (default): ``C = s0^2 H^-1 + C_bias``.  A voxel centroid is offset from its surface
  along the normal where the voxel faces cut the range noise, coherently over a surface patch, and
  the fit absorbs that offset into the pose without a trace in the residuals.  Each patch s (a strip
  of one plane along which its level in the voxel grid is constant, of width at least
  ``correlation_length``, per signed normal direction) gets an offset of RMS ``sigma_b = sigma_n
  sqrt(2 I sigma_n / v)`` (the truncated-normal mean over a uniform grid position, ``I = 0.320``,
  sigma_n = ``noise_m``), scaled per correspondence by the incidence factor ``sqrt(c_s^3 + c_t^3)``
  (c: |cos| between each scanner's ray and the normal), and propagated through the normal equations:
  ``C_bias = sigma_b^2 H^-1 (sum_s a_s a_s^T) H^-1``, ``a_s = sum_(i in s) f_i w_i J_i``
  (:func:`surface_bias_covariance`).  Along a weakly determined direction e, where few patches or a
  short lever fix it, C is raised to the correlation-inflated covariance below by the rank-one update
  ``C + a (C e)(C e)^T``, ``a = (e^T C_floor e - e^T C e) / (e^T C e)^2`` (:func:`raise_along`).
* ``inflation``: ``C = f s0^2 H^-1``, ``f = n / n_eff``, n_eff the number of cells of edge
  ``correlation_length`` holding an inlier correspondence (the effective number of observations).

Both add ``C_edge = H^-1 (sum_i w_i^2 h_i e_i^2 J_i J_i^T) H^-1`` (:func:`edge_covariance`): a
correspondence whose source and target normals differ by theta (two faces of an edge in one voxel) is
ambiguous by ``e_i = (v / 2) sin(theta)`` along the normal, of which the fit absorbs the part ``h_i``
(its leverage ``w_i J_i H^-1 J_i^T``).  With a prior, along the directions the data do not determine
``C = (C_data^-1 + P_u)^-1``, P_u the prior's information there.  ``inflation`` in the result is f, or
for ``surface_bias`` ``tr(C_t) / tr(C_t textbook)`` of the translation block.

Determinability
---------------
From the marginal covariance blocks (Schur complements of H): eigen-decomposition of the 3x3
translation and rotation blocks, rotation sigmas scaled to a metric displacement by the lever arm L
(RMS distance of the matched samples from their centroid).  A direction is *weakly determined* when
its metric sigma on the information shape (the textbook covariance) exceeds ``weak_ratio`` x the lower
median of the six, and its correlation-inflated sigma exceeds ``weak_min_sigma_m``; or, for a
translation, when fewer than ``min_support`` matched planes face it (``|n.u| >= 0.5``).  The information
eigenvalues and condition number are those of the scaled information matrix (rotations in metres of
arc at L).

Acceptance tests (``reasons`` in plain words with numbers)
---------------------------------------------------------
rejected: too few planar voxels or correspondences; overlap fraction (matched inliers / all source
samples) below ``min_overlap`` counted by voxel and by the surface area the samples stand for
(:func:`~.planes.area_weights`); RMS above the largest of ``max_rms_factor`` x ``noise_m``, the thickness a
voxel may have as a plane (``voxel_size x sqrt(max_planarity / 6)``) and the RMS thickness of the
matched planes themselves (:func:`expected_rms`); no convergence; free-space violation (more than
``max_freespace_fraction`` of the matched source samples lie closer to the target scanner than its
nearest return in that direction, by ``freespace_margin_m``); disagreement with the prior (chi-square,
6 dof, on ``delta(T, T_prior)`` with ``prior_cov + C``) when ``prior_reject``.  flagged (accepted, but
check): disagreement with the prior otherwise; a jump when re-run from perturbed starts
(``perturb_check``); weakly determined directions; directions held by the prior.
"""

from __future__ import annotations

from .config import CHI2_6DOF_999, ICPConfig
from .correspondences import GRAZING_COS, Correspondences, FinalFit, correspond, informative_normals
from .covariance import (
    TRUNCATION_INTEGRAL,
    DataCovariance,
    data_covariance,
    edge_covariance,
    incidence_bias_factor,
    raise_along,
    surface_bias_covariance,
    surface_bias_sigma,
)
from .determinability import determinability, support
from .freespace import AZ_BINS, EL_BINS, min_range_image, spherical_bins
from .pairwise import register, register_pair, register_voxels
from .planes import PlaneLevel, ReferenceModel, Samples, source_samples, voxel_planes
from .result import RegistrationResult
from .solver import final_fit, normal_equations, solve

__all__ = [
    "ICPConfig",
    "CHI2_6DOF_999",
    "ReferenceModel",
    "RegistrationResult",
    "register",
    "register_pair",
    "register_voxels",
    # the pieces other modules, the tests and the covariance study use
    "PlaneLevel",
    "Samples",
    "voxel_planes",
    "source_samples",
    "AZ_BINS",
    "EL_BINS",
    "spherical_bins",
    "min_range_image",
    "Correspondences",
    "correspond",
    "informative_normals",
    "GRAZING_COS",
    "normal_equations",
    "solve",
    "FinalFit",
    "final_fit",
    "DataCovariance",
    "data_covariance",
    "TRUNCATION_INTEGRAL",
    "surface_bias_sigma",
    "surface_bias_covariance",
    "incidence_bias_factor",
    "edge_covariance",
    "raise_along",
    "determinability",
    "support",
]
