"""The network of one acquisition: every scan and registration with its status, and the periodic
block adjustment (core/adjustment/) that turns pairwise registrations into adjusted poses with
stationing accuracy, partial redundancies, data snooping and a global test (the guide's 6.2-6.3).

Statuses (see core/scan.py): a scan is ``pending`` until adjusted, ``registered`` when its pose is
controlled, ``flagged`` when a quality test asks for a check (dead end, a registration removed as a
blunder, stationing accuracy worse than required) and ``failed`` (never in the network) with the
reason. A registration is ``accepted``, ``flagged`` (ICP or adjustment asks for a check: weak
direction, prior disagreement, uncontrolled), ``removed`` (data snooping) or ``rejected`` (ICP).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from .adjustment import RHO_MGON, AdjustmentResult, BlockAdjustment
from .config import POSITIVE, PROBABILITY, load_section
from .icp.config import CHI2_6DOF_999
from .prealignment import inclination_variance
from .scan import registration_name, scan_id
from .transforms import rpy_of, skew

_WEAK_HEADING_VAR = math.pi**2  # heading of the first prior without a compass: 'unknown'


def _components_text(vc: dict) -> str:
    """'; by observation kind (s0_k^2 = v^T P v / r_k, 1 if its sigmas fit): registration 0.52 (r 103.2),
    ...' - which group the variance factor comes from (core/adjustment ``variance_components``)."""
    parts = [
        f"{k} {c['value']:.2f} (r {c['redundancy']:.1f})" for k, c in (vc or {}).items() if c.get("value") is not None
    ]
    return ("; by observation kind (s0_k^2 = v^T P v / r_k, 1 if its sigmas fit): " + ", ".join(parts)) if parts else ""


@dataclass
class ScanState:
    index: int
    stamp_ns: int
    status: str = "pending"
    reason: str = ""
    T: np.ndarray | None = None
    covariance: np.ndarray | None = None
    prior_T: np.ndarray | None = None
    prior_cov: np.ndarray | None = None
    sigma_position_mm: float | None = None
    sigma_orientation_mgon: float | None = None
    notes: list[str] = field(default_factory=list)
    stage_failed: bool = False  # failed by ingest / prealignment / ICP: final; else recomputed per solve
    placed_by: str = ""  # 'prior': not connected to the datum, placed by its (or its component's) prior

    @property
    def id(self) -> str:
        return scan_id(self.index)


@dataclass
class RegistrationState:
    a: int
    b: int
    T: np.ndarray
    covariance: np.ndarray
    stamp_ns: int
    status: str
    reason: str
    icp: dict = field(default_factory=dict)
    redundancy_mean: float | None = None
    redundancy: list | None = None
    residuals: list | None = None
    w_max: float | None = None
    values: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return registration_name(self.a, self.b)


@dataclass
class _Outcome:
    """One adjustment's result (None: nothing adjusted) indexed for the status updates: the ids data
    snooping removed, its records by id, the dead ends and the unconnected scans by scan."""

    res: AdjustmentResult | None
    removed: set
    snoop_by_id: dict
    dead_ends: dict
    unconnected: dict

    @classmethod
    def of(cls, res: AdjustmentResult | None) -> _Outcome:
        return cls(
            res,
            set(res.rejected) if res else set(),
            {e.get("id"): e for e in (res.snooping if res else [])},
            {d["scan"]: d for d in (res.dead_ends if res else [])},
            {d["scan"]: d for d in (res.unconnected if res else [])},
        )


@dataclass
class NetworkState:
    scans: list[ScanState]
    registrations: list[RegistrationState]
    global_test: dict
    adjustment: dict


#: the datum of the block adjustment (core/adjustment/block_adjustment.py ``BlockAdjustment.set_datum``)
DATUMS = ("levelled", "first", "free", "control")


@dataclass
class AdjustmentConfig:
    """Params section ``adjustment``: the datum (``levelled``: the first scan's position and heading,
    its roll and pitch from the inclinometer; ``first``: the first scan's whole pose; ``free``;
    ``control``), data ``snooping`` (Baarda, one blunder at a time) at the w-test significance
    ``alpha0``, the global test at ``alpha``, the required stationing accuracy ``stationing_limit_mm``
    (the display's colours, warnings) and the largest inclination sigma a prior's roll and pitch may
    have to enter as an observation (``max_inclination_sigma_deg``).  ``inclinometer_offset``: the
    instrument's constant inclinometer tilt offset (two unknowns, one instrument per acquisition) is
    estimated with the poses from the inclinations of setups at different headings, its prior zero within
    ``inclinometer_offset_sigma_mrad`` (the calibration bound) - a common offset is then no blunder of
    every inclination; reported with its sigma (AdjustmentResult.inclinometer_offsets, the network's
    global-test record, poses.json)."""

    datum: str = field(default="levelled", metadata={"choices": DATUMS})
    snooping: bool = True
    alpha0: float = field(default=0.001, metadata=PROBABILITY)
    alpha: float = field(default=0.05, metadata=PROBABILITY)
    stationing_limit_mm: float = field(default=10.0, metadata=POSITIVE)
    max_inclination_sigma_deg: float = field(default=0.5, metadata=POSITIVE)
    inclinometer_offset: bool = True
    inclinometer_offset_sigma_mrad: float = field(default=1.0, metadata=POSITIVE)

    @classmethod
    def from_dict(cls, d: dict | None) -> AdjustmentConfig:
        return load_section(cls, d, "adjustment")


class Network:
    def __init__(self, params: dict | None = None):
        cfg = AdjustmentConfig.from_dict((params or {}).get("adjustment"))
        self.datum = cfg.datum
        self.snooping = cfg.snooping
        self.limit_mm = cfg.stationing_limit_mm
        self.max_incl_sigma_deg = cfg.max_inclination_sigma_deg
        # the instrument's inclinometer tilt offset as unknowns (None: not estimated)
        self.offset_key = "instrument" if cfg.inclinometer_offset else None
        self.offset_sigma_rad = 1e-3 * cfg.inclinometer_offset_sigma_mrad
        self.offset_test: dict = {}  # the last significance test of the offset (see _test_offset)
        self.ba = BlockAdjustment(alpha0=cfg.alpha0, alpha=cfg.alpha)
        self.scans: dict[int, ScanState] = {}
        self.regs: list[RegistrationState] = []
        self.datum_scan: int | None = None
        self.frame = "first_scan"  # 'enu': the project frame is the ENU frame of the site reference
        self.heading_id: str | None = None  # ENU frame: heading observation of the first prior
        self.heading_note = ""
        self.last = None
        self.not_levelled: set[int] = set()  # scans whose prior's roll and pitch were not measured

    # ------------------------------------------------------------ building
    def add_scan(self, index: int, stamp_ns: int, prior_T=None, prior_cov=None) -> ScanState:
        s = self.scans.setdefault(index, ScanState(index, stamp_ns))
        s.prior_T, s.prior_cov = prior_T, prior_cov
        return s

    def fail_scan(self, index: int, stamp_ns: int, reason: str):
        s = self.scans.setdefault(index, ScanState(index, stamp_ns))
        s.status, s.reason, s.stage_failed = "failed", reason, True

    def unregistered(self, index: int, stamp_ns: int, reason: str):
        """The ICP stage could not register this scan now. Unlike a stage failure this is not final:
        a later scan that registers to both it and the network brings it in."""
        s = self.scans.setdefault(index, ScanState(index, stamp_ns))
        s.status, s.reason, s.stage_failed = "failed", f"not registered: {reason}", False
        s.notes = [reason]

    def add_inclination(self, index: int, T_prior: np.ndarray, cov: np.ndarray, measured: bool | None = None):
        """Roll and pitch of the prior (inclinometer) as an absolute observation, if well determined and
        measured at this setup. ``measured`` False (the prior's roll and pitch were only carried by the
        gyros from the previous scan: no still window to level in): not an observation - it is the
        previous scan's adjusted tilt again plus the carry's drift, correlated with what the network
        already has; taken as independent it counts that tilt twice, pulls the scan off by more than its
        sigma, and data snooping then removes the registrations around it, detaching the rest of the
        chain. None: unknown (older priors), treated as measured."""
        if measured is False:
            self.not_levelled.add(index)
            return
        var = inclination_variance(cov)
        if not (np.isfinite(var) and var > 0 and math.degrees(math.sqrt(var)) <= self.max_incl_sigma_deg):
            return
        roll, pitch, _ = rpy_of(T_prior)
        if index not in self.ba.poses and np.all(np.isfinite(T_prior)):
            # a scan no registration placed yet starts at its prior (not at the origin): if it stays
            # unconnected, it is placed by it (:meth:`_place_by_prior`)
            self.ba.add_scan(index, T_prior)
        if self.offset_key is not None:
            self.ba.add_inclinometer_offset(self.offset_key, self.offset_sigma_rad)
        self.ba.add_inclination(
            index,
            float(roll),
            float(pitch),
            sigma_deg=None,
            cov=np.eye(2) * var,
            id=f"inclination scan_{index:04d}",
            offset=self.offset_key,
        )

    def set_datum(self, index: int, T: np.ndarray, frame: str = "first_scan", heading_var: float | None = None):
        """The first registered scan. ``frame`` 'first_scan': it defines the project frame (levelled by its
        inclinometer; the configured ``adjustment.datum``). 'enu' (the prior's frame is the ENU frame of the
        site reference): it starts at its prior pose and the datum is 'control': held by the GNSS fixes
        (:meth:`add_gnss`) and the inclinations, plus a heading observation of this scan from its prior
        (variance ``heading_var``, the prior's yaw variance; 'unknown' = pi^2 without a compass) while the
        GNSS fixes of the connected scans do not determine the heading better (see :meth:`_weak_heading`)."""
        self.datum_scan = index
        self.ba.add_scan(index, T)
        self.frame = "enu" if frame == "enu" else "first_scan"
        if self.frame == "enu":
            self.ba.set_datum("control")
            var = (
                float(heading_var)
                if heading_var is not None and np.isfinite(heading_var) and heading_var > 0
                else _WEAK_HEADING_VAR
            )
            self.heading_id = self.ba.add_heading(
                index,
                float(rpy_of(T)[2]),
                cov=np.array([[min(var, _WEAK_HEADING_VAR)]]),
                id=f"heading scan_{index:04d}",
            )
        else:
            self.ba.set_datum(self.datum, scan=index if self.datum in ("first", "levelled") else None)
        s = self.scans[index]
        s.T = np.asarray(T, float)

    def add_gnss(self, index: int, p_enu, cov) -> None:
        """The setup's averaged GNSS fix (ENU of the site reference, antenna = scanner origin) as an absolute
        observation; only in the ENU project frame (in the first-scan frame GNSS stays in the prealignment)."""
        if self.frame != "enu" or p_enu is None or cov is None:
            return
        p, C = np.asarray(p_enu, float).reshape(3), np.asarray(cov, float).reshape(3, 3)
        oid = f"gnss scan_{index:04d}"
        if oid in self.ba.obs or not (np.all(np.isfinite(p)) and np.all(np.isfinite(C))):
            return
        C = 0.5 * (C + C.T)
        if np.min(np.linalg.eigvalsh(C)) <= 0:
            return
        self.ba.add_gnss(index, p, C, id=oid)

    def _weak_heading(self) -> None:
        """ENU frame: the heading observation of the first prior is used while the GNSS fixes of the scans
        connected to it (accepted registrations) determine the heading worse than it does: best pair
        sigma_psi = sqrt(s_a^2 + s_b^2) / baseline, s^2 = mean horizontal variance of a fix."""
        o = self.ba.obs.get(self.heading_id) if self.heading_id else None
        if o is None:
            return
        regs = [
            r for r in self.ba.obs.values() if r.kind == "registration" and r.enabled and r.id not in self.ba.rejected
        ]
        adj: dict = {}
        for r in regs:
            adj.setdefault(r.i, set()).add(r.j)
            adj.setdefault(r.j, set()).add(r.i)
        seen, todo = {self.datum_scan}, [self.datum_scan]
        while todo:
            for b in adj.get(todo.pop(), ()):
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
        g = [
            x
            for x in self.ba.obs.values()
            if x.kind == "gnss" and x.enabled and x.id not in self.ba.rejected and x.scan in seen
        ]
        best = float("inf")
        for a in range(len(g)):
            for b in range(a + 1, len(g)):
                base = float(np.linalg.norm(g[a].p[:2] - g[b].p[:2]))
                if base > 0:
                    s2 = 0.5 * (np.trace(g[a].cov[:2, :2]) + np.trace(g[b].cov[:2, :2]))
                    best = min(best, math.sqrt(s2) / base)
        sig = math.sqrt(float(o.cov[0, 0]))
        o.enabled = not best < sig
        self.heading_note = (
            f"heading from the GNSS fixes (best pair {math.degrees(best):.3f} deg) better than the "
            f"first prior's ({math.degrees(sig):.2f} deg): prior heading not used"
            if not o.enabled
            else f"heading held by the first prior ({math.degrees(sig):.2f} deg; GNSS pairs: "
            + ("none" if not np.isfinite(best) else f"{math.degrees(best):.2f} deg")
            + ")"
        )

    def add_registration(self, a: int, b: int, T_ab, cov, record: dict, T_b_initial=None):
        """A pairwise registration from the ICP stage: its pose and covariance and its status record
        (core.registration.pair_record; on the graph it arrives on /tls/network/status)."""
        v = record["values"]
        status = v.get("icp_status", v.get("status", "accepted"))
        reason = v.get("reason", "")
        info = {"status": status, "reasons_text": reason if status != "accepted" else "", **v}
        T_ab = np.full((4, 4), np.nan) if T_ab is None else np.asarray(T_ab, float)
        cov = np.full((6, 6), np.nan) if cov is None else np.asarray(cov, float)
        reg = RegistrationState(a, b, T_ab, cov, int(v.get("stamp_ns", 0)), status, reason, info)
        self.regs.append(reg)
        if status != "rejected":
            self.ba.add_registration(a, b, reg.T, reg.covariance, id=reg.name, name=reg.name)
            if T_b_initial is not None and b not in self.ba.poses:
                self.ba.add_scan(b, T_b_initial)
        return reg

    def _in_registrations(self) -> set[int]:
        out = {self.datum_scan} if self.datum_scan is not None else set()
        for r in self.regs:
            if r.status not in ("rejected", "removed"):
                out.update((r.a, r.b))
        return out

    # ------------------------------------------------------------ adjusting
    def adjust(self) -> NetworkState:
        """Adjust the network and update the status of every registration and scan from the result."""
        self._weak_heading()
        in_net = [k for k in self.ba.scans]
        if len(in_net) > 1:
            self._test_offset()
        res = self.ba.solve(snooping=self.snooping) if len(in_net) > 1 or self.ba.obs else None
        self.last = res
        out = _Outcome.of(res)
        self._update_registrations(out)
        self._update_scans(out)
        return NetworkState(
            sorted(self.scans.values(), key=lambda s: s.index),
            list(self.regs),
            _global_test_record(res),
            self._adjustment_info(res),
        )

    def _test_offset(self) -> None:
        """Whether the instrument's inclinometer offset is estimated: an additional parameter enters the
        adjustment when it is significant (Baarda's test of additional parameters): estimated with the
        poses (a solve without data snooping), ``T = o^T C_o^-1 o`` against chi-square(2) at ``alpha0``.
        An insignificant offset is held at zero - it would only absorb noise of the inclinations (and shift
        the tilts the registrations are tested against); once significant it stays estimated."""
        key = self.offset_key
        if key is None or key not in self.ba.offsets:
            return
        if self.offset_test.get("significant"):
            self.ba.estimate_offset(key, True)
            return
        self.ba.estimate_offset(key, True)
        r = self.ba.solve(snooping=False)
        o = r.inclinometer_offsets.get(key)
        if o is None:
            self.ba.estimate_offset(key, False)
            return
        v = 1e-3 * np.asarray(o["value_mrad"])
        sig = 1e-3 * np.asarray(o["sigma_mrad"])
        t = float(np.sum((v / np.maximum(sig, 1e-12)) ** 2))
        crit = float(chi2.ppf(1.0 - self.ba.alpha0, 2))
        self.offset_test = {
            "value": t,
            "threshold": crit,
            "significant": t > crit,
            "estimate_mrad": o["value_mrad"],
            "sigma_mrad": o["sigma_mrad"],
            "method": "test of the additional parameters: T = o^T C_o^-1 o ~ chi2(2) (alpha0); held at zero "
            "while not significant, estimated once significant",
        }
        self.ba.estimate_offset(key, t > crit)

    def _update_registrations(self, out: _Outcome) -> None:
        """Status, reason and quality figures of every registration the adjustment used or removed."""
        obs = out.res.observations if out.res else {}
        for reg in self.regs:
            if reg.status == "rejected":
                continue
            if reg.name in out.removed:
                reg.status = "removed"
                ev = out.snoop_by_id.get(reg.name) or self.ba.rejected.get(reg.name, {})
                reg.reason = "removed as a blunder by data snooping: " + _evidence(ev)
                reg.redundancy_mean = None
                continue
            o = obs.get(reg.name)
            if o is not None:
                self._registration_quality(reg, o, out.snoop_by_id.get(reg.name))

    def _registration_quality(self, reg: RegistrationState, o, kev: dict | None) -> None:
        """A registration in the adjustment: accepted when controlled, flagged when the ICP stage flagged it,
        it is uncontrolled, or data snooping kept it over the critical value (a cut edge)."""
        reg.redundancy_mean = float(o.r_mean)
        reg.redundancy = [float(x) for x in o.r]
        reg.residuals = [float(x) for x in o.v]
        reg.w_max = None if not np.isfinite(o.w_max) else float(o.w_max)
        notes = [n for n in [reg.icp.get("reasons_text", "")] if n]
        if kev and kev.get("action") == "kept":
            notes.append(
                f"data snooping: |w| = {abs(kev['w']['value']):.2f} > {kev['w']['threshold']:.2f} on "
                f"component {kev['w']['component']}, but {kev['rule']}"
            )
        if o.r_mean < self.ba.r_uncontrolled:
            notes.append(
                f"uncontrolled: partial redundancy r = {o.r_mean:.3f} < {self.ba.r_uncontrolled} "
                "(r_i = (Q_vv P)_ii, mean over 6 components): no other observation checks it"
            )
        reg.status = "flagged" if notes or reg.icp.get("status") == "flagged" else "accepted"
        reg.reason = (
            "; ".join(notes)
            if notes
            else (
                f"controlled: partial redundancy r = {o.r_mean:.2f} ({o.controlled}), max |w| = "
                f"{o.w_max:.2f} <= {self.ba.critical_w:.2f} (Baarda, alpha0 = {self.ba.alpha0})"
            )
        )
        reg.values = {
            "partial_redundancy_mean": f"{o.r_mean:.4f}",
            "redundancy_class": o.controlled,
            "w_max": f"{o.w_max:.3f}",
            "w_critical": f"{self.ba.critical_w:.3f}",
            "residual_translation_mm": f"{1000 * np.linalg.norm(o.v[:3]):.3f}",
            "residual_rotation_mgon": f"{RHO_MGON * np.linalg.norm(o.v[3:]):.3f}",
        }

    def _update_scans(self, out: _Outcome) -> None:
        """Status, reason, pose and stationing accuracy of every scan not failed by an earlier stage."""
        in_regs = self._in_registrations()
        regs_of: dict[int, list] = {}  # the registrations of each scan (one pass, not one per scan)
        for r in self.regs:
            regs_of.setdefault(r.a, []).append(r)
            if r.b != r.a:
                regs_of.setdefault(r.b, []).append(r)
        for s in self.scans.values():
            if s.stage_failed:
                continue
            s.placed_by = ""
            if out.res is None or s.index not in out.res.poses or s.index not in in_regs:
                self._unplaced_scan(s, in_regs, regs_of)
            else:
                self._placed_scan(s, out, regs_of)

    def _unplaced_scan(self, s: ScanState, in_regs: set, regs_of: dict) -> None:
        """A scan the adjustment did not place: the datum scan (before any adjustment), or a scan whose
        registrations were all removed or rejected (no longer placed)."""
        if s.index == self.datum_scan:
            s.status, s.reason = "registered", "datum: defines the project frame (levelled first scan)"
            s.covariance = np.zeros((6, 6))
            s.sigma_position_mm, s.sigma_orientation_mgon = 0.0, 0.0
        elif s.index not in in_regs and regs_of.get(s.index):
            # every registration it had was removed as a blunder (or rejected): no longer placed.
            # A scan the ICP stage failed itself keeps that stage's reason unless a removal is news
            gone = [r.name for r in regs_of.get(s.index, ()) if r.status == "removed"]
            why = (
                "every registration of this scan was removed as a blunder by data snooping (" + ", ".join(gone) + ")"
                if gone
                else "no registration of this scan was accepted"
            ) + ("; " + s.notes[0] if s.notes else "")
            C, note = _prior_inflated(s.prior_cov, regs_of.get(s.index, ()))
            self._place_by_prior(s, why + note, s.prior_T, C)

    def _placed_scan(self, s: ScanState, out: _Outcome, regs_of: dict) -> None:
        """A scan the adjustment placed: its pose and stationing accuracy, and its status from the quality
        tests (dead end, stationing accuracy over the limit, a removed observation of it)."""
        s.T = out.res.poses[s.index]
        C = out.res.pose_cov.get(s.index)
        s.covariance = C
        st = out.res.stationing.get(s.index)
        if st:
            s.sigma_position_mm = float(st["position_mm"]["value"])
            s.sigma_orientation_mgon = float(np.sqrt(np.sum(np.square(st["orientation_mgon"]))))
        if s.index in out.unconnected and s.index != self.datum_scan:
            u = out.unconnected[s.index]
            pivot = self.scans.get(u.get("pivot_scan"))
            if pivot is None or not _usable_prior(pivot.prior_T, pivot.prior_cov):
                self._place_by_prior(s, u["reason"])
                return
            n = len(u.get("component_scans", ()))
            why = u["reason"] + (
                f"; its component of {n} scans is held at the prior of {pivot.id}" if pivot is not s else ""
            )
            P, note = _prior_inflated(pivot.prior_cov, regs_of.get(pivot.index, ()))
            self._place_by_prior(s, why + note, s.T, _propagated(P, pivot.prior_T, s.T, C))
            return
        notes = self._scan_notes(s, out, regs_of)
        if s.index == self.datum_scan:
            s.status = "registered"
            s.reason = (
                (
                    "first scan; project frame = ENU of the site reference, datum held by the GNSS fixes "
                    "and inclinations; " + self.heading_note
                )
                if self.frame == "enu"
                else "datum: defines the project frame (position and heading; roll and pitch from the inclinometers)"
            ) + ("; " + "; ".join(notes) if notes else "")
        elif notes:
            s.status, s.reason = "flagged", "; ".join(notes)
        else:
            n_reg = sum(1 for r in regs_of.get(s.index, ()) if r.status in ("accepted", "flagged"))
            s.status = "registered"
            s.reason = (
                f"{n_reg} registrations; stationing accuracy {s.sigma_position_mm:.2f} mm, "
                f"{s.sigma_orientation_mgon:.2f} mgon"
            )
        if s.index in self.not_levelled:
            s.reason += "; roll and pitch not measured at this setup (no still window): held by its registrations only"

    def _place_by_prior(self, s: ScanState, why: str, T=None, C=None) -> None:
        """One broken link loses no scan: a scan not connected to the datum keeps a place - its own prior
        (``T`` None) or its component's pose held at the component's pivot prior with that prior's
        covariance propagated (``T``, ``C``) - flagged 'placed by prior' with the reason; it joins the
        network when a registration connects it.  Without a usable prior (not determined in x, y or yaw)
        it fails with the reason."""
        if T is None:
            T, C = s.prior_T, s.prior_cov
        if not _usable_prior(T, C):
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

    def _scan_notes(self, s: ScanState, out: _Outcome, regs_of: dict) -> list[str]:
        """What asks for a check of a placed scan, in plain words with the numbers."""
        notes = []
        dead = out.dead_ends
        if s.index in dead and s.index != self.datum_scan:
            notes.append(f"dead end: {dead[s.index]['reason']} (add a connecting scan or a control point)")
        if s.sigma_position_mm is not None and s.sigma_position_mm > self.limit_mm:
            notes.append(
                f"stationing accuracy {s.sigma_position_mm:.1f} mm worse than the required "
                f"{self.limit_mm:.1f} mm (3D, 1000 sqrt(trace C_tt))"
            )
        removed_here = [r for r in regs_of.get(s.index, ()) if r.status == "removed"]
        if removed_here:
            notes.append(
                "a registration of this scan was removed as a blunder: " + ", ".join(r.name for r in removed_here)
            )
        sensor_gone = [
            oid
            for oid in out.removed
            if oid in self.ba.obs and self.ba.obs[oid].kind != "registration" and s.index in self.ba.obs[oid].scans
        ]
        if sensor_gone:
            notes.append(
                "removed as a blunder by data snooping: "
                + "; ".join(
                    f"{oid} ({_evidence(out.snoop_by_id.get(oid) or self.ba.rejected.get(oid, {}))})"
                    for oid in sensor_gone
                )
            )
        return notes

    def _adjustment_info(self, res) -> dict:
        """The adjustment's figures for the network status record ({} before any adjustment)."""
        if res is None:
            return {}
        return {
            "redundancy": res.redundancy,
            "variance_factor": res.variance_factor,
            "variance_components": res.variance_components,
            "global_test": res.global_test,
            "snooping": res.snooping,
            "datum": res.datum
            | {"project_frame": self.frame}
            | ({"heading": self.heading_note} if self.frame == "enu" else {}),
            "inclinometer_offset": {k: v | {"test": self.offset_test} for k, v in res.inclinometer_offsets.items()}
            or ({"test": self.offset_test} if self.offset_test else {}),
            "mode": res.mode,
            "iterations": res.iterations,
            "converged": res.converged,
            "warnings": res.warnings,
        }


def _usable_prior(T, C, max_sigma_xy_m: float = 50.0, max_sigma_yaw_deg: float = 90.0) -> bool:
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
_PRIOR_GATE = CHI2_6DOF_999


def _prior_inflated(C, regs) -> tuple[np.ndarray | None, str]:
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
    x = [v for v in x if np.isfinite(v) and v > _PRIOR_GATE]
    if not x:
        return C, ""
    k = max(x) / 6.0
    return np.asarray(C, float) * k, (
        f"; the prior's covariance scaled by {k:.1f} (its registrations found it off: chi-square up to "
        f"{max(x):.0f} > {_PRIOR_GATE:.1f})"
    )


def _propagated(P_pivot, T_pivot, T, C_internal) -> np.ndarray | None:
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


def _global_test_record(res) -> dict:
    """The global test in plain words for the network status record ({} before any adjustment)."""
    if res is None:
        return {}
    gt = res.global_test
    off = _offset_text(res.inclinometer_offsets)
    if gt.get("passed") is None:
        return {"passed": True, "text": gt["method"] + off}
    return {
        "passed": gt["passed"],
        "value": f"{gt['value']:.2f}",
        "dof": gt["dof"],
        "lower": f"{gt['lower']:.2f}",
        "upper": f"{gt['upper']:.2f}",
        "text": (
            f"{'passed' if gt['passed'] else 'FAILED'}: v^T P v / s0^2 = {gt['value']:.2f} with "
            f"{gt['dof']} dof, bounds [{gt['lower']:.2f}, {gt['upper']:.2f}] (alpha {gt['alpha']})"
            + _components_text(res.variance_components)
            + off
        ),
    }


def _offset_text(offsets: dict) -> str:
    """'inclinometer offset o_x 0.300 +- 0.040 mrad, o_y ...' of the adjustment's estimates ('' without)."""
    parts = [
        f"o_x {o['value_mrad'][0]:.3f} +- {o['sigma_mrad'][0]:.3f} mrad, o_y {o['value_mrad'][1]:.3f} +- "
        f"{o['sigma_mrad'][1]:.3f} mrad" + ("" if k == "instrument" else f" ({k})")
        for k, o in (offsets or {}).items()
    ]
    return ("; inclinometer offset " + "; ".join(parts)) if parts else ""


def _evidence(ev: dict) -> str:
    """Plain words from a data-snooping removal record: the w value, its threshold and the residual."""
    w = ev.get("w") or {}
    if not w:
        return "normalised residual above the critical value"
    res = ev.get("residual", {})
    unit = "m" if w.get("component") in ("x", "y", "z") else "rad"
    text = (
        f"|w| = {abs(w['value']):.2f} > {w['threshold']:.2f} on component {w.get('component')} "
        f"(residual {res.get('value', float('nan')):.4g} {unit}; {w.get('method', '')})"
    )
    alt = ev.get("instead_of")
    if ev.get("rule"):  # removed instead of the registration it conflicts with (adjustment.solve)
        text += "; " + ev["rule"]
    elif alt:
        text += (
            f"; not separable from {alt['id']} (|w| = {abs(alt['w']):.2f} on {alt['component']}): "
            f"the registration is removed, the {alt['kind']} kept - check both"
        )
    return text
