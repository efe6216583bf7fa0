"""The parameters ``outputs.*``: how the network outputs go out (full snapshots, change tolerances).

Read by the network outputs (io/outputs.py ``NetworkOutputs``) and by the stages that take the adjusted
poses back (core/feedback.py ``PoseUpdates.from_params``): one tolerance for the sender and the receivers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .config import NON_NEGATIVE, load_section

__all__ = ["OutputPolicy"]


@dataclass
class OutputPolicy:
    """Params section ``outputs``: how often the network outputs go out in full, and what counts as changed.

    * ``snapshot_every``: every N-th network update (and the last one: at the end of the bag offline,
      ``idle_flush_s`` after the last update in the graph) is a full snapshot: /tls/map and /tls/poses
      (only then), every scan pose, DELETEALL + every marker, the whole status array. The updates in
      between publish only what changed. 1 = every update in full.
    * ``pose_tolerance_m`` / ``pose_tolerance_rad``: a pose goes out on /tls/scan_poses when it is new or
      moved by more than this since it last went out (the receivers pass on exactly these:
      core.feedback.PoseUpdates.from_params, which the offline Session uses too), or when
    * ``sigma_tolerance``: its stationing accuracy (3D position sigma) changed by more than this fraction
      since (the field display's error ellipse).
    * ``marker_tolerance_m``: a scan's marker is re-sent when it moved by more than this, or its colour or
      label changed; a registration's line when one of its ends moved or its colour changed.
    * ``idle_flush_s`` (block_adjuster only): the full snapshot after this long without an update when the
      last update was not full (the trailing edge of the throttle).
    """

    snapshot_every: int = field(default=10, metadata={"min": 1})
    pose_tolerance_m: float = field(default=1e-4, metadata=NON_NEGATIVE)
    pose_tolerance_rad: float = field(default=5e-6, metadata=NON_NEGATIVE)
    sigma_tolerance: float = field(default=0.05, metadata=NON_NEGATIVE)
    marker_tolerance_m: float = field(default=0.001, metadata=NON_NEGATIVE)
    idle_flush_s: float = field(default=1.0, metadata=NON_NEGATIVE)

    @classmethod
    def from_dict(cls, d: dict | None) -> OutputPolicy:
        return load_section(cls, d, "outputs")

    @classmethod
    def from_params(cls, params: dict | None) -> OutputPolicy:
        """The ``outputs`` section of a nested params dict."""
        return cls.from_dict((params or {}).get("outputs"))
