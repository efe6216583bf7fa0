"""The parameters ``outputs.*``: how the network outputs go out (full snapshots, change tolerances).

Read by the network outputs (io/outputs.py ``NetworkOutputs``) and by the stages that take the adjusted
poses back (core/feedback.py ``PoseUpdates.from_params``): one tolerance for the sender and the receivers.
"""

from __future__ import annotations


class OutputPolicy:
    """How often the network outputs go out in full (parameters ``outputs.*``).

    * ``snapshot_every`` (10): every N-th network update (and the last one: at the end of the bag
      offline, ``idle_flush_s`` after the last update in the graph) is a full snapshot: /tls/map and
      /tls/poses (only then), every scan pose, DELETEALL + every marker, the whole status array. The
      updates in between publish only what changed. 1 = every update in full (the behaviour before).
    * ``pose_tolerance_m`` / ``pose_tolerance_rad`` (0.1 mm, 5 urad): a pose goes out on
      /tls/scan_poses when it is new or moved by more than this since it last went out (the receivers
      pass on exactly these: core.feedback.PoseUpdates.from_params, the same parameters, which the
      offline Session uses too), or when
    * ``sigma_tolerance`` (0.05): its stationing accuracy (3D position sigma) changed by more than this
      fraction since (the field display's error ellipse).
    * ``marker_tolerance_m`` (0.001): a scan's marker is re-sent when it moved by more than this, or its
      colour or label changed; a registration's line when one of its ends moved or its colour changed.
    * ``idle_flush_s`` (1.0, block_adjuster only): the full snapshot after this long without an update
      when the last update was not full (the trailing edge of the throttle).
    """

    def __init__(self, params: dict | None = None):
        p = dict((params or {}).get("outputs", {}) or {})
        self.snapshot_every = max(1, int(p.get("snapshot_every", 10)))
        self.pose_tol_m = float(p.get("pose_tolerance_m", 1e-4))
        self.pose_tol_rad = float(p.get("pose_tolerance_rad", 5e-6))
        self.sigma_tol = float(p.get("sigma_tolerance", 0.05))
        self.marker_tol_m = float(p.get("marker_tolerance_m", 0.001))
        self.idle_flush_s = float(p.get("idle_flush_s", 1.0))
