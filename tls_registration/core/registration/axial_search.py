"""The axial search as the registration stage uses it (the search itself is core/axial.py): a 1-D
search along the weakly determined translation direction of a result, within the prior, refined by the
fine ICP from a distinct peak and verified along the refined result's own least determined direction.

A mixin of :class:`~.stage.RegistrationStage`: it reads the stage's settings ``axial_search``,
``axial_step_m``, ``axial_max_peak_ratio`` (``axial_ratio``) and ``axial_max_offsets`` and calls its
``_reverse_check``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import axial, icp
from ..transforms import delta
from ..voxels import VoxelCloud
from .checks import largest_translation_sigma, within_prior


class AxialSearch:
    """The axial search on a result of the stage's search from the prior (see the module docstring)."""

    def _axial(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        res: icp.RegistrationResult,
        T_init: np.ndarray,
        cov: np.ndarray,
        cfg: icp.ICPConfig,
        img: list,
        ax: dict,
        what: str,
    ) -> icp.RegistrationResult | None:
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
        at the peak (moved less than a step along u) and within the prior; and it is verified by the
        same profile along its own least determined translation direction, which must have its
        distinct peak at the result (within a step).  A distinct peak elsewhere there (a result of a
        rotated run: right in rotation after the fine ICP, off along the true weak direction) gets one
        more round from that peak (:meth:`_fine_from_peak`, at most three rounds).  Else None, and
        ``ax['notes']`` says why (comparable peaks: a repetitive structure along u, not picked).  A
        pose already searched (same u, within a step across it and 0.02 deg) is not searched again."""
        u = self._axial_direction(res, cov, ax)
        if u is None:
            return None
        step = self.axial_step_m
        T, cur, steps = res.T, res, []
        # what this search leaves open at res's pose, for a later run that ends there (not searched again)
        opened = ax.setdefault("open", {}).setdefault(len(ax["searched"]) - 1, [])
        for rnd in range(3):
            prof, desc, fail = self._axial_profile(fine, model, T, u, T_init, cov, cfg, ax)
            if rnd == 0:
                desc = f"{desc} on {what} ({res.status})"
            elif fail is None and abs(prof.peak) <= step:
                # verified: the refined result is at the distinct peak of its least determined direction
                steps.append(f"verified along its least determined direction {np.round(u, 2).tolist()}: {desc}")
                came = f"; {what}: " + ", ".join(res.reasons) if res.reasons else ""
                cur.reasons = [f"from the axial search: {'; '.join(steps)}{came}"] + ax["notes"] + list(cur.reasons)
                ax["notes"] = []
                if any(w.get("kind") == "translation" for w in cur.weak_directions):
                    # still weakly determined along it: the search picked the peak to its vote half-width,
                    # and the fine ICP's data sigma there is no finer (a peak 100 mm off the truth at 12 mm)
                    _cover_offset(
                        cur,
                        u * prof.h,
                        f"still weakly determined along it, and the axial search picks its peak no finer than its "
                        f"vote half-width {prof.h * 1e3:.0f} mm",
                    )
                return cur
            if fail is None and rnd == 2:
                fail = f"its distinct peak is {prof.peak * 1e3:+.0f} mm away: not confirmed"
            if fail is None and rnd == 0 and abs(prof.peak) <= prof.h:
                # nothing to move along u: a fine ICP from there would only be a re-run without the coarse
                # stage, which can converge with another direction weak and off (a hall seen through its
                # gate), and take a wrong pose for a confirmed one
                fail = "the result is at its peak: nothing to move"
            if fail is not None:
                ax["notes"].append(f"axial search: {'; '.join(steps + [desc])}: {fail}")
                if rnd == 0 and prof is not None and fail.startswith("comparable peaks"):
                    _cover_peaks(res, u, prof, opened)
                elif rnd == 0 and prof is not None and fail.startswith("no peak"):
                    _cover_unsupported(res, u, T_init, cov, prof, opened)
                elif rnd == 0 and fail.startswith("the result is at its peak"):
                    # the profile resolves offsets to its vote half-width h: the votes within +-h of an
                    # offset are one peak; the data sigma of a weak direction is no finer than that
                    _cover_offset(
                        res,
                        u * prof.h,
                        f"the axial search along it resolves offsets no finer than its vote half-width "
                        f"{prof.h * 1e3:.0f} mm",
                        opened,
                    )
                return None
            r2, v_max, fail, text = self._fine_from_peak(fine, model, T, u, prof.peak, T_init, cov, cfg, img)
            steps.append(f"{desc}; the fine ICP from the peak: " + text)
            if fail is not None:
                ax["notes"].append(f"axial search: {'; '.join(steps)}")
                if r2.accepted and fail.startswith(UNRESOLVED):
                    _cover_offset(
                        res,
                        T[:3, 3] + prof.peak * u - res.T[:3, 3],
                        "a distinct peak there that the data can neither confirm nor rule out: either may be right",
                        opened,
                    )
                return None
            T, cur = r2.T, r2
            u = v_max
        return None

    def _axial_direction(self, res: icp.RegistrationResult, cov: np.ndarray, ax: dict) -> np.ndarray | None:
        """The unit direction to search along: the least determined of ``res``'s weak translation
        directions; None without one, with the search off, a non-finite result or prior, or when the
        pose was searched already (same direction, within a step across it and 0.02 deg; else it is
        recorded in ``ax['searched']``)."""
        weak = [w for w in res.weak_directions if w.get("kind") == "translation"]
        if (
            not self.axial_search
            or not weak
            or res.T is None
            or not np.all(np.isfinite(res.T))
            or not np.all(np.isfinite(np.asarray(cov, float)[:3, :3]))
        ):
            return None
        w = max(weak, key=lambda w_: float(w_.get("sigma", 0.0)))
        u = np.asarray(w["axis"], float)
        u = u / np.linalg.norm(u)
        step = self.axial_step_m
        for k, (T_s, u_s) in enumerate(ax["searched"]):
            d = delta(T_s, res.T)
            if (
                abs(float(u @ u_s)) > 0.99
                and np.linalg.norm(d[:3] - (d[:3] @ u) * u) <= step
                and np.degrees(np.linalg.norm(d[3:])) <= 0.02
            ):
                # not searched again, but what that search left open stays open: the fine ICP alone from
                # the prior ended where the rejected ICP from the prior had (random_7 courtyard, 217 mm off
                # along y) and said 21 mm, where that search had found a distinct peak at the truth
                for p, what in ax.get("open", {}).get(k, []):
                    _cover_offset(res, p - res.T[:3, 3], what + " (found by the search of an earlier run there)")
                return None
        ax["searched"].append((res.T.copy(), u))
        return u

    def _fine_from_peak(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        T: np.ndarray,
        u: np.ndarray,
        peak: float,
        T_init: np.ndarray,
        cov: np.ndarray,
        cfg: icp.ICPConfig,
        img: list,
    ):
        """The fine ICP from ``T`` moved to the profile's ``peak`` along ``u`` (no coarse stage, the prior
        out of the solution, its chi-square test kept) and the reverse free-space test, with the checks
        of :meth:`_axial`: (result, its least determined translation direction, why it is not taken or
        None, the text for the notes)."""
        step = self.axial_step_m
        T1 = T.copy()
        T1[:3, 3] += peak * u
        c_ax = replace(cfg, coarse_factor=0.0, prior_in_solution=False)
        r2 = self._reverse_check(
            fine, model, icp.register_voxels(fine, model, T1, c_ax, prior_cov=cov, T_prior=T_init), cfg, img
        )
        s_max, v_max = largest_translation_sigma(r2.covariance)
        s_u = float(np.sqrt(max(u @ r2.covariance[:3, :3] @ u, 0.0)))
        moved = float((r2.T[:3, 3] - T1[:3, 3]) @ u)
        fail = None
        if not r2.accepted:
            fail = "rejected: " + ", ".join(r2.reasons[:2])
        elif not s_max <= step / 3.0:
            fail = (
                f"does not determine its translation: largest sigma "
                f"{s_max * 1e3:.1f} mm, {s_u * 1e3:.1f} mm along it (limit {step / 3 * 1e3:.1f} mm)"
            )
        elif any(w_.get("kind") == "rotation" for w_ in r2.weak_directions):
            fail = "its rotation is weakly determined (the search is along a translation only)"
        elif abs(moved) > step:
            fail = f"moved {moved * 1e3:+.0f} mm along it, off the peak"
        elif not within_prior(r2, T_init, cov, cfg):
            fail = "disagrees with the prior"
        text = fail or (
            f"sigma along it {s_u * 1e3:.2f} mm (largest {s_max * 1e3:.2f} mm), {moved * 1e3:+.1f} mm from the peak"
        )
        return r2, v_max, fail, text

    def _axial_profile(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        T: np.ndarray,
        u: np.ndarray,
        T_init: np.ndarray,
        cov: np.ndarray,
        cfg: icp.ICPConfig,
        ax: dict,
    ):
        """The profile of :meth:`_axial` at ``T`` along ``u`` over the prior's 3-sigma interval along
        u; (profile, its description, None) or (profile or None, description, why no peak is taken)."""
        step = self.axial_step_m
        u_txt = np.round(u, 2).tolist()
        s_p = float(np.sqrt(max(u @ np.asarray(cov, float)[:3, :3] @ u, 0.0)))
        if not np.isfinite(s_p) or 6.0 * s_p / step > self.axial_max_offsets:
            return (
                None,
                f"along {u_txt}",
                (
                    f"not run: the prior's 3-sigma interval there (+-{3 * s_p:.3g} m) is wider "
                    f"than {self.axial_max_offsets} steps of {step * 1e3:.0f} mm"
                ),
            )
        d0 = float((T[:3, 3] - T_init[:3, 3]) @ u)
        lo, hi = -3.0 * s_p - d0, 3.0 * s_p - d0
        h = max(3.0 * cfg.noise_m, 0.1 * cfg.voxel_size)
        if "samples" not in ax:
            ax["samples"] = axial.facing_samples(fine, cfg)
        prof = axial.axial_profile(
            ax["samples"], model, T, u, lo, hi, step, h, max(2.0 * step, 4.0 * h), cfg.normal_cos_min
        )
        desc = (
            f"along {u_txt}, offsets {lo * 1e3:+.0f} to {hi * 1e3:+.0f} mm (the prior's 3 sigma, step "
            f"{step * 1e3:.0f} mm), {prof.n_facing} source planes facing it: "
        )
        if prof.peak_score == 0:
            desc += "no votes"
        else:
            desc += (
                f"best peak {prof.peak * 1e3:+.0f} mm with {prof.peak_score} votes, next {prof.second_score} at "
                f"{prof.second * 1e3:+.0f} mm (ratio {prof.ratio:.2f}, limit {self.axial_ratio:.2f})"
            )
        if prof.peak_score < cfg.min_support_solve:
            return prof, desc, f"no peak (minimum {cfg.min_support_solve} votes)"
        if prof.ratio > self.axial_ratio:
            return prof, desc, "comparable peaks (a repetitive structure along it): not picked"
        return prof, desc, None


#: the failures of the fine ICP from a distinct peak that leave the peak possible (not refuted by the
#: data or the prior): the result's covariance then widens to cover it (:func:`_cover_offset`)
UNRESOLVED = ("does not determine its translation", "its rotation is weakly determined", "moved ")


def _cover_offset(res: icp.RegistrationResult, d: np.ndarray, what: str, opened: list | None = None) -> None:
    """The result's covariance along ``d`` (m, target frame) widened to at least |d| (1 sigma), its pose
    kept, with ``what`` as the reason: a distinct peak along a weak direction that the fine ICP from it
    could neither confirm nor refute (it converged, but does not determine its translation to a third of
    the search step), or the search's own resolution (its vote half-width) when the result sits at its
    peak.  The data sigma of a weakly determined direction (10 mm) says how the residuals curve near the
    result, not how far off along that direction the ICP stopped (68 mm in issue 23's courtyard).
    ``opened`` (a list) receives the point left open, ``(res's position + d, what)``, whatever ``res``'s
    status: a later accepted run at the same pose is covered by it (:meth:`AxialSearch._axial_direction`)."""
    if opened is not None and res.T is not None:
        opened.append((np.asarray(res.T, float)[:3, 3] + np.asarray(d, float), what))
    reach = float(np.linalg.norm(d))
    if not res.accepted or reach <= 0.0 or not np.all(np.isfinite(res.covariance)):
        return
    u = d / reach
    C = np.array(res.covariance, float)
    s_old = float(np.sqrt(max(u @ C[:3, :3] @ u, 0.0)))
    if s_old >= reach:
        return
    C[:3, :3] += (reach**2 - s_old**2) * np.outer(u, u)
    res.covariance = C
    res.reasons = list(res.reasons) + [
        f"covariance along {np.round(u, 2).tolist()} widened from {s_old * 1e3:.0f} to {reach * 1e3:.0f} mm: {what}"
    ]


def _cover_unsupported(
    res: icp.RegistrationResult, u: np.ndarray, T_init: np.ndarray, cov: np.ndarray, prof, opened: list | None = None
) -> None:
    """No source plane facing the weak direction ``u`` meets a target plane at any offset within the
    prior's 3 sigma (fewer votes than the solver needs to move along a direction at all): the data do not
    determine the result along u.  What the ICP states there comes from the planes parallel to u (the long
    walls, floor and ceiling of a corridor: their normal noise, their voxel centroids shifting with the
    sampling pattern) and from a few odd planes, and where it stopped along u is where they left it - the
    corridor at 50,000 rays: 50 mm from the truth with a stated 4 mm, started at the truth.  The result
    keeps its pose, and its covariance along u widens to what is known there: the start's sigma along u and
    the result's distance from the start along u (1 sigma at least their root sum square)."""
    C0 = np.asarray(cov, float)[:3, :3]
    s_p = float(np.sqrt(max(u @ C0 @ u, 0.0))) if np.all(np.isfinite(C0)) else float("inf")
    off = float((res.T[:3, 3] - np.asarray(T_init, float)[:3, 3]) @ u)
    reach = float(np.hypot(s_p, off))
    s_old = float(np.sqrt(max(u @ np.asarray(res.covariance, float)[:3, :3] @ u, 0.0)))
    if not np.isfinite(reach):
        return
    votes = "no votes" if prof.peak_score == 0 else f"at most {prof.peak_score} votes"
    what = (
        f"no plane facing it supports an offset there ({votes} within the prior's 3 sigma): the data do not "
        f"determine it; the start's sigma along it {s_p * 1e3:.0f} mm and the result {off * 1e3:+.0f} mm from it"
    )
    if opened is not None:
        opened.append((np.asarray(res.T, float)[:3, 3] + reach * u, what))
    if s_old >= 0.9 * reach:
        return  # (already about as wide: the prior holds the direction in the ICP's own covariance)
    _cover_offset(res, reach * u, what)


def _cover_peaks(res: icp.RegistrationResult, u: np.ndarray, prof, opened: list | None = None) -> None:
    """Comparable peaks along ``u`` (a repetitive structure: the data cannot tell which is right): the
    result keeps its pose, but its covariance along u widens to cover the farther of the two peaks
    (offsets from the result), so that a flag says "placed, with a covariance that covers its possible
    error" - not 35 mm at a pose 457 mm off the truth."""
    reach = max(abs(float(prof.peak)), abs(float(prof.second)))
    _cover_offset(res, reach * u, "comparable peaks there (a repetitive structure), either may be right", opened)


def cover_both(res: icp.RegistrationResult, other: icp.RegistrationResult) -> None:
    """Two runs that converged to one pose (the restarts' agreement): ``res`` (the one returned) keeps
    its pose, its covariance raised to cover ``other``'s too - ``C + P+(C_other - C)``, P+ the positive
    part of the eigen-decomposition, the least covariance at least as wide as both - with ``other``'s
    "covariance ... widened" reasons.  The axial search widens a result along a weak direction where a
    distinct peak is left open (:func:`_cover_offset`), and a later run at the same pose is not searched
    again: without this the agreement returned the later run's 22 mm where the earlier one had 270 mm to
    cover the peak at the truth (the scanner-profile bench, random_7 courtyard scan_0000 -> scan_0001:
    269 mm off, 12 sigma)."""
    C, Co = np.asarray(res.covariance, float), np.asarray(other.covariance, float)
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(Co))):
        return
    D = 0.5 * ((Co - C) + (Co - C).T)
    e, V = np.linalg.eigh(D)
    if e[-1] <= 0.0:
        return
    res.covariance = C + (V * np.maximum(e, 0.0)) @ V.T
    res.reasons = list(res.reasons) + [
        f"{r} (kept from the run it agrees with)"
        for r in other.reasons
        if r.startswith("covariance along") and r not in res.reasons
    ]
