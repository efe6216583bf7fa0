"""The registration stage: each new scan against the already-registered scans (the guide's 5.4 and
5.3.1); see the package docstring for the steps."""

from __future__ import annotations

from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass, replace

import numpy as np

from .. import icp, overlap
from ..global_search import distinct_poses
from ..noise import NoiseConfig, ScanNoise, configured_note, estimate_noise, pair_noise
from ..transforms import delta, inv, rotate_cov
from ..voxels import VoxelCloud, packable_extent_m
from .checks import prior_undetermined, reverse_check
from .config import NetworkConfig, icp_config
from .records import PairwiseRegistration, RegistrationOutcome, pairs_text
from .search import PriorSearch
from .start import coarse_config, composed_start_cov, finite_cov, relative_start_cov


@dataclass
class _Ref:
    """A registered scan as a reference: its ICP target model (in the stage's ``models`` mapping, which
    may keep it out of memory) and its coarse voxel keys placed in the project frame (for the overlap
    with a new scan's prior; small, always in memory)."""

    models: Mapping
    index: int
    keys_project: np.ndarray

    @property
    def model(self) -> icp.ReferenceModel:
        return self.models[self.index]


class RegistrationStage(PriorSearch):
    """Registers each new scan against the registered ones (the references) from its prior; keeps the
    references' poses (updated after each block adjustment), their pose covariances and the network's
    relative covariances that the ICP's start needs."""

    # the searches call the reverse free-space test through the stage (one place to replace it)
    _reverse_check = staticmethod(reverse_check)

    def __init__(self, params: dict | None = None, voxel_size: float = 0.05):
        params = params or {}
        self._params = params
        self.config = icp_config(params.get("icp"), voxel_size)
        self.noise_config = NoiseConfig.from_dict(params.get("noise"))
        self.noise: dict[int, ScanNoise] = {}  # each scan's measured noise (core/noise.py)
        net = NetworkConfig.from_dict(params.get("network")).at_voxel(self.config.voxel_size)
        self.max_neighbours = net.max_neighbours
        self.max_attempts = net.max_attempts
        self.min_accepted = net.min_accepted
        self.overlap_voxel = net.overlap_voxel_m
        self.min_shared = net.min_shared_fraction
        # global fallback (core/global_search.py): no pair accepted from the prior, or the prior is
        # undetermined in x, y or yaw -> a levelled search without a start against 1-2 neighbours
        self.global_search = net.global_search
        # restarts from offset starts when the ICP from the prior is rejected (see PriorSearch)
        self.restarts = net.prior_restarts
        self.restart_sigmas = net.prior_restart_sigmas
        self.restart_step_m = net.prior_restart_step_m
        self.prior_confirm_chi2 = net.prior_confirm_chi2
        # the 1-D search along a weakly determined translation direction within the prior
        self.axial_search = net.axial_search
        self.axial_step_m = net.axial_step_m
        self.axial_ratio = net.axial_max_peak_ratio
        self.axial_max_offsets = net.axial_max_offsets
        self.global_neighbours = net.global_neighbours
        # the second run of a result with a weak rotation by the fine ICP alone (see PriorSearch._from_prior)
        self.basin_check = net.basin_check
        self.island_retries = net.island_retries
        self._retried: set[tuple[int, int]] = set()  # (island, reference) pairs tried once
        self.global_params = net.global_search_params
        self.refs: dict[int, _Ref] = {}
        # the references' coarse voxels by tile: the overlap ranking intersects only the references that
        # share a tile with the new scan (core/overlap.py FootprintIndex), not every registered scan
        self.footprints = overlap.FootprintIndex()
        # the reduced scans, the references' ICP models and the scans' centroids (for the overlap keys):
        # plain dicts, or mappings that keep only the working set in memory (app/session.py injects
        # io/scan_store.py ScanStore); each entry is set once and not changed in place
        self.voxels: MutableMapping[int, VoxelCloud] = {}
        self.models: MutableMapping[int, icp.ReferenceModel] = {}
        self.centroids: MutableMapping[int, np.ndarray] = {}
        self.poses: dict[int, np.ndarray] = {}
        self.islands: set[int] = set()  # placed by their prior only, not (yet) in the network
        # pose covariance of each reference (project axes): its prior while placed by it, then the
        # block adjustment's stationing accuracy (see relative_start_cov)
        self.pose_covs: dict[int, np.ndarray] = {}
        # the network's relative pose covariances to the scan the next prior is carried from:
        # {p: {a: cov of T_a^-1 T_p in a's axes}} (set_relative_covariances / add_relative_covariance),
        # or a callable (p, scans) -> {a: cov} queried for the chosen neighbours only (offline: the
        # block adjustment's last factor, core.adjustment.relative_covariances)
        self.rel_covs: dict[int, dict[int, np.ndarray]] = {}
        self.rel_cov_source = None

    def set_voxel(self, voxel_size: float) -> None:
        """The project voxel ``scene_preset: auto`` chose from the first scan (core/voxels/choice.py):
        the ICP and the voxel lengths of the searches follow it, as if the stage had been made with it.
        Only before the first scan: every scan's model must share one voxel."""
        if self.voxels:
            raise ValueError("the project voxel is fixed once a scan is in the registration stage")
        self.config = icp_config(self._params.get("icp"), voxel_size)
        net = NetworkConfig.from_dict(self._params.get("network")).at_voxel(self.config.voxel_size)
        self.overlap_voxel = net.overlap_voxel_m
        self.restart_step_m = net.prior_restart_step_m
        self.axial_step_m = net.axial_step_m

    # ------------------------------------------------------------ the registered scans
    def add_scan(self, index: int, fine: VoxelCloud, noise: ScanNoise | None = None):
        """A new (reduced) scan; it becomes a reference once it has a pose (:meth:`set_pose`). ``noise``:
        its measured noise (the ingest stage's); None: measured here from the same voxels."""
        self.voxels[index] = fine
        self.centroids[index] = fine.centroids
        self.noise[index] = noise if noise is not None else estimate_noise(fine, self.noise_config)

    def pair_config(self, config: icp.ICPConfig, a: int, b: int) -> tuple[icp.ICPConfig, str | None]:
        """The ICP configuration of the pair (a, b) with its noise: ``icp.noise_m`` when configured
        (with a note when it is more than 3 x from the pair's measured noise), else the pair's measured
        noise (:func:`~..noise.pair_noise` of the two scans' own)."""
        measured = pair_noise(self.noise[a].sigma_m, self.noise[b].sigma_m, self.noise_config.floor_m)
        if config.noise_m is not None:
            return config, configured_note(config.noise_m, measured)
        return replace(config, noise_m=measured), None

    def set_pose(self, index: int, T_project_scan: np.ndarray):
        """(Re)place a registered scan: after each block adjustment all poses are updated."""
        self.poses[index] = np.asarray(T_project_scan, float)
        if index not in self.refs:
            if index not in self.models:  # a scan registered again (retry) keeps its model
                self.models[index] = icp.ReferenceModel.from_voxels(self.voxels[index], config=self.config)
            self.refs[index] = _Ref(self.models, index, np.empty(0, np.int64))
        self.refs[index].keys_project = overlap.scan_keys(
            self.centroids[index], self.poses[index], self.overlap_voxel, presample=0
        )
        self.footprints.set(index, self.refs[index].keys_project)

    def register_given(
        self,
        a: int,
        b: int,
        fine: VoxelCloud,
        model: icp.ReferenceModel,
        T_a: np.ndarray,
        T_init: np.ndarray,
        cov_start: np.ndarray,
        start: str = "given",
    ) -> PairwiseRegistration:
        """One pair outside the scan-by-scan flow (batch reprocessing, app/reprocess.py): scan b's voxels
        ``fine`` against reference a's ``model`` (pose ``T_a``) from the start ``T_init`` (a's frame) with
        its covariance ``cov_start`` (a's axes), by the same ICP and searches as a new scan's pairs
        (:meth:`_from_prior`); the two scans' noises must be in :attr:`noise`."""
        cfg, note = self.pair_config(coarse_config(self.config, fine, cov_start), a, b)
        res = self._from_prior(fine, model, np.asarray(T_init, float), cfg, cov_start, np.asarray(T_a, float))
        return PairwiseRegistration(a, b, res, start, cfg.noise_m, note)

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
            except Exception:  # no usable factor: the absolute covariances are used
                return {}
        return self.rel_covs.get(p, {})

    def start(
        self, a: int, T_prior: np.ndarray, prior_cov: np.ndarray, relative=None, net_rel: dict | None = None
    ) -> tuple[np.ndarray, np.ndarray, str]:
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
            if (
                p is not None
                and p in self.poses
                and T_pb is not None
                and C_pb is not None
                and (
                    a == p or (net_rel is not None and a in net_rel and a not in self.islands and p not in self.islands)
                )
            ):
                T_ap = inv(T_a) @ self.poses[p]
                C_ap = None if a == p else net_rel[a]
                return T_ap @ T_pb, composed_start_cov(C_ap, T_ap, C_pb, T_pb), "relative"
        T_init = inv(T_a) @ T_prior
        cov_a = self.pose_covs.get(a)
        cov_a_axes = None if cov_a is None else rotate_cov(cov_a, T_a[:3, :3].T)
        return T_init, relative_start_cov(rotate_cov(prior_cov, T_a[:3, :3].T), cov_a_axes, T_init), "absolute"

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
        lim = 0.5 * packable_extent_m(self.overlap_voxel)  # half the voxel keys' range: 262 km at 0.5 m cells
        if not np.all(np.isfinite(T_prior)) or np.max(np.abs(T_prior[:3, 3])) > lim:
            # a diverged or corrupt prior: no overlap can be found from it (and the voxel keys would
            # overflow); the scan is reported with the reason instead of taking the pipeline down
            out.reason = (
                f"prior unusable: position {np.round(T_prior[:3, 3], 1).tolist()} m is not finite or "
                f"beyond {lim / 1e3:.0f} km from the project origin (a diverged prealignment?)"
            )
            return out
        ranked = self._ranked_neighbours(fine, T_prior, prior_cov)
        out.candidates = [(i, frac) for i, _, frac in ranked]
        chosen = [i for i, _, frac in ranked if frac >= self.min_shared][: self.max_attempts]
        undetermined = self.global_search and prior_undetermined(prior_cov)
        if undetermined:
            # an overlap ranking from a prior that says nothing about x, y or yaw means nothing
            chosen, ranked = [], []
        if not chosen:
            if not self._global_fallback(index, ranked, T_prior, out, prior_cov):
                out.reason = (
                    "the prior does not determine x, y or yaw"
                    if undetermined
                    else f"no registered scan overlaps the prior position (best shared fraction "
                    f"{ranked[0][2]:.0%} < {self.min_shared:.0%})"
                    if ranked
                    else "no candidate neighbours"
                )
                if self.global_search:
                    out.reason += "; " + pairs_text(out.pairs)
                self._island(index, T_prior, prior_cov)
                return out
        else:
            starts = self._register_chosen(index, fine, chosen, T_prior, prior_cov, relative, out)
            self._spare_area_overlaps(out)
            if not out.accepted:
                self._prior_as_evidence(fine, out, starts)
            if not out.accepted:
                self._global_fallback(index, ranked, T_prior, out, prior_cov)
        self._place(index, T_prior, prior_cov, out)
        if out.accepted and index not in self.islands:
            self._retry_islands(index, out)
        return out

    def retry(self, index: int, T_prior: np.ndarray, prior_cov: np.ndarray, attempt: int = 2) -> RegistrationOutcome:
        """Register scan ``index`` again from a new prior: the crew's manual prealignment of a scan that
        failed, is placed by its prior only, or is doubtful (sent from the field display). As
        :meth:`register` from an absolute prior (a hand on a plan is not carried from a predecessor), against
        every reference but the scan itself; its earlier pose, island state and pose covariance are
        replaced by the outcome's. ``attempt``: the outcome's number (records.RegistrationOutcome).
        Raises ValueError for a scan this stage has no cloud of, or the datum (it defines the frame)."""
        if index not in self.voxels:
            raise ValueError(f"scan_{index:04d}: no reduced scan to register (it failed before registration)")
        if index in self.refs and len(self.refs) == 1:
            raise ValueError(f"scan_{index:04d} is the datum (the project frame): it is not registered")
        saved = (self.refs.pop(index, None), self.poses.pop(index, None), self.pose_covs.pop(index, None))
        was_island = index in self.islands
        self.islands.discard(index)
        self._retried = {(i, r) for i, r in self._retried if i != index}  # its island retries: from the new pose
        try:
            out = self.register(index, T_prior, prior_cov, None)
        except Exception:
            self._restore(index, saved, was_island)
            raise
        if index not in self.refs:  # no pose from the outcome (an unusable prior): as it was
            self._restore(index, saved, was_island)
        out.attempt = int(attempt)
        return out

    def _restore(self, index: int, saved: tuple, was_island: bool) -> None:
        ref, pose, cov = saved
        if ref is not None:
            self.refs[index] = ref
        if pose is not None:
            self.poses[index] = pose
        if cov is not None:
            self.pose_covs[index] = cov
        if was_island:
            self.islands.add(index)

    def _retry_islands(self, index: int, out: RegistrationOutcome) -> None:
        """The islands (scans placed by their prior only) re-tried against the new scan ``index`` just placed
        in the network: up to ``island_retries`` of them (the latest first) whose voxels placed by their
        prior, dilated by its uncertainty, share at least ``min_shared_fraction`` with the new scan's.  Each
        is the ICP of the island (source) against the new scan (reference) from the island's prior, with
        the reverse free-space test; every attempt goes to ``out.retries`` (an accepted one connects the
        island's component to the network at the next adjustment).  Each (island, reference) pair is tried
        once."""
        if self.island_retries <= 0:
            return
        n = 0
        for i in sorted(self.islands, reverse=True):
            if n >= self.island_retries:
                break
            if i == index or (i, index) in self._retried or i not in self.voxels:
                continue
            if any(p.a == i for p in out.accepted):
                continue  # the new scan registered to it already
            cov_i = self.pose_covs.get(i)
            if cov_i is None or prior_undetermined(cov_i):
                continue
            fine = self.voxels[i]
            shared = dict((k, frac) for k, _, frac in self._ranked_neighbours(fine, self.poses[i], cov_i))
            if shared.get(index, 0.0) < self.min_shared:
                continue
            self._retried.add((i, index))
            n += 1
            T_init, cov_rel, _ = self.start(index, self.poses[i], cov_i)
            cfg, note = self.pair_config(coarse_config(self.config, fine, cov_rel), index, i)
            model = self.refs[index].model
            res = icp.register_voxels(fine, model, T_init, cfg, prior_cov=cov_rel)
            res = self._reverse_check(fine, model, res, cfg, [])
            res.reasons = [f"island retry: scan_{i:04d} (placed by its prior) against scan_{index:04d}"] + list(
                res.reasons
            )
            out.retries.append(PairwiseRegistration(index, i, res, "island retry", cfg.noise_m, note))

    def _ranked_neighbours(self, fine: VoxelCloud, T_prior: np.ndarray, prior_cov: np.ndarray) -> list:
        """The references ranked by overlap with the new scan placed by its prior, its voxels dilated by
        the prior's uncertainty: [(scan, shared voxels, shared fraction)]."""
        keys0 = overlap.scan_keys(fine.centroids, T_prior, self.overlap_voxel, presample=0)
        n_dil = overlap.dilation_cells(fine.centroids, finite_cov(prior_cov), self.overlap_voxel)
        keys = overlap.dilate_keys(keys0, n_dil)
        # the shared fraction is that of the new scan's own voxels within the prior's reach of a
        # registered scan (not of the dilated set, which is up to 343 x larger)
        # the references near the scan's footprint (a scan being registered again is out of refs meanwhile)
        near = [i for i in self.footprints.near(keys) if i in self.refs]
        return overlap.candidate_neighbours(
            keys, {i: self.refs[i].keys_project for i in near}, k=len(self.refs), base_keys=keys0, dilation=n_dil
        )

    def _register_chosen(
        self,
        index: int,
        fine: VoxelCloud,
        chosen: list[int],
        T_prior: np.ndarray,
        prior_cov: np.ndarray,
        relative,
        out: RegistrationOutcome,
    ) -> dict:
        """The ICP from the prior (with its searches) against the chosen references in turn, each pair
        appended to ``out.pairs``: the best ``max_neighbours`` by overlap, further down the list only
        while fewer than ``min_accepted`` registrations were accepted (a second connection gives
        redundancy).  Returns each reference's start: {a: (T_init, its covariance, the ICP settings)}."""
        starts = {}
        net_rel = None
        if relative is not None and relative[0] is not None:
            net_rel = self._network_relative(int(relative[0]), [a for a in chosen if a != relative[0]])
        for a in chosen:
            n_acc = len(out.accepted)
            if n_acc >= self.max_neighbours or (len(out.pairs) >= self.max_neighbours and n_acc >= self.min_accepted):
                break
            T_init, cov_rel, kind = self.start(a, T_prior, prior_cov, relative, net_rel)
            # the coarse reach from the start's own uncertainty (against this reference)
            cfg, note = self.pair_config(coarse_config(self.config, fine, cov_rel), a, index)
            res = self._from_prior(fine, self.refs[a].model, T_init, cfg, cov_rel, self.poses[a])
            out.pairs.append(PairwiseRegistration(a, index, res, kind, cfg.noise_m, note))
            starts[a] = (T_init, cov_rel, cfg)
        return starts

    def _spare_area_overlaps(self, out: RegistrationOutcome) -> None:
        """A pair the ICP accepted although too few of the source's voxels found a target plane - its
        overlap passed by the surface area they stand for (core/icp/acceptance.py ``overlap_reason``) - is the
        weakest evidence a registration gives: it rests on the sparse far field of one scan.  It is what
        connects a corridor's setups at 50,000 rays, but where a registration whose overlap passes by voxel
        count connects the scan it adds little and can pull the network: two_rooms' scan_0001 -> scan_0005
        (5 % of the voxels, 0.75 mm off at 2.3 sigma) made data snooping remove a correct registration
        (scan_0003 -> scan_0005, |w| 3.19 -> 3.40), and scan_0000 -> scan_0002 (9 %, 0.46 mm off) alone
        still pushed it to 3.30.  So it is the fallback: rejected with that reason where the scan has a
        registration that passes by voxel count."""
        full = [p for p in out.accepted if p.result.overlap_fraction >= self.config.min_overlap]
        if not full:
            return
        for p in out.pairs:
            r = p.result
            if r.accepted and r.overlap_fraction < self.config.min_overlap:
                r.accepted, r.status = False, "rejected"
                r.reasons = [
                    f"not needed: its overlap passed only by area ({r.overlap_fraction:.0%} of the source voxels, "
                    f"{r.area_overlap_fraction:.0%} of the surface they stand for), and {len(full)} registration(s) "
                    "of this scan pass it by voxel count"
                ] + list(r.reasons)

    def _prior_as_evidence(self, fine: VoxelCloud, out: RegistrationOutcome, starts: dict) -> None:
        """The prior is evidence, not a veto.  Every pair rejected *by the prior's test* is re-run without
        the prior in the solution or as a veto (from its own result; the prior's chi-square still
        reported); where the ICP alone then accepts a well-determined pose (no weak direction; overlap,
        RMS, convergence, forward and reverse free space passed) it is a candidate.  Two candidates
        against different references (not islands) that put the new scan at the same project pose
        (:func:`~tls_registration.core.global_search.distinct_poses`) are kept, flagged with the event
        "prior inconsistent by ..." - two independent neighbours outweigh one prior.  A single candidate
        is not kept, and its reason says which of the two is doubtful."""
        cands = []
        for p in out.pairs:
            if p.result.accepted or p.a not in starts or p.a in self.islands:
                continue
            if not any(r.startswith("disagrees with the prior") for r in p.result.reasons):
                continue
            T_init, cov, cfg = starts[p.a]
            c2 = replace(cfg, prior_reject=False, prior_in_solution=False)
            model = self.refs[p.a].model
            r = icp.register_voxels(fine, model, p.result.T, c2, prior_cov=cov, T_prior=T_init)
            r = self._reverse_check(fine, model, r, cfg, [])
            if r.accepted and not r.weak_directions:
                cands.append((p, r))
        for k, (p2, r2) in enumerate(cands):
            for p1, r1 in cands[:k]:
                if p1.a == p2.a:
                    continue
                distinct, apart = distinct_poses(self._project(p1.a, r1), self._project(p2.a, r2), self.config)
                if distinct:
                    continue
                for p, r, other in ((p1, r1, p2), (p2, r2, p1)):
                    d = delta(r.T, starts[p.a][0])
                    r.status, r.accepted = "flagged", True
                    r.reasons = [
                        f"prior inconsistent by {np.linalg.norm(d[:3]) * 1e3:.0f} mm and "
                        f"{np.degrees(np.linalg.norm(d[3:])):.2f} deg (chi-square {r.prior_chi2 or float('nan'):.3g}): "
                        f"the ICP against scan_{p.a:04d} and scan_{other.a:04d} (independent neighbours) places the "
                        f"scan at the same pose ({apart}), each well determined and free-space consistent; the prior "
                        "is doubtful, the registration kept"
                    ] + [x for x in r.reasons if not x.startswith("disagrees with the prior")]
                    p.result = r
                return
        for p, r in cands:
            p.result.reasons = list(p.result.reasons) + [
                f"only the prior speaks against it: without the prior the ICP accepts this pose (overlap "
                f"{r.overlap_fraction:.0%}, RMS {r.rms_m * 1e3:.2f} mm, every direction determined), so the "
                "prior is the doubtful one - but no second neighbour confirms the pose, and one registration "
                "alone is not kept against it"
            ]

    def _project(self, a: int, r: icp.RegistrationResult) -> icp.RegistrationResult:
        """A result against reference a as the new scan's project pose (covariance in project axes)."""
        T_a = self.poses[a]
        return replace(r, T=T_a @ r.T, covariance=rotate_cov(r.covariance, T_a[:3, :3]))

    def _place(self, index: int, T_prior: np.ndarray, prior_cov: np.ndarray, out: RegistrationOutcome) -> None:
        """The new scan's pose from the best accepted pair (an island when all its partners are), or
        an island placed by its prior when none was accepted."""
        acc = out.accepted
        if acc:
            # the pose estimate comes from the best anchored neighbour (an island's pose is only a prior)
            anchored = [p for p in acc if p.a not in self.islands] or acc
            best = min(anchored, key=lambda p: np.trace(p.result.covariance[:3, :3]))
            out.T_project_scan = self.poses[best.a] @ best.result.T
            self.set_pose(index, out.T_project_scan)  # usable for the next scan before the adjustment
            if all(p.a in self.islands for p in acc):
                self.islands.add(index)
        else:
            out.reason = "no registration accepted: " + pairs_text(out.pairs)
            self._island(index, T_prior, prior_cov)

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
