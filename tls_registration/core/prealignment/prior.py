"""The prior record of a scan: its pose in the project frame with a 6x6 covariance, the sensors and notes
behind it, and the prior relative to the scan it was carried from.

Determined components: a component of the prior is *determined* when its sigma is below
``determined_sigma_m`` / ``determined_sigma_deg``; the others get ``undetermined_var_*`` in the output
covariance (their correlations zeroed) and ICP must search them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tls_registration.core.transforms import make_T, rotate_cov, skew

from .config import PrealignmentConfig
from .state import DEG, IPSI, POSE_IDX, FilterState


@dataclass
class Prior:
    """The prior pose of one scan in the project frame."""

    index: int
    stamp_ns: int
    T_project_scan: np.ndarray
    covariance: np.ndarray  # 6x6, (x y z rx ry rz), parent-frame perturbation
    sources: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    determined: np.ndarray = field(default_factory=lambda: np.zeros(6, bool))
    frame: str = "first_scan"  # the project frame: 'first_scan' or 'enu' (SiteReference)
    gnss_enu: np.ndarray | None = None  # the setup's averaged GNSS fix used by the filter: ENU of the
    gnss_cov: np.ndarray | None = None  # SiteReference (m, antenna = scanner origin) and its 3x3 cov
    # roll and pitch measured at this setup (accelerometer levelling in the still window, or a manual
    # prior); False: only carried by the gyros from the previous scan's pose - not an inclinometer
    # observation (it is that pose again, plus the carry's drift). None: unknown (treated as measured)
    roll_pitch_measured: bool | None = None
    # the prior relative to the scan it was carried from (its predecessor, usually registered):
    # ``T_relative`` = T_pred_scan (x_pred = T x_scan) from the predecessor's filter pose, and the 6x6
    # covariance of that relative pose (the predecessor's axes, (x y z rx ry rz), left perturbation of
    # T_pred_scan): the carry's own uncertainty (IMU between the setups, plus what the absolute sensors
    # at this setup changed: a compass or GNSS update moves the prior independently of the predecessor,
    # then the predecessor's uncertainty enters here too). None for the first scan.
    relative_to: int | None = None
    T_relative: np.ndarray | None = None
    relative_cov: np.ndarray | None = None
    # honesty of the carry (issue 23): its moving time (s), the largest inflation a failed innovation
    # test at the arrival applied (1: none), and whether the relative prior was raised to its floor
    carry_s: float = 0.0
    inflation: float = 1.0
    floored: bool = False
    # the heading of the project frame in ENU (``R_enu_project = Rz(psi)``, rad) as the filter holds it after
    # this setup, and its sigma (rad); None before a compass or GNSS gave it.  In the ENU frame 0 exactly.
    psi: float | None = None
    psi_sigma: float | None = None
    # absolute: the pose is the crew's manual prior (given on a plan, independent of the other priors) or
    # carried from one by the sensors since the last registered pose: its error is against the plan's frame,
    # not the project frame, which in a first-scan frame is where the datum scan's own prior put it
    # (core/network/by_prior.py against_project_frame)
    absolute: bool = False

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))


def make_prior(cfg: PrealignmentConfig, index: int, stamp_ns: int, st: FilterState, sources, notes) -> Prior:
    """The prior of scan ``index`` (acquired from ``stamp_ns``) from the filter state ``st`` after its setup:
    the pose and its 6x6 covariance (undetermined components marked), the sensors used, the notes, and
    the prior relative to the cloned predecessor."""
    C = st.P[np.ix_(POSE_IDX, POSE_IDX)].copy()
    T = make_T(st.R, st.p)
    rel_to, T_rel, C_rel = relative_prior(cfg, st, T)
    floored = False
    if C_rel is not None:
        add = carry_floor(cfg, st.carry_s, C_rel)
        if np.any(add > 0):
            floored = True
            C_rel = C_rel + np.diag(add)
            # the absolute prior covers the same floor (in the project axes)
            C = C + rotate_cov(np.diag(add), st.clone[1][:3, :3])
            sig = np.sqrt(np.diag(C_rel))
            notes = [
                *notes,
                f"relative prior raised to its floor for a {st.carry_s:.0f} s carry: "
                f"position {np.linalg.norm(sig[:3]):.3f} m, heading {sig[5] / DEG:.3f} deg",
            ]
        mark_undetermined(cfg, C_rel)
    det = mark_undetermined(cfg, C)
    return Prior(
        index=index,
        stamp_ns=stamp_ns,
        T_project_scan=T,
        covariance=C,
        sources=list(dict.fromkeys(sources)),
        notes=list(notes),
        determined=det,
        frame="enu" if st.enu else "first_scan",
        roll_pitch_measured="accelerometer" in sources or "manual" in sources,
        relative_to=rel_to,
        T_relative=T_rel,
        relative_cov=C_rel,
        carry_s=float(st.carry_s),
        inflation=float(st.inflation),
        floored=floored,
        psi=float(st.psi) if st.psi_init else None,
        psi_sigma=float(np.sqrt(max(st.P[IPSI, IPSI], 0.0))) if st.psi_init else None,
        absolute=bool(st.absolute),
    )


def carry_floor(cfg: PrealignmentConfig, carry_s: float, C_rel: np.ndarray) -> np.ndarray:
    """What the diagonal of the relative covariance ``C_rel`` lacks of the floor of a carry of ``carry_s``
    moving seconds (6 values >= 0): a residual accelerometer bias ``b`` that nothing estimates moves the
    position by b t^2 / 2 and, through the tilt error b / g it leaves in the levelling, by g (b / g)
    t^2 / 2 again; the tilt is b / g off; a residual gyro bias ``b_g`` turns the heading by b_g t."""
    b, bg = cfg.carry_accel_floor_m_s2, cfg.carry_gyro_floor_deg_s * DEG
    t = max(float(carry_s), 0.0)
    if t <= 0.0 or (b <= 0.0 and bg <= 0.0):
        return np.zeros(6)
    g = 9.80665
    floor = np.r_[[b * t * t] * 3, [b / g] * 2, bg * t] ** 2
    return np.maximum(floor - np.diag(C_rel), 0.0)


def mark_undetermined(cfg: PrealignmentConfig, C: np.ndarray) -> np.ndarray:
    """Components of the 6x6 pose covariance ``C`` whose sigma is not below the determined thresholds
    get the undetermined variance and no correlations (in place); returns the determined mask."""
    c = cfg
    sig = np.sqrt(np.maximum(np.diag(C), 0.0))
    det = np.r_[sig[:3] < c.determined_sigma_m, sig[3:] < c.determined_sigma_deg * DEG]
    for k in np.flatnonzero(~det):
        C[k, :] = 0.0
        C[:, k] = 0.0
        C[k, k] = c.undetermined_var_m2 if k < 3 else c.undetermined_var_rad2
    return det


def relative_prior(cfg: PrealignmentConfig, st: FilterState, T: np.ndarray):
    """The prior relative to the cloned predecessor p: T_p_b = inv(T_p) T_b and the covariance of its
    error in p's axes, from the joint covariance of the two pose errors (e_b, e_p; project axes,
    left perturbation, translation additive):  delta = R_p^T (e_b - K e_p), K = [[I, -[t_b - t_p]x],
    [0, I]] (p's rotation error moves b by the lever arm), so C = R_p^T (C_bb + K C_pp K^T - X K^T -
    K X^T) R_p with X = cov(e_b, e_p).  Pure carry (IMU only): the carry's noise alone; a setup whose
    absolute sensors (compass, GNSS, barometer) moved the prior independently of p: p's uncertainty
    enters in those directions - never more than C_bb + K C_pp K^T (uncorrelated) allows.  Components
    above the determined thresholds get the undetermined variance, as in the absolute prior (by
    :func:`make_prior`, after the carry's floor)."""
    if st.X is None or st.clone is None:
        return None, None, None
    k, Tp, Cpp = st.clone
    Cbb = st.P[np.ix_(POSE_IDX, POSE_IDX)]
    Xb = st.X[POSE_IDX, :]
    K = np.eye(6)
    K[:3, 3:] = -skew(T[:3, 3] - Tp[:3, 3])
    C = rotate_cov(Cbb + K @ Cpp @ K.T - Xb @ K.T - K @ Xb.T, Tp[:3, :3].T)
    C = 0.5 * (C + C.T)
    w, V = np.linalg.eigh(C)
    C = (V * np.maximum(w, 0.0)) @ V.T
    T_rel = np.linalg.inv(Tp) @ T
    return int(k), T_rel, C


def manual_retry_prior(
    cfg: PrealignmentConfig, earlier: Prior, T_project_scan: np.ndarray, covariance: np.ndarray
) -> Prior:
    """The prior of a scan the crew placed by hand after its first registration (a failed, island or
    doubtful scan dragged on the field display): the crew's pose and covariance in the project frame of
    ``earlier`` (the scan's first prior), absolute (a hand on a plan is not carried from a predecessor).
    Its roll and pitch are not a new inclinometer measurement (the display keeps the first prior's), so
    they do not enter the block adjustment a second time. Components the gesture leaves wide are marked
    undetermined as in every prior (:func:`mark_undetermined`: ICP searches them)."""
    C = np.array(covariance, float)
    det = mark_undetermined(cfg, C)
    return Prior(
        index=earlier.index,
        stamp_ns=earlier.stamp_ns,
        T_project_scan=np.asarray(T_project_scan, float),
        covariance=C,
        sources=["manual"],
        notes=["manual prealignment by the crew (field display): registered again from it"],
        determined=det,
        frame=earlier.frame,
        roll_pitch_measured=False,
    )
