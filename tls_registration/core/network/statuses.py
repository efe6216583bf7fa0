"""The statuses after an adjustment: every registration (accepted, flagged, removed) and every scan
(registered, flagged, placed by prior, failed) with its reason, pose and stationing accuracy."""

from __future__ import annotations

import math

import numpy as np

from ..adjustment import RHO_MGON
from ..adjustment.reliability import removal_effect
from ..scan import scan_id
from .by_prior import against_project_frame, place_by_prior, prior_inflated, propagated, usable_prior
from .records import evidence_text
from .state import AdjustmentOutcome, RegistrationState, ScanState


class NetworkStatuses:
    """The status half of :class:`Network` (a mixin): it reads the network's ``ba``, ``scans``, ``regs``,
    ``datum_scan``, ``frame``, ``heading_note``, ``limit_mm`` and ``not_levelled``."""

    def update_registrations(self, out: AdjustmentOutcome, regs: list | None = None) -> None:
        """Status, reason and quality figures of every registration the adjustment used or removed (``regs``:
        only these, those of a local adjustment)."""
        obs = out.res.observations if out.res else {}
        for reg in self.regs if regs is None else regs:
            if reg.status == "rejected":
                continue
            if reg.name in out.removed:
                reg.status = "removed"
                ev = out.snoop_by_id.get(reg.name) or self.ba.rejected.get(reg.name, {})
                reg.reason = "removed as a blunder by data snooping: " + evidence_text(ev)
                reg.redundancy_mean = None
                reg.values = {k: v for k, v in reg.values.items() if not k.startswith("effect_")}
                reg.effect = self._effect(reg)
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
        reg.effect = self._effect(reg) if reg.status == "flagged" else None
        reg.values = {
            **self._effect_values(reg),
            "partial_redundancy_mean": f"{o.r_mean:.4f}",
            "redundancy_class": o.controlled,
            "w_max": f"{o.w_max:.3f}",
            "w_critical": f"{self.ba.critical_w:.3f}",
            "residual_translation_mm": f"{1000 * np.linalg.norm(o.v[:3]):.3f}",
            "residual_rotation_mgon": f"{RHO_MGON * np.linalg.norm(o.v[3:]):.3f}",
        }

    #: an effect is computed again once its registration's scans moved by more than this (m; or their
    #: rotation by :attr:`EFFECT_ROT_TOL`), its partial redundancy by more than :attr:`EFFECT_R_TOL`, or the
    #: adjusted network grew by more than :attr:`EFFECT_GROWTH` since it was computed
    EFFECT_MOVE_TOL_M = 1e-3
    EFFECT_ROT_TOL = 1e-4  # the rotation matrices' entries (rad): 0.1 mm at 1 m
    EFFECT_R_TOL = 1e-3
    EFFECT_GROWTH = 0.1

    def _effect(self, reg: RegistrationState):
        """How far the scans move if this registration is removed (or, removed, put back): external
        reliability in mm (core/adjustment/reliability.py); None where the last solve cannot say.

        Each one costs solves with the whole network's factor (O(scans)), and the flagged and removed
        registrations grow with the campaign: computed for every one after every adjustment, that is
        O(scans^2) per scan. So an effect is kept, and computed again only when it can have changed: the
        registration's status changed, its partial redundancy or one of its two scans moved (the tolerances
        above), or the network grew by a tenth. The effect on its own scans is the local geometry's and stays
        exact to the tolerances; the largest effect (``worst``) can lie at the far end of a chain beyond it
        (a removed link turns the rest of an open traverse), which grows with the chain: between two
        computations it is the figure of a network up to a tenth smaller."""
        loc = getattr(self, "_effect_ba", None)
        if loc is not None:  # a local adjustment's registration: its effect within it (not kept)
            try:
                eff = removal_effect(loc, reg.name)
            except (np.linalg.LinAlgError, ValueError, IndexError, KeyError):
                eff = None
            if eff is not None:
                reg.values = {**reg.values, **self._effect_values(reg, eff)}
            return eff
        cache = self._effects
        poses = [self.ba.poses.get(k) for k in (reg.a, reg.b)]
        n = len(self.ba.poses)
        old = cache.get(reg.name)
        if (
            old is not None
            and old[0] == reg.status
            and n <= (1.0 + self.EFFECT_GROWTH) * old[3]
            and (reg.redundancy_mean is None) == (old[1] is None)
            and (reg.redundancy_mean is None or abs(reg.redundancy_mean - old[1]) <= self.EFFECT_R_TOL)
            and all(
                p is not None
                and q is not None
                and np.max(np.abs(p[:3, 3] - q[:3, 3])) <= self.EFFECT_MOVE_TOL_M
                and np.max(np.abs(p[:3, :3] - q[:3, :3])) <= self.EFFECT_ROT_TOL
                for p, q in zip(poses, old[2])
            )
        ):
            eff = old[4]
        else:
            try:
                eff = removal_effect(self.ba, reg.name)
            except (np.linalg.LinAlgError, ValueError, IndexError, KeyError):  # the statuses go out without it
                eff = None
            kept = [None if p is None else p.copy() for p in poses]
            cache[reg.name] = (reg.status, reg.redundancy_mean, kept, n, eff)
        if eff is not None:
            reg.values = {**reg.values, **self._effect_values(reg, eff)}
        return eff

    def _effect_values(self, reg: RegistrationState, eff=None) -> dict:
        eff = eff if eff is not None else getattr(reg, "effect", None)
        if eff is None:
            return {}
        vals = eff.as_values()
        if isinstance(vals.get("effect_scan"), str) and vals["effect_scan"].isdigit():
            vals["effect_scan"] = scan_id(int(vals["effect_scan"]))
        return {**vals, "effect_limit_mm": f"{self.limit_mm:g}"}

    def update_scans(self, out: AdjustmentOutcome, only: set | None = None) -> None:
        """Status, reason, pose and stationing accuracy of every scan not failed by an earlier stage
        (``only``: of these, the scans of a local adjustment)."""
        in_regs = self.in_registrations()
        regs_of: dict[int, list] = {}  # the registrations of each scan (one pass, not one per scan)
        for r in self.regs:
            regs_of.setdefault(r.a, []).append(r)
            if r.b != r.a:
                regs_of.setdefault(r.b, []).append(r)
        for s in self.scans.values() if only is None else (self.scans[k] for k in only if k in self.scans):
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
            C, note = prior_inflated(s.prior_cov, regs_of.get(s.index, ()))
            C, frame_note = self._in_project_frame(s, C)
            place_by_prior(s, why + note + frame_note, s.prior_T, C)

    def _in_project_frame(self, s: ScanState, C) -> tuple[np.ndarray | None, str]:
        """The covariance ``C`` of scan ``s``'s prior against the project frame, and a note for the reason.
        An absolute prior (a manual one) in a first-scan project frame whose datum is held at its own prior
        (datum 'levelled' or 'first'): the datum prior's error carried over the lever arm is added
        (by_prior.against_project_frame).  A prior the filter carried in the project frame, or an ENU
        project frame (held by GNSS and control, not by one prior): ``C`` as it is."""
        d = self.scans.get(self.datum_scan) if self.datum_scan is not None else None
        if (
            not s.prior_absolute
            or d is None
            or d is s
            or self.frame != "first_scan"
            or self.ba.datum not in ("levelled", "first")
            or s.prior_T is None
        ):
            return C, ""
        T_d = d.T if d.T is not None else d.prior_T
        C2, add_m = against_project_frame(C, s.prior_T, d.prior_cov, T_d, levelled=self.ba.datum == "levelled")
        if add_m < 1e-3:
            return C2, ""
        return C2, (
            f"; {d.id}'s prior error added ({1e3 * add_m:.0f} mm here): this prior and the datum's are absolute "
            f"(manual), and the project frame is where {d.id}'s prior put it"
        )

    def _placed_scan(self, s: ScanState, out: AdjustmentOutcome, regs_of: dict) -> None:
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
            if pivot is None or not usable_prior(pivot.prior_T, pivot.prior_cov):
                place_by_prior(s, u["reason"])
                return
            n = len(u.get("component_scans", ()))
            why = u["reason"] + (
                f"; its component of {n} scans is held at the prior of {pivot.id}" if pivot is not s else ""
            )
            P, note = prior_inflated(pivot.prior_cov, regs_of.get(pivot.index, ()))
            P, frame_note = self._in_project_frame(pivot, P)
            place_by_prior(s, why + note + frame_note, s.T, propagated(P, pivot.prior_T, s.T, C))
            return
        notes = self._scan_notes(s, out, regs_of)
        if s.index == self.datum_scan:
            s.status = "registered"
            s.reason = (
                (
                    "first scan; project frame = ENU of the site reference, datum held by the "
                    + ("control points, " if math.isfinite(self.control_heading_sigma) else "")
                    + "GNSS fixes and inclinations; "
                    + self.heading_note
                )
                if self.frame == "enu"
                else "datum: defines the project frame (position and heading; roll and pitch from the inclinometers)"
            ) + ("; " + "; ".join(notes) if notes else "")
        elif notes:
            s.status, s.reason = "flagged", "; ".join(notes)
        else:
            n_reg = sum(1 for r in regs_of.get(s.index, ()) if r.status in ("accepted", "flagged"))
            s.status = "registered"
            s.reason = "; ".join(
                [
                    f"{n_reg} registrations; stationing accuracy {s.sigma_position_mm:.2f} mm, "
                    f"{s.sigma_orientation_mgon:.2f} mgon"
                ]
                + self._quiet_notes(s, regs_of)
            )
        if s.index in self.not_levelled:
            s.reason += "; roll and pitch not measured at this setup (no still window): held by its registrations only"

    def _moves(self, reg: RegistrationState, k) -> float | None:
        """How far scan ``k`` moves (mm) when ``reg`` is removed or put back; None when unknown."""
        eff = getattr(reg, "effect", None)
        if eff is None or not eff.determined:
            return None
        return eff.position_mm.get(k)

    def _quiet_notes(self, s: ScanState, regs_of: dict) -> list[str]:
        """What is worth knowing of a placed scan but asks for nothing: a removed registration of it that
        moves it by less than the required stationing accuracy."""
        out = []
        for r in regs_of.get(s.index, ()):
            mm = self._moves(r, s.index) if r.status == "removed" else None
            if mm is not None and mm <= self.limit_mm:
                out.append(
                    f"{r.name} was left out by the adjustment; with it this scan would move {mm:.2g} mm, "
                    f"below the required {self.limit_mm:.1f} mm"
                )
        return out

    def _scan_notes(self, s: ScanState, out: AdjustmentOutcome, regs_of: dict) -> list[str]:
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
        # a removed registration asks for a check only when it matters: putting it back would move this
        # scan by more than the required stationing accuracy (or the effect is unknown)
        matters = [
            r for r in removed_here if self._moves(r, s.index) is None or self._moves(r, s.index) > self.limit_mm
        ]
        if matters:
            notes.append("a registration of this scan was removed as a blunder: " + ", ".join(r.name for r in matters))
        sensor_gone = [
            oid
            for oid in out.removed
            if oid in self.ba.obs and self.ba.obs[oid].kind != "registration" and s.index in self.ba.obs[oid].scans
        ]
        if sensor_gone:
            notes.append(
                "removed as a blunder by data snooping: "
                + "; ".join(
                    f"{oid} ({evidence_text(out.snoop_by_id.get(oid) or self.ba.rejected.get(oid, {}))})"
                    for oid in sensor_gone
                )
            )
        return notes
