"""Global registration without a start (the guide's 5.5, voxel-based automatic registration): the
fallback of the ICP when the prior is missing or the ICP from the prior was rejected.

The hypotheses come from the levelled 4-DOF search of core/levelled_search.py (yaw x plan translation by
FFT correlation of the wall grids, the height from the floors, ranked by score).

:func:`global_then_icp` verifies the best few hypotheses with the fine ICP (coarse-to-fine from
each hypothesis, no prior) and returns the first one the ICP accepts - its failure tests (overlap,
RMS, free space) are what rejects a wrong hypothesis or a pair that does not overlap - and that also
passes the *reverse* free-space test (the target's planes must not lie where the source scanner saw
through).  Without a prior the reverse test matters: a room matched onto an identical room elsewhere
(rooms in a row, repeated storeys) fits its walls, and the forward test alone often passes, but the
target scanner's view through the doorways then crosses the source's walls: many of the target's planes
lie in the source's free space, where the right match has next to none.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from scipy.ndimage import minimum_filter

from . import icp
from .levelled_search import GlobalSearchConfig, Hypothesis, global_hypotheses
from .overlap import freespace_violations
from .surface_area import area_freespace_fraction, area_samples
from .transforms import delta, from_xyz_rpy, inv, make_T
from .voxels import VoxelCloud

__all__ = [
    "GlobalSearchConfig",
    "Hypothesis",
    "distinct_poses",
    "global_register",
    "global_hypotheses",
    "global_then_icp",
]


def global_register(
    source: VoxelCloud, target, config=None, roll_pitch_known: bool = True, T_level_source=None, T_level_target=None
) -> list[np.ndarray]:
    """Candidate ``T_target_source`` (4x4, best first) for a levelled pair with no start.

    source: the new scan reduced to voxels (its own frame).  target: the registered scan, a
    :class:`~tls_registration.core.icp.ReferenceModel` or a VoxelCloud (its own frame).  config: a
    :class:`GlobalSearchConfig` or dict.  roll_pitch_known: the frames are levelled, or
    ``T_level_*`` (4x4 or 3x3 rotation, levelled <- scan) level them; False: level each scan from its
    horizontal surfaces.
    """
    return [h.T for h in global_hypotheses(source, target, config, roll_pitch_known, T_level_source, T_level_target)]


def freespace_image(vc: VoxelCloud) -> np.ndarray:
    """Nearest return per 0.5 deg direction bin of a scan seen from its own origin (3x3 minimum), as
    the ICP's target model keeps it."""
    b, r = icp.spherical_bins(vc.centroids)
    img = np.full(icp.AZ_BINS * icp.EL_BINS, np.inf)
    np.minimum.at(img, b, r)
    return minimum_filter(img.reshape(icp.AZ_BINS, icp.EL_BINS), size=3, mode=("wrap", "nearest")).ravel()


def reverse_freespace_fraction(
    source: VoxelCloud, target_model: icp.ReferenceModel, T: np.ndarray, margin_m: float, img: np.ndarray | None = None
) -> float:
    """Fraction of the target's planes that lie where the SOURCE scanner saw through (closer to the
    source origin than its nearest return in that direction by more than ``margin_m``).  The ICP
    tests the source against the target's free space; without a prior the converse matters as much:
    a room matched onto an identical room elsewhere fits its walls, but the target scanner's view
    through the doorways then crosses the source's walls."""
    img = freespace_image(source) if img is None else img
    q = target_model.fine.centroids
    if len(q) == 0:
        return 0.0
    R, t = T[:3, :3], T[:3, 3]
    p = (q - t) @ R  # target points in the source frame
    b, _ = icp.spherical_bins(p)
    bad, seen = freespace_violations(p, target_model.fine.normals @ R, img[b], margin_m)
    return float(bad) / max(seen, 1)


def global_then_icp(
    source: VoxelCloud,
    target_model: icp.ReferenceModel,
    cfg: icp.ICPConfig | None = None,
    search_config=None,
    roll_pitch_known: bool = True,
    T_level_source=None,
    T_level_target=None,
    n_verify: int | None = None,
    prior=None,
    window_sigmas: float = 3.0,
    target_voxels: VoxelCloud | None = None,
) -> icp.RegistrationResult:
    """Global search, then the fine ICP from the best ``n_verify`` hypotheses; the first accepted
    result (best score first), else the best rejected one (most correspondences).  The result's
    reasons say that it comes from the global search, which hypothesis and its score.

    ``prior`` = (T_prior, prior_cov) (``T_target_source`` and its covariance in the target's axes):
    the search is restricted to the prior's ``window_sigmas`` confidence region (yaw and plan
    position, see :func:`global_hypotheses`) and every hypothesis is verified with the prior - its
    test (chi-square on the distance from the prior) rejects a result the prior rules out, and along
    a direction the data do not determine the prior is kept (flagged, not rejected).  What this
    serves: an ICP from a determined prior that slid into a wrong basin (the coarse stage's wide
    search in rooms in a row), where the search without the prior ranks the repeated structure's
    peaks first.  Unlike the search without a prior, a result with weakly determined directions is
    accepted (flagged): on a corridor the hypotheses along the axis may then stop off along it with a
    stated sigma that does not cover the offset (docs/BENCHMARKS.md, icp_robustness).

    Every hypothesis the ICP accepts must also pass the free-space tests weighted by the surface area each
    voxel stands for (core/surface_area.py): the source's surfaces against the target's free space and -
    with ``target_voxels`` (the target scan's VoxelCloud, own frame) - the target's against the
    source's.  Counted by voxel, the sparse far walls that contradict a wrong hypothesis weigh too little."""
    t0 = time.perf_counter()
    cfg = cfg or icp.ICPConfig(voxel_size=target_model.voxel_size)
    gcfg = (
        search_config if isinstance(search_config, GlobalSearchConfig) else GlobalSearchConfig.from_dict(search_config)
    )
    window = None if prior is None else _prior_window(prior, gcfg, window_sigmas)
    hyps = global_hypotheses(
        source, target_model, gcfg, roll_pitch_known, T_level_source, T_level_target, window=window
    )
    what = "the prior's confidence region" if prior is not None else "no usable prior"
    if not hyps:
        return icp.RegistrationResult(
            np.eye(4),
            np.eye(6) * 1e6,
            False,
            "rejected",
            [f"global search ({what}): too few wall features"],
            time_s=time.perf_counter() - t0,
        )
    n = min(len(hyps), n_verify or gcfg.n_verify)
    img = {"target_voxels": target_voxels, "T_level_target": T_level_target}
    res = _first_accepted(source, target_model, cfg, gcfg, hyps[:n], what, prior, img)
    res.time_s = time.perf_counter() - t0
    return res


def _prior_window(prior, gcfg: GlobalSearchConfig, window_sigmas: float) -> tuple:
    """The search window of :func:`global_hypotheses` from ``prior`` = (T_prior, prior_cov): the yaw within
    ``window_sigmas`` sigma of the prior's (plus half a yaw step), the plan position within ``window_sigmas``
    times the largest horizontal sigma (an undetermined variance counts as 1e12)."""
    P = np.where(np.isfinite(prior[1]), prior[1], 1e12)
    s_xy = float(np.sqrt(max(np.linalg.eigvalsh(P[:2, :2]).max(), 0.0)))
    s_yaw = float(np.degrees(np.sqrt(max(P[5, 5], 0.0))))
    return (prior[0], window_sigmas * s_yaw + 0.5 * gcfg.yaw_step_deg, window_sigmas * s_xy)


def _first_accepted(
    source, target_model, cfg: icp.ICPConfig, gcfg: GlobalSearchConfig, hyps: list, what: str, prior, img: dict
):
    """The fine ICP from each hypothesis in turn (the coarse reach widened to ``icp_coarse_distance_m``):
    the first accepted result after its ambiguity test, else the rejected one with most correspondences."""
    n = len(hyps)
    icfg = replace(cfg, coarse_max_distance=max(cfg.coarse_max_distance, gcfg.icp_coarse_distance_m))
    best_rej = None
    for k, h in enumerate(hyps):
        res = _verify(source, target_model, cfg, icfg, h, k, n, what, prior, img)
        if res.accepted:
            _ambiguity(source, target_model, cfg, icfg, gcfg, hyps, k, res, what, prior, img)
            if res.accepted and prior is None and gcfg.symmetry_test:
                _symmetry_twin(source, target_model, cfg, icfg, res, what, img)
            return res
        if best_rej is None or res.n_correspondences > best_rej.n_correspondences:
            best_rej = res
    return best_rej


def _verify(
    source: VoxelCloud,
    target_model: icp.ReferenceModel,
    cfg: icp.ICPConfig,
    icfg: icp.ICPConfig,
    h: Hypothesis,
    k: int,
    n: int,
    what: str,
    prior,
    img: dict,
) -> icp.RegistrationResult:
    """The fine ICP from hypothesis ``h`` (number ``k`` of ``n``) with the tests a result of the search
    must pass beyond the ICP's own: without a prior every direction determined, the reverse free-space
    test and the area-weighted ones (:func:`_area_freespace`).  ``img``: the source's free-space image
    and area samples, computed on the first use and kept there ('target_voxels': the target's cloud)."""
    if prior is None:
        res = icp.register_voxels(source, target_model, h.T, icfg, prior_cov=None)
    else:
        res = icp.register_voxels(source, target_model, h.T, icfg, prior_cov=prior[1], T_prior=prior[0])
    note = (
        f"from the global search ({what}): yaw hypothesis {k + 1} of {n}, score "
        f"{h.score:.0f} (yaw {h.yaw_deg:.1f} deg in the levelled frames)"
    )
    res.reasons = [note] + list(res.reasons)
    if res.accepted and res.weak_directions and prior is None:
        # without a prior nothing holds a weakly determined direction: such a hypothesis cannot be
        # told from its neighbours along that direction (repeated trees, a corridor)
        res.accepted, res.status = False, "rejected"
        res.reasons.append(
            "rejected: a registration found without a prior must determine every direction "
            f"({len(res.weak_directions)} weakly determined)"
        )
    if res.accepted:
        if "image" not in img:
            img["image"] = freespace_image(source)
        fs = reverse_freespace_fraction(source, target_model, res.T, cfg.freespace_margin_m, img["image"])
        if fs > cfg.max_freespace_fraction:
            res.accepted, res.status = False, "rejected"
            res.reasons.append(
                f"reverse free-space conflict: {fs:.0%} of the target planes lie in space the "
                f"source scanner saw through (more than {cfg.freespace_margin_m:.2f} m before "
                f"its nearest return; limit {cfg.max_freespace_fraction:.0%})"
            )
    if res.accepted:
        _area_freespace(source, target_model, cfg, res, img)
    return res


def _area_freespace(
    source: VoxelCloud, target_model: icp.ReferenceModel, cfg: icp.ICPConfig, res: icp.RegistrationResult, img: dict
) -> None:
    """The free-space tests of an accepted hypothesis weighted by the surface area each voxel stands for
    (core/surface_area.py): more than ``max_freespace_fraction`` of the source's surface in the target's
    free space, or (with the target's cloud) of the target's in the source's, rejects it."""
    if "source_area" not in img:
        img["source_area"] = area_samples(source, cfg.min_source_points, cfg.max_source_planarity)
    tests = []
    if target_model.min_range_image is not None:
        tests.append(
            (
                "source",
                "target",
                area_freespace_fraction(
                    img["source_area"],
                    res.T,
                    target_model.min_range_image,
                    target_model.sensor_origin,
                    cfg.freespace_margin_m,
                ),
            )
        )
    tv = img.get("target_voxels")
    if tv is not None:
        if "target_area" not in img:
            img["target_area"] = area_samples(tv, cfg.min_target_points, cfg.max_planarity)
        tests.append(
            (
                "target",
                "source",
                area_freespace_fraction(img["target_area"], inv(res.T), img["image"], None, cfg.freespace_margin_m),
            )
        )
    for a, b, fs in tests:
        if fs > cfg.max_freespace_fraction:
            res.accepted, res.status = False, "rejected"
            res.reasons.append(
                f"free-space conflict by area: {fs:.0%} of the {a}'s surface (each voxel weighted by the area its "
                f"returns stand for) lies in space the {b} scanner saw through (limit {cfg.max_freespace_fraction:.0%})"
            )
            return


def distinct_poses(r1: icp.RegistrationResult, r2: icp.RegistrationResult, cfg: icp.ICPConfig) -> tuple[bool, str]:
    """Whether two accepted results are different poses, not one pose found twice: their difference is
    beyond the chi-square gate ``prior_chi2`` of their summed covariances (the stated uncertainty does not
    cover both) and more than two voxels or 0.5 deg.  (distinct, 'X m and Y deg apart')."""
    d = delta(r1.T, r2.T)
    C = r1.covariance + r2.covariance
    try:
        chi2 = float(d @ np.linalg.solve(C, d))
    except np.linalg.LinAlgError:
        chi2 = float(d @ np.linalg.pinv(C) @ d)
    dt, dr = float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))
    far = dt > 2 * cfg.voxel_size or dr > 0.5
    return bool(far and chi2 > cfg.prior_chi2), f"{dt:.2f} m and {dr:.1f} deg apart (chi-square {chi2:.3g})"


def _ambiguity(
    source: VoxelCloud,
    target_model: icp.ReferenceModel,
    cfg: icp.ICPConfig,
    icfg: icp.ICPConfig,
    gcfg: GlobalSearchConfig,
    hyps: list,
    k_acc: int,
    res: icp.RegistrationResult,
    what: str,
    prior,
    img: dict,
) -> None:
    """The ambiguity test on the accepted result ``res`` of hypothesis ``k_acc``: the later hypotheses
    that score near it (at least ``ambiguity_score_ratio`` of its score) are verified too; one the ICP
    also accepts, at a pose ``res``'s covariance does not cover (:func:`distinct_poses`) and with nearly
    its overlap (``ambiguity_overlap_ratio``), means the scene repeats (a hall symmetric under a
    180-degree turn, rooms in a row): the data cannot tell the two apart, and ``res`` is rejected with
    both poses in its reason rather than kept with a sub-millimetre sigma for one of them."""
    s_acc = hyps[k_acc].score
    for k in range(k_acc + 1, len(hyps)):
        h = hyps[k]
        if h.score < gcfg.ambiguity_score_ratio * s_acc:
            break  # ranked by score: the rest score lower still
        d = delta(res.T, h.T)
        if np.linalg.norm(d[:3]) <= gcfg.nms_dist_m and np.degrees(np.linalg.norm(d[3:])) <= gcfg.nms_yaw_deg:
            continue  # a start near the accepted pose: it converges there
        r2 = _verify(source, target_model, cfg, icfg, h, k, len(hyps), what, prior, img)
        if not r2.accepted or r2.overlap_fraction < gcfg.ambiguity_overlap_ratio * res.overlap_fraction:
            continue
        distinct, apart = distinct_poses(res, r2, cfg)
        if distinct:
            res.accepted, res.status = False, "rejected"
            res.reasons.append(
                f"ambiguous: yaw hypothesis {k + 1} (score {h.score:.0f} against {s_acc:.0f}) fits as well, "
                f"{apart} (overlap {r2.overlap_fraction:.0%} against {res.overlap_fraction:.0%}, RMS "
                f"{r2.rms_m * 1e3:.2f} against {res.rms_m * 1e3:.2f} mm): a symmetric or repeated scene, the "
                "data cannot tell the two apart"
            )
            return


#: the rejections a twin of the symmetry test may have and still fit: too little overlap is no conflict (a
#: twin farther from the target scanner meets only its sparse far field), nor is a weakly determined
#: direction (the rule for a result without a prior: the sparse far field that the overlap counted by area
#: lets through holds roll and pitch loosely); anything else refutes the twin
TWIN_SPARSE_ONLY = (
    "overlap too small",
    "rejected: a registration found without a prior must determine every direction",
)
#: ... and its overlap must be at least this fraction of the result's (a twin that lands beyond the scene
#: has no conflict either, nor anything to fit)
TWIN_MIN_OVERLAP_RATIO = 0.15


def wall_symmetries(target_model: icp.ReferenceModel, T_level=None) -> list[np.ndarray]:
    """The turns (``T_target_target``, 4x4) by 90, 180 and 270 deg about the vertical through the centre of
    the target's walls, under which a plain rectangular room or courtyard maps onto itself.  The walls are
    the target's planes with a horizontal normal; their two dominant directions (azimuth mod 90 deg,
    levelled by ``T_level`` (levelled <- target) when given) and the extreme wall positions along each
    (0.5 and 99.5 percentiles) give the rectangle and its centre.  A candidate only: it is what the
    symmetry test verifies, not a claim that the scene is symmetric."""
    c, n = target_model.fine.centroids, target_model.fine.normals
    if len(c) < 20:
        return []
    R = np.eye(3) if T_level is None else np.asarray(T_level, float)[:3, :3]
    cl, nl = c @ R.T, n @ R.T
    wall = np.abs(nl[:, 2]) < 0.3
    if wall.sum() < 20:
        return []
    az = np.arctan2(nl[wall, 1], nl[wall, 0]) % (np.pi / 2)
    hist, edges = np.histogram(az, bins=90, range=(0.0, np.pi / 2))
    a0 = 0.5 * (edges[np.argmax(hist)] + edges[np.argmax(hist) + 1])
    centre = np.zeros(2)
    for a in (a0, a0 + np.pi / 2):
        u = np.array([np.cos(a), np.sin(a)])
        along = np.abs(nl[wall, :2] @ u) > np.cos(np.radians(10.0))
        if along.sum() < 10:
            return []
        x = cl[wall][along, :2] @ u
        centre += 0.5 * (np.percentile(x, 0.5) + np.percentile(x, 99.5)) * u
    out = []
    for turn in (90.0, 180.0, 270.0):
        Rz = from_xyz_rpy([0.0, 0.0, 0.0], [0.0, 0.0, np.radians(turn)])[:3, :3]
        p = np.r_[centre, 0.0]
        S_l = make_T(Rz, p - Rz @ p)  # the turn about the centre, levelled frame
        L = make_T(R, np.zeros(3))
        out.append(inv(L) @ S_l @ L)
    return out


def _symmetry_twin(
    source: VoxelCloud,
    target_model: icp.ReferenceModel,
    cfg: icp.ICPConfig,
    icfg: icp.ICPConfig,
    res: icp.RegistrationResult,
    what: str,
    img: dict,
) -> None:
    """The symmetry test on an accepted result found without a prior: its twins ``S T`` under the turns of
    :func:`wall_symmetries` (a plain hall turned by 180 deg about its centre) are verified by the fine
    ICP; a twin that converges to a pose ``res``'s covariance does not cover (:func:`distinct_poses`)
    without a conflict - the ICP accepts it, or rejects it only for too little overlap (a twin farther
    from the target scanner meets only its sparse far field: at 50,000 rays a setup 20 m away overlaps
    by 5 % at its true pose), but with at least ``TWIN_MIN_OVERLAP_RATIO`` of the result's - means the data
    cannot tell the two apart: ``res`` is rejected as ambiguous.  The pair's own hypotheses need not hold
    the twin, for the same reason."""
    for S in wall_symmetries(target_model, img.get("T_level_target")):
        tw = Hypothesis(S @ res.T, 0.0, 0.0, S[:3, 3])
        r2 = _verify(source, target_model, cfg, icfg, tw, 0, 1, what, None, img)
        if not r2.accepted:
            rej = [w for w in r2.reasons[1:] if w.startswith(_REJECTIONS)]
            if not r2.converged or not rej or any(not w.startswith(TWIN_SPARSE_ONLY) for w in rej):
                continue
        if r2.overlap_fraction < TWIN_MIN_OVERLAP_RATIO * res.overlap_fraction:
            continue
        distinct, apart = distinct_poses(res, r2, cfg)
        if distinct:
            turn = np.degrees(np.linalg.norm(delta(np.eye(4), S)[3:]))
            res.accepted, res.status = False, "rejected"
            res.reasons.append(
                f"ambiguous: its twin under a {turn:.0f}-degree turn about the centre of the target's walls fits "
                f"without a conflict, {apart} (overlap {r2.overlap_fraction:.0%} against "
                f"{res.overlap_fraction:.0%}, RMS {r2.rms_m * 1e3:.2f} against {res.rms_m * 1e3:.2f} mm): a "
                "symmetric scene, the data cannot tell the two apart"
            )
            return


#: the beginnings of the reasons that reject a result (the ICP's failure tests and those of the search)
_REJECTIONS = (
    "too few",
    "overlap too small",
    "residual RMS",
    "did not converge",
    "free-space conflict",
    "reverse free-space conflict",
    "rejected",
    "disagrees with the prior",
)
