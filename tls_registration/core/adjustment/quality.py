"""The quality measures of an adjustment (guide 6.2.3, 6.3) and its results.

For an observation group with residuals ``v``, covariance ``C`` (weight ``P = C^-1``) and Jacobian blocks
``J`` (one per unknown it touches):

* residual cofactors ``Q_vv = C - J Q_xx J^T`` (only the 6x6 blocks of Q_xx the observation touches,
  :class:`.marginals.Marginals`),
* partial redundancy ``r_i = (Q_vv P)_ii`` per component; ``sum r_i = n - u`` over the network,
* normalised residual ``w_i = v_i / (s0 sqrt(q_vv,ii))`` (Baarda), not tested where ``r_i`` is below
  ``r_test_min``,
* the test of the whole observation ``T = v^T Q_vv^+ v / s0^2 ~ chi2(rank Q_vv)``,
* the global test ``v^T P v / s0_prior^2 ~ chi2(n - u)`` (two-sided) and ``s0_post^2 = v^T P v / (n - u)``,
* the variance component of each observation kind ``s0_k^2 = v_k^T P_k v_k / (s0_prior^2 r_k)``,
* the stationing accuracy of a scan from the diagonal of its 6x6 pose covariance,
* uncontrolled registrations (mean r below ``r_uncontrolled``) and dead ends (scans that no controlled
  registration holds).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from .marginals import Marginals
from .observations import LinearisedGroup

__all__ = [
    "RHO_MGON",
    "AdjustmentResult",
    "ObservationResult",
    "control_point_records",
    "global_test",
    "network_control",
    "observation_results",
    "redundancy_class",
    "stationing_accuracy",
    "variance_components",
]

RHO_MGON = 200000.0 / math.pi  # mgon per radian


def redundancy_class(r_mean: float) -> str:
    """Usual geodetic classification of the (mean) partial redundancy of an observation."""
    if not np.isfinite(r_mean) or r_mean < 0.01:
        return "uncontrolled"
    if r_mean < 0.1:
        return "weakly controlled"
    if r_mean < 0.3:
        return "sufficiently controlled"
    return "well controlled"


@dataclass
class ObservationResult:
    id: str
    kind: str
    scans: tuple
    components: tuple
    v: np.ndarray  # residuals (predicted - observed), per component
    sigma: np.ndarray  # a-priori standard deviation per component
    qvv: np.ndarray  # diagonal of the residual cofactor block Q_vv,ii
    w: np.ndarray  # normalised residuals v / (s0 sqrt(qvv)); nan where qvv ~ 0
    r: np.ndarray  # partial redundancy per component, diag(Q_vv P)_ii
    r_sum: float
    r_mean: float
    controlled: str  # redundancy_class(r_mean)
    w_max: float
    group_test: dict  # chi-square test of the whole observation v^T Qvv^+ v
    target: Hashable | None = None

    def as_dict(self) -> dict:
        return {
            "id": self.id,
            "kind": self.kind,
            "scans": list(self.scans),
            "residuals": {c: float(x) for c, x in zip(self.components, self.v)},
            "normalised_residuals": {
                "value": {c: (None if not np.isfinite(x) else float(x)) for c, x in zip(self.components, self.w)},
                "method": "normalised residual w = v / (s0 sqrt(qvv)) (Baarda)",
            },
            "partial_redundancy": {
                "value": {c: float(x) for c, x in zip(self.components, self.r)},
                "sum": self.r_sum,
                "mean": self.r_mean,
                "class": self.controlled,
                "method": "r_i = (Q_vv P)_ii",
                "threshold": 0.01,
            },
            "group_test": self.group_test,
        }


@dataclass
class AdjustmentResult:
    poses: dict  # scan -> T_project_scan (4x4)
    pose_cov: dict  # scan -> 6x6 (s0_prior^2 Q_xx block; project-frame perturbation)
    stationing: dict  # scan -> stationing accuracy (mm, mgon, deg) with method
    targets: dict  # target -> project coordinates (3,)
    target_cov: dict  # target -> 3x3
    observations: dict  # id -> ObservationResult (the final, accepted observations)
    redundancy: dict  # n, u, n - u, sum r_i
    sigma0_prior: float
    variance_factor: dict  # a-posteriori s0^2 with method
    variance_components: dict  # observation kind -> its own s0_k^2 (v^T P v / r of the group)
    global_test: dict  # chi-square test of v^T P v
    snooping: list  # one dict per removal, in order, with its evidence
    rejected: list  # ids of observations removed by data snooping (all solves)
    uncontrolled: list  # registration ids with r ~ 0 (dicts with value/method/threshold)
    dead_ends: list  # scans no registration controls (dicts with reason)
    unconnected: list  # scans without any usable connection (dicts with reason)
    datum: dict
    mode: str = "full"
    iterations: int = 0
    converged: bool = False
    warnings: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    cluster: dict | None = None  # cluster mode: clusters, border registrations, border stress
    inclinometer_offsets: dict = field(default_factory=dict)  # instrument -> tilt offset (mrad) with sigma
    common_tilt: dict = field(default_factory=dict)  # key -> the inclinations' common tilt (mrad) with sigma
    site_frames: dict = field(default_factory=dict)  # key -> levelled transform project -> site frame, with cov
    control_points: list = field(default_factory=list)  # per target observation of a control point:
    #   {'target', 'scan', 'id', 'X_known', 'X_scan' (= T_project_scan p_scan, adjusted), 'enabled'}

    def registration_results(self) -> list:
        return [o for o in self.observations.values() if o.kind == "registration"]


_CHI2_CACHE: dict = {}


def _chi2_ppf(q: float, dof: int) -> float:
    key = (q, dof)
    if key not in _CHI2_CACHE:
        _CHI2_CACHE[key] = float(chi2.ppf(q, dof))
    return _CHI2_CACHE[key]


# ----------------------------------------------------------------------------------------------------
# per observation
# ----------------------------------------------------------------------------------------------------
def observation_results(
    groups: list | None, marginals: Marginals | None, s0: float, alpha0: float, r_test_min: float
) -> tuple[dict, float, dict]:
    """id -> :class:`ObservationResult` of every observation, the sum of the partial redundancies and, per
    observation kind, [v^T P v, sum of r, observations, components] (for :func:`variance_components`)."""
    obs_res: dict = {}
    sum_r = 0.0
    by_kind: dict = {}
    for g in groups or []:
        sum_r += _group_results(g, marginals, s0, alpha0, r_test_min, obs_res, by_kind)
    return obs_res, sum_r, by_kind


def _residual_cofactors(g: LinearisedGroup, marginals: Marginals | None) -> np.ndarray:
    """Q_vv = C - J Q_xx J^T of every observation of the group (m, d, d)."""
    m, d = g.v.shape
    AQA = np.zeros((m, d, d))
    if marginals is not None:
        for ba, Ja in g.slots:
            for bb, Jb in g.slots:
                ok = (ba >= 0) & (bb >= 0)
                if not np.any(ok):
                    continue
                Q = marginals.cofactor_blocks(ba[ok], bb[ok])
                AQA[ok] += Ja[ok] @ Q @ np.transpose(Jb[ok], (0, 2, 1))
    return g.C - AQA


def _whole_observation_tests(g: LinearisedGroup, Qvv: np.ndarray, s0: float) -> tuple[np.ndarray, np.ndarray]:
    """T = v^T Qvv^+ v / s0^2 of every observation and the rank of its Qvv (eigenvalues above 1e-9 of the
    largest variance)."""
    ev, evec = np.linalg.eigh(0.5 * (Qvv + np.transpose(Qvv, (0, 2, 1))))
    cmax = np.max(np.einsum("mii->mi", g.C), axis=1)
    keep = ev > 1e-9 * np.maximum(cmax, 1e-30)[:, None]
    z = np.einsum("mab,ma->mb", evec, g.v)
    Tg = np.sum(np.where(keep, z**2 / np.where(keep, ev, 1.0), 0.0), axis=1) / s0**2
    return Tg, keep.sum(axis=1)


def _group_test(T: float, dof: int, alpha0: float) -> dict:
    if dof:
        return {
            "value": float(T),
            "dof": dof,
            "threshold": _chi2_ppf(1 - alpha0, dof),
            "method": "T = v^T Qvv^+ v / s0^2 ~ chi2(rank Qvv) (multi-dimensional "
            "outlier test of the whole observation)",
            "alpha": alpha0,
        }
    return {"value": None, "dof": 0, "threshold": None, "method": "not testable (no redundancy)"}


def _group_results(
    g: LinearisedGroup,
    marginals: Marginals | None,
    s0: float,
    alpha0: float,
    r_test_min: float,
    obs_res: dict,
    by_kind: dict,
) -> float:
    """The results of one group into ``obs_res`` and ``by_kind``; returns the group's sum of r."""
    m, d = g.v.shape
    Qvv = _residual_cofactors(g, marginals)
    P = np.linalg.inv(g.C)
    RP = Qvv @ P
    r = np.einsum("mii->mi", RP)
    qvv = np.einsum("mii->mi", Qvv)
    sig = np.sqrt(np.einsum("mii->mi", g.C))
    with np.errstate(invalid="ignore", divide="ignore"):
        w = g.v / (s0 * np.sqrt(np.maximum(qvv, 0)))
    w = np.where((r > r_test_min) & (qvv > 0), w, np.nan)
    vpv = np.einsum("ma,mab,mb->m", g.v, P, g.v)
    for k, o in enumerate(g.obs):
        c_ = by_kind.setdefault(o.kind, [0.0, 0.0, 0, 0])
        c_[0] += float(vpv[k])
        c_[1] += float(r[k].sum())
        c_[2] += 1
        c_[3] += d
    Tg, dofs = _whole_observation_tests(g, Qvv, s0)
    wmaxs = np.max(np.where(np.isfinite(w), np.abs(w), -1.0), axis=1)
    for k, o in enumerate(g.obs):
        rs = float(r[k].sum())
        obs_res[o.id] = ObservationResult(
            o.id,
            o.kind,
            tuple(o.scans),
            o.components,
            g.v[k],
            sig[k],
            qvv[k],
            w[k],
            r[k],
            rs,
            rs / d,
            redundancy_class(rs / d),
            float(wmaxs[k]) if wmaxs[k] >= 0 else float("nan"),
            _group_test(Tg[k], int(dofs[k]), alpha0),
            target=getattr(o, "target", None),
        )
    return float(r.sum())


# ----------------------------------------------------------------------------------------------------
# the network
# ----------------------------------------------------------------------------------------------------
def global_test(omega: float, f: int, s0: float, alpha: float) -> tuple[dict, dict, float]:
    """The global test of ``omega = v^T P v`` with ``f = n - u`` degrees of freedom, the a-posteriori
    variance factor record and ``s0_post^2`` (nan without redundancy)."""
    if f > 0:
        lo, hi = float(chi2.ppf(alpha / 2, f)), float(chi2.ppf(1 - alpha / 2, f))
        s0post2 = omega / f
        stat = omega / s0**2
        gtest = {
            "value": stat,
            "dof": f,
            "lower": lo,
            "upper": hi,
            "alpha": alpha,
            "passed": bool(lo <= stat <= hi),
            "threshold": [lo, hi],
            "method": "global test: v^T P v / s0_prior^2 ~ chi2(n - u), two-sided",
        }
    else:
        s0post2 = float("nan")
        gtest = {
            "value": omega / s0**2,
            "dof": f,
            "lower": None,
            "upper": None,
            "alpha": alpha,
            "passed": None,
            "threshold": None,
            "method": "no redundancy: global test not possible",
        }
    vf = {
        "value": s0post2,
        "s0_post": math.sqrt(s0post2) if f > 0 else float("nan"),
        "method": "s0_post^2 = v^T P v / (n - u)",
        "expected": s0**2,
    }
    return gtest, vf, s0post2


def variance_components(by_kind: dict, s0: float) -> dict:
    """Which observation group the variance factor comes from: each kind's own estimate."""
    return {
        k: {
            "value": (om / (s0**2 * rs)) if rs > 1e-9 else None,
            "vtpv": om / s0**2,
            "redundancy": rs,
            "observations": no,
            "components": nc,
            "method": "s0_k^2 = v_k^T P_k v_k / (s0_prior^2 r_k), r_k = the group's sum of partial "
            "redundancies (Foerstner's simplified variance component estimate; 1 = the "
            "group's stated sigmas fit, < 1 too wide, > 1 too narrow)",
        }
        for k, (om, rs, no, nc) in sorted(by_kind.items())
    }


def stationing_accuracy(C: np.ndarray, fixed: bool, method: str) -> dict:
    """Stationing accuracy of a scan from its 6x6 pose covariance (project-frame perturbation)."""
    sd = np.sqrt(np.maximum(np.diag(C), 0))
    return {
        "position_mm": {
            "value": float(1000 * math.sqrt(max(np.trace(C[:3, :3]), 0))),
            "method": "3D: 1000 sqrt(trace C_tt)",
        },
        "xyz_mm": (1000 * sd[:3]).tolist(),
        "orientation_mgon": (RHO_MGON * sd[3:]).tolist(),
        "orientation_deg": np.degrees(sd[3:]).tolist(),
        "fixed": fixed,
        "method": method,
    }


def network_control(obs_res: dict, used: list, unconnected: list, r_uncontrolled: float) -> tuple[list, list, list]:
    """The uncontrolled registrations (mean r below ``r_uncontrolled``), the dead ends (scans held by one
    registration, or only by uncontrolled ones) and the scans placed without any registration (not yet in
    ``unconnected``), each with its reason and numbers."""
    unc, dead = [], []
    reg_by_scan = defaultdict(list)
    for o in obs_res.values():
        if o.kind == "registration":
            for k in o.scans:
                reg_by_scan[k].append(o)
            if o.r_mean < r_uncontrolled:
                unc.append(
                    {
                        "id": o.id,
                        "scans": list(o.scans),
                        "value": o.r_mean,
                        "threshold": r_uncontrolled,
                        "method": "mean partial redundancy r = sum diag(Q_vv P) / 6 of the registration",
                    }
                )
    for k in used:
        lst = reg_by_scan.get(k, [])
        if not lst:
            continue
        ctl = [o for o in lst if o.r_mean >= r_uncontrolled]
        if len(lst) == 1:
            dead.append(
                {
                    "scan": k,
                    "reason": "only one registration connects this scan",
                    "registrations": [o.id for o in lst],
                    "value": lst[0].r_mean,
                    "threshold": r_uncontrolled,
                    "method": "count of connecting registrations; mean partial redundancy",
                }
            )
        elif not ctl:
            dead.append(
                {
                    "scan": k,
                    "reason": "all connecting registrations uncontrolled (r ~ 0)",
                    "registrations": [o.id for o in lst],
                    "value": max(o.r_mean for o in lst),
                    "threshold": r_uncontrolled,
                    "method": "max mean partial redundancy of the connecting registrations",
                }
            )
    no_reg = []
    for k in used:
        if k not in reg_by_scan and not any(u_["scan"] == k for u_ in unconnected):
            no_reg.append({"scan": k, "reason": "no registration (only absolute observations)"})
    return unc, dead, no_reg


def control_point_records(obs: dict, poses: dict, rejected: dict, frames: dict | None = None) -> list:
    """Per target observation of a control point: its known coordinates, where the adjusted pose of its
    scan puts it (for a point in a site frame, through that frame's levelled transform ``frames``: the
    frame of its known coordinates), and whether the adjustment used it."""
    cps = []
    ctrl = {o.target: o for o in obs.values() if o.kind == "control" and o.enabled}
    for o in obs.values():
        if o.kind == "target" and o.target in ctrl and o.scan in poses:
            T = poses[o.scan]
            f = ctrl[o.target].frame
            if f is not None and f in (frames or {}):
                c, s = np.cos(frames[f][3]), np.sin(frames[f][3])
                T = (
                    np.array([[c, -s, 0, frames[f][0]], [s, c, 0, frames[f][1]], [0, 0, 1, frames[f][2]], [0, 0, 0, 1]])
                    @ T
                )
            cps.append(
                {
                    "target": o.target,
                    "scan": o.scan,
                    "id": o.id,
                    "X_known": ctrl[o.target].X.copy(),
                    "X_scan": T[:3, :3] @ o.p + T[:3, 3],
                    "used": bool(o.enabled and o.id not in rejected and ctrl[o.target].id not in rejected),
                }
            )
    return cps
