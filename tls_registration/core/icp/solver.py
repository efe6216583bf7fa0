"""The solver: point-to-plane normal equations and Gauss-Newton in the parent-frame perturbation
convention, the coarse and fine stages, and the final fit at the solution (:func:`final_fit`)."""

from __future__ import annotations

import numpy as np

from ..transforms import boxplus, delta
from .config import ICPConfig
from .correspondences import Correspondences, FinalFit, correspond, informative_arms, informative_normals
from .covariance import correlation_inflation
from .planes import PlaneLevel, ReferenceModel, Samples
from .prior import prior_on


def normal_equations(c: Correspondences, clean: bool = True, min_support: int = 0, dirs: list | None = None):
    """H, g, J; with ``dirs`` (a list) it receives the directions taken out for lack of support: the
    translations (3-vectors, :func:`informative_normals`) and the rotation axes (6-vectors ``(0, 0, 0,
    u)``, :func:`informative_arms`)."""
    sel = np.flatnonzero(c.ok)  # (row gathers by index: cheaper than a boolean mask)
    nt, q, r, w = (np.take(c.nt, sel, axis=0), np.take(c.q, sel, axis=0), np.take(c.r, sel), np.take(c.w, sel))
    J = np.empty((len(r), 6))
    inl = np.abs(np.take(c.z, sel)) <= 3.0 * c.k if c.z is not None else None
    if clean:
        J[:, :3], cl = informative_normals(nt, w, inl, min_support)
        if dirs is not None:
            dirs.extend(u for u in cl if np.sum(inl & (np.abs(nt @ u) >= 0.5)) < min_support)
    else:
        J[:, :3] = nt
    # the rotation's moment arm is R p = q - t, not q: the pose is perturbed as R <- Exp(dphi) R,
    # t <- t + dt (transforms.boxplus, the covariance convention), which turns the source about its own
    # origin; with q (a turn about the target origin, the translation turning with it) H, the steps and
    # the covariance would belong to the parameters (dt - dphi x t, dphi), and the stated covariance would
    # put a yaw's uncertainty into the lateral translation by the baseline |t|
    if c.t is not None:
        q = q - c.t
    # np.cross(q, nt), the same products and differences, without its copies and axis moves
    J[:, 3] = q[:, 1] * nt[:, 2] - q[:, 2] * nt[:, 1]
    J[:, 4] = q[:, 2] * nt[:, 0] - q[:, 0] * nt[:, 2]
    J[:, 5] = q[:, 0] * nt[:, 1] - q[:, 1] * nt[:, 0]
    if clean:
        J[:, 3:], rot = informative_arms(J[:, 3:], nt, w, inl, min_support)
        if dirs is not None:
            dirs.extend(rot)
    Jw = J * w[:, None]
    return Jw.T @ J, Jw.T @ r, J


def unit_variance(c: Correspondences) -> float:
    """The a-posteriori variance of unit weight ``sum(w r^2) / (sum(w) - 6)`` of the matches (floored)."""
    ok = c.ok
    return max(float(np.sum(c.w[ok] * c.r[ok] ** 2) / max(c.w[ok].sum() - 6.0, 1.0)), 1e-12)


def gauss_newton(
    S: Samples,
    L: PlaneLevel,
    T: np.ndarray,
    d0: float,
    dmin: float,
    iters: int,
    cfg: ICPConfig,
    k0: float | None = None,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, int, bool, float, float]:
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
    for it in range(1, iters + 1):  # noqa: B007 - the count of iterations run is returned
        c = correspond(S, L, T, dmax, cfg, k)
        k = c.k
        if c.ok.sum() < 12:
            break
        dirs: list = []
        H, g, _ = normal_equations(c, min_support=cfg.min_support_solve, dirs=dirs)
        lam = 1e-9 * np.trace(H) / 6.0 + 1e-12
        if prior is not None and dirs:
            # (the solver's weight of the prior along undetermined directions keeps the n / n_eff
            # scaling of the data it always had: the solutions do not change with the covariance model)
            sig2 = unit_variance(c) * correlation_inflation(c, cfg)
            Pu = prior_on(dirs, prior[1])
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
        step_small = (
            np.linalg.norm(dx[:3]) < cfg.tol_translation_m and np.linalg.norm(dx[3:]) < cfg.tol_rotation_rad
        ) or float(dx @ H @ dx) / s0sq < 0.01
        if step_small and new_d >= dmax * 0.999:
            converged = True
            dmax = new_d
            break
        dmax = new_d
    return T, it, converged, dmax, (k if k is not None else dmax)


def coarse_stage(
    S_coarse: Samples | None,
    coarse: PlaneLevel | None,
    T0: np.ndarray,
    cfg: ICPConfig,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, int]:
    """The coarse stage of :func:`solve` (none without coarse samples or level): (T, iterations)."""
    T = np.asarray(T0, float).copy()
    if S_coarse is None or coarse is None:
        return T, 0
    T, n, _, _, _ = gauss_newton(
        S_coarse, coarse, T, cfg.coarse_max_distance, 1.5 * coarse.voxel_size, cfg.coarse_iterations, cfg, prior=prior
    )
    return T, n


def solve(
    S_fine: Samples,
    S_coarse: Samples | None,
    target: ReferenceModel,
    T0: np.ndarray,
    cfg: ICPConfig,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
    coarse_done: tuple[np.ndarray, int] | None = None,
):
    """Coarse then fine stage: (T, iterations, converged, final dmax, final kernel scale).
    ``coarse_done``: the coarse stage's (T, iterations) if already run (:func:`register_pair`)."""
    T, iters = coarse_stage(S_coarse, target.coarse, T0, cfg, prior) if coarse_done is None else coarse_done
    v = target.voxel_size
    if hasattr(S_fine, "result"):  # made on the other core during the coarse stage
        S_fine = S_fine.result()
    if len(S_fine.p) < cfg.min_correspondences:
        return T, iters, False, cfg.max_correspondence_distance, cfg.max_correspondence_distance
    T, n, conv, dmax, k = gauss_newton(
        S_fine, target.fine, T, cfg.max_correspondence_distance, 1.5 * v, cfg.max_iterations, cfg, k0=None, prior=prior
    )
    return T, iters + n, conv, dmax, k


def final_fit(S: Samples, L: PlaneLevel, T: np.ndarray, dmax: float, cfg: ICPConfig) -> FinalFit:
    """The correspondences of the samples ``S`` with the plane level ``L`` at the solution ``T`` within
    the last search distance ``dmax``, a fresh robust kernel, and the normal equations on them (the
    directions without support taken out, as the solver took them out)."""
    c = correspond(S, L, T, dmax, cfg, None)
    dirs: list = []
    H, _, J = normal_equations(c, min_support=cfg.min_support_solve, dirs=dirs)
    ok = c.ok
    inl = np.abs(c.z[ok]) <= 3.0 * c.k
    return FinalFit(c, H, J, dirs, c.r[ok], c.w[ok], inl, len(S.p), float(dmax), S.area)
