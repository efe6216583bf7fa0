"""The block adjustment: the network's observations and unknowns, the datum, and the Gauss-Newton solve that
yields an :class:`.quality.AdjustmentResult` (the model is in the package docstring).

Each solve: initial values (:mod:`.initial_values`), the unknowns and their blocks, Gauss-Newton on the
minimal parametrisation (linearise every observation kind, :mod:`.observations`; assemble and factor the
regularised normal equations, :mod:`.linear_system`, :mod:`.sparse_solver`; S-transform the step to the
datum, :mod:`.datum`; update the poses), then the covariances (:mod:`.marginals`) and quality measures
(:mod:`.quality`); :meth:`BlockAdjustment.solve` adds data snooping (:mod:`.snooping`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from tls_registration.core.transforms import orthonormalize

from .datum import DatumConstraints, components, datum_report, null_space, rigid_basis
from .initial_values import chain_poses, initial_targets
from .linear_system import Unknowns, assemble, block_pattern, regularised_normal_matrix
from .marginals import Marginals
from .observations import (
    CommonTiltPrior,
    ControlCoordinates,
    GnssObservation,
    Heading,
    Inclination,
    InclinometerOffsetPrior,
    Registration,
    SiteFrame,
    TargetObservation,
    as_cov,
    linearise,
)
from .quality import (
    AdjustmentResult,
    control_point_records,
    global_test,
    network_control,
    observation_results,
    stationing_accuracy,
    variance_components,
)
from .snooping import restored_records, retest_unlocated, snoop
from .sparse_solver import BlockFactor, BlockSymbolic

__all__ = ["BlockAdjustment", "GaussNewton"]


@dataclass
class GaussNewton:
    """Where the Gauss-Newton iteration ended: the groups linearised at the solution and their whitened
    residuals, the last factor, the datum constraints (None without a defect) and the defects found."""

    groups: list | None = None
    rw: np.ndarray | None = None
    factor: BlockFactor | None = None
    datum: DatumConstraints | None = None
    defects: list = field(default_factory=list)
    iterations: int = 0
    converged: bool = False


class BlockAdjustment:
    """Observations of a TLS network and their least-squares adjustment.

    Typical use (incremental, after every new scan)::

        ba = BlockAdjustment()
        ba.add_registration(0, 1, T_01, cov_01)
        ba.add_inclination(1, roll, pitch, sigma_deg=0.01)
        res = ba.solve()                  # warm-started from the last solution
    """

    def __init__(
        self,
        sigma0_prior: float = 1.0,
        alpha: float = 0.05,
        alpha0: float = 0.001,
        r_uncontrolled: float = 0.01,
        r_test_min: float = 1e-3,
        max_iterations: int = 30,
        tol: float = 1e-10,
        stationing_uses_posterior: bool = False,
    ):
        self.sigma0_prior = float(sigma0_prior)
        self.alpha = float(alpha)  # global test, two-sided
        self.alpha0 = float(alpha0)  # data snooping, per component, two-sided
        self.r_uncontrolled = float(r_uncontrolled)
        self.r_test_min = float(r_test_min)  # components with r below are not w-tested
        self.max_iterations = int(max_iterations)
        self.tol = float(tol)
        self.stationing_uses_posterior = bool(stationing_uses_posterior)
        self.obs: dict[str, Any] = {}
        self.scans: list = []  # insertion order
        self._scan_set: set = set()
        self.poses: dict = {}  # current (last adjusted / initial) poses
        self.targets: dict = {}  # current target coordinates
        self.offsets: dict = {}  # instrument -> current inclinometer tilt offset (o_x, o_y), rad
        self.offsets_fixed: set = set()  # instruments whose offset is held at zero (not estimated)
        self.common_tilts: set = set()  # keys (in ``offsets``) of the inclinations' common tilt, project axes
        # levelled transforms project -> site frame (t_x, t_y, t_z, kappa): unknowns of the solve while their
        # control points determine them (observations.py SiteFrame, ControlCoordinates.frame)
        self.frames: dict = {}
        self.frozen: set = set()
        self.datum = "first"
        self.datum_scan = None
        self.rejected: dict[str, dict] = {}  # id -> evidence of its removal
        self._counter = 0
        self._n_put = 0
        self._seq: dict[str, int] = {}  # id -> order in which the observation was added
        self._sym_cache = None  # BlockSymbolic of the last solve's block pattern
        self.marginals: Marginals | None = None  # covariances of the last solve
        self.last_unknowns: Unknowns | None = None

    def empty_like(self) -> BlockAdjustment:
        """An adjustment with no scans or observations and this one's settings (tests, limits): the
        inner adjustments of the cluster mode and the local adjustment."""
        return BlockAdjustment(
            sigma0_prior=self.sigma0_prior,
            alpha=self.alpha,
            alpha0=self.alpha0,
            r_uncontrolled=self.r_uncontrolled,
            r_test_min=self.r_test_min,
            max_iterations=self.max_iterations,
            tol=self.tol,
            stationing_uses_posterior=self.stationing_uses_posterior,
        )

    # ------------------------------------------------------------------ building the network
    @property
    def critical_w(self) -> float:
        """The critical value of the normalised residuals, sqrt(chi2_1(1 - alpha0)) (cached: it changes only
        with alpha0, and every adjustment asks for it)."""
        c = getattr(self, "_critical_w", None)
        if c is None or c[0] != self.alpha0:
            c = self._critical_w = (self.alpha0, float(chi2.ppf(1.0 - self.alpha0, 1) ** 0.5))
        return c[1]

    @property
    def observations_added(self) -> int:
        """How many observations were added so far (the order number of the newest)."""
        return self._n_put

    def _add_scan(self, k):
        if k not in self._scan_set:
            self._scan_set.add(k)
            self.scans.append(k)

    def add_scan(self, k, T_initial: np.ndarray | None = None):
        self._add_scan(k)
        if T_initial is not None:
            self.poses[k] = orthonormalize(T_initial)

    def _new_id(self, prefix: str) -> str:
        self._counter += 1
        return f"{prefix}{self._counter}"

    def add_observation(self, o) -> str:
        """Add an observation object of one of the kinds of :mod:`.observations` (its id must be new)."""
        if o.id in self.obs:
            raise ValueError(f"observation id {o.id!r} exists")
        self.obs[o.id] = o
        self._n_put += 1
        self._seq[o.id] = self._n_put
        return o.id

    def add_registration(self, i, j, T_ij: np.ndarray, cov: np.ndarray, id: str | None = None, name: str = "") -> str:
        """Pairwise registration ``x_i = T_ij x_j`` with its 6x6 covariance (parent(i) frame)."""
        self._add_scan(i)
        self._add_scan(j)
        oid = id if id is not None else self._new_id("reg")
        T_ij = np.asarray(T_ij, float)
        # a measurement off SO(3) (inherited from its reference pose) would carry over to the poses
        T_ij = orthonormalize(T_ij) if np.all(np.isfinite(T_ij)) else T_ij.copy()
        return self.add_observation(Registration(oid, i, j, T_ij, as_cov(cov, 6), name or oid))

    def add_inclination(
        self,
        scan,
        roll: float | None = None,
        pitch: float | None = None,
        sigma_deg: float | None = 0.01,
        cov: np.ndarray | None = None,
        up_scan: np.ndarray | None = None,
        id: str | None = None,
        offset=None,
        common=None,
    ) -> str:
        """Inclinometer: roll and pitch of the scan (rad), or ``up_scan`` = the measured specific force /
        up direction in the scan frame (at rest +g on z when level).  sigma_deg per axis or cov 2x2 rad^2.
        ``offset``: the instrument whose tilt offset (:meth:`add_inclinometer_offset`) the reading has;
        ``common``: the common tilt of the inclinations (:meth:`add_common_tilt`) it shares."""
        self._add_scan(scan)
        if up_scan is not None:
            u = np.asarray(up_scan, float)
            u = u / np.linalg.norm(u)
            roll = math.atan2(u[1], u[2])
            pitch = math.asin(float(np.clip(-u[0], -1.0, 1.0)))
        c = as_cov(cov, 2, None if sigma_deg is None else math.radians(sigma_deg))
        oid = id if id is not None else f"incl:{scan}:{self._new_id('')}"
        return self.add_observation(Inclination(oid, scan, float(roll), float(pitch), c, offset=offset, common=common))

    def add_inclinometer_offset(self, instrument="instrument", sigma_rad: float = 1e-3) -> str:
        """A constant tilt offset ``(o_x, o_y)`` of the instrument's inclinometer as unknowns (the readings
        of :meth:`add_inclination` with ``offset=instrument``), with its prior: zero within ``sigma_rad``
        per axis (the calibration bound).  Returns the prior's id; the estimate is
        ``AdjustmentResult.inclinometer_offsets``."""
        self.offsets.setdefault(instrument, np.zeros(2))
        oid = f"inclinometer offset {instrument}"
        if oid not in self.obs:
            self.add_observation(InclinometerOffsetPrior(oid, instrument, np.eye(2) * float(sigma_rad) ** 2))
        return oid

    def add_common_tilt(self, key="levelling", sigma_rad: float = 1e-5) -> str:
        """The tilt common to the inclinations of all setups (``c``, about the project's x and y axes: the
        readings of :meth:`add_inclination` with ``common=key``) as two unknowns, with its prior: zero
        within ``sigma_rad`` per axis (observations.py :class:`CommonTiltPrior`: the part of the
        inclinations' errors that does not average down with their number).  Returns the prior's id; the
        estimate is ``AdjustmentResult.common_tilt``."""
        self.offsets.setdefault(key, np.zeros(2))
        self.common_tilts.add(key)
        oid = f"common tilt {key}"
        if oid not in self.obs:
            self.add_observation(CommonTiltPrior(oid, key, np.eye(2) * float(sigma_rad) ** 2))
        return oid

    def add_heading(self, scan, yaw: float, sigma_deg: float | None = None, cov=None, id: str | None = None) -> str:
        """Heading (yaw, rad) of the scan: ``atan2(R[1,0], R[0,0])``; sigma_deg or cov (1x1 rad^2)."""
        self._add_scan(scan)
        c = as_cov(cov, 1, None if sigma_deg is None else math.radians(sigma_deg))
        oid = id if id is not None else f"heading:{scan}:{self._new_id('')}"
        return self.add_observation(Heading(oid, scan, float(yaw), c.reshape(1, 1)))

    def add_gnss(
        self,
        scan,
        p_project: np.ndarray,
        cov: np.ndarray,
        antenna_scan: np.ndarray | None = None,
        id: str | None = None,
    ) -> str:
        self._add_scan(scan)
        oid = id if id is not None else f"gnss:{scan}:{self._new_id('')}"
        a = np.zeros(3) if antenna_scan is None else np.asarray(antenna_scan, float)
        return self.add_observation(GnssObservation(oid, scan, np.asarray(p_project, float), as_cov(cov, 3), a))

    def add_target_observation(self, scan, target, p_scan: np.ndarray, cov: np.ndarray, id: str | None = None) -> str:
        self._add_scan(scan)
        oid = id if id is not None else f"tgt:{target}@{scan}:{self._new_id('')}"
        return self.add_observation(TargetObservation(oid, scan, target, np.asarray(p_scan, float), as_cov(cov, 3)))

    def set_control_coordinates(
        self,
        target,
        X_project: np.ndarray,
        cov: np.ndarray | None = None,
        fixed: bool = False,
        id: str | None = None,
        frame=None,
    ) -> str:
        """Known project coordinates of a target (total station), with covariance or ``fixed``. ``frame``: the
        coordinates are in the site frame of that key (:meth:`set_site_frame`), not the project frame."""
        oid = id if id is not None else f"cp:{target}"
        if oid in self.obs:
            del self.obs[oid]
        c = np.zeros((3, 3)) if cov is None else as_cov(cov, 3)
        if cov is None:
            fixed = True
        if frame is not None and (fixed or frame not in self.frames):
            raise ValueError(f"control coordinates in frame {frame!r}: need a covariance and set_site_frame first")
        return self.add_observation(
            ControlCoordinates(oid, target, np.asarray(X_project, float), c, bool(fixed), frame=frame)
        )

    def set_site_frame(self, key, T_site_project: np.ndarray) -> None:
        """The levelled transform project -> site frame ``key`` as unknowns (observations.py ``SiteFrame``),
        starting at ``T_site_project`` (its rotation taken about the vertical only). It is estimated with the
        poses while the active control points in that frame determine it (two apart in plan, see
        :meth:`frame_determined`); the estimate is ``AdjustmentResult.site_frames``."""
        T = np.asarray(T_site_project, float)
        self.frames[key] = np.array([T[0, 3], T[1, 3], T[2, 3], math.atan2(T[1, 0], T[0, 0])])

    def frame_determined(self, key, active: list | None = None, min_baseline_m: float = 1e-3) -> bool:
        """Whether the active control points in the site frame ``key`` (observed in a scan) determine its
        levelled transform: two distinct points at least ``min_baseline_m`` apart in plan (their heights
        then give t_z and the level is the inclinometers')."""
        act = self.active() if active is None else active
        seen = {o.target for o in act if o.kind == "target"}
        X = [o.X for o in act if o.kind == "control" and o.frame == key and not o.fixed and o.target in seen]
        return any(np.linalg.norm(a[:2] - b[:2]) >= min_baseline_m for i, a in enumerate(X) for b in X[i + 1 :])

    def add_control_point(
        self,
        scan,
        target,
        p_scan: np.ndarray,
        cov_scan: np.ndarray,
        X_project: np.ndarray | None = None,
        cov_project: np.ndarray | None = None,
        fixed: bool = False,
    ) -> str:
        """Target observed in ``scan`` at ``p_scan``; if ``X_project`` is given, the target's known project
        coordinates (sigma from the total station in ``cov_project``) are set too."""
        oid = self.add_target_observation(scan, target, p_scan, cov_scan)
        if X_project is not None:
            self.set_control_coordinates(target, X_project, cov_project, fixed=fixed)
        return oid

    def freeze(self, scan, T: np.ndarray | None = None):
        """Keep a scan fixed (at ``T`` or its current pose)."""
        self._add_scan(scan)
        self.frozen.add(scan)
        if T is not None:
            self.poses[scan] = orthonormalize(T)

    def unfreeze(self, scan):
        self.frozen.discard(scan)

    def set_datum(self, kind: str = "first", scan=None):
        if kind not in ("first", "free", "control", "levelled"):
            raise ValueError("datum must be 'first', 'free', 'control' or 'levelled'")
        self.datum = kind
        self.datum_scan = scan

    def disable_observation(self, oid: str):
        self.obs[oid].enabled = False

    def enable_observation(self, oid: str):
        self.obs[oid].enabled = True
        self.rejected.pop(oid, None)

    def remove_observation(self, oid: str):
        self.obs.pop(oid)
        self.rejected.pop(oid, None)

    def observations_of_scan(self, scan) -> list:
        return [o for o in self.obs.values() if scan in o.scans]

    # ------------------------------------------------------------------ internals
    def active(self) -> list:
        """The observations the next solve uses: enabled and not removed by data snooping."""
        return [o for o in self.obs.values() if o.enabled and o.id not in self.rejected]

    _active = active  # the name test_adjustment.py uses

    def fixed_datum_scan(self, scans_used: list):
        """The scan the 'first' datum holds fixed (the configured one, else the first scan used); None for
        the other datums."""
        if self.datum != "first":
            return None
        if self.datum_scan is not None:
            return self.datum_scan
        return scans_used[0] if scans_used else None

    def initialise(self, active: list, initial_poses: dict | None):
        """Take the given initial poses and chain the scans still without one (:mod:`.initial_values`)."""
        if initial_poses:
            for k, T in initial_poses.items():
                self.poses[k] = orthonormalize(T)
        chain_poses(self.poses, self.scans, active)

    def estimate_offset(self, instrument, on: bool) -> None:
        """Estimate the instrument's inclinometer offset (``on``) or hold it at zero (not an unknown)."""
        if on:
            self.offsets_fixed.discard(instrument)
        elif instrument in self.offsets:
            self.offsets_fixed.add(instrument)
            self.offsets[instrument] = np.zeros(2)

    def _linearise(self, active, bidx_scan, bidx_tgt, bidx_par=None, bidx_frame=None):
        if not bidx_par and not bidx_frame:
            return linearise(active, self.poses, self.targets | self.offsets, bidx_scan, bidx_tgt)
        return linearise(
            active,
            self.poses,
            self.targets | self.offsets | self.frames,
            bidx_scan,
            bidx_tgt | (bidx_par or {}) | (bidx_frame or {}),
        )

    _assemble = staticmethod(assemble)

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        initial_poses: dict | None = None,
        snooping: bool = True,
        max_removals: int | None = None,
        retest_rejected: bool = False,
        compute_quality: bool = True,
    ) -> AdjustmentResult:
        """Adjust (Gauss-Newton to convergence, warm start), compute the quality measures and, if
        ``snooping``, remove the worst blunder (whole observation) one at a time while a normalised
        residual exceeds the critical value (Baarda, alpha0; :mod:`.snooping`)."""
        t0 = time.perf_counter()
        if retest_rejected:
            self.rejected.clear()
        retested = retest_unlocated(self.rejected, self.obs, self._seq) if snooping else []
        res = self._solve_once(initial_poses, compute_quality=compute_quality or snooping)
        log = []
        if snooping:
            res, log = snoop(
                res,
                self._solve_once,
                self.rejected,
                crit=self.critical_w,
                alpha0=self.alpha0,
                r_test_min=self.r_test_min,
                n_observations=self._n_put,
                max_removals=max_removals,
            )
        res.snooping = log + restored_records(retested, self.rejected, self.obs)
        res.rejected = list(self.rejected)
        res.timing["total_s"] = time.perf_counter() - t0
        return res

    def _solve_once(self, initial_poses=None, compute_quality=True) -> AdjustmentResult:
        """One adjustment of the active observations: initial values, unknowns, Gauss-Newton to
        convergence, the datum record and the quality measures."""
        t0 = time.perf_counter()
        active = self.active()
        self.initialise(active, initial_poses)
        tgt_obs, ctrl = initial_targets(self.targets, self.poses, active)
        unk = self._unknowns(active, tgt_obs, ctrl)
        comp_of_block, ncomp = components(active, unk.blocks_scan, unk.blocks_tgt, unk.nblk, unk.blocks_frame)
        gn = self._gauss_newton(active, unk, comp_of_block, ncomp)
        warnings = [] if gn.converged else [f"Gauss-Newton not converged after {self.max_iterations} iterations"]
        t_gn = time.perf_counter() - t0
        datum, w, unconnected = datum_report(
            self.datum,
            self.datum_scan,
            unk.fixed,
            unk.datum_scan,
            gn.defects,
            gn.datum is not None,
            unk.blocks_scan,
            comp_of_block,
        )
        warnings += w
        unk.unconnected += unconnected
        self.last_unknowns = unk  # the unknowns of the last solve (a local adjustment's prior reads them)
        res = self._quality(gn, unk, datum, warnings, compute_quality)
        res.iterations, res.converged = gn.iterations, gn.converged
        res.timing.update({"gauss_newton_s": t_gn, "solve_s": time.perf_counter() - t0})
        return res

    def _unknowns(self, active: list, tgt_obs: dict, ctrl: dict) -> Unknowns:
        """The scans used (those with an active observation), the fixed ones and the blocks of the free
        scans and targets."""
        obs_scans = set()
        for o in active:
            obs_scans.update(o.scans)
        used = [k for k in self.scans if k in obs_scans]
        unconnected = [
            {"scan": k, "reason": "no active observation (scan not connected)"}
            for k in self.scans
            if k not in obs_scans
        ]
        dscan = self.fixed_datum_scan(used)
        fixed = set(self.frozen)
        if dscan is not None:
            fixed.add(dscan)
            if dscan not in self.poses:
                self.poses[dscan] = np.eye(4)
        free_scans = [k for k in used if k not in fixed]
        blocks_scan = {k: b for b, k in enumerate(free_scans)}
        free_tgts = [c for c in tgt_obs if not (c in ctrl and ctrl[c].fixed)]
        blocks_tgt = {c: len(free_scans) + b for b, c in enumerate(free_tgts)}
        # an instrument's inclinometer offset is an unknown while an active reading has it
        pars = list(
            dict.fromkeys(
                k
                for o in active
                if o.kind == "inclination"
                for k in (o.offset, o.common)
                if k in self.offsets and k not in self.offsets_fixed
            )
        )
        blocks_par = {k: len(free_scans) + len(free_tgts) + b for b, k in enumerate(pars)}
        # a site frame is an unknown while its active control points determine it (else they are not used)
        frames = [k for k in self.frames if self.frame_determined(k, active)]
        n0 = len(free_scans) + len(free_tgts) + len(pars)
        blocks_frame = {k: n0 + b for b, k in enumerate(frames)}
        return Unknowns(used, fixed, dscan, blocks_scan, blocks_tgt, unconnected, blocks_par, blocks_frame)

    def _gauss_newton(self, active: list, unk: Unknowns, comp_of_block: np.ndarray, ncomp: int) -> GaussNewton:
        """Gauss-Newton on the minimal parametrisation from the current poses and targets: each step solves
        the regularised normal equations and is S-transformed to the datum (:mod:`.datum`); stops when the
        largest step is below ``tol`` (or below 1e-8 and no longer shrinking), and relinearises there."""
        nblk = unk.nblk
        gn = GaussNewton(converged=nblk == 0)
        H, piv = None, []
        sym = None
        last_step = float("inf")
        for it in range(1, self.max_iterations + 1):
            gn.iterations = it
            gn.groups = self._linearise(active, unk.blocks_scan, unk.blocks_tgt, unk.blocks_par, unk.blocks_frame)
            A, gn.rw = self._assemble(gn.groups, nblk)
            if nblk == 0:
                gn.converged = True
                break
            N = (A.T @ A).tocsc()
            if it == 1 or H is not None:
                G = rigid_basis(
                    self.poses,
                    self.targets,
                    unk.blocks_scan,
                    unk.blocks_tgt,
                    comp_of_block,
                    ncomp,
                    nblk,
                    self.frames,
                    unk.blocks_frame,
                )
                H, piv, gn.defects = null_space(
                    A, G, comp_of_block, ncomp, unk.blocks_scan, N.diagonal(), self.datum, self.datum_scan
                )
            b = -(A.T @ gn.rw)
            if sym is None:
                sym = self._symbolic(gn.groups, nblk)
            gn.factor = BlockFactor(
                regularised_normal_matrix(N, piv, unk.blocks_tgt, nblk, unk.blocks_par, unk.blocks_frame), sym
            )
            dx = gn.factor.solve(b)
            gn.datum = None if H is None else DatumConstraints.of(H, piv, unk.blocks_tgt | unk.blocks_frame, self.datum)
            if gn.datum is not None:
                dx = gn.datum.project(dx)
            self._apply(dx, unk.blocks_scan, unk.blocks_tgt, unk.blocks_par, unk.blocks_frame)
            step = float(np.max(np.abs(dx))) if dx.size else 0.0
            if step < self.tol or (it > 1 and step < 1e-8 and step >= last_step * 0.9):
                gn.converged = True
                gn.groups = self._linearise(active, unk.blocks_scan, unk.blocks_tgt, unk.blocks_par, unk.blocks_frame)
                A, gn.rw = self._assemble(gn.groups, nblk)
                break
            last_step = step
        return gn

    def _symbolic(self, groups, nblk) -> BlockSymbolic:
        """The symbolic factorisation of the normal matrix's block pattern (which the observations fix),
        reused from the last solve when the pattern is the same."""
        key = block_pattern(groups, nblk)
        c = self._sym_cache
        if c is not None and c.nb == nblk and len(c.pattern) == len(key) and np.array_equal(c.pattern, key):
            return c
        c = BlockSymbolic(nblk, key // nblk, key % nblk)
        self._sym_cache = c
        return c

    def _apply(self, dx, blocks_scan, blocks_tgt, blocks_par=None, blocks_frame=None):
        if blocks_scan:
            ks = list(blocks_scan)
            b = np.fromiter(blocks_scan.values(), int, len(ks))
            D = dx.reshape(-1, 6)[b]
            T = np.stack([self.poses[k] for k in ks])
            Tn = np.zeros_like(T)
            Tn[:, 3, 3] = 1.0
            Tn[:, :3, :3] = Rotation.from_rotvec(D[:, 3:]).as_matrix() @ T[:, :3, :3]
            Tn[:, :3, 3] = T[:, :3, 3] + D[:, :3]
            Tn = orthonormalize(Tn)  # rounding of the warm-started updates must not accumulate
            for k, Tk in zip(ks, Tn):
                self.poses[k] = Tk
        for c, b in blocks_tgt.items():
            self.targets[c] = self.targets[c] + dx[b * 6 : b * 6 + 3]
        for k, b in (blocks_par or {}).items():
            self.offsets[k] = self.offsets[k] + dx[b * 6 : b * 6 + 2]
        for k, b in (blocks_frame or {}).items():
            self.frames[k] = self.frames[k] + dx[b * 6 : b * 6 + 4]

    # ------------------------------------------------------------------ quality
    def _quality(self, gn: GaussNewton, unk: Unknowns, datum: dict, warnings: list, compute: bool) -> AdjustmentResult:
        """The quality measures of the solve (:mod:`.quality`) and its covariances (:mod:`.marginals`, kept
        as ``self.marginals`` for the relative and joint covariances)."""
        t0 = time.perf_counter()
        s0 = self.sigma0_prior
        n = int(sum(g.v.size for g in gn.groups)) if gn.groups else 0
        defect = 0 if gn.datum is None else gn.datum.H.shape[1]
        u = (
            len(unk.blocks_scan) * 6
            + len(unk.blocks_tgt) * 3
            + len(unk.blocks_par) * 2
            + len(unk.blocks_frame) * 4
            - defect
        )
        f = n - u
        omega = float(gn.rw @ gn.rw)
        gtest, vf, s0post2 = global_test(omega, f, s0, self.alpha)
        scale = s0post2 if self.stationing_uses_posterior and f > 0 else s0**2
        marg = (
            Marginals(gn.factor, gn.datum, dict(unk.blocks_scan), set(unk.fixed), unk.nblk, scale)
            if gn.factor is not None and unk.nblk
            else None
        )
        self.marginals = marg
        obs_res, sum_r, by_kind = observation_results(gn.groups, marg, s0, self.alpha0, self.r_test_min)
        red = {
            "n": n,
            "u": u,
            "n_minus_u": f,
            "sum_r": sum_r,
            "datum_defect": defect,
            "method": "sum of partial redundancies r_i = (Q_vv P)_ii equals n - u",
        }
        poses = {k: self.poses[k].copy() for k in unk.used}
        for k in unk.fixed:
            if k in self.poses:
                poses[k] = self.poses[k].copy()
        pose_cov = marg.pose_covariances() if marg is not None else {k: np.zeros((6, 6)) for k in unk.fixed}
        target_cov = marg.target_covariances(unk.blocks_tgt) if marg is not None else {}
        par = unk.blocks_par or {}
        offsets = _offset_records(self.offsets, {k: b for k, b in par.items() if k not in self.common_tilts}, marg)
        common = _common_tilt_records(self.offsets, {k: b for k, b in par.items() if k in self.common_tilts}, marg)
        frames = _frame_records(self.frames, unk.blocks_frame, marg)
        meth = (
            "stationing accuracy: sqrt of the diagonal of the 6x6 block of "
            + ("s0_post^2" if self.stationing_uses_posterior else "s0_prior^2")
            + " Q_xx (project-frame perturbation; w.r.t. the datum)"
        )
        station = {k: stationing_accuracy(C, k in unk.fixed, meth) for k, C in pose_cov.items()}
        unc, dead, no_reg = network_control(obs_res, unk.used, unk.unconnected, self.r_uncontrolled)
        unk.unconnected += no_reg
        if compute and marg is not None and abs(sum_r - f) > 1e-6 * max(f, 1):
            warnings.append(f"sum of partial redundancies {sum_r:.6f} differs from n - u = {f}")
        return AdjustmentResult(
            control_points=control_point_records(self.obs, self.poses, self.rejected, self.frames),
            poses=poses,
            pose_cov=pose_cov,
            stationing=station,
            targets={c: self.targets[c].copy() for c in self.targets},
            target_cov=target_cov,
            observations=obs_res,
            redundancy=red,
            sigma0_prior=s0,
            variance_factor=vf,
            global_test=gtest,
            snooping=[],
            rejected=list(self.rejected),
            variance_components=variance_components(by_kind, s0),
            uncontrolled=unc,
            dead_ends=dead,
            unconnected=unk.unconnected,
            datum=datum,
            warnings=warnings,
            timing={"quality_s": time.perf_counter() - t0},
            inclinometer_offsets=offsets,
            common_tilt=common,
            site_frames=frames,
        )


def _offset_records(offsets: dict, blocks_par: dict, marg: Marginals | None) -> dict:
    """instrument -> its estimated inclinometer tilt offset: value and sigma (mrad, about the instrument's x
    and y axes: roll_obs = roll + o_x, pitch_obs = pitch + o_y) with the method."""
    out = {}
    for k, b in blocks_par.items():
        C = marg.covariance_blocks(np.array([b]))[0][:2, :2] if marg is not None else np.full((2, 2), np.nan)
        out[k] = {
            "value_mrad": [float(1e3 * x) for x in offsets[k]],
            "sigma_mrad": [float(1e3 * np.sqrt(max(C[i, i], 0.0))) for i in range(2)],
            "method": "constant tilt offset of the inclinometer estimated with the poses (roll_obs = roll + o_x, "
            "pitch_obs = pitch + o_y; prior: zero within the calibration bound)",
        }
    return out


def _common_tilt_records(offsets: dict, blocks: dict, marg: Marginals | None) -> dict:
    """key -> the inclinations' common tilt: value and sigma (mrad, about the project's x and y axes)."""
    out = {}
    for k, b in blocks.items():
        C = marg.covariance_blocks(np.array([b]))[0][:2, :2] if marg is not None else np.full((2, 2), np.nan)
        out[k] = {
            "value_mrad": [float(1e3 * x) for x in offsets[k]],
            "sigma_mrad": [float(1e3 * np.sqrt(max(C[i, i], 0.0))) for i in range(2)],
            "method": "tilt common to the inclinations of all setups (project axes), held by its prior only: "
            "the block's tilt is known from the inclinations no better than that prior",
        }
    return out


def _frame_records(frames: dict, blocks_frame: dict, marg: Marginals | None) -> dict:
    """key -> the estimated levelled transform project -> site frame: ``value`` (t_x, t_y, t_z m, kappa rad),
    its 4x4 ``covariance`` and ``block`` (for the cross-covariances with the poses, :mod:`.marginals`);
    a frame its control points do not determine (not an unknown of this solve) is left out."""
    out = {}
    for k, b in blocks_frame.items():
        C = marg.covariance_blocks(np.array([b]))[0][:4, :4] if marg is not None else np.full((4, 4), np.nan)
        out[k] = {
            "value": frames[k].copy(),
            "T_site_project": SiteFrame.matrix(frames[k]),
            "covariance": C,
            "block": b,
            "method": "levelled transform X_site = Rz(kappa) X_project + t, 4 unknowns of the block adjustment "
            "estimated with the poses from the control points in the site frame",
        }
    return out
