"""Building the block adjustment from the stage results: scans, stage failures, inclinations, the datum,
GNSS fixes, the first prior's heading, and the pairwise registrations."""

from __future__ import annotations

import math

import numpy as np

from ..prealignment import inclination_variance
from ..transforms import rpy_of
from .state import RegistrationState, ScanState

_WEAK_HEADING_VAR = math.pi**2  # heading of the first prior without a compass: 'unknown'


class NetworkBuilding:
    """The building half of :class:`Network` (a mixin): it works on the network's ``ba`` (the
    BlockAdjustment), ``scans``, ``regs``, ``datum_scan``, ``frame``, ``heading_id``/``heading_note``,
    ``offset_key``/``offset_sigma_rad``, ``common_key``/``common_sigma_rad``, ``max_incl_sigma_deg`` and
    ``not_levelled``."""

    def add_scan(self, index: int, stamp_ns: int, prior_T=None, prior_cov=None, absolute: bool = False) -> ScanState:
        """A scan and its prior; ``absolute``: the prior's error is against the frame the manual priors are
        given in, not the project frame (``Prior.absolute``; see by_prior.against_project_frame)."""
        s = self.scans.setdefault(index, ScanState(index, stamp_ns))
        s.prior_T, s.prior_cov, s.prior_absolute = prior_T, prior_cov, bool(absolute)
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
            # unconnected, it is placed by it (by_prior.place_by_prior)
            self.ba.add_scan(index, T_prior)
        if self.offset_key is not None:
            self.ba.add_inclinometer_offset(self.offset_key, self.offset_sigma_rad)
        common = getattr(self, "common_key", None)
        if common is not None:
            self.ba.add_common_tilt(common, self.common_sigma_rad)
        self.ba.add_inclination(
            index,
            float(roll),
            float(pitch),
            sigma_deg=None,
            cov=np.eye(2) * var,
            id=f"inclination scan_{index:04d}",
            offset=self.offset_key,
            common=common,
        )

    def set_datum(self, index: int, T: np.ndarray, frame: str = "first_scan", heading_var: float | None = None):
        """The first registered scan. ``frame`` 'first_scan': it defines the project frame (levelled by its
        inclinometer; the configured ``adjustment.datum``). 'enu' (the prior's frame is the ENU frame of the
        site reference): it starts at its prior pose and the datum is 'control': held by the GNSS fixes
        (:meth:`add_gnss`) and the inclinations, plus a heading observation of this scan from its prior
        (variance ``heading_var``, the prior's yaw variance; 'unknown' = pi^2 without a compass) while the
        GNSS fixes of the connected scans do not determine the heading better (see :meth:`weak_heading`)."""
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

    def weak_heading(self) -> None:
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
        # control points holding the datum (core/control_datum.py) give the heading too
        cp = float(getattr(self, "control_heading_sigma", math.inf))
        o.enabled = not min(best, cp) < sig
        self.heading_note = (
            f"heading from the control points ({math.degrees(cp):.4f} deg) better than the first prior's "
            f"({math.degrees(sig):.2f} deg): prior heading not used"
            if cp < sig and cp <= best
            else f"heading from the GNSS fixes (best pair {math.degrees(best):.3f} deg) better than the "
            f"first prior's ({math.degrees(sig):.2f} deg): prior heading not used"
            if not o.enabled
            else f"heading held by the first prior ({math.degrees(sig):.2f} deg; GNSS pairs: "
            + ("none" if not np.isfinite(best) else f"{math.degrees(best):.2f} deg")
            + ")"
        )

    def add_registration(self, a: int, b: int, T_ab, cov, record: dict, T_b_initial=None, replace_initial=False):
        """A pairwise registration from the ICP stage: its pose and covariance and its status record
        (core.registration.pair_record; on the graph it arrives on /tls/network/status). ``T_b_initial``:
        where the adjustment starts scan b if it has no pose yet (always with ``replace_initial``: a scan
        registered again from the crew's prealignment, whose earlier pose was wrong or its prior's)."""
        v = record["values"]
        status = v.get("icp_status", v.get("status", "accepted"))
        reason = v.get("reason", "")
        info = {"status": status, "reasons_text": reason if status != "accepted" else "", **v}
        T_ab = np.full((4, 4), np.nan) if T_ab is None else np.asarray(T_ab, float)
        cov = np.full((6, 6), np.nan) if cov is None else np.asarray(cov, float)
        reg = RegistrationState(a, b, T_ab, cov, int(v.get("stamp_ns", 0)), status, reason, info)
        why = getattr(self, "excluded", {}).get(reg.name)
        if why is not None:  # the crew excluded it before it arrived
            status = reg.status = "rejected"
            reg.reason = why
        self.regs.append(reg)
        if status != "rejected":
            self.ba.add_registration(a, b, reg.T, reg.covariance, id=reg.name, name=reg.name)
            if T_b_initial is not None and (replace_initial or b not in self.ba.poses):
                self.ba.add_scan(b, T_b_initial)
        return reg

    def exclude_registration(self, name: str, why: str = "excluded by the crew") -> bool:
        """A registration the crew knows is wrong (a person walked through, a door moved; sent from the
        field display): out of the adjustment from now on, status 'rejected' with the crew's reason; one
        that has not arrived yet is excluded when it does. True when it was already in the network."""
        if not hasattr(self, "excluded"):
            self.excluded = {}
        self.excluded[name] = why
        for r in self.regs:
            if r.name == name:
                r.status, r.reason, r.values = "rejected", why, {}
                if name in self.ba.obs:
                    self.ba.disable_observation(name)
                return True
        return False

    def supersede_registrations(self, b: int) -> list[str]:
        """Scan ``b`` is registered again (the crew's manual prealignment, RegistrationStage.retry): the
        registrations into it of the earlier attempt (``x -> b``: its own and the island retries that
        started from its old pose) leave the network and the adjustment; the new attempt's take their place.
        The registrations later scans made *to* it (``b -> y``) are measurements of those scans and stay.
        Returns the names removed."""
        s = self.scans.get(b)
        if s is not None and s.stage_failed:  # an error of the earlier attempt: decided by the new one now
            s.stage_failed = False
        gone = [r for r in self.regs if r.b == b]
        self.regs = [r for r in self.regs if r.b != b]
        for r in gone:
            if r.name in self.ba.obs:
                self.ba.remove_observation(r.name)
        return [r.name for r in gone]

    def in_registrations(self) -> set[int]:
        out = {self.datum_scan} if self.datum_scan is not None else set()
        for r in self.regs:
            if r.status not in ("rejected", "removed"):
                out.update((r.a, r.b))
        return out
