"""The pairwise driver: :func:`register`, :func:`register_pair` and :func:`register_voxels`, with the
threads that make the two scans' samples and planes side by side, and :func:`register_samples`, which
runs the steps from the samples to the result: the two stages, the final fit, the covariance, the
weak directions, the prior and the acceptance tests."""

from __future__ import annotations

import dataclasses
import threading
import time
from concurrent.futures import Future

import numpy as np

from .. import parallel
from ..noise import estimate_noise, pair_noise
from ..voxels import VoxelCloud, reduce
from .acceptance import (
    MIN_TARGET_PLANES,
    Verdict,
    convergence_reason,
    correspondences_reason,
    expected_rms,
    freespace_counts,
    freespace_test,
    overlap_reason,
    perturbation_test,
    planes_reason,
    prior_test,
    rms_reason,
)
from .config import ICPConfig
from .covariance import data_covariance
from .determinability import information_spectrum, lever_arm, weak_directions
from .freespace import min_range_image
from .planes import (
    PlaneLevel,
    ReferenceModel,
    Samples,
    coarse_source_planes,
    kdtree,
    normal_space_sample,
    source_samples,
    voxel_planes,
)
from .prior import covariance_with_prior, prior_of
from .result import RegistrationResult
from .solver import coarse_stage, final_fit, solve


def register(
    source_points: np.ndarray,
    target: ReferenceModel,
    T_init: np.ndarray,
    config: ICPConfig | None = None,
    prior_cov: np.ndarray | None = None,
) -> RegistrationResult:
    """Register source scan B (points in its own frame) to the target model A.

    T_init: start value of ``T_target_source``.  prior_cov: 6x6 covariance of T_init (our
    convention); enables the prior-consistency test.  Returns a :class:`RegistrationResult`; never
    raises on bad data (a failure is a rejected result with reasons).
    """
    return register_voxels(
        reduce(np.asarray(source_points, float), target.voxel_size, viewpoint=np.zeros(3)),
        target,
        T_init,
        config,
        prior_cov,
    )


def register_pair(
    points_a: np.ndarray,
    points_b: np.ndarray,
    T_init: np.ndarray,
    config: ICPConfig | None = None,
    prior_cov: np.ndarray | None = None,
    T_prior: np.ndarray | None = None,
    sensor_origin=(0.0, 0.0, 0.0),
    source_viewpoint=(0.0, 0.0, 0.0),
) -> RegistrationResult:
    """Register scan B to scan A from the raw points of both (each in its own scanner frame): the
    same result, bit for bit, as ``register_voxels(reduce(points_b, v, viewpoint=source_viewpoint),
    ReferenceModel.build(points_a, sensor_origin=sensor_origin, config=config), ...)``, with the
    independent work of the two scans on the two cores side by side.

    Two threads, each running its tasks alone, one hand-over each way (:func:`_pair_source_side`):
    this one reduces A and makes A's coarse level, the pool reduces B and makes B's coarse samples;
    then this thread runs the coarse stage (it needs nothing else) while the pool makes B's fine
    samples and A's fine planes and their k-d tree, and A's free-space image is made by whichever is
    free first (the pool while it waits for A's cloud or after A's planes, this thread after the coarse
    stage); the fine stage and the tests follow as in :func:`register_voxels`.  (The coarse stage runs
    before it is known whether A has the fine planes a registration needs; without them its result is
    dropped, as :func:`register_voxels` would not have run it.)
    ``sensor_origin``: A's scanner position in A's frame (None: no free-space test, as in
    :meth:`ReferenceModel.build`); ``source_viewpoint``: the point B's normals face (its scanner)."""
    t0 = time.perf_counter()
    cfg = config or ICPConfig()
    pts_a = np.asarray(points_a, dtype=np.float64)
    if cfg.noise_m is None:  # measured: both scans' noise from their own voxels (core/noise.py)
        vp = [np.zeros(3) if o is None else np.asarray(o, float) for o in (sensor_origin, source_viewpoint)]
        na = estimate_noise(reduce(pts_a, cfg.voxel_size, viewpoint=vp[0])).sigma_m
        nb = estimate_noise(reduce(np.asarray(points_b, float), cfg.voxel_size, viewpoint=vp[1])).sigma_m
        cfg = dataclasses.replace(cfg, noise_m=pair_noise(na, nb))
    origin = None if sensor_origin is None else np.asarray(sensor_origin, float)
    vp_b = None if source_viewpoint is None else np.asarray(source_viewpoint, float)
    if parallel.WORKERS < 2 or parallel.is_serial():
        return _pair_serial(pts_a, points_b, T_init, cfg, prior_cov, T_prior, origin, vp_b)

    T_init = np.asarray(T_init, float)
    rng = np.random.default_rng(cfg.seed)
    # A's coarse level: as ReferenceModel.from_voxels makes it
    fac = int(round(cfg.coarse_factor)) if cfg.coarse_factor and cfg.coarse_factor > 0 else 0
    a_ready: Future = Future()  # A's cloud with its coarse level merged (this thread -> the pool)
    coarse_src: Future = Future()  # B's coarse samples (the pool -> this thread)
    # A's free-space image: made by the thread free first (the pool, if A's cloud is not ready when it
    # has B's samples; else this one after the coarse stage)
    img_task = None if origin is None else _Once(min_range_image, pts_a, origin)
    fut = parallel.submit(_pair_source_side, points_b, vp_b, cfg, fac, rng, a_ready, coarse_src, img_task)
    try:
        va, coarse, Sc, coarse_done, img = _pair_target_side(
            pts_a, origin, cfg, fac, T_init, prior_cov, T_prior, a_ready, coarse_src, img_task
        )
    except BaseException as e:
        if not a_ready.done():
            a_ready.set_exception(e)
        raise
    finally:
        S, fine = fut.result()  # (re-raises the pool's error)
    target = ReferenceModel(float(va.voxel_size), fine, coarse, va.keys, origin, img, int(va.counts.sum()))
    va.drop_coarser()
    if isinstance(coarse_done, BaseException) and len(fine.centroids) >= MIN_TARGET_PLANES:
        raise coarse_done
    return register_samples(
        S, Sc, target, T_init, cfg, prior_cov, T_prior, rng, t0, None if Sc is None or coarse is None else coarse_done
    )


def _pair_serial(
    pts_a: np.ndarray,
    points_b,
    T_init: np.ndarray,
    cfg: ICPConfig,
    prior_cov,
    T_prior,
    origin: np.ndarray | None,
    vp_b: np.ndarray | None,
) -> RegistrationResult:
    """:func:`register_pair` on one thread: B reduced with the levels its samples and the coarse stage
    read, A's model with its free-space image from A's points, then :func:`register_voxels`."""
    v = cfg.voxel_size
    vcs = reduce(np.asarray(points_b, float), v, viewpoint=vp_b)
    for f in (2, 4, 8):  # the levels the samples' plane test and the coarse stage read
        vcs.coarsen(f)
    img = None if origin is None else min_range_image(pts_a, origin)
    va = reduce(pts_a, v, viewpoint=np.zeros(3) if origin is None else origin)
    target = ReferenceModel.from_voxels(va, sensor_origin=None, config=cfg)
    target = dataclasses.replace(target, sensor_origin=origin, min_range_image=img)
    return register_voxels(vcs, target, T_init, cfg, prior_cov, T_prior)


def _pair_target_side(
    pts_a: np.ndarray,
    origin: np.ndarray | None,
    cfg: ICPConfig,
    fac: int,
    T_init: np.ndarray,
    prior_cov,
    T_prior,
    a_ready: Future,
    coarse_src: Future,
    img_task: _Once | None,
):
    """This thread's part of :func:`register_pair` (serial numpy: the pool runs the other part): A's
    reduction and coarse level (handed to the pool), the coarse stage on B's coarse samples as
    :func:`~.solver.solve` runs it (an error kept, to be raised only if :func:`register_voxels` would
    have run the stage), then A's free-space image unless the pool has made it.  Returns (A's cloud,
    A's coarse level, B's coarse samples, the coarse stage's (T, iterations) or its error or None, the
    image)."""
    with parallel.serial():
        va = reduce(pts_a, cfg.voxel_size, viewpoint=np.zeros(3) if origin is None else origin)
        coarse = None
        if fac:
            coarse = PlaneLevel.build(
                va.coarsen(fac), cfg.min_target_points, max(cfg.max_planarity, 0.06), parent=False
            )
        a_ready.set_result(va)
        Sc = coarse_src.result()
        # the coarse stage as solve runs it (the source's coarse factor is the target level's)
        coarse_done: tuple | BaseException | None = None
        if Sc is not None and coarse is not None:
            try:
                _, _, prior = prior_of(cfg, prior_cov, T_init, T_prior)
                coarse_done = coarse_stage(Sc, coarse, T_init, cfg, prior)
            except Exception as e:  # raised by register_pair only if register_voxels would have run it
                coarse_done = e
        img = None if img_task is None else img_task.result()
    return va, coarse, Sc, coarse_done, img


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
        except BaseException as e:  # (handed to result())
            self._fut.set_exception(e)

    def result(self):
        self.run()
        return self._fut.result()


def _pair_source_side(
    points_b, vp_b, cfg: ICPConfig, fac: int, rng, a_ready: Future, coarse_src: Future, img_task: _Once | None = None
):
    """The pool's part of :func:`register_pair`: B's reduction, its coarse samples (handed over as soon
    as they exist, unless they need a random subset: the fine samples draw from ``rng`` first), its fine
    samples, A's free-space image (``img_task``) if A's cloud is not ready then, and - once the other
    thread has A's cloud and coarse level - A's fine planes and k-d tree (as
    :meth:`ReferenceModel.from_voxels` makes them), then the image if the other thread has not taken
    it.  Returns (fine samples, A's fine level)."""
    v = cfg.voxel_size
    try:
        vcs = reduce(np.asarray(points_b, float), v, viewpoint=vp_b)
        cn = None
        sub = False
        if fac:
            # the source's coarse factor: the target's coarse level size over v (1 for an empty A,
            # whose registration is rejected before any stage runs: any samples serve)
            c, n, sg = coarse_source_planes(vcs.coarsen(fac), cfg)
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
            img_task.run()  # (A's cloud is not ready yet: the image meanwhile)
        va = a_ready.result()
        c, n, sg, sp = voxel_planes(va, cfg.min_target_points, cfg.max_planarity, True, spread=True)
        fine = PlaneLevel(va.voxel_size, c, n, kdtree(c), sg, sp)
        if img_task is not None:
            img_task.run()  # (unless the other thread has made it, or is making it)
        return S, fine
    except BaseException as e:
        if not coarse_src.done():
            coarse_src.set_exception(e)
        raise


def register_voxels(
    vcs: VoxelCloud,
    target: ReferenceModel,
    T_init: np.ndarray,
    config: ICPConfig | None = None,
    prior_cov: np.ndarray | None = None,
    T_prior: np.ndarray | None = None,
) -> RegistrationResult:
    """:func:`register` for a source already reduced at the target's voxel size (``/tls/scans``).

    T_prior: the prior's mean when the start ``T_init`` is not the prior itself (a restart from an
    offset start): the prior observation and the prior test use ``T_prior`` (default ``T_init``)."""
    try:
        return _register_voxels(vcs, target, T_init, config, prior_cov, T_prior)
    finally:
        vcs.drop_coarser()


def _register_voxels(
    vcs: VoxelCloud,
    target: ReferenceModel,
    T_init: np.ndarray,
    config: ICPConfig | None,
    prior_cov: np.ndarray | None,
    T_prior: np.ndarray | None,
) -> RegistrationResult:
    """:func:`register_voxels` up to the source samples: the fine ones (on the pool) and the coarse ones
    at the target's coarse level, drawn from one generator in a fixed order, then :func:`register_samples`."""
    t0 = time.perf_counter()
    cfg = measured_config(config or ICPConfig(), vcs, target)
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
        S = parallel.submit(
            source_samples, vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples, rng, True
        )
        c, n, sg = coarse_source_planes(vcc, cfg)
        if cfg.max_samples and len(c) > cfg.max_samples:
            S.result()  # the random subsets in the same order: fine first
            idx = normal_space_sample(n, cfg.max_samples, rng)
            c, n, sg = c[idx], n[idx], sg[idx]
        Sc = Samples(np.ascontiguousarray(c), np.ascontiguousarray(n), sg)
    else:
        S = source_samples(vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples, rng, True)
    return register_samples(S, Sc, target, T_init, cfg, prior_cov, T_prior, rng, t0)


#: a free-space conflict up to this many times ``max_freespace_fraction`` is a soft failure (see
#: :func:`register_samples`); beyond it the registration is rejected
SOFT_FREESPACE = 2.0


def measured_config(cfg: ICPConfig, vcs: VoxelCloud, target: ReferenceModel) -> ICPConfig:
    """``cfg`` with ``noise_m`` resolved: as configured, else the pair's noise (:func:`~..noise.pair_noise`)
    of the source's and the target's measured noise (core/noise.py; the target model's own estimate, or
    the source's when the model has none)."""
    if cfg.noise_m is not None:
        return cfg
    nb = estimate_noise(vcs).sigma_m
    na = nb if target.noise is None else target.noise.sigma_m
    return dataclasses.replace(cfg, noise_m=pair_noise(na, nb))


def register_samples(
    S,
    Sc: Samples | None,
    target: ReferenceModel,
    T_init: np.ndarray,
    cfg: ICPConfig,
    prior_cov: np.ndarray | None,
    T_prior: np.ndarray | None,
    rng,
    t0: float,
    coarse_done: tuple[np.ndarray, int] | None = None,
) -> RegistrationResult:
    """:func:`register_voxels` from the source samples on: ``S`` the fine samples (or a future of them),
    ``Sc`` the coarse ones, ``rng`` the generator that made them (the perturbation test draws from it
    next), ``t0`` the start time; ``coarse_done``: the coarse stage already run (:func:`register_pair`).

    The steps: solve (coarse then fine stage); the final fit at the solution; the data's covariance
    (:func:`~.covariance.data_covariance`), raised along the weak directions
    (:func:`~.determinability.weak_directions`); the prior along the directions the data do not
    determine (:func:`~.prior.covariance_with_prior`); the acceptance tests (:mod:`.acceptance`)."""
    T_pr, Pinv, prior = prior_of(cfg, prior_cov, T_init, T_prior)
    if len(target.fine.centroids) >= MIN_TARGET_PLANES:
        T, iters, converged, dmax, _ = solve(S, Sc, target, T_init, cfg, prior, coarse_done)
    S = S.result() if hasattr(S, "result") else S
    why = planes_reason(len(S.p), len(target.fine.centroids), cfg)
    if why:
        return _too_few_planes(T_init, len(S.p), why, t0)
    # the free-space test (the pose and the samples are final) on the second core while this one makes
    # the final correspondences and the covariance
    fs_job = None if target.min_range_image is None else parallel.submit(freespace_counts, S, T, target, cfg)
    fit = final_fit(S, target.fine, T, dmax, cfg)
    why = correspondences_reason(fit.n_corr, cfg)
    if why:
        return _too_few_correspondences(T, fit, why, iters, converged, t0)
    rms_exp = expected_rms(S, target.fine, fit.c, fit.ok, fit.inl, T)
    cov = data_covariance(fit, S, T, cfg, target.voxel_size, target.fine.spreads)
    lever = lever_arm(fit.q_matched)
    C_data, weak = weak_directions(cov, fit, lever, cfg)
    C, prior_notes = covariance_with_prior(C_data, cov, fit.H, fit.dirs, Pinv, cfg)
    info_eig, cond = information_spectrum(C, lever)

    def rerun(T0):
        return solve(S, Sc, target, T0, cfg, prior)[0]

    fs = None if fs_job is None else fs_job.result()
    verdict, fs, chi2, jumps = _acceptance(
        T, C, C_data, fit, rms_exp, target, cfg, converged, iters, fs, T_pr, prior_cov, rng, rerun
    )
    for why in [wd["text"] for wd in weak] + prior_notes:
        verdict.flag(why)
    return RegistrationResult(
        T=T,
        covariance=C,
        accepted=verdict.status != "rejected",
        status=verdict.status,
        reasons=verdict.reasons,
        overlap_fraction=fit.overlap,
        area_overlap_fraction=fit.area_overlap,
        n_correspondences=fit.n_corr,
        n_samples=fit.n_samples,
        rms_m=fit.rms,
        iterations=iters,
        converged=converged,
        information_eigenvalues=info_eig,
        weak_directions=weak,
        condition_number=cond,
        lever_arm_m=lever,
        inflation=cov.inflation,
        covariance_textbook=cov.C_text,
        freespace_fraction=fs,
        prior_chi2=chi2,
        perturb_jumps=jumps,
        correspondence_distance_m=fit.dmax,
        time_s=time.perf_counter() - t0,
    )


def _too_few_planes(T_init: np.ndarray, n_samples: int, why: str, t0: float) -> RegistrationResult:
    """The rejected result when the source has too few samples or the target too few planes to register:
    the initial pose kept, a large diagonal covariance (nothing determined by the data)."""
    return RegistrationResult(
        T_init.copy(),
        np.eye(6) * 1e6,
        False,
        "rejected",
        [why],
        n_samples=n_samples,
        time_s=time.perf_counter() - t0,
    )


def _too_few_correspondences(T, fit, why: str, iters: int, converged: bool, t0: float) -> RegistrationResult:
    """The rejected result when the final fit has too few correspondences for a covariance: the pose and
    the fit's figures as they stand, the covariance NaN below the six the pose has (nothing determined),
    else a large diagonal (determined, but not to be trusted)."""
    return RegistrationResult(
        T,
        np.full((6, 6), np.nan) if fit.n_corr < 6 else np.eye(6) * 1e6,
        False,
        "rejected",
        [why],
        overlap_fraction=fit.overlap,
        area_overlap_fraction=fit.area_overlap,
        n_correspondences=fit.n_corr,
        n_samples=fit.n_samples,
        rms_m=fit.rms,
        iterations=iters,
        converged=converged,
        correspondence_distance_m=fit.dmax,
        time_s=time.perf_counter() - t0,
    )


def _acceptance(T, C, C_data, fit, rms_exp, target, cfg, converged, iters, fs_counts, T_pr, prior_cov, rng, rerun):
    """The acceptance tests of a registration with a covariance: the hard ones (overlap, convergence,
    free space far beyond its limit) reject; the soft ones (the residual rms beyond the noise, free space
    beyond its limit) reject unless the registration agrees with its prior and ``rerun`` (a solve from a
    perturbed start) converges back to the same pose from every start, in which case they flag (the scans
    disagree beyond their noise: motion, calibration, a changed scene; the pose is the one minimum). The
    prior's chi-square test rejects or flags as configured. Returns the verdict, the free-space fraction,
    the prior's chi-square and the perturbation jumps."""
    verdict = Verdict()
    for why in (overlap_reason(fit, cfg), convergence_reason(converged, iters)):
        verdict.reject(why)
    # the tests a correct registration of real scans can fail too (scans that disagree beyond their
    # noise: motion, calibration, a changed scene): decided below with the prior and the re-run test
    soft = [rms_reason(fit.rms, rms_exp, target.voxel_size, cfg)]
    fs, why = freespace_test(fs_counts, cfg)
    if why and fs > SOFT_FREESPACE * cfg.max_freespace_fraction:
        verdict.reject(why)  # far beyond the limit: a scan placed in space the other saw through
    elif why:
        soft.append(why)
    soft = [w for w in soft if w]
    chi2, why = prior_test(T, T_pr, prior_cov, C_data, cfg)
    (verdict.reject if cfg.prior_reject else verdict.flag)(why)
    jumps: list[dict] = []
    if soft and (verdict.rejected or prior_cov is None or not cfg.soft_accept):
        for why in soft:
            verdict.reject(why)
    elif soft:
        # a registration that agrees with its prior and converges to the same pose from starts perturbed
        # around it is the one minimum there: the excess is the scans' disagreement, not a wrong pose;
        # it is kept, flagged, with the covariance from its own residuals (the cluster sandwich)
        jumps, why = perturbation_test(T, C, cfg, rng, rerun)
        if why:
            for w in [*soft, why]:
                verdict.reject(w)
        else:
            for w in soft:
                verdict.flag(
                    w + "; kept: agrees with the prior and converged to the same pose from "
                    f"{cfg.perturb_runs} perturbed starts (the scans disagree beyond their noise)"
                )
    if cfg.perturb_check and not verdict.rejected and not jumps:
        jumps, why = perturbation_test(T, C, cfg, rng, rerun)
        verdict.flag(why)
    return verdict, fs, chi2, jumps
