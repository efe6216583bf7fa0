"""Scans placed by prior: a scan not connected to the datum keeps a place - its own prior, or its component's
pose held at the component's pivot prior with that prior's covariance propagated - flagged with the reason.

Which frame a prior's error is against decides its covariance in the project frame
(:func:`against_project_frame`): a prior the prealignment filter carried in the project frame (from the
first scan, which defines that frame with no error, or from registered poses fed back) is there already;
an *absolute* prior (``Prior.absolute``: the crew's manual prior, given on a plan) has its error against
the plan's frame, while a first-scan project frame is where the datum scan's own prior put it - off the
plan by that prior's error, which reaches the placed scan over the lever arm."""

from __future__ import annotations

import math

import numpy as np

from ..adjustment import RHO_MGON
from ..icp.config import CHI2_6DOF_999
from ..transforms import skew
from .state import ScanState


def place_by_prior(s: ScanState, why: str, T=None, C=None) -> None:
    """One broken link loses no scan: a scan not connected to the datum keeps a place - its own prior
    (``T`` None) or its component's pose held at the component's pivot prior with that prior's
    covariance propagated (``T``, ``C``) - flagged 'placed by prior' with the reason; it joins the
    network when a registration connects it.  Without a usable prior (not determined in x, y or yaw)
    it fails with the reason."""
    if T is None:
        T, C = s.prior_T, s.prior_cov
    if not usable_prior(T, C):
        s.status, s.reason = "failed", "not registered: " + why + "; no usable prior to place it by"
        s.T, s.covariance = None, None
        s.sigma_position_mm = s.sigma_orientation_mgon = None
        return
    C = 0.5 * (np.asarray(C, float) + np.asarray(C, float).T)
    s.T, s.covariance, s.placed_by = np.asarray(T, float), C, "prior"
    s.sigma_position_mm = 1e3 * math.sqrt(max(np.trace(C[:3, :3]), 0.0))
    s.sigma_orientation_mgon = RHO_MGON * math.sqrt(max(np.trace(C[3:, 3:]), 0.0))
    s.status = "flagged"
    s.reason = (
        f"placed by prior: {why}; stationing accuracy of the prior {s.sigma_position_mm:.0f} mm, "
        f"{math.degrees(math.sqrt(max(np.trace(C[3:, 3:]), 0.0))):.2f} deg (joins the network when a "
        "registration connects it)"
    )


def usable_prior(T, C, max_sigma_xy_m: float = 50.0, max_sigma_yaw_deg: float = 90.0) -> bool:
    """A prior that can place a scan: finite, and determined in x, y and yaw (a prior without position or
    heading would put the scan anywhere)."""
    if T is None or C is None:
        return False
    T, C = np.asarray(T, float), np.asarray(C, float)
    if T.shape != (4, 4) or C.shape != (6, 6) or not (np.all(np.isfinite(T)) and np.all(np.isfinite(C))):
        return False
    d = np.diag(C)
    return bool(max(d[0], d[1]) <= max_sigma_xy_m**2 and d[5] <= math.radians(max_sigma_yaw_deg) ** 2)


#: the prior's chi-square test (6 dof, p = 0.999), as the ICP stage applies it (icp.ICPConfig.prior_chi2)
PRIOR_GATE = CHI2_6DOF_999


def prior_inflated(C, regs) -> tuple[np.ndarray | None, str]:
    """The covariance of a scan placed by its own prior when its registrations contradicted that prior: the
    ICP's prior test (chi-square ``X`` with 6 dof, value ``prior_chi2`` of the pair records) beyond its
    gate says the prior claims too much, so its covariance is scaled by ``X / 6`` (the largest of them:
    the factor that makes that disagreement a 1-sigma one on average) - the prior is demonstrably
    inconsistent and must not place the scan with its own sigma.  (C, note for the reason)."""
    if C is None:
        return C, ""
    x = []
    for r in regs:
        try:
            x.append(float(r.icp.get("prior_chi2", "nan")))
        except (TypeError, ValueError):
            continue
    x = [v for v in x if np.isfinite(v) and v > PRIOR_GATE]
    if not x:
        return C, ""
    k = max(x) / 6.0
    return np.asarray(C, float) * k, (
        f"; the prior's covariance scaled by {k:.1f} (its registrations found it off: chi-square up to "
        f"{max(x):.0f} > {PRIOR_GATE:.1f})"
    )


def against_project_frame(C, T, P_datum, T_datum, levelled: bool = True) -> tuple[np.ndarray | None, float]:
    """The covariance of an absolute prior (``C`` at pose ``T``, its error against the frame the priors are
    given in) against a project frame defined by the datum scan held at its own absolute prior (``T_datum``,
    covariance ``P_datum``): the placed scan's error there is ``e - K e_datum`` (the frame is off by the
    datum prior's error ``e_datum``; its rotation error moves the scan by the lever arm), the two priors
    independent (a manual prior overrides the filter, uncorrelated with the rest), so
    ``C + K P_datum K^T`` (:func:`propagated`).  ``levelled`` (datum 'levelled'): the frame is held at the
    datum's position and heading only - its roll and pitch are the inclinometers', as every scan's - so
    the datum prior's roll and pitch rows are left out.  (C, the added position sigma in m)."""
    if C is None or P_datum is None or T_datum is None:
        return C, 0.0
    P = np.array(P_datum, float)
    if P.shape != (6, 6) or not np.all(np.isfinite(P)):
        return C, 0.0
    if levelled:
        P[3:5, :] = 0.0
        P[:, 3:5] = 0.0
    C_new = propagated(P, T_datum, T, np.asarray(C, float))
    return C_new, math.sqrt(max(float(np.trace(C_new[:3, :3] - np.asarray(C, float)[:3, :3])), 0.0))


def propagated(P_pivot, T_pivot, T, C_internal) -> np.ndarray | None:
    """The covariance of a scan at ``T`` in a component held at its pivot's prior: the pivot prior's
    covariance ``P_pivot`` (project axes) carried over the lever arm, ``K P K^T`` with
    ``K = [[I, -[t - t_pivot]x], [0, I]]`` (a rotation error of the pivot moves the scan), plus the
    scan's covariance within the component (``C_internal``, the adjustment's with minimal constraints on
    the pivot)."""
    if P_pivot is None or T is None:
        return None
    K = np.eye(6)
    K[:3, 3:] = -skew(np.asarray(T, float)[:3, 3] - np.asarray(T_pivot, float)[:3, 3])
    C = K @ np.asarray(P_pivot, float) @ K.T
    if C_internal is not None and np.all(np.isfinite(C_internal)):
        C = C + np.asarray(C_internal, float)
    return C
