"""The checks the registration stage puts on a pairwise result beyond the ICP's own: agreement with
the prior (chi-square with the prior's plus the result's covariance), the reverse free-space test, and
whether a result determines its translation well enough to confirm another."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import icp
from ..global_search import distinct_poses, freespace_image, reverse_freespace_fraction
from ..transforms import delta, rotate_cov
from ..voxels import VoxelCloud


def prior_chi2(d: np.ndarray, prior_cov: np.ndarray, result_cov: np.ndarray) -> float:
    """Chi-square of a result's distance ``d`` (6) from the prior, with the prior's covariance (its
    undetermined components as 1e12) plus the result's, both in the same axes."""
    C = np.where(np.isfinite(prior_cov), prior_cov, 1e12) + result_cov
    try:
        return float(d @ np.linalg.solve(C, d))
    except np.linalg.LinAlgError:
        return float(d @ np.linalg.pinv(C) @ d)


def prior_undetermined(cov: np.ndarray, max_sigma_xy_m: float = 50.0, max_sigma_yaw_deg: float = 90.0) -> bool:
    """The prior says (almost) nothing about x, y or yaw (huge or non-finite variance)."""
    d = np.diag(np.asarray(cov, float))
    if not np.all(np.isfinite(d[[0, 1, 5]])):
        return True
    return bool(max(d[0], d[1]) > max_sigma_xy_m**2 or d[5] > np.radians(max_sigma_yaw_deg) ** 2)


def largest_translation_sigma(C: np.ndarray) -> tuple[float, np.ndarray]:
    """The largest translation sigma of a 6x6 pose covariance and its direction (its largest component
    positive): a result determines its translation to a third of a search step when the sigma is at most
    step / 3 (the restarts' agreement and the axial search, :meth:`~.axial_search.AxialSearch._axial`);
    a non-finite covariance is undetermined (inf)."""
    Ct = 0.5 * (C[:3, :3] + C[:3, :3].T)
    if not np.all(np.isfinite(Ct)):
        # a degenerate result (an ICP without the data to solve): undetermined, along its worst axis (LAPACK
        # does not converge on a non-finite matrix: a scanner-profile campaign at 0.4 m voxels failed so)
        d = np.nan_to_num(np.abs(np.diag(Ct)), nan=np.inf)
        return float("inf"), np.eye(3)[int(np.argmax(d))]
    et, vt = np.linalg.eigh(Ct)
    v = vt[:, -1] if vt[np.argmax(np.abs(vt[:, -1])), -1] >= 0 else -vt[:, -1]
    return float(np.sqrt(max(et[-1], 0.0))), v


def within_prior(res: icp.RegistrationResult, T_init: np.ndarray, cov: np.ndarray, cfg: icp.ICPConfig) -> bool:
    """The prior test on a result that did not start at the prior: the ICP's own (its
    ``prior_chi2``, when it was run against ``T_init``), else the chi-square of ``delta(T, T_init)``
    with the prior's plus the result's covariance (the reference's axes); with ``prior_reject``
    off a failing result is flagged instead of dropped."""
    chi2 = res.prior_chi2
    if chi2 is None:
        chi2 = prior_chi2(delta(res.T, T_init), cov, res.covariance)
    if chi2 <= cfg.prior_chi2:
        return True
    if cfg.prior_reject:
        return False
    if res.prior_chi2 is not None:  # the ICP flagged it already
        return True
    res.status = "flagged"
    res.reasons = list(res.reasons) + [f"disagrees with the prior: chi-square {chi2:.1f} > {cfg.prior_chi2:.1f}"]
    return True


def reverse_check(
    fine: VoxelCloud, model: icp.ReferenceModel, res: icp.RegistrationResult, cfg: icp.ICPConfig, img: list
) -> icp.RegistrationResult:
    """The reverse free-space test (the target's planes must not lie where the source scanner saw
    through) on an accepted result from the prior.  The ICP tests the source against the target's
    free space only; a scan of one room started in the next of two rooms side by side fits that room's
    floor, ceiling and two of its walls (the scan's own room's other walls lie behind them: no forward
    conflict) - but the next room's other walls then lie in space the source scanner saw through.
    ``img``: the source's free-space image, computed on the first call and kept there."""
    if not res.accepted:
        return res
    if not img:
        img.append(freespace_image(fine))
    fs = reverse_freespace_fraction(fine, model, res.T, cfg.freespace_margin_m, img[0])
    if fs > cfg.max_freespace_fraction:
        res.accepted, res.status = False, "rejected"
        res.reasons = list(res.reasons) + [
            f"reverse free-space conflict: {fs:.0%} of the target planes lie in space the source scanner saw "
            f"through (more than {cfg.freespace_margin_m:.2f} m before its nearest return; limit "
            f"{cfg.max_freespace_fraction:.0%})"
        ]
    return res


def prior_gate(
    res: icp.RegistrationResult, T_a: np.ndarray, T_prior: np.ndarray, prior_cov: np.ndarray, config: icp.ICPConfig
) -> dict | None:
    """The prior's gate on a global-search result against a *determined* prior (the search ran without
    it): None when ``delta(T_a T, T_prior)`` passes the chi-square test with the prior's plus the result's
    covariance.  Otherwise the disagreement is noted on the result (still accepted by the ICP: the caller
    decides, see :func:`confirm_against_prior` and :func:`reject_against_prior`) and returned:
    {'chi2', 'd' (6, project axes)}."""
    T_b = T_a @ res.T
    d = delta(T_b, T_prior)
    C_res = rotate_cov(res.covariance, T_a[:3, :3])
    chi2 = prior_chi2(d, prior_cov, C_res)
    if chi2 <= config.prior_chi2:
        return None
    P = np.where(np.isfinite(prior_cov), prior_cov, 0.0)
    s_t = float(np.sqrt(max(np.trace(P[:3, :3]), 0.0)))
    s_r = float(np.degrees(np.sqrt(max(np.trace(P[3:, 3:]), 0.0))))
    res.reasons = list(res.reasons) + [
        f"disagrees with the prior: chi-square {chi2:.3g} > {config.prior_chi2:.1f} (6 dof, p=0.999); "
        f"{np.linalg.norm(d[:3]):.2f} m and {np.degrees(np.linalg.norm(d[3:])):.1f} deg from the prior "
        f"(its stated sigma {s_t * 1e3:.0f} mm, {s_r:.2f} deg)"
    ]
    return {"chi2": chi2, "d": d}


def confirm_against_prior(held: list, poses: dict, islands: set, config: icp.ICPConfig) -> bool:
    """The prior is evidence, not a veto: the global-search results ``held`` ((pair, disagreement of
    :func:`prior_gate`), each accepted by the
    ICP and its free-space tests but beyond the prior's gate) are accepted when two of them, against
    independent neighbours placed in the network (not islands), put the new scan at the same project pose
    (:func:`~tls_registration.core.global_search.distinct_poses` false) and each determines every
    direction.  Both then carry the event "prior inconsistent by ..." (the prior is what is doubtful);
    True when accepted."""
    last, dis_last = held[-1]
    if last.a in islands or last.result.weak_directions:
        return False
    for p, dis_p in held[:-1]:
        if p.a in islands or p.result.weak_directions:
            continue
        r1, r2 = _in_project(p, poses), _in_project(last, poses)
        distinct, apart = distinct_poses(r1, r2, config)
        if distinct:
            continue
        for q, other, dis in ((p, last, dis_p), (last, p, dis_last)):
            q.result.accepted, q.result.status = True, "flagged"
            q.result.reasons = list(q.result.reasons) + [
                f"prior inconsistent by {np.linalg.norm(dis['d'][:3]):.2f} m and "
                f"{np.degrees(np.linalg.norm(dis['d'][3:])):.1f} deg (chi-square {dis['chi2']:.3g}): the global "
                f"searches against scan_{q.a:04d} and scan_{other.a:04d} (independent neighbours) place the scan "
                f"at the same pose ({apart}); the prior is doubtful, the registration kept"
            ]
        return True
    return False


def _in_project(p, poses: dict) -> icp.RegistrationResult:
    """A pair's result as the new scan's project pose (T_a T, covariance in project axes)."""
    T_a = poses[p.a]
    return replace(p.result, T=T_a @ p.result.T, covariance=rotate_cov(p.result.covariance, T_a[:3, :3]))


def reject_against_prior(res: icp.RegistrationResult, n_held: int) -> None:
    """A global-search result beyond a usable prior's gate that no independent neighbour confirmed is
    rejected, and the reason says which of the two is doubtful: only the prior speaks against it, so
    either the prior (if its chain of carries is off) or the registration (a symmetric or repeated scene
    matched in the wrong place) is wrong, and one registration cannot tell which."""
    res.accepted, res.status = False, "rejected"
    res.reasons = list(res.reasons) + [
        "rejected: beyond the prior's gate and not confirmed by an independent neighbour "
        f"({n_held} search result(s) beyond the gate, none agreeing with another): either the prior is wrong "
        "or the search matched a symmetric or repeated part of the scene; placed by its prior instead"
    ]


def scene_repeats(pairs: list, poses: dict, config: icp.ICPConfig) -> bool:
    """The global searches of one new scan without a usable prior, taken together: when one of them was
    rejected as ambiguous (the scene repeats: a twin fits as well) or two accepted ones put the scan at
    different project poses (:func:`~tls_registration.core.global_search.distinct_poses`), every accepted
    one is rejected - the twin a search against one neighbour saw exists for the others too, even where
    the sparse sampling of a distant setup hides it from their hypotheses; a pose kept from one of them
    would be a twin as likely as the truth, with a sub-millimetre sigma.  True when it rejected any."""
    glob = [p for p in pairs if p.start == "global"]
    acc = [p for p in glob if p.result.accepted]
    if not acc:
        return False
    why = next(
        (
            f"the search against scan_{p.a:04d} found the scene ambiguous"
            for p in glob
            if any(r.startswith("ambiguous:") for r in p.result.reasons)
        ),
        None,
    )
    for i, p in enumerate(acc):
        if why is not None:
            break
        for q in acc[i + 1 :]:
            distinct, apart = distinct_poses(_in_project(p, poses), _in_project(q, poses), config)
            if distinct:
                why = f"the searches against scan_{p.a:04d} and scan_{q.a:04d} place the scan {apart}"
                break
    if why is None:
        return False
    for p in acc:
        p.result.accepted, p.result.status = False, "rejected"
        p.result.reasons = list(p.result.reasons) + [
            f"ambiguous: {why} (no usable prior to tell twins apart): a symmetric or repeated scene, this "
            "search's pose may be a twin of the truth; placed by its prior instead"
        ]
    return True
