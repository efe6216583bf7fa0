"""The network of one acquisition (:class:`Network`): built from the stage results (building.py), adjusted
(core/adjustment/), its statuses updated from the result (statuses.py)."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2

from ..adjustment import BlockAdjustment
from ..adjustment.local_adjustment import FullSnapshot, local_adjustment
from .building import NetworkBuilding
from .config import AdjustmentConfig
from .records import global_test_record
from .state import AdjustmentOutcome, NetworkState, RegistrationState, ScanState
from .statuses import NetworkStatuses


class Network(NetworkBuilding, NetworkStatuses):
    def __init__(self, params: dict | None = None):
        cfg = AdjustmentConfig.from_dict((params or {}).get("adjustment"))
        self.datum = cfg.datum
        self.snooping = cfg.snooping
        self.limit_mm = cfg.stationing_limit_mm
        self.max_incl_sigma_deg = cfg.max_inclination_sigma_deg
        # the instrument's inclinometer tilt offset as unknowns (None: not estimated)
        self.offset_key = "instrument" if cfg.inclinometer_offset else None
        self.offset_sigma_rad = 1e-3 * cfg.inclinometer_offset_sigma_mrad
        # the inclinations' common tilt as unknowns held by their prior (None: inclinations independent)
        self.common_key = "levelling" if cfg.common_tilt else None
        self.common_sigma_rad = 1e-3 * cfg.common_tilt_sigma_mrad
        self.offset_test: dict = {}  # the last significance test of the offset (see _test_offset)
        self.ba = BlockAdjustment(alpha0=cfg.alpha0, alpha=cfg.alpha)
        self.scans: dict[int, ScanState] = {}
        self.regs: list[RegistrationState] = []
        self.datum_scan: int | None = None
        self.frame = "first_scan"  # 'enu': the project frame is the ENU frame of the site reference
        self.heading_id: str | None = None  # ENU frame: heading observation of the first prior
        self.heading_note = ""
        self.control_heading_sigma = float("inf")  # rad: the heading the control points give (control datum)
        self.last = None
        self.not_levelled: set[int] = set()  # scans whose prior's roll and pitch were not measured
        self._effects: dict[str, tuple] = {}  # registration -> the inputs and result of its last effect
        self.full_growth = cfg.full_every_growth
        self.snapshot: FullSnapshot | None = None  # the last full adjustment (for the local ones)
        self.snapshot_scans = 0  # len(ba.scans) at the last full adjustment
        self.full_info: dict = {}  # the last full adjustment's figures for the network status record
        self.local_ba: BlockAdjustment | None = None  # the last local adjustment (None: the last was full)
        self.local_note = ""  # why the last adjustment was full (when a local one was possible)
        self._effect_ba: BlockAdjustment | None = None

    # ------------------------------------------------------------ adjusting
    def adjust(self, full: bool = False) -> NetworkState:
        """Adjust the network and update the statuses from the result: a local adjustment of the scans since
        the last full adjustment while the network grew by less than ``adjustment.full_every_growth`` since
        it (and the local one does not ask for a full one), else (and with ``full``) the full adjustment,
        every registration and scan updated."""
        self.weak_heading()
        if not full:
            st = self._adjust_local()
            if st is not None:
                return st
        self.local_ba = None
        in_net = [k for k in self.ba.scans]
        if len(in_net) > 1:
            self._test_offset(force=full)
        res = self.ba.solve(snooping=self.snooping) if len(in_net) > 1 or self.ba.obs else None
        self.last = res
        out = AdjustmentOutcome.of(res)
        self.update_registrations(out)
        self.update_scans(out)
        self.snapshot = FullSnapshot.of(self.ba, res) if res is not None else None
        self.snapshot_scans = len(self.ba.scans)
        self.full_info = self._adjustment_info(res)
        info = self.full_info | ({"full_because": self.local_note} if self.local_note else {})
        self.local_note = ""
        return NetworkState(
            sorted(self.scans.values(), key=lambda s: s.index),
            list(self.regs),
            global_test_record(res),
            info,
        )

    @property
    def settled(self) -> bool:
        """Whether the last adjustment was a full one (the end of a run needs it)."""
        return self.local_ba is None

    def local_period(self) -> int:
        """How many scans may join before the next full adjustment: ``ceil(full_every_growth x scans)``."""
        snap = self.snapshot
        if snap is None or self.full_growth <= 0:
            return 1
        return max(1, math.ceil(self.full_growth * snap.n_scans))

    def _adjust_local(self) -> NetworkState | None:
        """The local adjustment of the scans since the last full adjustment (core/adjustment/
        local_adjustment.py), their statuses and those of their registrations updated; None when a full
        adjustment is due (the period, or the local one asks for it: why in ``local_note``)."""
        snap = self.snapshot
        if (
            snap is None
            or self.full_growth <= 0
            or self.frame != "first_scan"
            or self.datum not in ("levelled", "first")
        ):
            return None
        if len(self.ba.scans) - self.snapshot_scans >= self.local_period():
            return None
        res, loc, verdict = local_adjustment(self.ba, snap)
        if not verdict.ok:
            self.local_note = verdict.reason
            return None
        new = set(res.poses)
        for k in new:  # the next full adjustment starts there
            self.ba.poses[k] = res.poses[k].copy()
        self.local_ba = loc
        out = AdjustmentOutcome.of(res)
        self._effect_ba = loc
        try:
            self.update_registrations(out, [r for r in self.regs if r.a in new or r.b in new])
            self.update_scans(out, new)
        finally:
            self._effect_ba = None
        info = self.full_info | {
            "mode": "local",
            "global_test": res.global_test,
            "variance_factor": res.variance_factor,
            "local": verdict.record
            | {"full_every_scans": self.local_period(), "since_full": len(self.ba.scans) - self.snapshot_scans},
            "iterations": res.iterations,
            "converged": res.converged,
        }
        return NetworkState(
            sorted(self.scans.values(), key=lambda s: s.index), list(self.regs), global_test_record(res), info
        )

    def solution_of(self, p) -> BlockAdjustment:
        """The block adjustment whose last solve placed scan ``p`` (its covariances): the last local
        adjustment for the scans it placed, else the full one."""
        loc = self.local_ba
        if loc is not None and loc.marginals is not None and (p in loc.marginals.blocks_scan or p in loc.frozen):
            return loc
        return self.ba

    #: the offset test runs again once the network's scans grew by this fraction since the last test (at
    #: every adjustment below 1 / this many scans)
    OFFSET_RETEST_GROWTH = 0.05

    def _test_offset(self, force: bool = False) -> None:
        """Whether the instrument's inclinometer offset is estimated: an additional parameter enters the
        adjustment when it is significant (Baarda's test of additional parameters): estimated with the
        poses (a solve without data snooping), ``T = o^T C_o^-1 o`` against chi-square(2) at ``alpha0``.
        An insignificant offset is held at zero - it would only absorb noise of the inclinations (and shift
        the tilts the registrations are tested against); once significant it stays estimated.

        The test is a whole solve of the network (as costly as the adjustment itself): while the offset
        is not significant it runs again only once the network grew by :attr:`OFFSET_RETEST_GROWTH` since
        the last test (the offset's evidence grows with the setups at different headings, not from one
        scan to the next), and at every adjustment asked to be full (``force``: the end of a run)."""
        key = self.offset_key
        if key is None or key not in self.ba.offsets:
            return
        if self.offset_test.get("significant"):
            self.ba.estimate_offset(key, True)
            return
        n = len(self.ba.scans)
        last = getattr(self, "_offset_tested_at", None)
        if not force and last is not None and n < last + max(1, math.ceil(self.OFFSET_RETEST_GROWTH * last)):
            return
        self._offset_tested_at = n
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
            "scans": n,
            "method": "test of the additional parameters: T = o^T C_o^-1 o ~ chi2(2) (alpha0); held at zero "
            "while not significant (tested again once the network grew by 5 %), estimated once significant",
        }
        self.ba.estimate_offset(key, t > crit)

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
            "common_tilt": res.common_tilt,  # the inclinations' common tilt: held by its prior (its sigma)
            "mode": res.mode,
            "iterations": res.iterations,
            "converged": res.converged,
            "warnings": res.warnings,
        }
