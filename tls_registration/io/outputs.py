"""The network outputs of the contract, built from a :class:`~tls_registration.core.network.NetworkState`.

Shared by the block_adjuster node and the offline command, so both publish/record the same messages:
``/tls/scan_poses`` (one nav_msgs/Odometry per registered scan, covariance = stationing accuracy),
``/tls/poses`` (PoseArray), ``/tf_static`` (tf2_msgs/TFMessage, project -> scan_NNNN), ``/tls/map``
(merged reduced map in ``project``), ``/tls/network/markers``
(scan positions coloured by stationing accuracy, registrations coloured by partial redundancy) and
``/tls/network/status`` (a status with reason for every scan and every registration).

:class:`NetworkOutputs` publishes them incrementally: after each network update only what changed
(moved poses, changed markers and statuses), every ``outputs.snapshot_every``-th update and the last
one in full (with /tls/map, /tls/poses and /tf_static, which only go out then). See core/output_policy.py
``OutputPolicy``.
"""

from __future__ import annotations

import numpy as np

from ..core.feedback import PoseUpdates
from ..core.merged_map import MergedMap
from ..core.output_policy import OutputPolicy
from ..core.scan import PLACED, SNAPSHOT_RECORD, scan_id, status_record
from . import messages as M

# colours (r, g, b, a)
GREEN, YELLOW, ORANGE, RED, GREY, BLUE = (
    (0.1, 0.75, 0.2, 1),
    (0.95, 0.8, 0.1, 1),
    (1.0, 0.5, 0.0, 1),
    (0.9, 0.1, 0.1, 1),
    (0.6, 0.6, 0.6, 1),
    (0.2, 0.4, 1.0, 1),
)


def redundancy_colour(r: float | None):
    """Partial redundancy of a registration (mean over its 6 components): >= 0.3 controlled (green),
    0.1-0.3 weakly controlled (yellow), < 0.1 uncontrolled (red)."""
    if r is None or not np.isfinite(r):
        return GREY
    return GREEN if r >= 0.3 else (YELLOW if r >= 0.1 else RED)


def accuracy_colour(sigma_mm: float | None, limit_mm: float):
    if sigma_mm is None or not np.isfinite(sigma_mm):
        return GREY
    return GREEN if sigma_mm <= 0.5 * limit_mm else (YELLOW if sigma_mm <= limit_mm else RED)


def tf_static(state, stamp_ns: int):
    """/tf_static: project -> scan_NNNN for every placed scan, the adjusted poses (a static broadcaster's
    message: the full set each time, the latest replaces the earlier ones of this publisher)."""
    return M.tf_message(
        [
            M.transform_stamped(stamp_ns, "project", s.id, s.T)
            for s in state.scans
            if s.T is not None and s.status in PLACED
        ]
    )


def pose_array(state, stamp_ns: int):
    return M.pose_array(stamp_ns, "project", [s.T for s in state.scans if s.T is not None and s.status in PLACED])


def merged_map(state, voxels: dict, voxel_size: float, stamp_ns: int, max_points: int = 2_000_000):
    """Merged reduced map in ``project`` built from scratch: every registered scan's voxel centroids,
    re-reduced (the offline command and the block_adjuster keep it incrementally: core/merged_map.py)."""
    m = MergedMap.rebuilt(state, voxels, voxel_size)
    return map_cloud(m.centroids, m.counts, stamp_ns, max_points)


def map_cloud(centroids: np.ndarray, counts: np.ndarray, stamp_ns: int, max_points: int = 2_000_000):
    """The /tls/map message: map voxel centroids with their point counts; above ``max_points`` an evenly
    spaced subset (counts of the same voxels)."""
    c, n = np.asarray(centroids, float).reshape(-1, 3), np.asarray(counts)
    if len(c) > max_points:
        j = np.linspace(0, len(c) - 1, max_points).astype(int)
        c, n = c[j], n[j]
    return M.pointcloud(stamp_ns, "project", c, {"count": n.astype(np.uint32)})


# ---------------------------------------------------------------- what changed since the last update
#: Marker actions (visualization_msgs/Marker)
ADD, DELETE, DELETEALL = 0, 2, 3


def _scan_colour(s, limit_mm: float):
    if s.status == "failed":
        return RED
    if s.status == "flagged":
        return ORANGE
    return accuracy_colour(s.sigma_position_mm, limit_mm)


def _scan_values(s) -> dict:
    vals = {"index": s.index}
    if getattr(s, "placed_by", ""):
        vals["placed_by"] = s.placed_by
    if s.sigma_position_mm is not None:
        vals["stationing_sigma_position_mm"] = f"{s.sigma_position_mm:.3f}"
        vals["stationing_sigma_orientation_mgon"] = f"{s.sigma_orientation_mgon:.3f}"
    return vals


def _reg_values(r) -> dict:
    return {"a": scan_id(r.a), "b": scan_id(r.b), **r.values}


def _global_record(g: dict, stamp_ns: int):
    return status_record(
        "network global test",
        "registered" if g.get("passed") else "flagged",
        g.get("text", ""),
        "block_adjuster",
        stamp_ns,
        {k: v for k, v in g.items() if k != "text"},
    )


class NetworkOutputs:
    """The network outputs after each update, each topic carrying what changed (a ROS engineer's
    incremental publishing), a full snapshot every ``policy.snapshot_every``-th update.

    Per update (``build``): /tls/scan_poses for the scans whose pose is new or moved beyond the tolerance
    (or whose stationing sigma changed), /tls/network/markers with ADD for the scan and registration
    markers that changed and DELETE for those gone (one marker per scan in ``scan_positions`` /
    ``scan_labels`` and one per registration in ``registrations``, id = scan index / registration
    number), /tls/network/status opened by a 'network snapshot' record (delta) and the records whose
    status or reason changed. A full update publishes everything (markers after a DELETEALL) plus
    /tls/poses; the caller adds /tls/map. Deciding what changed is a comparison per scan and
    registration of a few numbers and strings; the messages are built only for what changed.
    """

    def __init__(self, policy: OutputPolicy | None = None, limit_mm: float = 10.0):
        self.policy = policy or OutputPolicy()
        self.limit_mm = float(limit_mm)
        self.moved = PoseUpdates(self.policy.pose_tolerance_m, self.policy.pose_tolerance_rad)
        self.sigma: dict[int, float | None] = {}  # stationing sigma last sent with the pose
        self.scan_sig: dict[int, tuple] = {}  # scan -> (status, reason) last sent
        self.reg_sig: dict[int, tuple] = {}
        self.global_sig: tuple | None = None
        self.scan_mk: dict[int, tuple] = {}  # scan -> (x, y, z, colour, label) last drawn
        self.reg_mk: dict[int, tuple] = {}
        self.updates = 0
        self.pending = False  # an update since the last full one (the trailing snapshot is due)
        self.last_stamp_ns = 0
        self.last = {"full": False, "scan_poses": 0, "markers": 0, "status": 0}

    def full_due(self) -> bool:
        """Whether the next update is a full one."""
        return self.updates % self.policy.snapshot_every == 0

    def build(self, state, stamp_ns: int, full: bool | None = None) -> list[tuple[str, str, object]]:
        """(topic, msgtype, message) of this update; ``full`` None: every ``snapshot_every``-th."""
        full = self.full_due() if full is None else bool(full)
        self.updates += 1
        self.pending = not full
        self.last_stamp_ns = int(stamp_ns)
        poses = self._scan_poses(state, full)
        out = [("/tls/scan_poses", M.ODOMETRY, m) for m in poses]
        if full:
            out.append(("/tls/poses", M.POSE_ARRAY, pose_array(state, stamp_ns)))
            out.append(("/tf_static", M.TF_MESSAGE, tf_static(state, stamp_ns)))
        mk = self._markers(state, stamp_ns, full)
        if mk is not None:
            out.append(("/tls/network/markers", M.MARKER_ARRAY, mk))
        st, n_rec = self._status(state, stamp_ns, full)
        out.append(("/tls/network/status", M.DIAGNOSTIC_ARRAY, st))
        self.last = {
            "full": full,
            "scan_poses": len(poses),
            "markers": 0 if mk is None else len(mk.markers),
            "status": n_rec,
        }
        return out

    # ------------------------------------------------------------ per topic
    def _scan_poses(self, state, full: bool) -> list:
        out = []
        tol = self.policy.sigma_tolerance
        for s in state.scans:
            # a scan placed by its prior has no adjusted pose to publish (the stages would take it for one)
            if s.T is None or s.status not in PLACED or getattr(s, "placed_by", "") == "prior":
                if s.index in self.sigma:  # no longer placed: a pose it gets again is new
                    del self.sigma[s.index]
                    self.moved.detached(s.index)
                continue
            moved = self.moved.changed(s.index, s.T)
            sig, old = s.sigma_position_mm, self.sigma.get(s.index, -1.0)
            sig_changed = (sig is None) != (old is None) or (
                sig is not None and old is not None and abs(sig - old) > tol * max(abs(old), 1e-9)
            )
            if moved or sig_changed or full:
                self.sigma[s.index] = sig
                out.append(M.odometry(s.stamp_ns, "project", s.id, s.T, s.covariance))
        return out

    def _markers(self, state, stamp_ns: int, full: bool):
        q = self.policy.marker_tolerance_m
        out = []
        if full:
            out.append(M.marker(stamp_ns, "project", "", 0, 0, action=DELETEALL))
            self.scan_mk, self.reg_mk = {}, {}
        by_index = {s.index: s for s in state.scans}
        seen = set()
        for s in state.scans:
            if s.T is None:
                continue
            seen.add(s.index)
            p = s.T[:3, 3]
            label = s.id + ("" if s.sigma_position_mm is None else f"  {s.sigma_position_mm:.1f} mm")
            col = _scan_colour(s, self.limit_mm)
            old = self.scan_mk.get(s.index)
            if old is not None and old[1] == col and old[2] == label and float(np.max(np.abs(old[0] - p))) <= q:
                continue
            self.scan_mk[s.index] = (p.copy(), col, label)
            pose = np.eye(4)
            pose[:3, 3] = p
            out.append(
                M.marker(stamp_ns, "project", "scan_positions", s.index, 2, pose=pose, scale=(0.3, 0.3, 0.3), rgba=col)
            )
            pose = pose.copy()
            pose[2, 3] += 0.5
            out.append(
                M.marker(
                    stamp_ns,
                    "project",
                    "scan_labels",
                    s.index,
                    9,
                    pose=pose,
                    scale=(0, 0, 0.25),
                    rgba=(1, 1, 1, 1),
                    text=label,
                )
            )
        for i in [i for i in self.scan_mk if i not in seen]:
            del self.scan_mk[i]
            out += [
                M.marker(stamp_ns, "project", ns, i, 2 if ns == "scan_positions" else 9, action=DELETE)
                for ns in ("scan_positions", "scan_labels")
            ]
        drawn = set()
        for k, r in enumerate(state.registrations):
            a, b = by_index.get(r.a), by_index.get(r.b)
            if a is None or b is None or a.T is None or b.T is None or r.status == "rejected":
                continue
            drawn.add(k)
            c = RED if r.status == "removed" else redundancy_colour(r.redundancy_mean)
            pa, pb = a.T[:3, 3], b.T[:3, 3]
            old = self.reg_mk.get(k)
            if (
                old is not None
                and old[2] == c
                and float(np.max(np.abs(old[0] - pa))) <= q
                and float(np.max(np.abs(old[1] - pb))) <= q
            ):
                continue
            self.reg_mk[k] = (pa.copy(), pb.copy(), c)
            out.append(
                M.marker(stamp_ns, "project", "registrations", k, 5, points=[pa, pb], colors=[c, c], scale=(0.05, 0, 0))
            )
        for k in [k for k in self.reg_mk if k not in drawn]:
            del self.reg_mk[k]
            out.append(M.marker(stamp_ns, "project", "registrations", k, 5, action=DELETE))
        return M.marker_array(out) if out else None

    def _status(self, state, stamp_ns: int, full: bool):
        recs = []
        n_s = n_r = 0
        for s in state.scans:
            sig = (s.status, s.reason)
            if full or self.scan_sig.get(s.index) != sig:
                self.scan_sig[s.index] = sig
                recs.append(status_record(s.id, s.status, s.reason, "block_adjuster", s.stamp_ns, _scan_values(s)))
                n_s += 1
        for k, r in enumerate(state.registrations):
            sig = (r.status, r.reason)
            if full or self.reg_sig.get(k) != sig:
                self.reg_sig[k] = sig
                recs.append(status_record(r.name, r.status, r.reason, "block_adjuster", r.stamp_ns, _reg_values(r)))
                n_r += 1
        g = state.global_test
        if g:
            sig = (bool(g.get("passed")), g.get("text", ""))
            if full or sig != self.global_sig:
                self.global_sig = sig
                recs.append(_global_record(g | {"stationing_limit_mm": f"{self.limit_mm:g}"}, stamp_ns))
        kind = "full" if full else "delta"
        head = {
            "level": 0,
            "name": SNAPSHOT_RECORD,
            "hardware_id": "block_adjuster",
            "message": (
                f"full snapshot: {len(state.scans)} scans, {len(state.registrations)} registrations"
                if full
                else f"changes since the last update: {n_s} of {len(state.scans)} scans, "
                f"{n_r} of {len(state.registrations)} registrations"
            ),
            "values": {
                "snapshot": kind,
                "update": str(self.updates),
                "scans": str(len(state.scans)),
                "registrations": str(len(state.registrations)),
                "stamp_ns": str(int(stamp_ns)),
            },
        }
        return M.diagnostic_array(stamp_ns, [head] + recs), len(recs)
