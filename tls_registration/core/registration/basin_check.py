"""The basin check: a registration from the prior whose rotation is weakly determined is run a second
time from the same start with the fine ICP alone, and where the two runs end in different basins the
data have not singled out one pose.

Why.  The ICP from the prior runs coarse-to-fine: the coarse stage (voxel x ``coarse_factor``, its first
correspondence distance the start's 3-sigma reach, up to 1.5 m) decides the basin, the fine stage then
settles in it.  Where two scans share little (two rooms seen through one door: 12 % overlap, the
horizontal pose held by a few wall pieces) the coarse planes match across the wrong walls and the
coarse stage walks off - in the scanner-profile bench (random_1, two_rooms, scan_0001 -> scan_0002) by
8.4 deg of yaw and 457 mm even from the true pose - while the fine ICP alone from the same start ends at
the truth (16 % overlap, RMS 3.11 mm against 12.5 %, 3.42 mm).  Every test of the result passes: an
overlap above the 10 % minimum, an RMS 1.08 x the measured noise, the prior's chi-square 6.7 (a 5.2 deg
move from a start 3.2 deg off, its heading sigma 4 deg), no free-space conflict, and in the block
adjustment the pair is the scan's only link (partial redundancy 0: data snooping cannot see it).  What
the stated covariance says about the weak yaw (0.43 deg) is the curvature of the residuals at the
basin's floor, not which basin the run found: a pose 19 sigma off, flagged only as "weakly determined".

What.  A result from the prior that is accepted (accepted or flagged) with a weakly determined
rotation, by an ICP with a coarse stage, gets a second run: the fine ICP alone (no coarse stage) from
the same start, with the coarse stage's reach as its first correspondence distance (:func:`fine_alone`),
the same prior and the reverse free-space test.  When that run is accepted too and the two poses are
distinct (:func:`~tls_registration.core.global_search.distinct_poses`: beyond the chi-square gate of
their summed covariances and more than two voxels or 0.5 deg apart), the start decides the pose, not
the data.  Of the two, the run that fits better on both counts (larger overlap and no larger RMS) is
kept, else the first; its covariance is widened by the rank-one term ``d d^T`` (d the 6-vector from it
to the other pose on the components where the two disagree, :func:`cover_pose`), so that the other pose
lies within about one sigma, and it is flagged with both poses in its reason: "placed, with a covariance
that covers its possible error", not a confident pose in one of two basins.  A second run that is
rejected or lands at the same pose is no evidence either way and changes nothing.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import icp
from ..global_search import distinct_poses
from ..transforms import delta


def needs_check(res: icp.RegistrationResult, cfg: icp.ICPConfig) -> bool:
    """A result the basin check applies to: accepted (or flagged), a weakly determined rotation, finite,
    and from an ICP with a coarse stage (without one the second run would be the same run)."""
    return bool(
        res.accepted
        and cfg.coarse_factor > 0
        and any(w.get("kind") == "rotation" for w in res.weak_directions)
        and res.T is not None
        and np.all(np.isfinite(res.T))
        and np.all(np.isfinite(res.covariance))
    )


def fine_alone(cfg: icp.ICPConfig) -> icp.ICPConfig:
    """The second run's settings: no coarse stage, the fine stage's first correspondence distance the
    coarse stage's reach (the start's 3 sigma, :func:`~.start.coarse_config`), everything else kept."""
    return replace(
        cfg,
        coarse_factor=0.0,
        max_correspondence_distance=max(cfg.max_correspondence_distance, cfg.coarse_max_distance),
    )


def cover_pose(res: icp.RegistrationResult, T_other: np.ndarray, C_other: np.ndarray | None = None) -> float:
    """Widen ``res.covariance`` by ``d d^T``, d = ``delta(T_other, res.T)`` (the perturbation that moves
    the result onto the other pose, target axes), so that the other pose is within about one sigma
    (squared Mahalanobis distance q / (1 + q) < 1, q the one before).  With ``C_other`` (the other pose's
    covariance) only the components on which the two disagree - |d_i| beyond 3 sigma of the summed
    variances - enter d: where both runs agree (the height, roll and pitch a floor and a ceiling fix) the
    widening would only couple a well determined component to the doubtful ones, and the block adjustment
    would then move the pose along d to fit the inclinometer (67 mm in the bench's pair).  Returns q."""
    d = delta(np.asarray(T_other, float), res.T)
    C = np.array(res.covariance, float)
    if C_other is not None:
        s = np.sqrt(np.maximum(np.diag(C) + np.diag(np.asarray(C_other, float)), 0.0))
        d = np.where(np.abs(d) > 3.0 * s, d, 0.0)
    try:
        q = float(d @ np.linalg.solve(C, d))
    except np.linalg.LinAlgError:
        q = float(d @ np.linalg.pinv(C) @ d)
    res.covariance = C + np.outer(d, d)
    return q


def settle(first: icp.RegistrationResult, second: icp.RegistrationResult, cfg: icp.ICPConfig) -> icp.RegistrationResult:
    """The outcome of the basin check from the ``first`` result (coarse-to-fine) and the ``second`` (the
    fine ICP alone from the same start): ``first`` unchanged unless both are accepted at distinct poses;
    then the better fit (see the module docstring) with its covariance covering the other, flagged."""
    if not second.accepted:
        return first
    distinct, apart = distinct_poses(first, second, cfg)
    if not distinct:
        return first
    better = second.overlap_fraction > first.overlap_fraction and second.rms_m <= first.rms_m
    keep, other = (second, first) if better else (first, second)
    s_old = np.sqrt(np.maximum(np.diag(keep.covariance), 0.0))
    q = cover_pose(keep, other.T, other.covariance)
    s_new = np.sqrt(np.maximum(np.diag(keep.covariance), 0.0))
    keep.accepted, keep.status = True, "flagged"
    kept = "the fine ICP alone's (better fit)" if better else "the coarse-to-fine run's"

    def fit(r):
        return f"overlap {r.overlap_fraction:.0%}, RMS {r.rms_m * 1e3:.2f} mm"

    keep.reasons = [
        f"start-dependent pose: the ICP with its coarse stage and the fine ICP alone from the same start end "
        f"{apart} ({fit(first)} against {fit(second)}); the data do not single out one basin, so {kept} pose "
        f"is kept with its covariance widened to cover the other (sigma {np.linalg.norm(s_old[:3]) * 1e3:.0f} -> "
        f"{np.linalg.norm(s_new[:3]) * 1e3:.0f} mm, {np.degrees(np.linalg.norm(s_old[3:])):.2f} -> "
        f"{np.degrees(np.linalg.norm(s_new[3:])):.2f} deg; the other pose {np.sqrt(q):.0f} sigma away before, "
        "within about 1 now)"
    ] + list(keep.reasons)
    return keep
