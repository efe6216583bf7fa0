"""The acceptance tests of a registration: each returns the plain-words reason (with its numbers)
when a result fails it, else None; a :class:`Verdict` collects them as rejections or flags.

rejected: too few planar voxels or correspondences, too small an overlap, a residual RMS above what
the noise and the matched planes allow, no convergence, a free-space conflict, and (``prior_reject``)
a disagreement with the prior.  flagged: a disagreement with the prior otherwise, a jump on a re-run
from perturbed starts, and the weakly determined directions and those the prior holds."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..overlap import freespace_violations
from ..transforms import boxplus, delta
from .config import ICPConfig
from .correspondences import Correspondences, FinalFit
from .freespace import spherical_bins
from .planes import PlaneLevel, ReferenceModel, Samples

#: target planes a registration needs at least (fewer: rejected before any stage runs)
MIN_TARGET_PLANES = 10


def expected_rms(
    S: Samples, L: PlaneLevel, c: Correspondences, ok: np.ndarray, inl: np.ndarray, T: np.ndarray
) -> float:
    """The residual RMS (scaled residuals ``z`` of the inliers, as the test measures it) expected at
    the true pose from the matched planes themselves: ``sqrt(mean(scale^2 (t_s^2 + t_t^2 + (d sin
    theta)^2)))`` with t_s, t_t the source sample's and the target plane's thickness ``sqrt(lambda_min)``
    (range noise included), theta the angle between the two planes' normals and d the distance of the
    sample from the target centroid along the target plane (two scans' voxel grids differ: the nearest
    target centroid is up to a voxel away, and a normal tilted by theta moves the plane there by
    d sin theta), and ``scale`` the residual's scaling to the median noise (see :func:`correspond`).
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
    return float(np.sqrt(np.mean(sc**2 * (S.spread[sel] ** 2 + L.spreads[jt] ** 2 + tilt2))))


def freespace_counts(S: Samples, T: np.ndarray, target: ReferenceModel, cfg: ICPConfig) -> tuple[int, int]:
    """(violations, tested) of the free-space test of the samples at pose T against the target's image."""
    qa = S.p @ T[:3, :3].T + T[:3, 3] - target.sensor_origin
    b, rs = spherical_bins(qa)
    return freespace_violations(qa, S.n @ T[:3, :3].T, target.min_range_image[b], cfg.freespace_margin_m)


@dataclass
class Verdict:
    """The reasons of a result, in the order the tests ran: rejections first, then flags."""

    rejected: list[str] = field(default_factory=list)
    flagged: list[str] = field(default_factory=list)

    def reject(self, why: str | None) -> None:
        if why:
            self.rejected.append(why)

    def flag(self, why: str | None) -> None:
        if why:
            self.flagged.append(why)

    @property
    def status(self) -> str:
        return "rejected" if self.rejected else "flagged" if self.flagged else "accepted"

    @property
    def reasons(self) -> list[str]:
        return self.rejected + self.flagged


def planes_reason(n_samples: int, n_planes: int, cfg: ICPConfig) -> str | None:
    """Too few source samples (fewer than ``min_correspondences``) or target planes (fewer than
    :data:`MIN_TARGET_PLANES`) to register at all."""
    if n_samples < cfg.min_correspondences or n_planes < MIN_TARGET_PLANES:
        return (
            f"too few planar voxels: {n_samples} source samples, "
            f"{n_planes} target planes (minimum {cfg.min_correspondences})"
        )
    return None


def correspondences_reason(n_corr: int, cfg: ICPConfig) -> str | None:
    """Fewer final correspondences than ``min_correspondences``."""
    if n_corr < cfg.min_correspondences:
        return f"too few correspondences: {n_corr} (minimum {cfg.min_correspondences})"
    return None


def overlap_reason(fit: FinalFit, cfg: ICPConfig) -> str | None:
    """The overlap below ``min_overlap`` counted both ways: matched inliers over all source samples, and
    the surface area they stand for over the source's (:attr:`FinalFit.area_overlap`).  Voxels count a
    scanner's near surfaces many times over and its far ones (sparse single returns) little; the other
    scanner sees the source's near field from afar, so two scans that share a long stretch of surface
    can share few of the source's voxels.  Short of overlap is short by both counts."""
    area = fit.area_overlap
    if fit.overlap < cfg.min_overlap and not area >= cfg.min_overlap:
        by_area = "" if not np.isfinite(area) else f" ({area:.0%} of the surface area they stand for)"
        return (
            f"overlap too small: {fit.overlap:.0%} of {fit.n_samples} source voxels{by_area} found a target "
            f"plane within {fit.dmax:.3f} m (minimum {cfg.min_overlap:.0%})"
        )
    return None


def rms_reason(rms: float, rms_exp: float, voxel_size: float, cfg: ICPConfig) -> str | None:
    """The residual RMS above what the matched surfaces allow at the true pose.

    Each residual is the distance of a source plane's centroid from its target plane, and two scans
    sample a surface differently (incidence, occlusion, a facade's recesses within a coarse voxel), so
    the two centroids differ along the normal by up to the planes' own thickness, whatever the range
    noise (which the thickness includes): ``rms_exp`` (:func:`expected_rms`).  The limit is never below
    ``max_rms_factor`` x the configured noise nor the thickness a fine voxel may have as a plane,
    ``v sqrt(max_planarity / 6)`` (``lambda_min <= max_planarity sum(lambda)``, ``sum ~ v^2 / 6``), so the
    expectation only widens the test where the matched planes are thicker than that (ancestor normals
    of 2-8 v, facades with recesses)."""
    v = voxel_size
    rms_plane = v * np.sqrt(max(cfg.max_planarity, cfg.max_source_planarity) / 6.0)
    rms_lim = max(cfg.max_rms_factor * cfg.noise_m, rms_plane, rms_exp)
    if not np.isfinite(rms) or rms > rms_lim:
        return (
            f"residual RMS {rms * 1e3:.2f} mm is {rms / cfg.noise_m:.1f} x the configured noise "
            f"{cfg.noise_m * 1e3:.1f} mm (limit {rms_lim * 1e3:.1f} mm: {cfg.max_rms_factor:.1f} x the "
            f"noise, the thickness a {v:.2f} m voxel may have as a plane ({rms_plane * 1e3:.1f} mm) or the RMS "
            f"thickness of the matched planes ({rms_exp * 1e3:.1f} mm))"
        )
    return None


def convergence_reason(converged: bool, iters: int) -> str | None:
    """The fine stage stopped at its iteration limit without converging."""
    return None if converged else f"did not converge in {iters} iterations"


def freespace_test(counts: tuple[int, int] | None, cfg: ICPConfig) -> tuple[float, str | None]:
    """(fraction, reason) of the free-space test from its ``counts`` (violations, tested; None: the
    target has no min-range image): more than ``max_freespace_fraction`` of the tested source samples
    lie where the target scanner saw through."""
    if counts is None or not counts[1]:
        return float("nan"), None
    fs = counts[0] / counts[1]
    if fs > cfg.max_freespace_fraction:
        return fs, (
            f"free-space conflict: {fs:.0%} of the source voxels lie in space the target "
            f"scanner saw through (more than {cfg.freespace_margin_m:.2f} m, plus the image's 1 deg "
            f"reach along the ray, before its nearest return; limit {cfg.max_freespace_fraction:.0%})"
        )
    return fs, None


def prior_test(
    T: np.ndarray, T_prior: np.ndarray, prior_cov: np.ndarray | None, C: np.ndarray, cfg: ICPConfig
) -> tuple[float | None, str | None]:
    """(chi-square, reason) of the result's agreement with the prior: ``d^T (P + C)^-1 d`` with
    ``d = delta(T, T_prior)``, against ``prior_chi2`` (6 dof); (None, None) without a prior."""
    if prior_cov is None:
        return None, None
    d = delta(T, T_prior)
    Sig = np.asarray(prior_cov, float) + C
    try:
        chi2 = float(d @ np.linalg.solve(Sig, d))
    except np.linalg.LinAlgError:
        chi2 = float(d @ np.linalg.pinv(Sig) @ d)
    if chi2 > cfg.prior_chi2:
        return chi2, (
            f"disagrees with the prior: chi-square {chi2:.1f} > {cfg.prior_chi2:.1f} (6 dof, p=0.999); "
            f"moved {np.linalg.norm(d[:3]) * 1e3:.0f} mm and {np.degrees(np.linalg.norm(d[3:])):.2f} deg "
            f"from the prior"
        )
    return chi2, None


def perturbation_test(
    T: np.ndarray, C: np.ndarray, cfg: ICPConfig, rng, rerun: Callable[[np.ndarray], np.ndarray]
) -> tuple[list[dict], str | None]:
    """(runs, reason) of the re-run test: up to ``perturb_runs`` runs of ``rerun`` (the solver from a
    start) from ``T`` perturbed by ``perturb_translation_m`` / ``perturb_rotation_deg`` in random
    directions drawn from ``rng``; a run that converges farther than the chi-square bound ``prior_chi2``
    on ``2 C`` (C with a small floor) is a jump: the solution is not the only minimum nearby."""
    jumps: list[dict] = []
    Cinv_ok = C + np.diag(np.r_[np.full(3, (0.1 * cfg.noise_m) ** 2), np.full(3, 1e-10)])
    for _ in range(cfg.perturb_runs):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        dp = np.r_[u * cfg.perturb_translation_m, a * np.radians(cfg.perturb_rotation_deg)]
        T2 = rerun(boxplus(T, dp))
        dd = delta(T2, T)
        c2 = float(dd @ np.linalg.solve(2 * Cinv_ok, dd))
        jumps.append({"start_offset": dp.tolist(), "delta": dd.tolist(), "chi2": c2})
        if c2 > cfg.prior_chi2:
            return jumps, (
                f"jump on re-run from a start perturbed by {cfg.perturb_translation_m * 1e3:.0f} mm / "
                f"{cfg.perturb_rotation_deg:.1f} deg: converged {np.linalg.norm(dd[:3]) * 1e3:.2f} mm / "
                f"{np.degrees(np.linalg.norm(dd[3:])):.4f} deg away (chi-square {c2:.1f} > {cfg.prior_chi2:.1f})"
            )
    return jumps, None
