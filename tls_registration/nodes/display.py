"""field_display node: the web page for the crew's tablet, fed only by the published /tls/* topics.

Subscribes /tls/network/status, /tls/scan_poses, /tls/prealignment, /tls/map, /tls/network/markers and
/tls/scans (kept decimated, for the slice view of a link); publishes what the crew sends from the page:
/tls/manual_prealignment (a scan dragged and turned on the plan, with the sigma of the gesture) and, on
/tls/network/status, an exclusion request for a registration (a record of stage ``field_display``,
``values.action = exclude``). The model of what is shown lives in
:mod:`tls_registration.display.state` (ROS-free), the web server in :mod:`tls_registration.display.server`
(starlette/uvicorn: writes need the token this node prints at start, as Jupyter does). When no publisher
of /tls/network/status is left (the graph stopped, the replay ended), the page keeps the final state and
says the run has ended. Parameters:

  host (string, "127.0.0.1")     interface to bind; set "0.0.0.0" to reach it from a tablet on the LAN
  port (int, 8765)                HTTP port (0: any free port, logged)
  token (string, "")              the token of writes ("" : a random one, printed at start)
  allowed_hosts (string, "")      more Host names the page may be reached by (comma-separated)
  max_map_points (int, 50000)     plan-view cells of the map sent to the page
  min_interval_s (double, 0.2)    at most one page update per this many seconds (bursts are coalesced)
  max_connections (int, 64)       connections and tasks at once (503 beyond)
  idle_timeout_s (double, 20.0)   a connection silent this long is closed
  slice_points_per_scan (int, 200000) points of each /tls/scans cloud kept for the slice view

The snapshot topics (map, poses, markers) are subscribed twice, transient local (a display started
late gets the latest at once from the adjuster) and volatile (a bag_player replay of a recorded
session publishes volatile); duplicates are dropped.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

import numpy as np

from ..core.scan import status_record
from ..display.commands import excluded_link, manual_prealignment
from ..display.server import DisplayServer
from ..display.slices import ScanClouds
from ..display.state import DisplayState
from ..io import messages as M
from ..io import pointcloud2, reduced
from ..io.outputs import ADD, DELETE, DELETEALL
from .common import SCAN_POSES_KEPT, SNAPSHOT_HISTORY, STATUS_KEPT, TlsNode, qos_events, qos_latched, run

ORANGE_G = 0.5


class FieldDisplayNode(TlsNode):
    def __init__(self):
        super().__init__("field_display")
        self.state = DisplayState(max_map_points=int(self.param("max_map_points", 50000)))
        host = str(self.param("host", "127.0.0.1"))
        port = int(self.param("port", 8765))
        self.clouds = ScanClouds(int(self.param("slice_points_per_scan", 200_000)))
        self.pub_manual = self.raw_publisher("manual", qos=qos_events(10))
        self.pub_status = self.raw_publisher("status", qos=qos_latched(STATUS_KEPT))
        self.server = DisplayServer(
            self.state,
            host,
            port,
            float(self.param("min_interval_s", 0.2)),
            token=str(self.param("token", "")) or None,
            on_write=self.on_write,
            max_connections=int(self.param("max_connections", 64)),
            idle_timeout_s=float(self.param("idle_timeout_s", 20.0)),
            allowed_hosts=tuple(h.strip() for h in str(self.param("allowed_hosts", "")).split(",") if h.strip()),
            slice_source=self.slice,
        ).start()
        # as Jupyter does: the address with the token of writes, on stdout and in the log
        print(f"field display on {self.server.url_with_token}", flush=True)
        self.get_logger().info(f"field display on {self.server.url} (writes need the printed token)")
        self._map_msg = None
        self._map_event = threading.Event()
        self._closing = False
        self._map_thread = threading.Thread(target=self._map_worker, name="field-display-map", daemon=True)
        self._map_thread.start()
        self._link_thread = threading.Thread(target=self._link_worker, name="field-display-links", daemon=True)
        self._link_thread.start()
        # every topic on two subscriptions: a volatile one (the stream of every publisher) and a latched
        # one (what the adjuster keeps for a display that joins a running graph: its last full status and
        # marker snapshot and the changes after it, the last scan poses, the map). Applied in order, they
        # give the whole network. A latched subscription matches only latched publishers;
        # a message that arrives on both is applied once
        self._recent: OrderedDict = OrderedDict()  # identities of the latest messages (bounded)
        for key, cb, ident, depth, kept in (
            ("status", self.on_status, _key, 1000, SNAPSHOT_HISTORY),
            ("scan_poses", self.on_scan_pose, _key, 1000, SCAN_POSES_KEPT),
            ("map", self.on_map, _signature, 10, 1),
            ("markers", self.on_markers, _signature, 100, SNAPSHOT_HISTORY),
            ("poses", lambda m: None, _signature, 10, 1),
        ):
            once = self._once(key, cb, ident)
            self.raw_subscription(key, once, qos=qos_events(depth))
            self.raw_subscription(key, once, qos=qos_latched(kept))
        self.raw_subscription("prealignment", self.on_prior, qos=qos_events(1000))
        self.raw_subscription("scans", self.on_scan, qos=qos_events(10))
        self._status_seen = False
        self._quiet_checks = 0
        self.create_timer(1.0, self._watch_graph)

    def _once(self, key, cb, ident):
        def f(m):
            k = (key,) + ident(m)
            if k in self._recent:
                return
            self._recent[k] = None
            while len(self._recent) > SCAN_POSES_KEPT + 100:
                self._recent.popitem(last=False)
            cb(m)

        return f

    # ------------------------------------------------------------ inputs
    def on_status(self, m):
        self.state.on_status(M.read_diagnostics(m))

    def on_scan_pose(self, m):
        stamp, _, child, T, C = M.read_odometry(m)
        self.state.on_scan_pose(stamp, child, T, C)

    def on_prior(self, m):
        stamp, _, child, T, C = M.read_odometry(m)
        self.state.on_prior(stamp, child, T, C)

    def on_scan(self, m):
        try:
            # the centroids only: the cloud-to-cloud measure takes its normals from them (as the report)
            vc = reduced.from_msg(m, 0.05)  # the voxel size only keys the cells: not used here
            self.clouds.put(m.header.frame_id, M.stamp_ns(m.header), vc.centroids)
        except Exception as e:  # a bad cloud must not stop the display
            self.get_logger().warning(f"cannot keep {m.header.frame_id} for slices: {type(e).__name__}: {e}")

    def slice(self, a: str, b: str, thickness_m: float) -> dict:
        with self.state.lock:
            poses = {k: self.state.poses.get(k) for k in (a, b)}
        return self.clouds.slice(a, b, poses, thickness_m)

    def _watch_graph(self):
        """The run has ended when no publisher of /tls/network/status is left (checked twice, 1 s apart)."""
        n = self.count_publishers("/tls/network/status") - 1  # this node's own exclusion publisher
        if n > 0:
            self._status_seen, self._quiet_checks = True, 0
            self.state.on_run_ended(False)
        elif self._status_seen:
            self._quiet_checks += 1
            if self._quiet_checks >= 2:
                self.state.on_run_ended(True)

    # ------------------------------------------------------------ what the crew sends
    def on_write(self, kind: str, payload: dict) -> dict:
        if kind == "manual_prealignment":
            with self.state.lock:
                known = set(self.state.scans)
                prior = self.state.priors.get(str(payload.get("scan", "")))
                stamp = self.state.scans[payload["scan"]].stamp_ns if payload.get("scan") in known else 0
            sid, T, C = manual_prealignment(payload, prior, known)
            self.pub_manual(M.pose_with_covariance_stamped(stamp or self.get_clock().now().nanoseconds, sid, T, C))
            sd = np.sqrt(np.diag(C))
            self.get_logger().info(
                f"manual prealignment of {sid} sent from the display: x {T[0, 3]:.2f} y {T[1, 3]:.2f} m, heading "
                f"{np.degrees(np.arctan2(T[1, 0], T[0, 0])):.1f} deg, sigma {sd[0]:.2f} m, {np.degrees(sd[5]):.1f} deg"
            )
            return {"scan": sid, "sigma_xy_m": float(sd[0]), "sigma_yaw_deg": float(np.degrees(sd[5]))}
        if kind == "exclude_link":
            with self.state.lock:
                name = excluded_link(payload, set(self.state.regs))
            rec = status_record(name, "excluded", "excluded by the crew on the field display", "field_display", 0)
            rec["values"]["action"] = "exclude"
            self.pub_status(M.diagnostic_array(self.get_clock().now().nanoseconds, [rec]))
            self.get_logger().info(f"{name}: exclusion sent from the display")
            return {"registration": name}
        raise ValueError(f"unknown request {kind!r}")

    def on_map(self, m):
        self._map_msg = m  # latest wins; decimated off the executor thread
        self._map_event.set()

    def _map_worker(self):
        while not self._closing:
            if not self._map_event.wait(0.2):
                continue
            self._map_event.clear()
            m, self._map_msg = self._map_msg, None
            if m is None:
                continue
            try:
                pts, _, _ = pointcloud2.decode(m)
                self.state.on_map(pts)
            except Exception as e:  # a bad map must not stop the display
                self.get_logger().warning(f"cannot show /tls/map: {type(e).__name__}: {e}")

    def _link_worker(self):
        """The cloud-to-cloud figures of every placed link, recomputed (cached per pose pair) at most every
        2 s while the network changes."""
        rev = -1
        while not self._closing:
            time.sleep(2.0)
            if self.state.revision == rev:
                continue
            rev = self.state.revision
            try:
                links = self.state.links_to_measure()
                with self.state.lock:
                    poses = dict(self.state.poses)
                self.state.on_link_figures({(a, b): self.clouds.link_figures(a, b, poses) for a, b in links})
            except Exception as e:  # the figures must not stop the display
                self.get_logger().warning(f"link figures: {type(e).__name__}: {e}")

    def on_markers(self, m):
        pos, deleted, reset = marker_changes(m)
        self.state.on_markers(pos, deleted, reset)

    def close(self):
        self._closing = True
        self._map_event.set()
        self.server.stop()
        self._map_thread.join(timeout=2.0)
        self._link_thread.join(timeout=3.0)


def _key(m) -> tuple:
    """Identity of a status array or scan pose message (to apply it once when it arrives twice)."""
    h = m.header
    if hasattr(m, "child_frame_id"):
        p = m.pose.pose.position
        return (M.stamp_ns(h), m.child_frame_id, p.x, p.y, p.z)
    st = getattr(m, "status", [])
    return (
        (M.stamp_ns(h), h.frame_id, len(st))
        + tuple((x.name, x.message) for x in st[:2])
        + tuple((x.name, x.message) for x in st[-2:])
    )


def _signature(m) -> tuple:
    h = getattr(m, "header", None)
    if h is not None:
        return (
            M.stamp_ns(h),
            h.frame_id,
            getattr(m, "width", None),
            len(getattr(m, "data", b"")),
            len(getattr(m, "poses", [])),
        )
    mk = getattr(m, "markers", [])
    return (
        (len(mk),)
        + tuple((M.stamp_ns(x.header), x.ns, x.id, x.action, len(x.points), x.text) for x in mk[:1])
        + tuple((x.ns, x.id, x.action, len(x.points), x.text) for x in mk[-2:])
        + tuple(
            tuple(round(c, 4) for p in x.points[:50] for c in (p.x, p.y))
            for x in mk
            if x.ns == "scan_positions" and x.type == 7
        )
        + tuple(
            (x.id, round(x.pose.position.x, 4), round(x.pose.position.y, 4))
            for x in mk[:50]
            if x.ns == "scan_positions" and x.type == 2
        )
    )


def marker_changes(m) -> tuple[dict[str, tuple[float, float, str]], list[str], bool]:
    """(positions, deleted ids, reset) of a /tls/network/markers message: scan id -> (x, y, status) of
    the scan markers it adds or modifies, the scan ids whose markers it deletes, and whether it replaces
    every marker (it opens with DELETEALL, or it is a single sphere list: the format of older
    recordings)."""
    sid_of = {}
    for mk in m.markers:
        if mk.ns == "scan_labels" and mk.text:
            sid_of[mk.id] = mk.text.split()[0]
    if any(mk.ns == "scan_positions" and mk.type == 7 for mk in m.markers):
        return _sphere_list_positions(m), [], True
    reset = any(mk.action == DELETEALL for mk in m.markers)
    pos, deleted = {}, []
    for mk in m.markers:
        if mk.ns != "scan_positions":
            continue
        sid = sid_of.get(mk.id, f"scan_{mk.id:04d}")
        if mk.action == DELETE:
            deleted.append(sid)
        elif mk.action == ADD:
            p = mk.pose.position
            if sid.startswith("scan_") and np.isfinite(p.x) and np.isfinite(p.y):
                pos[sid] = (p.x, p.y, _colour_status(mk.color))
    return pos, deleted, reset


def _sphere_list_positions(m) -> dict[str, tuple[float, float, str]]:
    """Scan id -> (x, y, status) of the older markers: one sphere list with the labels in the same order."""
    pos, labels = [], []
    for mk in m.markers:
        if mk.ns == "scan_positions" and mk.type == 7:
            pos = [(p.x, p.y, _colour_status(c)) for p, c in zip(mk.points, mk.colors or [None] * len(mk.points))]
        elif mk.ns == "scan_labels":
            labels.append((mk.id, mk.text.split()[0] if mk.text else ""))
    out = {}
    for k, sid in sorted(labels):
        if 0 <= k < len(pos) and sid.startswith("scan_") and np.isfinite(pos[k][0]) and np.isfinite(pos[k][1]):
            out[sid] = pos[k]
    return out


def _colour_status(c) -> str:
    if c is None:
        return "registered"
    if c.r > 0.8 and c.g < 0.3:
        return "failed"
    if c.r > 0.9 and abs(c.g - ORANGE_G) < 0.1:
        return "flagged"
    return "registered"


def main(args=None):
    return run(FieldDisplayNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
