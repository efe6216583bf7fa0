"""A whole params dict as one checked object: :class:`Settings`.

Every section is a dataclass read by core/config.py ``load_section`` (unknown keys refused with the
valid ones listed, types and ranges checked); the top-level keys fall into groups, each a dataclass of
the concept it configures:

=================  ==========================================================================
``scene``          ``scene_preset``, ``voxel_size``: the reduction voxel (core/config.py)
``map``            ``map_voxel_size``, ``map_move_fraction`` (core/merged_map.py)
``ingest``         ``max_points``, ``min_voxels``, ``keep_points``, ``max_coordinate_m`` (core/ingest.py)
``nodes``          the graph nodes' own keys (:class:`NodeConfig`)
=================  ==========================================================================

and the sections ``outputs`` (core/output_policy.py :class:`OutputPolicy`), ``filters``, ``targets``,
``icp``, ``noise``,
``prealignment``, ``network``, ``adjustment``, ``control_points`` and ``site``. A top-level key in no
group that names no section is refused as well. The voxel size is resolved once (core/config.py
``voxel_size_of``); the ICP
(core/registration/config.py ``icp_config``), the map voxel and the registration stage's lengths follow
it. :meth:`Settings.to_params` gives the effective configuration with every default, which
:meth:`Settings.dump` writes as a params file that reads back to the same settings.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

from .config import (
    NON_NEGATIVE,
    POSITIVE,
    SceneConfig,
    check_keys,
    load_keys,
    section_dict,
    site_reference_of,
)
from .control_points import ControlPointConfig
from .filters import FilterConfig
from .icp import ICPConfig
from .icp.config import VOXEL_LENGTHS
from .ingest import IngestConfig
from .merged_map import MapConfig
from .network import AdjustmentConfig
from .noise import NoiseConfig
from .output_policy import OutputPolicy
from .prealignment import PrealignmentConfig
from .registration.config import NETWORK_VOXEL_LENGTHS, NetworkConfig, icp_config
from .sensors import SiteReference
from .targets import TargetConfig

__all__ = ["NodeConfig", "Settings", "ROS_PARAMETERS", "check_params"]

#: parameters every ROS node declares itself: a params file may set them; the core does not read them
ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")


@dataclass
class NodeConfig:
    """The graph nodes' own top-level keys (the offline command does not read them; one params file
    serves both).

    wait_for_previous_s: how long the prealignment and ICP nodes wait for the previous scan's adjusted
        pose before going on without it; wait_for_relative_s: how long the ICP node waits for a prior's
        relative form. adjust_period_s: the block adjuster's timer; output_dir: its result files ('' none).
    chunk_timeout_s: a chunked scan whose chunks stop arriving this long fails (scan_ingest).
    watch_dir ('' none), watch_frame_id, watch_prior_sigma_xyz_m, watch_prior_sigma_rpy_deg,
        watch_settle_s, watch_existing, watch_period_s: the scan_ingest node's watched folder.
    rejoin_wait_s: how long a node that starts (or is restarted) first takes in what the running graph
        kept latched (poses, registrations, statuses; docs/ARCHITECTURE.md "Supervision") before it acts.
    still_wait_s: how long the prealignment node waits, after a scan came in, for the IMU to show the
        motion after it (the end of its still window, as the offline command takes it) before the newest
        sample ends the window; sensor_silence_s: no IMU sample for this long ends that wait at once (the
        end of the data). sensor_history: the graph's recording (`run` sets it to its session.mcap when it
        records): a prealignment node restarted into the running graph takes the sensor samples it missed
        from it ('' none: its next priors are made from what it receives after the restart), and a restarted
        scan_ingest node the project voxel (``scene_preset: auto``) when no live record names it; history_wait_s:
        how long it waits for that recording to reach the samples it received itself (the recorder is behind).
    """

    wait_for_previous_s: float = field(default=30.0, metadata=NON_NEGATIVE)
    wait_for_relative_s: float = field(default=5.0, metadata=NON_NEGATIVE)
    adjust_period_s: float = field(default=0.5, metadata=POSITIVE)
    output_dir: str = ""
    chunk_timeout_s: float = field(default=10.0, metadata=POSITIVE)
    watch_dir: str = ""
    watch_frame_id: str = "scanner"
    watch_prior_sigma_xyz_m: tuple[float, float, float] = field(default=(0.1, 0.1, 0.1), metadata=POSITIVE)
    watch_prior_sigma_rpy_deg: tuple[float, float, float] = field(default=(1.0, 1.0, 5.0), metadata=POSITIVE)
    watch_settle_s: float = field(default=2.0, metadata=NON_NEGATIVE)
    watch_existing: bool = True
    watch_period_s: float = field(default=0.5, metadata=POSITIVE)
    rejoin_wait_s: float = field(default=2.0, metadata=NON_NEGATIVE)
    still_wait_s: float = field(default=30.0, metadata=NON_NEGATIVE)
    sensor_silence_s: float = field(default=2.0, metadata=POSITIVE)
    sensor_history: str = ""
    history_wait_s: float = field(default=5.0, metadata=NON_NEGATIVE)


#: the groups of top-level keys (fields of :class:`Settings`), each a dataclass
TOP_LEVEL = {"scene": SceneConfig, "map": MapConfig, "ingest": IngestConfig, "nodes": NodeConfig}


@dataclass
class Settings:
    """Every parameter, checked, with the voxel size and the lengths that follow it resolved."""

    scene: SceneConfig
    map: MapConfig
    ingest: IngestConfig
    nodes: NodeConfig
    outputs: OutputPolicy
    filters: FilterConfig
    targets: TargetConfig
    icp: ICPConfig
    noise: NoiseConfig
    prealignment: PrealignmentConfig
    network: NetworkConfig
    adjustment: AdjustmentConfig
    control_points: ControlPointConfig
    site: SiteReference | None = None
    # scene_preset auto: the keys (section, name) left to follow the voxel the first scan chooses (the ICP's
    # voxel and lengths, the network's voxel lengths, the map voxel): None in to_params, so that a dumped
    # configuration still follows the voxel and does not pin the provisional one
    follows_voxel: tuple[tuple[str, str], ...] = field(default=(), compare=False)

    @property
    def voxel_size(self) -> float:
        return self.scene.voxel

    @classmethod
    def section_names(cls) -> list[str]:
        return [f.name for f in fields(cls) if f.name not in TOP_LEVEL and f.name != "follows_voxel"]

    @classmethod
    def from_params(cls, params: dict | None) -> Settings:
        """The settings of a nested params dict (io/params.py ``load_params``, or a node's parameters);
        any key that is not a parameter, any value of the wrong type or out of range is a ConfigError."""
        params = section_dict(params, "")
        top = [f.name for group in TOP_LEVEL.values() for f in fields(group)]
        check_keys(params, [*top, *cls.section_names(), *ROS_PARAMETERS], "")
        scene = load_keys(SceneConfig, params)
        voxel = scene.voxel
        icp = icp_config(params.get("icp"), voxel)
        follows: list[tuple[str, str]] = []
        if scene.auto:
            given_icp, given_net = (
                section_dict(params.get("icp"), "icp"),
                section_dict(params.get("network"), "network"),
            )
            follows += [("icp", k) for k in ("voxel_size", *VOXEL_LENGTHS) if k not in given_icp]
            follows += [("network", k) for k in NETWORK_VOXEL_LENGTHS if k not in given_net]
            follows += [("", "map_voxel_size")] if "map_voxel_size" not in params else []
        return cls(
            scene=scene if scene.auto else replace(scene, voxel_size=voxel),
            map=load_keys(MapConfig, params).at_voxel(voxel),
            ingest=load_keys(IngestConfig, params),
            nodes=load_keys(NodeConfig, params),
            outputs=OutputPolicy.from_dict(params.get("outputs")),
            filters=FilterConfig.from_dict(params.get("filters")),
            targets=TargetConfig.from_dict(params.get("targets")),
            icp=icp,
            noise=NoiseConfig.from_dict(params.get("noise")),
            prealignment=PrealignmentConfig.from_dict(params.get("prealignment")),
            network=NetworkConfig.from_dict(params.get("network")).at_voxel(icp.voxel_size),
            adjustment=AdjustmentConfig.from_dict(params.get("adjustment")),
            control_points=ControlPointConfig.from_dict(params.get("control_points")),
            site=site_reference_of(params),
            follows_voxel=tuple(follows),
        )

    def to_params(self) -> dict:
        """The effective configuration as a nested params dict: every key with its value (the top-level
        keys first, then the sections; no ``site`` without a site reference)."""
        out: dict = {}
        for name in TOP_LEVEL:
            out.update(asdict(getattr(self, name)))
        for name in self.section_names():
            value = getattr(self, name)
            if value is not None:
                out[name] = asdict(value)
        for section, key in self.follows_voxel:
            (out[section] if section else out)[key] = None
        return out


def check_params(params: dict) -> dict:
    """``params`` itself, once :meth:`Settings.from_params` found every key and value valid."""
    Settings.from_params(params)
    return params
