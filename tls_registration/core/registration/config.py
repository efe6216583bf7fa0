"""The registration stage's configuration: the ICP at the reduction voxel (params section ``icp``) and
the choice of neighbours with the fallback searches (params section ``network``), for
core/registration/stage.py ``RegistrationStage``.

The ICP follows the reduction voxel (core/config.py ``voxel_size_of``, or the voxel ``scene_preset:
auto`` chose from the first scan): its lengths are those of ``icp.preset`` when the section names one,
else scaled with the reduction voxel (core/icp/config.py ``ICPConfig.at_voxel``: the Table 2 preset's
own for a Table 2 voxel), and ``icp.voxel_size`` defaults to the reduction voxel. So ``scene_preset:
urban_outdoor`` alone gives 25 cm voxels with the correspondence distances scaled to them, and an auto
voxel of 20 cm four times the small interior's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..config import FRACTION, NON_NEGATIVE, POSITIVE, load_section, section_dict
from ..global_search import GlobalSearchConfig
from ..icp import ICPConfig

__all__ = ["NETWORK_VOXEL_LENGTHS", "NetworkConfig", "icp_config"]

#: the network's lengths that follow the ICP voxel when left None (:meth:`NetworkConfig.at_voxel`)
NETWORK_VOXEL_LENGTHS = ("overlap_voxel_m", "prior_restart_step_m", "axial_step_m")


def icp_config(icp_params: dict | None, voxel_size: float) -> ICPConfig:
    """The ICP configuration of the params section ``icp`` at the reduction voxel ``voxel_size`` (see
    the module docstring): the preset's lengths, every key of the section over them."""
    d = section_dict(icp_params, "icp")
    d.setdefault("voxel_size", voxel_size)
    return ICPConfig.from_dict(d, base=ICPConfig.at_voxel(voxel_size))


@dataclass
class NetworkConfig:
    """Params section ``network``: which registered scans a new scan is registered against and the
    searches when the ICP from the prior fails (core/registration/stage.py ``RegistrationStage``).

    max_neighbours: accepted registrations wanted per scan; max_attempts: candidates tried (ranked by the
        voxels they share with the new scan placed by its prior, at least ``min_shared_fraction``);
        min_accepted: accepted registrations that are enough once ``max_neighbours`` candidates were tried.
    overlap_voxel_m: cell of that overlap test (None: ``max(0.5, 10 x the ICP voxel)``).
    global_search: no pair accepted from the prior, or a prior undetermined in x, y or yaw: the levelled
        search without a start (core/global_search.py, ``global_search_params``) against the best
        ``global_neighbours`` candidates.
    prior_restarts, prior_restart_sigmas, prior_restart_step_m: restarts from starts offset within the
        prior after a rejected ICP (step None: ``max(0.25, 5 x the ICP voxel)``).
    axial_search, axial_step_m, axial_max_peak_ratio, axial_max_offsets: the 1-D search along a weakly
        determined translation direction within the prior (step None: half the ICP voxel).
    prior_confirm_chi2: the prior is evidence, not a veto: a result of the ICP from the prior that
        fails only the prior's chi-square test (``icp.prior_chi2``, p = 0.999), but stays below this
        bound (default: 6 dof, p = 1 - 1e-9), determines every direction and is reached again by the ICP
        without the prior from the prior and from a start ``prior_restart_sigmas`` sigmas off it (no run accepted
        elsewhere), is kept (flagged: "prior inconsistent by ..."); 0: off. A 200-setup chain met a prior
        4.8 sigma off once, and its correct registration, rejected, broke the chain.
    basin_check: a result of the ICP from the prior with a weakly determined rotation is run again from the
        same start by the fine ICP alone (core/registration/basin_check.py); when both runs are accepted at
        distinct poses the better fit is kept, flagged, its covariance widened to cover the other (a coarse
        stage that walked into another basin: 8.4 deg off at a stated 0.43 deg in the scanner-profile bench).
    island_retries: after a new scan is registered into the network, up to this many scans placed by
        their prior only (islands) that overlap it are registered against it (0: off) - a component cut
        off by one broken link joins again as the crew scans on.
    """

    max_neighbours: int = field(default=3, metadata={"min": 1})
    max_attempts: int = field(default=6, metadata={"min": 1})
    min_accepted: int = field(default=2, metadata={"min": 1})
    overlap_voxel_m: float | None = field(default=None, metadata=POSITIVE)
    min_shared_fraction: float = field(default=0.05, metadata=FRACTION)
    global_search: bool = True
    prior_restarts: int = field(default=6, metadata=NON_NEGATIVE)
    prior_restart_sigmas: float = field(default=2.0, metadata=POSITIVE)
    prior_restart_step_m: float | None = field(default=None, metadata=POSITIVE)
    axial_search: bool = True
    axial_step_m: float | None = field(default=None, metadata=POSITIVE)
    axial_max_peak_ratio: float = field(default=0.5, metadata=NON_NEGATIVE)
    axial_max_offsets: int = field(default=400, metadata={"min": 1})
    global_neighbours: int = field(default=2, metadata={"min": 1})
    prior_confirm_chi2: float = field(default=53.34, metadata=NON_NEGATIVE)
    basin_check: bool = True
    island_retries: int = field(default=2, metadata=NON_NEGATIVE)
    global_search_params: GlobalSearchConfig = field(default_factory=GlobalSearchConfig)

    @classmethod
    def from_dict(cls, d: dict | None) -> NetworkConfig:
        return load_section(cls, d, "network")

    def at_voxel(self, voxel_size: float) -> NetworkConfig:
        """The lengths left None filled in from the ICP voxel."""
        return replace(
            self,
            overlap_voxel_m=self.overlap_voxel_m if self.overlap_voxel_m is not None else max(0.5, 10 * voxel_size),
            prior_restart_step_m=(
                self.prior_restart_step_m if self.prior_restart_step_m is not None else max(0.25, 5 * voxel_size)
            ),
            axial_step_m=self.axial_step_m if self.axial_step_m is not None else 0.5 * voxel_size,
        )
