"""The pairwise driver: :func:`register`, :func:`register_pair` and :func:`register_voxels`, with the
threads that make the two scans' samples and planes side by side."""
from __future__ import annotations

import dataclasses
import threading
import time
from concurrent.futures import Future

import numpy as np

from .. import parallel
from ..transforms import boxplus, delta
from ..voxels import VoxelCloud, reduce
from .acceptance import expected_rms, freespace_counts
from .config import ICPConfig
from .correspondences import correspond
from .covariance import (COVARIANCE_DIAGNOSTICS, _sandwich_diagnostics, edge_covariance, effective_count,
                         raise_along, surface_bias_covariance)
from .determinability import determinability, format_axis, format_length, support
from .freespace import min_range_image
from .planes import PlaneLevel, ReferenceModel, Samples, kdtree, normal_space_sample, source_samples, voxel_planes
from .prior import prior_of, prior_on
from .result import RegistrationResult
from .solver import coarse_stage, normal_equations, solve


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
        img = None if origin is None else min_range_image(pts_a, origin)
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
    img_task = None if origin is None else _Once(min_range_image, pts_a, origin)
    fut = parallel.submit(_pair_source_side, points_b, vp_b, cfg, fac, rng, a_ready, coarse_src, img_task)
    try:
        with parallel.serial():
            va = reduce(pts_a, v, viewpoint=np.zeros(3) if origin is None else origin)
            coarse = None
            if fac:
                coarse = PlaneLevel.build(va.coarsen(fac), cfg.min_target_points, max(cfg.max_planarity, 0.06),
                                          parent=False)
            a_ready.set_result(va)
            Sc = coarse_src.result()
            # the coarse stage as solve runs it (the source's coarse factor is the target level's)
            coarse_done: tuple | BaseException | None = None
            if Sc is not None and coarse is not None:
                try:
                    _, _, prior = prior_of(cfg, prior_cov, T_init, T_prior)
                    coarse_done = coarse_stage(Sc, coarse, T_init, cfg, prior)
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
    return register_samples(S, Sc, target, T_init, cfg, prior_cov, T_prior, rng, t0,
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
            c, n, sg = voxel_planes(vcs.coarsen(fac), cfg.min_source_points, max(cfg.max_source_planarity, 0.06), False)
            sub = bool(cfg.max_samples and len(c) > cfg.max_samples)
            cn = (c, n, sg)
            if not sub:
                coarse_src.set_result(Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg))
        else:
            coarse_src.set_result(None)
        S = source_samples(vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples, rng, True)
        if sub:
            c, n, sg = cn
            idx = normal_space_sample(n, cfg.max_samples, rng)
            c, n, sg = c[idx], n[idx], sg[idx]
            coarse_src.set_result(Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg))
        if img_task is not None and not a_ready.done():
            img_task.run()               # (A's cloud is not ready yet: the image meanwhile)
        va = a_ready.result()
        c, n, sg, sp = voxel_planes(va, cfg.min_target_points, cfg.max_planarity, True, spread=True)
        fine = PlaneLevel(va.voxel_size, c, n, kdtree(c), sg, sp)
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
        S = parallel.submit(source_samples, vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples,
                            rng, True)
        c, n, sg = voxel_planes(vcc, cfg.min_source_points, max(cfg.max_source_planarity, 0.06), False)
        if cfg.max_samples and len(c) > cfg.max_samples:
            S.result()                    # the random subsets in the same order: fine first
            idx = normal_space_sample(n, cfg.max_samples, rng)
            c, n, sg = c[idx], n[idx], sg[idx]
        Sc = Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg)
    else:
        S = source_samples(vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples, rng, True)
    return register_samples(S, Sc, target, T_init, cfg, prior_cov, T_prior, rng, t0)


def register_samples(S, Sc: Samples | None, target: ReferenceModel, T_init: np.ndarray, cfg: ICPConfig,
                     prior_cov: np.ndarray | None, T_prior: np.ndarray | None, rng, t0: float,
                      coarse_done: tuple[np.ndarray, int] | None = None) -> RegistrationResult:
    """:func:`register_voxels` from the source samples on: ``S`` the fine samples (or a future of them),
    ``Sc`` the coarse ones, ``rng`` the generator that made them (the perturbation test draws from it
    next), ``t0`` the start time; ``coarse_done``: the coarse stage already run (:func:`register_pair`)."""
    T_pr, Pinv, prior = prior_of(cfg, prior_cov, T_init, T_prior)
    v = target.voxel_size
    enough_target = len(target.fine.centroids) >= 10
    if enough_target:
        T, iters, converged, dmax, k = solve(S, Sc, target, T_init, cfg, prior, coarse_done)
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
    fs_job = None if target.min_range_image is None else parallel.submit(freespace_counts, S, T, target, cfg)
    # final correspondences and statistics
    c = correspond(S, target.fine, T, dmax, cfg, None)
    dirs_final: list = []
    H, g, J = normal_equations(c, min_support=cfg.min_support_solve, dirs=dirs_final)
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
    f_corr = max(float(inl.sum()) / max(effective_count(qm, cfg.correlation_length), 1), 1.0)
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
    rms_exp = expected_rms(S, target.fine, c, ok, inl, T)      # (for the RMS test below)
    C_edge = edge_job.result()
    C = C + C_edge
    C = 0.5 * (C + C.T)
    lever = float(np.sqrt(np.mean(np.sum((qm - qm.mean(axis=0)) ** 2, axis=1))))
    # weak directions: from the information shape (the textbook covariance) for surface_bias, whose
    # bias term floors every direction; the absolute floor on the correlation-inflated textbook sigma
    C_shape = C_text if cfg.covariance_model == "surface_bias" else None
    C_floor = f_corr * C_text + C_edge if cfg.covariance_model == "surface_bias" else None
    def weak_of(C_):
        w0 = determinability(C_, max(lever, 1e-3), cfg, C_shape, C_floor)
        return w0 + support(c, ok, C_, cfg, {tuple(np.round(w_["axis"], 6)) for w_ in w0}, C_shape)

    weak = weak_of(C)
    if C_floor is not None and weak:
        # along a weakly determined direction the surface-bias model (a bias per plane patch, averaged
        # over the many patches that face a direction) does not hold: few patches or a short lever fix
        # it, and their correlated errors are what the correlation-inflated sigma bounds; the same
        # directions again, their sigmas now the raised ones
        C = raise_along(C, C_floor, weak)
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
            Hp = H + sig2 * prior_on(dirs_final, Pinv)
            e2, v2 = np.linalg.eigh(0.5 * (Hp + Hp.T))
            C = sig2 * (v2 / np.maximum(e2, max(e2.max(), 1e-300) * 1e-14)) @ v2.T + C_edge
        else:
            ed, vd = np.linalg.eigh(C_data)
            info = (vd / np.maximum(ed, max(ed.max(), 1e-300) * 1e-14)) @ vd.T
            Hp = info + prior_on(dirs_final, Pinv)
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
                    f"translation along {format_axis(u)} not determined by the scan data (sigma from the data "
                    f"{format_length(s_d)}): the prior is kept there, sigma {format_length(s_c)} with the prior")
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
            T2, *_ = solve(S, Sc, target, boxplus(T, dp), cfg, prior)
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
