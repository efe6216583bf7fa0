"""The registration stage: each new scan against the already-registered scans (the guide's 5.4 and
5.3.1); see the package docstring for the steps."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import icp, overlap
from ..noise import NoiseConfig, ScanNoise, configured_note, estimate_noise, pair_noise
from ..transforms import inv, rotate_cov
from ..voxels import VoxelCloud, packable_extent_m
from .checks import prior_undetermined, reverse_check
from .config import NetworkConfig, icp_config
from .records import PairwiseRegistration, RegistrationOutcome, pairs_text
from .search import PriorSearch
from .start import coarse_config, composed_start_cov, finite_cov, relative_start_cov


@dataclass
class _Ref:
    """A registered scan as a reference: its ICP target model and its coarse voxel keys placed in the
    project frame (for the overlap with a new scan's prior)."""

    model: icp.ReferenceModel
    keys_project: np.ndarray


class RegistrationStage(PriorSearch):
    """Registers each new scan against the registered ones (the references) from its prior; keeps the
    references' poses (updated after each block adjustment), their pose covariances and the network's
    relative covariances that the ICP's start needs."""

    # the searches call the reverse free-space test through the stage (one place to replace it)
    _reverse_check = staticmethod(reverse_check)

    def __init__(self, params: dict | None = None, voxel_size: float = 0.05):
        params = params or {}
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
        # the 1-D search along a weakly determined translation direction within the prior
        self.axial_search = net.axial_search
        self.axial_step_m = net.axial_step_m
        self.axial_ratio = net.axial_max_peak_ratio
        self.axial_max_offsets = net.axial_max_offsets
        self.global_neighbours = net.global_neighbours
        self.global_params = net.global_search_params
        self.refs: dict[int, _Ref] = {}
        self.voxels: dict[int, VoxelCloud] = {}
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

    # ------------------------------------------------------------ the registered scans
    def add_scan(self, index: int, fine: VoxelCloud, noise: ScanNoise | None = None):
        """A new (reduced) scan; it becomes a reference once it has a pose (:meth:`set_pose`). ``noise``:
        its measured noise (the ingest stage's); None: measured here from the same voxels."""
        self.voxels[index] = fine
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
        fine = self.voxels[index]
        if index not in self.refs:
            model = icp.ReferenceModel.from_voxels(fine, config=self.config)
            self.refs[index] = _Ref(model, np.empty(0, np.int64))
        self.refs[index].keys_project = overlap.scan_keys(
            fine.centroids, self.poses[index], self.overlap_voxel, presample=0
        )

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
            self._register_chosen(index, fine, chosen, T_prior, prior_cov, relative, out)
            if not out.accepted:
                self._global_fallback(index, ranked, T_prior, out, prior_cov)
        self._place(index, T_prior, prior_cov, out)
        return out

    def _ranked_neighbours(self, fine: VoxelCloud, T_prior: np.ndarray, prior_cov: np.ndarray) -> list:
        """The references ranked by overlap with the new scan placed by its prior, its voxels dilated by
        the prior's uncertainty: [(scan, shared voxels, shared fraction)]."""
        keys0 = overlap.scan_keys(fine.centroids, T_prior, self.overlap_voxel, presample=0)
        n_dil = overlap.dilation_cells(fine.centroids, finite_cov(prior_cov), self.overlap_voxel)
        keys = overlap.dilate_keys(keys0, n_dil)
        # the shared fraction is that of the new scan's own voxels within the prior's reach of a
        # registered scan (not of the dilated set, which is up to 343 x larger)
        return overlap.candidate_neighbours(
            keys, {i: r.keys_project for i, r in self.refs.items()}, k=len(self.refs), base_keys=keys0, dilation=n_dil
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
    ) -> None:
        """The ICP from the prior (with its searches) against the chosen references in turn, each pair
        appended to ``out.pairs``: the best ``max_neighbours`` by overlap, further down the list only
        while fewer than ``min_accepted`` registrations were accepted (a second connection gives
        redundancy)."""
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
