"""Registration stage: each new scan against the already-registered scans (the guide's 5.4 and 5.3.1).

For a new scan B with its prior pose (prealignment) this stage
1. finds candidate neighbours by overlap: the registered scans whose coarse voxels intersect B's
   voxels placed by the prior (core/overlap.py), ranked by shared voxels;
2. registers B against the best ``max_neighbours`` of them with the fine ICP (core/icp.py), each
   seeded by the prior expressed relative to that neighbour, with the prior's covariance for the
   Mahalanobis plausibility test;
3. returns every pairwise result (accepted or not, with reasons) and a pose estimate of B from the
   best accepted one.
Only accepted registrations enter the network; a rejected one is reported and never used.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg

from . import icp, overlap
from .registration_config import NetworkConfig, icp_config
from .scan import status_record
from .transforms import boxplus, delta, inv, rotate_cov, skew
from .voxels import VoxelCloud, packable_extent_m


@dataclass
class PairwiseRegistration:
    """One pairwise registration ``T_a_b`` (x_a = T_a_b x_b): scan B (new) into scan A (registered)."""

    a: int
    b: int
    result: icp.RegistrationResult
    start: str = ""      # where the ICP started: 'relative' (relative prior + network), 'absolute', 'global'

    @property
    def name(self) -> str:
        return f"registration scan_{self.a:04d}->scan_{self.b:04d}"


@dataclass
class RegistrationOutcome:
    index: int
    pairs: list[PairwiseRegistration] = field(default_factory=list)
    T_project_scan: np.ndarray | None = None
    candidates: list[tuple[int, float]] = field(default_factory=list)
    reason: str = ""
    datum: bool = False          # the first scan: it defines the project frame, nothing to register

    @property
    def accepted(self) -> list[PairwiseRegistration]:
        return [p for p in self.pairs if p.result.accepted]


@dataclass
class _Ref:
    model: icp.ReferenceModel
    keys_project: np.ndarray


def _finite_cov(C: np.ndarray) -> np.ndarray:
    """Unknown components (huge or non-finite variance) are capped for the overlap dilation."""
    C = np.where(np.isfinite(C), C, 0.0)
    d = np.minimum(np.diag(C), np.r_[np.full(3, 100.0), np.full(3, 1.0)])
    return np.diag(d)


def _prior_chi2(d: np.ndarray, prior_cov: np.ndarray, result_cov: np.ndarray) -> float:
    """Chi-square of a result's distance ``d`` (6) from the prior, with the prior's covariance (its
    undetermined components as 1e12) plus the result's, both in the same axes."""
    C = np.where(np.isfinite(prior_cov), prior_cov, 1e12) + result_cov
    try:
        return float(d @ np.linalg.solve(C, d))
    except np.linalg.LinAlgError:
        return float(d @ np.linalg.pinv(C) @ d)


def _prior_undetermined(cov: np.ndarray, max_sigma_xy_m: float = 50.0, max_sigma_yaw_deg: float = 90.0) -> bool:
    """The prior says (almost) nothing about x, y or yaw (huge or non-finite variance)."""
    d = np.diag(np.asarray(cov, float))
    if not np.all(np.isfinite(d[[0, 1, 5]])):
        return True
    return bool(max(d[0], d[1]) > max_sigma_xy_m ** 2 or d[5] > np.radians(max_sigma_yaw_deg) ** 2)


def _largest_translation_sigma(C: np.ndarray) -> tuple[float, np.ndarray]:
    """The largest translation sigma of a 6x6 pose covariance and its direction (its largest component
    positive): a result determines its translation to a third of a search step when the sigma is at most
    step / 3 (the restarts' agreement and the axial search, :meth:`RegistrationStage._axial`)."""
    Ct = 0.5 * (C[:3, :3] + C[:3, :3].T)
    et, vt = np.linalg.eigh(Ct)
    v = vt[:, -1] if vt[np.argmax(np.abs(vt[:, -1])), -1] >= 0 else -vt[:, -1]
    return float(np.sqrt(max(et[-1], 0.0))), v


def _level_of(T: np.ndarray) -> np.ndarray:
    """The levelling rotation of a pose (its roll and pitch, yaw removed): levelled <- scan."""
    R = np.asarray(T, float)[:3, :3]
    yaw = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rz.T @ R


def _pairs_text(pairs: list[PairwiseRegistration]) -> str:
    return "; ".join(f"against scan_{p.a:04d}: {', '.join(p.result.reasons) or p.result.status}" for p in pairs)


def relative_start_cov(cov_b: np.ndarray, cov_a: np.ndarray | None, T_a_b: np.ndarray) -> np.ndarray:
    """Covariance of the start T_a_b = inv(T_a) T_b prior, in the reference scan a's axes.

    ``cov_b`` is the new scan's prior (project axes), ``cov_a`` the reference's pose covariance
    (project axes: its stationing accuracy, or its prior while it is placed by its prior only), None
    when unknown.  The two are not independent: a prior carried from the reference's pose already
    contains the reference's uncertainty, so adding both would count it twice.  But where the new
    prior is far *more* certain than the reference (a heading given by GNSS fixes after a first scan
    whose heading nobody knew), the prior cannot have come from the reference there, and the start is
    only as good as the reference.  So the start's covariance is the larger of the two in every
    direction: B + the positive part of (A - B) in the metric of B, A = the reference's error
    propagated to the relative pose (its rotation moves the new scan by the lever arm), B = the new
    prior in a's axes (generalised eigenvectors of A against B; exact for A <= B: B unchanged)."""
    B = np.where(np.isfinite(cov_b), cov_b, 1e12)
    if cov_a is None or not np.all(np.isfinite(cov_a)):
        return B
    J = -np.eye(6)
    J[:3, 3:] = skew(T_a_b[:3, 3])   # the reference's rotation moves the new scan by the lever arm
    A = J @ cov_a @ J.T
    Bs = 0.5 * (B + B.T) + np.eye(6) * 1e-18
    try:
        lam, V = scipy.linalg.eigh(0.5 * (A + A.T), Bs)
    except (np.linalg.LinAlgError, ValueError):
        return B
    if not np.any(lam > 1.0):
        return B
    Vinv = np.linalg.inv(V)
    return B + Vinv.T @ np.diag(np.maximum(lam - 1.0, 0.0)) @ Vinv


def composed_start_cov(cov_ap: np.ndarray | None, T_ap: np.ndarray, cov_pb: np.ndarray, T_pb: np.ndarray) -> np.ndarray:
    """Covariance of the start T_a_b = T_a_p T_p_b (in a's axes) from the network's relative pose of the
    predecessor p to the reference a (``cov_ap``, a's axes; None or zero for a = p) and the prior
    relative to p (``cov_pb``, p's axes).  Both are left perturbations with additive translation
    (T_true = [Exp(dth) R, t + dt]); composed:  dt = dt_ap - [R_ap t_pb]x dth_ap + R_ap dt_pb,
    dth = dth_ap + R_ap dth_pb.  The two errors are taken as independent: the carry (IMU between the
    setups) knows nothing of the network; where absolute sensors at the new setup (GNSS in the ENU
    frame) moved the prior, cov_pb holds p's uncertainty and the sum over-states the start (safe side)."""
    R = T_ap[:3, :3]
    C = rotate_cov(np.where(np.isfinite(cov_pb), cov_pb, 1e12), R)
    if cov_ap is not None:
        J1 = np.eye(6)
        J1[:3, 3:] = -skew(R @ T_pb[:3, 3])
        C = C + J1 @ cov_ap @ J1.T
    return 0.5 * (C + C.T)


class RegistrationStage:
    def __init__(self, params: dict | None = None, voxel_size: float = 0.05):
        params = params or {}
        self.config = icp_config(params.get("icp"), voxel_size)
        net = NetworkConfig.from_dict(params.get("network")).at_voxel(self.config.voxel_size)
        self.max_neighbours = net.max_neighbours
        self.max_attempts = net.max_attempts
        self.min_accepted = net.min_accepted
        self.overlap_voxel = net.overlap_voxel_m
        self.min_shared = net.min_shared_fraction
        # global fallback (core/global_search.py): no pair accepted from the prior, or the prior is
        # undetermined in x, y or yaw -> a levelled search without a start against 1-2 neighbours
        self.global_search = net.global_search
        # restarts from offset starts when the ICP from the prior is rejected (see _from_prior)
        self.restarts = net.prior_restarts
        self.restart_sigmas = net.prior_restart_sigmas
        self.restart_step_m = net.prior_restart_step_m
        # the 1-D search along a weakly determined translation direction within the prior (see _axial)
        self.axial_search = net.axial_search
        self.axial_step_m = net.axial_step_m
        self.axial_ratio = net.axial_max_peak_ratio
        self.axial_max_offsets = net.axial_max_offsets
        self.global_neighbours = net.global_neighbours
        self.global_params = net.global_search_params
        self.refs: dict[int, _Ref] = {}
        self.voxels: dict[int, VoxelCloud] = {}
        self.poses: dict[int, np.ndarray] = {}
        self.islands: set[int] = set()     # placed by their prior only, not (yet) in the network
        # pose covariance of each reference (project axes): its prior while placed by it, then the
        # block adjustment's stationing accuracy (see relative_start_cov)
        self.pose_covs: dict[int, np.ndarray] = {}
        # the network's relative pose covariances to the scan the next prior is carried from:
        # {p: {a: cov of T_a^-1 T_p in a's axes}} (set_relative_covariances / add_relative_covariance),
        # or a callable (p, scans) -> {a: cov} queried for the chosen neighbours only (offline: the
        # block adjustment's last factor, core.adjustment.relative_covariances)
        self.rel_covs: dict[int, dict[int, np.ndarray]] = {}
        self.rel_cov_source = None

    # ------------------------------------------------------------ the registered scans
    def add_scan(self, index: int, fine: VoxelCloud):
        """A new (reduced) scan; it becomes a reference once it has a pose (:meth:`set_pose`)."""
        self.voxels[index] = fine

    def set_pose(self, index: int, T_project_scan: np.ndarray):
        """(Re)place a registered scan: after each block adjustment all poses are updated."""
        self.poses[index] = np.asarray(T_project_scan, float)
        fine = self.voxels[index]
        if index not in self.refs:
            model = icp.ReferenceModel.from_voxels(fine, config=self.config)
            self.refs[index] = _Ref(model, np.empty(0, np.int64))
        self.refs[index].keys_project = overlap.scan_keys(fine.centroids, self.poses[index], self.overlap_voxel, presample=0)

    def set_relative_covariances(self, p: int, covs: dict):
        """The network's covariances of T_a^-1 T_p (a's axes) for the scans a, p = the scan the next
        prior will be carried from (the adjustment after p's registration)."""
        self.rel_covs = {int(p): {int(a): np.asarray(C, float) for a, C in covs.items()}}

    def add_relative_covariance(self, p: int, a: int, cov: np.ndarray, keep: int = 3):
        """One of :meth:`set_relative_covariances` (the graph: one message per scan a); the latest
        ``keep`` predecessors are kept."""
        self.rel_covs.setdefault(int(p), {})[int(a)] = np.asarray(cov, float)
        for k in sorted(self.rel_covs)[:-keep]:
            del self.rel_covs[k]

    def _network_relative(self, p: int, scans: list[int]) -> dict:
        if self.rel_cov_source is not None:
            try:
                return self.rel_cov_source(p, scans) or {}
            except Exception:   # no usable factor: the absolute covariances are used
                return {}
        return self.rel_covs.get(p, {})

    def start(self, a: int, T_prior: np.ndarray, prior_cov: np.ndarray, relative=None,
              net_rel: dict | None = None) -> tuple[np.ndarray, np.ndarray, str]:
        """The ICP start against reference a and its covariance (a's axes), and which it is.

        With the prior relative to its predecessor p (``relative`` = (p, T_p_b, cov_p_b), from the
        prealignment) and p placed: the start is T_a_p T_p_b with the current poses of a and p, its
        covariance the carry's plus the network's relative uncertainty between a and p
        (:func:`composed_start_cov`; for a = p the carry's alone).  That is what the start's error is:
        a loop closure to an old scan gets the chain's relative uncertainty, a neighbour of p only
        what connects them.  Otherwise (first scans, no network covariance for (a, p): a or p an
        island, a graph node that has not had it yet) the absolute prior and the reference's pose
        covariance (:func:`relative_start_cov`)."""
        T_a = self.poses[a]
        if relative is not None:
            p, T_pb, C_pb = relative
            if p is not None and p in self.poses and T_pb is not None and C_pb is not None \
                    and (a == p or (net_rel is not None and a in net_rel and a not in self.islands
                                    and p not in self.islands)):
                T_ap = inv(T_a) @ self.poses[p]
                C_ap = None if a == p else net_rel[a]
                return T_ap @ T_pb, composed_start_cov(C_ap, T_ap, C_pb, T_pb), "relative"
        T_init = inv(T_a) @ T_prior
        cov_a = self.pose_covs.get(a)
        return T_init, relative_start_cov(rotate_cov(prior_cov, T_a[:3, :3].T),
                                          None if cov_a is None else rotate_cov(cov_a, T_a[:3, :3].T), T_init), "absolute"

    def _config_for_prior(self, fine: VoxelCloud, prior_cov: np.ndarray) -> icp.ICPConfig:
        """The coarse stage's first correspondence distance follows the start's uncertainty (``prior_cov``:
        the start's covariance against the reference, see :meth:`start`; 3 sigma of
        position plus rotation x the scan's 90th-percentile range), never above the configured value: a
        wide search around a good prior only invites wrong partners (columns, repeated facades)."""
        C = np.where(np.isfinite(prior_cov), prior_cov, 1e12)
        s_t = float(np.sqrt(max(np.linalg.eigvalsh(C[:3, :3]).max(), 0.0)))
        s_r = float(np.sqrt(max(np.linalg.eigvalsh(C[3:, 3:]).max(), 0.0)))
        r90 = float(np.percentile(np.linalg.norm(fine.centroids, axis=1), 90)) if len(fine) else 10.0
        reach = 3.0 * (s_t + s_r * r90)
        lo = 4.0 * self.config.voxel_size
        d = float(np.clip(reach, lo, self.config.coarse_max_distance))
        return replace(self.config, coarse_max_distance=d)

    # ------------------------------------------------------------ a new scan
    def register(self, index: int, T_prior: np.ndarray, prior_cov: np.ndarray, relative=None) -> RegistrationOutcome:
        """Register scan ``index`` (added with :meth:`add_scan`) from its prior. The first scan, with
        nothing registered yet, is the datum: its pose is its (levelled) prior.  ``relative``: the
        prior relative to its predecessor, (p, T_p_b, cov_p_b) (see :meth:`start`), or None."""
        fine = self.voxels[index]
        out = RegistrationOutcome(index)
        if not self.refs:
            out.datum = True
            out.T_project_scan = np.asarray(T_prior, float)
            out.reason = "datum: defines the project frame (levelled first scan)"
            self.set_pose(index, out.T_project_scan)
            self.pose_covs[index] = np.asarray(prior_cov, float)
            return out
        T_prior = np.asarray(T_prior, float)
        lim = 0.5 * packable_extent_m(self.overlap_voxel)   # half the voxel keys' range: 262 km at 0.5 m cells
        if not np.all(np.isfinite(T_prior)) or np.max(np.abs(T_prior[:3, 3])) > lim:
            # a diverged or corrupt prior: no overlap can be found from it (and the voxel keys would
            # overflow); the scan is reported with the reason instead of taking the pipeline down
            out.reason = (f"prior unusable: position {np.round(T_prior[:3, 3], 1).tolist()} m is not finite or "
                          f"beyond {lim / 1e3:.0f} km from the project origin (a diverged prealignment?)")
            return out
        keys0 = overlap.scan_keys(fine.centroids, T_prior, self.overlap_voxel, presample=0)
        n_dil = overlap.dilation_cells(fine.centroids, _finite_cov(prior_cov), self.overlap_voxel)
        keys = overlap.dilate_keys(keys0, n_dil)
        # the shared fraction is that of the new scan's own voxels within the prior's reach of a
        # registered scan (not of the dilated set, which is up to 343 x larger)
        ranked = overlap.candidate_neighbours(keys, {i: r.keys_project for i, r in self.refs.items()},
                                              k=len(self.refs), base_keys=keys0, dilation=n_dil)
        out.candidates = [(i, frac) for i, _, frac in ranked]
        chosen = [i for i, _, frac in ranked if frac >= self.min_shared][: self.max_attempts]
        undetermined = self.global_search and _prior_undetermined(prior_cov)
        if undetermined:
            # an overlap ranking from a prior that says nothing about x, y or yaw means nothing
            chosen, ranked = [], []
        if not chosen:
            if not self._global_fallback(index, ranked, T_prior, out, prior_cov):
                out.reason = ("the prior does not determine x, y or yaw" if undetermined else
                              f"no registered scan overlaps the prior position (best shared fraction "
                              f"{ranked[0][2]:.0%} < {self.min_shared:.0%})" if ranked else "no candidate neighbours")
                if self.global_search:
                    out.reason += "; " + _pairs_text(out.pairs)
                self._island(index, T_prior, prior_cov)
                return out
        else:
            net_rel = None
            if relative is not None and relative[0] is not None:
                net_rel = self._network_relative(int(relative[0]), [a for a in chosen if a != relative[0]])
            for a in chosen:
                # the best max_neighbours by overlap; further down the list only while fewer than
                # min_accepted registrations were accepted (a second connection gives redundancy)
                n_acc = len(out.accepted)
                if n_acc >= self.max_neighbours or (len(out.pairs) >= self.max_neighbours and n_acc >= self.min_accepted):
                    break
                T_init, cov_rel, kind = self.start(a, T_prior, prior_cov, relative, net_rel)
                # the coarse reach from the start's own uncertainty (against this reference)
                cfg = self._config_for_prior(fine, cov_rel)
                res = self._from_prior(fine, self.refs[a].model, T_init, cfg, cov_rel, self.poses[a])
                out.pairs.append(PairwiseRegistration(a, index, res, kind))
            if not out.accepted:
                self._global_fallback(index, ranked, T_prior, out, prior_cov)
        acc = out.accepted
        if acc:
            # the pose estimate comes from the best anchored neighbour (an island's pose is only a prior)
            anchored = [p for p in acc if p.a not in self.islands] or acc
            best = min(anchored, key=lambda p: np.trace(p.result.covariance[:3, :3]))
            out.T_project_scan = self.poses[best.a] @ best.result.T
            self.set_pose(index, out.T_project_scan)   # usable for the next scan before the adjustment
            if all(p.a in self.islands for p in acc):
                self.islands.add(index)
        else:
            out.reason = "no registration accepted: " + _pairs_text(out.pairs)
            self._island(index, T_prior, prior_cov)
        return out

    def _from_prior(self, fine: VoxelCloud, model: icp.ReferenceModel, T_init: np.ndarray, cfg: icp.ICPConfig,
                    cov: np.ndarray, T_a: np.ndarray | None = None) -> icp.RegistrationResult:
        """The ICP from the prior (plus the reverse free-space test); if rejected, up to ``restarts``
        restarts, the first accepted one is returned (its reasons say so), else the first rejection.

        Restarts (measured on two_rooms, doorway A-B -> exit doorway, bench/icp_robustness.py): a start
        0.5 m off along a weakly determined direction (two doorways in line: only door jambs face it)
        converges with everything else right but 0.4-0.5 m off along that direction - the wide coarse
        stage matches the jambs to the wrong faces (from the truth itself it slides there), and the
        free-space test rejects it.  So first from the rejected result shifted by +-1 and +-2
        ``restart_step_m`` along its weak translation direction(s), with the coarse distance cut to the
        step; then from the prior offset by +-``restart_sigmas`` prior sigmas along its largest position
        axis.  Restarts leave the prior out of the solution (along a direction the data do not yet
        determine it would pull the run back to the prior's value) but keep its chi-square test
        (``T_prior``).

        Before the restarts, with the reference's pose ``T_a`` known and a determined prior: the
        levelled search of core/global_search.py restricted to the prior's 3-sigma region (yaw and
        plan position), each hypothesis verified by the ICP with the prior (its chi-square test; the
        first accepted one is returned).  Measured (bench/icp_robustness.py, small_interior 6->8 of
        seeds 0 and 1, h+yaw): from 0.5 m / 5 deg the coarse stage's wide search follows wrong
        partners and turns the yaw 17 deg away from the prior (7 prior sigmas) into another basin;
        the restarts then started from that result, and two of them agreed on a pose 206 mm off along
        its weak direction (flagged); the search without the prior ranks the repeated rooms' peaks
        first (yaw 240 deg).  Within the prior's window the best hypotheses are within a grid step of
        the truth and the ICP from them is at 0.1-0.2 mm.  Not enough for large_hall 0->1 (the hall
        seen from outside through the gate): there the ICP started at the true pose moves 1.3 m / 8.8 deg
        away and does not converge (coarse stage, 3 m search: the y / yaw mode rests on ~10 coarse
        correspondences, 4 of them 0.2-0.5 m off, which turn it), and from the windowed hypotheses
        it stops 4 mm / 0.2 deg off without converging.  On the corridor (axis undetermined) 4 of the
        13 pairs rejected before are accepted flagged from it, 2 of them 250-410 mm off along the
        axis with 3-6 mm stated there (wrong, flagged); none accepted unflagged.

        Axial search (:meth:`_axial`, core/axial.py) on every result on the way that has a weakly
        determined translation direction u - the ICP from the prior (accepted-flagged or rejected),
        after a rejected one the prior itself along the same u, the windowed global search's result,
        each restart: a 1-D profile over the prior's 3-sigma interval along u, a distinct peak refined
        by the fine ICP and verified (see there).  Measured (bench/icp_robustness.py --seeds 0 1
        --starts 1): the corridor pairs determined at the truth (1->2, 2->3, 5->6 of both seeds,
        0.7-2.4 mm stated there: the end wall 9-23 m away fixes the axis) came out 157-488 mm off along
        the axis from 0.5 m / 5 deg starts (flagged), or rejected; their profiles have one peak of 89-97
        votes (1->2) or 12-15 (2->3, 5->6: the far end wall) against 1-4 elsewhere (ratio 0.01-0.33),
        and 11 of the 12 registrations are now within 0.2-1.8 mm: "all scenes, geometry determined at
        the truth" 322 -> 333 of 334 (96.4 -> 99.7 %).  The one left (5->6 seed 0, h+yaw) turns
        9-72 deg away in yaw in every run, so no result is right in rotation to search from.  The
        pairs weak at the truth (corridor 3->4, 4->5, 6->8: no end wall within reach, their profiles
        have 1-5 votes at the truth; large_hall 0->1, 1->3) stay as they were (5 correct, 8 flagged
        within their sigma, 3 wrong and flagged, 8 rejected of 24); the other scenes, the 25 deliberately wrong cases (19 rejected,
        2 flagged, 4 at the truth; corridor shifts of 3 and 7 m: the end wall lies outside the
        prior's interval) and the campaigns of bench/run_campaigns.py (all but the two scaled ones:
        corridor 2.10 mm, two_rooms 0.24, large_hall 0.68 mm RMS ...) are unchanged, to the digit.
        Cost: a profile is one k-d tree query of the facing samples at 61 offsets, 0.01 s CPU for the
        ~350 that face a corridor's axis, 0.2 s for 13 000 (a rotated run whose weak direction lies
        across the corridor: its side walls face it); a fine ICP only from a distinct peak.  CPU over
        all two_rooms and corridor registrations of the bench: 149.0 s without, 149.8 s with the
        search (at load 6-7 on 2 cores)."""
        img: list = []
        ax: dict = {"notes": [], "searched": []}
        res = self._reverse_check(fine, model, icp.register_voxels(fine, model, T_init, cfg, prior_cov=cov), cfg, img)
        r_ax = self._axial(fine, model, res, T_init, cov, cfg, img, ax, "the ICP from the prior")
        if r_ax is None and not res.accepted and any(w.get("kind") == "translation" for w in res.weak_directions):
            # a rejected run may have turned away from the prior's rotation too (the corridor: tens of
            # degrees of yaw from a start 0.5 m off along the axis): the prior itself along the same direction
            at_prior = replace(res, T=np.asarray(T_init, float).copy(), accepted=False, status="rejected", reasons=[])
            r_ax = self._axial(fine, model, at_prior, T_init, cov, cfg, img, ax,
                               "the prior itself (the weak direction of the ICP from it)")
        if r_ax is not None:
            return r_ax
        if res.accepted or self.restarts <= 0:
            return self._noted(res, ax)
        if self.global_search and T_a is not None and not _prior_undetermined(cov):
            # the levelled search within the prior's confidence region (see above)
            from . import global_search
            r3 = global_search.global_then_icp(fine, model, cfg, self.global_params, T_level_source=_level_of(T_a @ T_init),
                                               T_level_target=_level_of(T_a), prior=(T_init, cov))
            if r3.accepted and self._within_prior(r3, T_init, cov, cfg):
                r3.reasons = list(r3.reasons) + ["from the prior: " + ", ".join(res.reasons)]
                r_ax = self._axial(fine, model, r3, T_init, cov, cfg, img, ax, "the windowed global search's result")
                return r_ax if r_ax is not None else self._noted(r3, ax)
        C = np.where(np.isfinite(cov), cov, 0.0)
        step = self.restart_step_m
        cfg_near = replace(cfg, prior_in_solution=False,
                           coarse_max_distance=float(np.clip(step, 4 * cfg.voxel_size, cfg.coarse_max_distance)))
        cfg_far = replace(cfg, prior_in_solution=False)
        starts = []
        weak = [np.asarray(w["axis"], float) for w in res.weak_directions if w.get("kind") == "translation"]
        for u in weak[:1]:
            for m in (1, -1, 2, -2):
                starts.append((boxplus(res.T, np.r_[m * step * u, np.zeros(3)]), cfg_near,
                               f"the rejected result {m * step * 1e3:+.0f} mm along its weak direction {np.round(u, 2).tolist()}"))
        et, vt = np.linalg.eigh(C[:3, :3])
        for sgn in (1, -1):
            d = np.r_[sgn * self.restart_sigmas * np.sqrt(max(et[2], 0.0)) * vt[:, 2], np.zeros(3)]
            if np.linalg.norm(d[:3]) >= 2 * cfg.voxel_size:
                starts.append((boxplus(T_init, d), cfg_far, f"the prior {np.linalg.norm(d[:3]) * 1e3:.0f} mm off "
                                                            f"({self.restart_sigmas:g} prior sigmas)"))
        done: list = []
        for k, (T0, c_r, what) in enumerate(starts[: self.restarts]):
            r2 = icp.register_voxels(fine, model, T0, c_r, prior_cov=cov, T_prior=T_init)
            r2 = self._reverse_check(fine, model, r2, cfg, img)
            r_ax = self._axial(fine, model, r2, T_init, cov, cfg, img, ax, f"restart {k + 1} (start: {what})")
            if r_ax is not None:
                r_ax.reasons = list(r_ax.reasons) + ["from the prior: " + ", ".join(res.reasons)]
                return r_ax
            if not r2.accepted:
                continue
            # a restart counts only when another restart, from a different start, converged to the same
            # pose: along a direction the data hardly determine a run stays near wherever it started
            # (prior out of the solution), and one such run accepted 160 mm off with a 12 mm sigma.  Nor
            # can two runs confirm each other when one does not determine its translation to a third of
            # the restart step: their agreement tolerance (3 sigma) would span the starts themselves
            # (interior_200 after the rotation Jacobian's fix: restarts 250-500 mm apart "agreed" along
            # an axis stated at 300-440 m, eight registrations entered 0.5 m off, 458 mm RMS)
            if _largest_translation_sigma(r2.covariance)[0] > step / 3.0:
                continue
            for k1, r1, what1 in done:
                d = delta(r1.T, r2.T)
                s_t = np.sqrt(max(np.trace(r1.covariance[:3, :3] + r2.covariance[:3, :3]), 0.0))
                if np.linalg.norm(d[:3]) <= max(3.0 * s_t, 2 * cfg.noise_m) and np.degrees(np.linalg.norm(d[3:])) <= 0.02:
                    r2.reasons = [f"from restarts {k1 + 1} and {k + 1} (starts: {what1}; {what}), both converged to "
                                  f"within {np.linalg.norm(d[:3]) * 1e3:.1f} mm; from the prior: "
                                  + ", ".join(res.reasons)] + list(r2.reasons)
                    return self._noted(r2, ax)
            done.append((k, r2, what))
        return self._noted(res, ax)

    @staticmethod
    def _noted(res: icp.RegistrationResult, ax: dict) -> icp.RegistrationResult:
        """The result with what the axial searches on the way found (and why they did not pick)."""
        if ax["notes"]:
            res.reasons = list(res.reasons) + ax["notes"]
            ax["notes"] = []
        return res

    def _axial(self, fine: VoxelCloud, model: icp.ReferenceModel, res: icp.RegistrationResult, T_init: np.ndarray,
               cov: np.ndarray, cfg: icp.ICPConfig, img: list, ax: dict, what: str) -> icp.RegistrationResult | None:
        """The 1-D search along the weakly determined translation direction u of ``res`` (accepted,
        flagged or rejected) within the prior (core/axial.py): the offsets over the prior's 3-sigma
        interval along u (grid ``axial_step_m``), scored by the source planes facing u that meet a
        target plane there.  When the best peak has at least ``min_support_solve`` votes (what the
        solver needs to move along a direction at all) and the next one farther than the exclusion is
        at most ``axial_max_peak_ratio`` of it, and the peak is not at the result itself (within the
        vote half-width: nothing to move), the fine ICP (no coarse stage, the prior out of the
        solution, its chi-square test kept) runs from the result shifted to the peak.  Its result must
        be accepted (and pass the reverse free-space test), determined in translation (largest stated
        sigma at most a third of the grid step) and in rotation (no weakly determined rotation), still
        at the peak (moved less than a step along u) and within the prior; and it is verified by the same profile along its own least determined
        translation direction, which must have its distinct peak at the result (within a step).  A
        distinct peak elsewhere there (a result of a rotated run: right in rotation after the fine
        ICP, off along the true weak direction) gets one more round from that peak.  Else None, and
        ``ax['notes']`` says why (comparable peaks: a repetitive structure along u, not picked).  A
        pose already searched (same u, within a step across it and 0.02 deg) is not searched again."""
        weak = [w for w in res.weak_directions if w.get("kind") == "translation"]
        if not self.axial_search or not weak or res.T is None or not np.all(np.isfinite(res.T)) \
                or not np.all(np.isfinite(np.asarray(cov, float)[:3, :3])):
            return None
        w = max(weak, key=lambda w_: float(w_.get("sigma", 0.0)))
        u = np.asarray(w["axis"], float)
        u = u / np.linalg.norm(u)
        step = self.axial_step_m
        for T_s, u_s in ax["searched"]:
            d = delta(T_s, res.T)
            if abs(float(u @ u_s)) > 0.99 and np.linalg.norm(d[:3] - (d[:3] @ u) * u) <= step \
                    and np.degrees(np.linalg.norm(d[3:])) <= 0.02:
                return None
        ax["searched"].append((res.T.copy(), u))
        t0 = time.perf_counter()
        T, cur, steps = res.T, res, []
        for rnd in range(3):
            prof, desc, fail = self._axial_profile(fine, model, T, u, T_init, cov, cfg, ax)
            if rnd == 0:
                desc = f"{desc} on {what} ({res.status})"
            elif fail is None and abs(prof.peak) <= step:
                # verified: the refined result is at the distinct peak of its least determined direction
                steps.append(f"verified along its least determined direction {np.round(u, 2).tolist()}: {desc}")
                came = f"; {what}: " + ", ".join(res.reasons) if res.reasons else ""
                cur.reasons = [f"from the axial search: {'; '.join(steps)} ({time.perf_counter() - t0:.2f} s){came}"] \
                    + ax["notes"] + list(cur.reasons)
                ax["notes"] = []
                return cur
            if fail is None and rnd == 2:
                fail = f"its distinct peak is {prof.peak * 1e3:+.0f} mm away: not confirmed"
            if fail is None and rnd == 0 and abs(prof.peak) <= prof.h:
                # nothing to move along u: a fine ICP from there would only be a re-run (large_hall 0->1,
                # the hall seen through its gate: rejected from the prior, the re-run without the coarse
                # stage converged with its yaw weak, 0.08 deg off, and took the campaign from 0.7 to 24 mm)
                fail = "the result is at its peak: nothing to move"
            if fail is not None:
                ax["notes"].append(f"axial search: {'; '.join(steps + [desc])}: {fail} "
                                   f"({time.perf_counter() - t0:.2f} s)")
                return None
            T1 = T.copy()
            T1[:3, 3] += prof.peak * u
            c_ax = replace(cfg, coarse_factor=0.0, prior_in_solution=False)
            r2 = self._reverse_check(fine, model, icp.register_voxels(fine, model, T1, c_ax, prior_cov=cov, T_prior=T_init),
                                     cfg, img)
            s_max, v_max = _largest_translation_sigma(r2.covariance)
            s_u = float(np.sqrt(max(u @ r2.covariance[:3, :3] @ u, 0.0)))
            moved = float((r2.T[:3, 3] - T1[:3, 3]) @ u)
            if not r2.accepted:
                fail = "rejected: " + ", ".join(r2.reasons[:2])
            elif not s_max <= step / 3.0:
                fail = (f"does not determine its translation: largest sigma "
                        f"{s_max * 1e3:.1f} mm, {s_u * 1e3:.1f} mm along it (limit {step / 3 * 1e3:.1f} mm)")
            elif any(w_.get("kind") == "rotation" for w_ in r2.weak_directions):
                fail = "its rotation is weakly determined (the search is along a translation only)"
            elif abs(moved) > step:
                fail = f"moved {moved * 1e3:+.0f} mm along it, off the peak"
            elif not self._within_prior(r2, T_init, cov, cfg):
                fail = "disagrees with the prior"
            steps.append(f"{desc}; the fine ICP from the peak: " + (fail or (
                f"sigma along it {s_u * 1e3:.2f} mm (largest {s_max * 1e3:.2f} mm), {moved * 1e3:+.1f} mm from the peak")))
            if fail is not None:
                ax["notes"].append(f"axial search: {'; '.join(steps)} ({time.perf_counter() - t0:.2f} s)")
                return None
            T, cur = r2.T, r2
            u = v_max
        return None

    def _axial_profile(self, fine: VoxelCloud, model: icp.ReferenceModel, T: np.ndarray, u: np.ndarray,
                       T_init: np.ndarray, cov: np.ndarray, cfg: icp.ICPConfig, ax: dict):
        """The profile of :meth:`_axial` at ``T`` along ``u`` over the prior's 3-sigma interval along
        u; (profile, its description, None) or (profile or None, description, why no peak is taken)."""
        from . import axial
        step = self.axial_step_m
        u_txt = np.round(u, 2).tolist()
        s_p = float(np.sqrt(max(u @ np.asarray(cov, float)[:3, :3] @ u, 0.0)))
        if not np.isfinite(s_p) or 6.0 * s_p / step > self.axial_max_offsets:
            return None, f"along {u_txt}", (f"not run: the prior's 3-sigma interval there (+-{3 * s_p:.3g} m) is wider "
                                            f"than {self.axial_max_offsets} steps of {step * 1e3:.0f} mm")
        d0 = float((T[:3, 3] - T_init[:3, 3]) @ u)
        lo, hi = -3.0 * s_p - d0, 3.0 * s_p - d0
        h = max(3.0 * cfg.noise_m, 0.1 * cfg.voxel_size)
        if "samples" not in ax:
            ax["samples"] = axial.facing_samples(fine, cfg)
        prof = axial.axial_profile(ax["samples"], model, T, u, lo, hi, step, h, max(2.0 * step, 4.0 * h),
                                   cfg.normal_cos_min)
        desc = (f"along {u_txt}, offsets {lo * 1e3:+.0f} to {hi * 1e3:+.0f} mm (the prior's 3 sigma, step "
                f"{step * 1e3:.0f} mm), {prof.n_facing} source planes facing it: ")
        if prof.peak_score == 0:
            desc += "no votes"
        else:
            desc += (f"best peak {prof.peak * 1e3:+.0f} mm with {prof.peak_score} votes, next {prof.second_score} at "
                     f"{prof.second * 1e3:+.0f} mm (ratio {prof.ratio:.2f}, limit {self.axial_ratio:.2f})")
        if prof.peak_score < cfg.min_support_solve:
            return prof, desc, f"no peak (minimum {cfg.min_support_solve} votes)"
        if prof.ratio > self.axial_ratio:
            return prof, desc, "comparable peaks (a repetitive structure along it): not picked"
        return prof, desc, None

    @staticmethod
    def _within_prior(res: icp.RegistrationResult, T_init: np.ndarray, cov: np.ndarray, cfg: icp.ICPConfig) -> bool:
        """The prior test on a result that did not start at the prior: the ICP's own (its
        ``prior_chi2``, when it was run against ``T_init``), else the chi-square of ``delta(T, T_init)``
        with the prior's plus the result's covariance (the reference's axes); with ``prior_reject``
        off a failing result is flagged instead of dropped."""
        chi2 = res.prior_chi2
        if chi2 is None:
            chi2 = _prior_chi2(delta(res.T, T_init), cov, res.covariance)
        if chi2 <= cfg.prior_chi2:
            return True
        if cfg.prior_reject:
            return False
        if res.prior_chi2 is not None:       # the ICP flagged it already
            return True
        res.status = "flagged"
        res.reasons = list(res.reasons) + [f"disagrees with the prior: chi-square {chi2:.1f} > {cfg.prior_chi2:.1f}"]
        return True

    @staticmethod
    def _reverse_check(fine: VoxelCloud, model: icp.ReferenceModel, res: icp.RegistrationResult,
                       cfg: icp.ICPConfig, img: list) -> icp.RegistrationResult:
        """The reverse free-space test (the target's planes must not lie where the source scanner saw
        through) on an accepted result from the prior.  The ICP tests the source against the target's
        free space only; a room-A scan started in room B of two_rooms fits room B's floor, ceiling, south
        and west walls (room A's other walls lie behind room B's: no forward conflict) and was accepted
        6 m off - but room B's east and north walls then lie in space the room-A scanner saw through."""
        if not res.accepted:
            return res
        from .global_search import _freespace_image, reverse_freespace_fraction
        if not img:
            img.append(_freespace_image(fine))
        fs = reverse_freespace_fraction(fine, model, res.T, cfg.freespace_margin_m, img[0])
        if fs > cfg.max_freespace_fraction:
            res.accepted, res.status = False, "rejected"
            res.reasons = list(res.reasons) + [
                f"reverse free-space conflict: {fs:.0%} of the target planes lie in space the source scanner saw "
                f"through (more than {cfg.freespace_margin_m:.2f} m before its nearest return; limit "
                f"{cfg.max_freespace_fraction:.0%})"]
        return res

    def _global_fallback(self, index: int, ranked: list, T_prior: np.ndarray, out: RegistrationOutcome,
                         prior_cov: np.ndarray | None = None) -> bool:
        """No pair accepted from the prior (or an undetermined prior): the levelled global search (no
        start, core/global_search.py) against the best ``global_neighbours`` candidates by overlap, or
        without a usable overlap the most recently registered scans.  Roll and pitch come from the prior
        (inclinometer) and the neighbour's pose.  Each attempt is appended to ``out.pairs``; True when
        one was accepted (it then places the scan like any accepted pair)."""
        if not self.global_search:
            return False
        from . import global_search
        order = [i for i, _, frac in ranked if frac > 0] + sorted(self.refs, reverse=True)
        cand = [i for i in dict.fromkeys(order) if i != index][: self.global_neighbours]
        R_ls = _level_of(T_prior)
        for a in cand:
            res = global_search.global_then_icp(self.voxels[index], self.refs[a].model, self.config,
                                                self.global_params, T_level_source=R_ls,
                                                T_level_target=_level_of(self.poses[a]))
            if res.accepted and prior_cov is not None and not _prior_undetermined(prior_cov):
                self._prior_flag(res, self.poses[a], T_prior, prior_cov)
            out.pairs.append(PairwiseRegistration(a, index, res, "global"))
            if res.accepted:
                return True
        return False

    def _prior_flag(self, res: icp.RegistrationResult, T_a: np.ndarray, T_prior: np.ndarray, prior_cov: np.ndarray):
        """A global-search result against a *determined* prior (the ICP from the prior was rejected): if
        it disagrees with the prior beyond the prior's covariance it is flagged, not silently accepted -
        either the prior was wrong (then the flag asks for a check) or the search matched symmetric
        facades (courtyard: accepted 23 m / 180 deg off a 0.25 m prior)."""
        T_b = T_a @ res.T
        d = delta(T_b, T_prior)
        chi2 = _prior_chi2(d, prior_cov, rotate_cov(res.covariance, T_a[:3, :3]))
        if chi2 > self.config.prior_chi2:
            res.status = "flagged"
            res.reasons = list(res.reasons) + [
                f"disagrees with the prior: chi-square {chi2:.1f} > {self.config.prior_chi2:.1f} (6 dof, p=0.999); "
                f"{np.linalg.norm(d[:3]):.2f} m and {np.degrees(np.linalg.norm(d[3:])):.1f} deg from the prior"]

    def _island(self, index: int, T_prior: np.ndarray, prior_cov: np.ndarray | None = None):
        """A scan that could not be registered stays available, placed by its prior: later scans may
        register to it, and once one of them also registers to the network, the block adjustment
        connects it (a scan is never lost because the one before it failed)."""
        self.set_pose(index, T_prior)
        self.islands.add(index)
        if prior_cov is not None:
            self.pose_covs[index] = np.asarray(prior_cov, float)

    def anchor(self, index: int, T_project_scan: np.ndarray, covariance: np.ndarray | None = None):
        """The block adjustment placed this scan in the network (it is no island any more);
        ``covariance``: its stationing accuracy (6x6, project axes), when known."""
        self.islands.discard(index)
        self.set_pose(index, T_project_scan)
        if covariance is not None:
            self.pose_covs[index] = np.asarray(covariance, float)


def pair_record(pair: PairwiseRegistration, stamp_ns: int) -> dict:
    """The ``/tls/network/status`` entry of a pairwise registration as the ICP stage decided it; the
    block adjuster builds its network from these records plus the ``/tls/registrations`` poses."""
    r = pair.result
    s = r.sigmas
    values = {"icp_status": r.status, "overlap": f"{r.overlap_fraction:.3f}", "correspondences": r.n_correspondences,
              "rms_mm": f"{1000 * r.rms_m:.3f}", "iterations": r.iterations, "converged": r.converged,
              "sigma_xyz_mm": " ".join(f"{1000 * x:.3f}" for x in s[:3]),
              "sigma_rpy_deg": " ".join(f"{np.degrees(x):.5f}" for x in s[3:]),
              "covariance_inflation": f"{r.inflation:.2f}"}
    if pair.start:
        values["start"] = pair.start
    for k, w in enumerate(r.weak_directions):
        values[f"weak_direction_{k}"] = w["text"]
    reason = "; ".join(r.reasons) if r.reasons else (
        f"overlap {r.overlap_fraction:.0%}, RMS {1000 * r.rms_m:.2f} mm, {r.n_correspondences} correspondences")
    return status_record(pair.name, r.status, reason, "icp_registration", stamp_ns, values)
