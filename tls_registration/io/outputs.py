"""The network outputs of the contract, built from a :class:`~tls_registration.core.network.NetworkState`.

Shared by the block_adjuster node and the offline command, so both publish/record the same messages:
``/tls/scan_poses`` (one nav_msgs/Odometry per registered scan, covariance = stationing accuracy),
``/tls/poses`` (PoseArray), ``/tls/map`` (merged reduced map in ``project``), ``/tls/network/markers``
(scan positions coloured by stationing accuracy, registrations coloured by partial redundancy) and
``/tls/network/status`` (a status with reason for every scan and every registration).
"""
from __future__ import annotations

import numpy as np

from ..core.scan import status_record
from . import messages as M

# colours (r, g, b, a)
GREEN, YELLOW, ORANGE, RED, GREY, BLUE = (0.1, 0.75, 0.2, 1), (0.95, 0.8, 0.1, 1), (1.0, 0.5, 0.0, 1), \
    (0.9, 0.1, 0.1, 1), (0.6, 0.6, 0.6, 1), (0.2, 0.4, 1.0, 1)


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


def scan_pose_messages(state) -> list:
    return [M.odometry(s.stamp_ns, "project", s.id, s.T, s.covariance) for s in state.scans if s.T is not None
            and s.status in ("registered", "flagged")]


def pose_array(state, stamp_ns: int):
    return M.pose_array(stamp_ns, "project", [s.T for s in state.scans if s.T is not None
                                               and s.status in ("registered", "flagged")])


def merged_map(state, voxels: dict, voxel_size: float, stamp_ns: int, max_points: int = 2_000_000):
    """Merged reduced map in ``project`` built from scratch: every registered scan's voxel centroids,
    re-reduced (the offline command and the block_adjuster keep it incrementally: core/merged_map.py)."""
    from ..core.merged_map import MergedMap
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


def markers(state, stamp_ns: int, accuracy_limit_mm: float = 10.0):
    out = []
    pos = [(s, s.T[:3, 3]) for s in state.scans if s.T is not None]
    colours = []
    for s, _ in pos:
        if s.status == "failed":
            colours.append(RED)
        elif s.status == "flagged":
            colours.append(ORANGE)
        else:
            colours.append(accuracy_colour(s.sigma_position_mm, accuracy_limit_mm))
    out.append(M.marker(stamp_ns, "project", "scan_positions", 0, 7, points=[p for _, p in pos], colors=colours,
                        scale=(0.3, 0.3, 0.3)))
    for k, (s, p) in enumerate(pos):
        label = s.id + ("" if s.sigma_position_mm is None else f"  {s.sigma_position_mm:.1f} mm")
        pose = np.eye(4)
        pose[:3, 3] = p + np.array([0, 0, 0.5])
        out.append(M.marker(stamp_ns, "project", "scan_labels", k, 9, pose=pose, scale=(0, 0, 0.25),
                            rgba=(1, 1, 1, 1), text=label))
    by_index = {s.index: s for s in state.scans}
    pts, cols = [], []
    for r in state.registrations:
        a, b = by_index.get(r.a), by_index.get(r.b)
        if a is None or b is None or a.T is None or b.T is None or r.status == "rejected":
            continue
        c = RED if r.status == "removed" else redundancy_colour(r.redundancy_mean)
        pts += [a.T[:3, 3], b.T[:3, 3]]
        cols += [c, c]
    out.append(M.marker(stamp_ns, "project", "registrations", 0, 5, points=pts, colors=cols, scale=(0.05, 0, 0)))
    return M.marker_array(out)


def status_array(state, stamp_ns: int):
    recs = []
    for s in state.scans:
        vals = {"index": s.index}
        if s.sigma_position_mm is not None:
            vals["stationing_sigma_position_mm"] = f"{s.sigma_position_mm:.3f}"
            vals["stationing_sigma_orientation_mgon"] = f"{s.sigma_orientation_mgon:.3f}"
        recs.append(status_record(s.id, s.status, s.reason, "block_adjuster", s.stamp_ns, vals))
    for r in state.registrations:
        vals = {"a": f"scan_{r.a:04d}", "b": f"scan_{r.b:04d}"}
        vals.update({k: v for k, v in r.values.items()})
        recs.append(status_record(r.name, r.status, r.reason, "block_adjuster", r.stamp_ns, vals))
    g = state.global_test
    if g:
        recs.append(status_record("network global test", "registered" if g.get("passed") else "flagged",
                                  g.get("text", ""), "block_adjuster", stamp_ns,
                                  {k: v for k, v in g.items() if k != "text"}))
    return M.diagnostic_array(stamp_ns, recs)
