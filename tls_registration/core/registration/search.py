"""The search strategies of the registration stage when the ICP from the prior is not accepted: the
axial search along a weakly determined direction, the levelled global search within the prior's
window, restarts from offset starts, and the global fallback without a start.

A mixin of :class:`~.stage.RegistrationStage`: it reads the stage's settings (``restarts``,
``restart_sigmas``, ``restart_step_m``, ``global_search``, ``global_neighbours``, ``global_params``,
``basin_check``),
its references (``refs``, ``voxels``, ``poses``, ``config``) and calls its ``_reverse_check``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import global_search, icp
from ..transforms import boxplus, delta
from ..voxels import VoxelCloud
from . import basin_check
from .axial_search import AxialSearch, cover_both
from .checks import (
    confirm_against_prior,
    largest_translation_sigma,
    prior_gate,
    prior_undetermined,
    reject_against_prior,
    scene_repeats,
    within_prior,
)
from .records import PairwiseRegistration, RegistrationOutcome
from .start import level_of


class PriorSearch(AxialSearch):
    """The ICP from the prior and what is tried when it is not accepted (see the module docstring)."""

    def _from_prior(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        T_init: np.ndarray,
        cfg: icp.ICPConfig,
        cov: np.ndarray,
        T_a: np.ndarray | None = None,
    ) -> icp.RegistrationResult:
        """The ICP from the prior (plus the reverse free-space test), then, while nothing is accepted,
        the search strategies in turn; the first accepted result is returned (its reasons say how it
        was found), else the first rejection with the notes of the searches on the way.

        1. The axial search (:meth:`_axial`, core/axial.py) on the ICP's result when it has a weakly
           determined translation direction u (accepted-flagged or rejected), and after a rejected one
           on the prior itself along the same u (:meth:`_axial_from_prior`).
        2. With the reference's pose ``T_a`` known and a determined prior: the levelled search of
           core/global_search.py restricted to the prior's 3-sigma region (yaw and plan position), each
           hypothesis verified by the ICP with the prior (its chi-square test; :meth:`_windowed_global`).
           From a start off along a weak direction the coarse stage's wide search can follow wrong
           partners into another basin, and a search without the prior ranks the peaks of repeated
           rooms first; within the prior's window the best hypotheses lie within a grid step of the truth.
        3. Up to ``restarts`` restarts (:meth:`_restarts`): first from the rejected result shifted by
           +-1 and +-2 ``restart_step_m`` along its weak translation direction(s), with the coarse
           distance cut to the step; then from the prior offset by +-``restart_sigmas`` prior sigmas
           along its largest position axis.  A start off along a weakly determined direction (two
           doorways in line: only door jambs face it) converges with everything else right but off
           along that direction - the wide coarse stage matches the jambs to the wrong faces - and the
           free-space test rejects it.  Restarts leave the prior out of the solution (along a direction
           the data do not yet determine it would pull the run back to the prior's value) but keep its
           chi-square test (``T_prior``); each gets the axial search too.
        4. The fine ICP alone from the prior (:meth:`_fine_alone_from_prior`): the coarse stage may have
           walked off from a good start.

        The axial search costs one k-d tree query of the facing samples per offset; a fine ICP runs
        only from a distinct peak.

        Then the basin check (:mod:`.basin_check`, ``network.basin_check``) on what is returned: an
        accepted result with a weakly determined rotation is run again from ``T_init`` by the fine ICP
        alone; two accepted runs at distinct poses give the better fit, flagged, its covariance covering
        the other."""
        res = self._searched_from_prior(fine, model, T_init, cfg, cov, T_a)
        if not (self.basin_check and basin_check.needs_check(res, cfg)):
            return res
        second = icp.register_voxels(fine, model, T_init, basin_check.fine_alone(cfg), prior_cov=cov)
        second = self._reverse_check(fine, model, second, cfg, [])
        return basin_check.settle(res, second, cfg)

    def _searched_from_prior(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        T_init: np.ndarray,
        cfg: icp.ICPConfig,
        cov: np.ndarray,
        T_a: np.ndarray | None = None,
    ) -> icp.RegistrationResult:
        """:meth:`_from_prior` before its basin check."""
        img: list = []
        ax: dict = {"notes": [], "searched": []}
        res = self._reverse_check(fine, model, icp.register_voxels(fine, model, T_init, cfg, prior_cov=cov), cfg, img)
        r_c = self._despite_prior(fine, model, res, T_init, cfg, cov, img)
        if r_c is not None:
            return r_c
        r_ax = self._axial_from_prior(fine, model, res, T_init, cov, cfg, img, ax)
        if r_ax is not None:
            return r_ax
        if res.accepted or self.restarts <= 0:
            return self._noted(res, ax)
        if self.global_search and T_a is not None and not prior_undetermined(cov):
            r3 = self._windowed_global(fine, model, res, T_init, cfg, cov, T_a, img, ax)
            if r3 is not None:
                return r3
        r2 = self._restarts(fine, model, res, T_init, cfg, cov, img, ax)
        if r2 is not None:
            return r2
        r_f = self._fine_alone_from_prior(fine, model, T_init, cfg, cov, img, ax)
        if r_f is not None:
            r_f.reasons = list(r_f.reasons) + ["from the prior: " + ", ".join(res.reasons)]
            return self._noted(r_f, ax)
        return self._noted(res, ax)

    def _despite_prior(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        res: icp.RegistrationResult,
        T_init: np.ndarray,
        cfg: icp.ICPConfig,
        cov: np.ndarray,
        img: list,
    ) -> icp.RegistrationResult | None:
        """The prior is evidence, not a veto (``network.prior_confirm_chi2``): a result of the ICP from the
        prior rejected by the prior's chi-square test alone (below the bound), that determines every
        direction, is confirmed by runs of the ICP *without* the prior - from the prior and from the prior
        offset by ``restart_sigmas`` sigmas either way along its largest position axis: the run from the
        prior and at least one offset run accepted, determining every direction and converging to the same
        pose (as the restarts' agreement), and no run accepted at another pose (a start outside the basin
        that finds nothing is no evidence either way). The run from the prior is then kept, flagged
        "prior inconsistent by ...":
        the prior's tail (or a carry gone wrong) is what is doubtful, and the adjusted pose fed back to
        the filter resets it. None when the case does not arise or the runs do not confirm it."""
        chi2 = res.prior_chi2
        if res.accepted or self.prior_confirm_chi2 <= 0 or chi2 is None or res.weak_directions:
            return None
        if not (cfg.prior_chi2 < chi2 <= self.prior_confirm_chi2):
            return None
        off = self._prior_offset(cov)
        free = replace(cfg, prior_in_solution=False)
        runs = []
        for k, d in enumerate((np.zeros(3), off, -off)):
            r = icp.register_voxels(fine, model, boxplus(T_init, np.r_[d, np.zeros(3)]), free)
            r = self._reverse_check(fine, model, r, cfg, img)
            if not r.accepted:
                if k == 0:
                    return None
                continue  # a start outside the basin found nothing: no evidence either way
            if r.weak_directions or (runs and self._agreement([(0, runs[0], "")], r, cfg) is None):
                return None  # another pose accepted from a start within the prior: ambiguous
            runs.append(r)
        if len(runs) < 2:
            return None
        out = runs[0]
        dp = delta(T_init, out.T)
        out.status = "flagged"
        out.prior_chi2 = chi2
        out.reasons = [
            f"prior inconsistent by {np.linalg.norm(dp[:3]) * 1e3:.0f} mm and "
            f"{np.degrees(np.linalg.norm(dp[3:])):.2f} deg (chi-square {chi2:.1f} > {cfg.prior_chi2:.1f}): the ICP "
            f"without the prior converges to the same pose from the prior and from {len(runs) - 1} start(s) "
            f"{np.linalg.norm(off) * 1e3:.0f} mm off it; the prior is doubtful, the registration kept"
        ] + [w for w in out.reasons if not w.startswith("disagrees with the prior")]
        return out

    def _axial_from_prior(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        res: icp.RegistrationResult,
        T_init: np.ndarray,
        cov: np.ndarray,
        cfg: icp.ICPConfig,
        img: list,
        ax: dict,
    ) -> icp.RegistrationResult | None:
        """Step 1 of :meth:`_from_prior`: the axial search on the ICP's result from the prior, and after a
        rejected one on the prior itself along the result's weak direction."""
        r_ax = self._axial(fine, model, res, T_init, cov, cfg, img, ax, "the ICP from the prior")
        if r_ax is None and not res.accepted and any(w.get("kind") == "translation" for w in res.weak_directions):
            # a rejected run may have turned away from the prior's rotation too (a corridor: tens of
            # degrees of yaw from a start off along the axis): the prior itself along the same direction
            at_prior = replace(res, T=np.asarray(T_init, float).copy(), accepted=False, status="rejected", reasons=[])
            r_ax = self._axial(
                fine,
                model,
                at_prior,
                T_init,
                cov,
                cfg,
                img,
                ax,
                "the prior itself (the weak direction of the ICP from it)",
            )
        return r_ax

    def _fine_alone_from_prior(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        T_init: np.ndarray,
        cfg: icp.ICPConfig,
        cov: np.ndarray,
        img: list,
        ax: dict,
    ) -> icp.RegistrationResult | None:
        """Step 4 of :meth:`_from_prior`, when nothing else was accepted: the fine ICP alone from the
        prior (no coarse stage, its first correspondence distance the coarse stage's reach,
        :func:`.basin_check.fine_alone`; the prior as in the first run), with the reverse free-space test
        and the axial search on its result.  The coarse stage decides the basin, and where the scans share
        little it can walk off from a good start (:mod:`.basin_check`): in a featureless corridor at 50,000
        rays the coarse planes turned the scan by 13.5 deg from a prior 1 cm and 0.08 deg from the truth
        (rejected: free-space conflict), while the fine ICP alone from the same start ended 9 mm from the
        truth (sigma along the corridor axis the prior's).  Its result must pass every test of the ICP,
        the prior's included, with no soft acceptance; None when it does not, or when there is no coarse
        stage to leave out."""
        if cfg.coarse_factor <= 0:
            return None
        # strict: a last resort that fails the RMS or free-space test is not kept as the scans'
        # disagreement (soft_accept): random_5 courtyard, 0.4 m voxels at 30,000 rays, kept a result 2.7 m off
        # at a stated 358 mm with an RMS of 334 mm against planes 203 mm thick
        c_f = replace(basin_check.fine_alone(cfg), soft_accept=False)
        r = self._reverse_check(fine, model, icp.register_voxels(fine, model, T_init, c_f, prior_cov=cov), c_f, img)
        r_ax = self._axial(fine, model, r, T_init, cov, cfg, img, ax, "the fine ICP alone from the prior")
        if r_ax is not None:
            return r_ax
        if not r.accepted:
            ax["notes"].append("the fine ICP alone from the prior (no coarse stage): " + ", ".join(r.reasons[:2]))
            return None
        r.reasons = ["from the fine ICP alone from the prior (no coarse stage: the coarse stage walked off)"] + list(
            r.reasons
        )
        return r

    def _windowed_global(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        res: icp.RegistrationResult,
        T_init: np.ndarray,
        cfg: icp.ICPConfig,
        cov: np.ndarray,
        T_a: np.ndarray,
        img: list,
        ax: dict,
    ) -> icp.RegistrationResult | None:
        """Step 2 of :meth:`_from_prior`: the levelled search within the prior's confidence region, its
        result (after the axial search on it) when accepted and within the prior, else None."""
        r3 = global_search.global_then_icp(
            fine,
            model,
            cfg,
            self.global_params,
            T_level_source=level_of(T_a @ T_init),
            T_level_target=level_of(T_a),
            prior=(T_init, cov),
        )
        if r3.accepted and within_prior(r3, T_init, cov, cfg):
            r3.reasons = list(r3.reasons) + ["from the prior: " + ", ".join(res.reasons)]
            r_ax = self._axial(fine, model, r3, T_init, cov, cfg, img, ax, "the windowed global search's result")
            return r_ax if r_ax is not None else self._noted(r3, ax)
        return None

    def _prior_offset(self, cov: np.ndarray) -> np.ndarray:
        """``restart_sigmas`` prior sigmas along the prior's largest position axis (3,): the offset of the
        restarts' starts from the prior and of the runs that confirm a result against it."""
        C = np.where(np.isfinite(cov), cov, 0.0)
        et, vt = np.linalg.eigh(C[:3, :3])
        return self.restart_sigmas * np.sqrt(max(et[2], 0.0)) * vt[:, 2]

    def _restart_starts(
        self, res: icp.RegistrationResult, T_init: np.ndarray, cfg: icp.ICPConfig, cov: np.ndarray
    ) -> list[tuple[np.ndarray, icp.ICPConfig, str]]:
        """The restarts' (start, ICP settings, description): the rejected result +-1, +-2 steps along its
        first weak translation direction (coarse distance cut to the step), then the prior +-
        ``restart_sigmas`` sigmas along its largest position axis (when that is at least two voxels)."""
        step = self.restart_step_m
        cfg_near = replace(
            cfg,
            prior_in_solution=False,
            coarse_max_distance=float(np.clip(step, 4 * cfg.voxel_size, cfg.coarse_max_distance)),
        )
        cfg_far = replace(cfg, prior_in_solution=False)
        starts = []
        weak = [np.asarray(w["axis"], float) for w in res.weak_directions if w.get("kind") == "translation"]
        for u in weak[:1]:
            for m in (1, -1, 2, -2):
                starts.append(
                    (
                        boxplus(res.T, np.r_[m * step * u, np.zeros(3)]),
                        cfg_near,
                        f"the rejected result {m * step * 1e3:+.0f} mm along its weak direction "
                        f"{np.round(u, 2).tolist()}",
                    )
                )
        off = self._prior_offset(cov)
        for sgn in (1, -1):
            d = np.r_[sgn * off, np.zeros(3)]
            if np.linalg.norm(d[:3]) >= 2 * cfg.voxel_size:
                starts.append(
                    (
                        boxplus(T_init, d),
                        cfg_far,
                        f"the prior {np.linalg.norm(d[:3]) * 1e3:.0f} mm off ({self.restart_sigmas:g} prior sigmas)",
                    )
                )
        return starts

    def _restarts(
        self,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        res: icp.RegistrationResult,
        T_init: np.ndarray,
        cfg: icp.ICPConfig,
        cov: np.ndarray,
        img: list,
        ax: dict,
    ) -> icp.RegistrationResult | None:
        """Step 3 of :meth:`_from_prior`: the restarts in turn; a restart's result found by the axial search
        is taken at once, an accepted one only when another restart, from a different start, converged
        to the same pose (:meth:`_agreement`).  None when no restart is taken."""
        step = self.restart_step_m
        done: list = []
        for k, (T0, c_r, what) in enumerate(self._restart_starts(res, T_init, cfg, cov)[: self.restarts]):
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
            # (prior out of the solution).  Nor can two runs confirm each other when one does not
            # determine its translation to a third of the restart step: their agreement tolerance
            # (3 sigma) would span the starts themselves
            if largest_translation_sigma(r2.covariance)[0] > step / 3.0:
                continue
            agreed = self._agreement(done, r2, cfg)
            if agreed is not None:
                k1, what1, dist, r1 = agreed
                # one pose found twice: what either run's axial search left open stays covered
                cover_both(r2, r1)
                r2.reasons = [
                    f"from restarts {k1 + 1} and {k + 1} (starts: {what1}; {what}), both converged to "
                    f"within {dist * 1e3:.1f} mm; from the prior: " + ", ".join(res.reasons)
                ] + list(r2.reasons)
                return self._noted(r2, ax)
            done.append((k, r2, what))
        return None

    @staticmethod
    def _agreement(done: list, r2: icp.RegistrationResult, cfg: icp.ICPConfig) -> tuple | None:
        """The first earlier restart (k, result, start) in ``done`` that converged to the pose of ``r2``:
        within 3 sigma of their combined translation (at least twice the noise) and 0.02 deg; its (k,
        start, distance in m, result), else None."""
        for k1, r1, what1 in done:
            d = delta(r1.T, r2.T)
            s_t = np.sqrt(max(np.trace(r1.covariance[:3, :3] + r2.covariance[:3, :3]), 0.0))
            if np.linalg.norm(d[:3]) <= max(3.0 * s_t, 2 * cfg.noise_m) and np.degrees(np.linalg.norm(d[3:])) <= 0.02:
                return k1, what1, np.linalg.norm(d[:3]), r1
        return None

    @staticmethod
    def _noted(res: icp.RegistrationResult, ax: dict) -> icp.RegistrationResult:
        """The result with what the axial searches on the way found (and why they did not pick)."""
        if ax["notes"]:
            res.reasons = list(res.reasons) + ax["notes"]
            ax["notes"] = []
        return res

    def _global_fallback(
        self,
        index: int,
        ranked: list,
        T_prior: np.ndarray,
        out: RegistrationOutcome,
        prior_cov: np.ndarray | None = None,
    ) -> bool:
        """No pair accepted from the prior (or an undetermined prior): the levelled global search (no
        start, core/global_search.py) against the best ``global_neighbours`` candidates by overlap, or
        without a usable overlap the most recently registered scans.  Roll and pitch come from the prior
        (inclinometer) and the neighbour's pose.  Each attempt is appended to ``out.pairs``; True when
        one was accepted (it then places the scan like any accepted pair).

        Against a usable prior (determined in x, y and yaw) a result beyond the prior's gate is not kept
        on its own (:func:`.checks.prior_gate`): the search matches a symmetric or repeated scene as
        readily as the right one (a hall turned by 180 deg), and a flag would put the scan 13 m off with a
        sub-millimetre sigma.  The prior is evidence, not a veto: when the searches against two
        independent neighbours (not islands) place the scan at the same pose, both are accepted with the
        event "prior inconsistent by ..." (:func:`.checks.confirm_against_prior`).

        Without a usable prior every candidate is searched (not only up to the first accepted one), and the
        results are taken together (:func:`.checks.scene_repeats`): a search against one neighbour that
        found the scene ambiguous (twins that fit alike), or two accepted results at different poses, mean
        that the scene repeats, and a single accepted result elsewhere cannot tell the twins apart either."""
        if not self.global_search:
            return False
        order = [i for i, _, frac in ranked if frac > 0] + sorted(self.refs, reverse=True)
        cand = [i for i in dict.fromkeys(order) if i != index][: self.global_neighbours]
        R_ls = level_of(T_prior)
        usable = prior_cov is not None and not prior_undetermined(prior_cov)
        held: list[PairwiseRegistration] = []  # accepted by the search, beyond the prior's gate
        for a in cand:
            cfg, note = self.pair_config(self.config, a, index)
            res = global_search.global_then_icp(
                self.voxels[index],
                self.refs[a].model,
                cfg,
                self.global_params,
                T_level_source=R_ls,
                T_level_target=level_of(self.poses[a]),
                target_voxels=self.voxels.get(a),
            )
            pair = PairwiseRegistration(a, index, res, "global", cfg.noise_m, note)
            out.pairs.append(pair)
            dis = prior_gate(res, self.poses[a], T_prior, prior_cov, cfg) if res.accepted and usable else None
            if dis is not None:
                held.append((pair, dis))
                if confirm_against_prior(held, self.poses, self.islands, self.config):
                    return True
                continue
            if res.accepted and usable:
                break
        for p, _ in held:
            reject_against_prior(p.result, len(held))
        if not usable:
            scene_repeats(out.pairs, self.poses, self.config)
        return bool(out.pairs) and any(p.result.accepted for p in out.pairs)
