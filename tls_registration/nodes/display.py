"""field_display node: a read-only web page for the crew's tablet, fed only by the published /tls/* topics.

Subscribes /tls/network/status, /tls/scan_poses, /tls/prealignment, /tls/map and /tls/network/markers;
the model of what is shown lives in :mod:`tls_registration.display.state` (ROS-free), the HTTP/SSE
server in :mod:`tls_registration.display.server`. Parameters:

  host (string, "127.0.0.1")     interface to bind; set "0.0.0.0" to reach it from a tablet on the LAN
  port (int, 8765)                HTTP port (0: any free port, logged)
  max_map_points (int, 50000)     plan-view cells of the map sent to the page
  min_interval_s (double, 0.2)    at most one page update per this many seconds (bursts are coalesced)

The snapshot topics (map, poses, markers) are subscribed twice, transient local (a display started
late gets the latest at once from the adjuster) and volatile (a bag_player replay of a recorded
session publishes volatile); duplicates are dropped.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from ..display.server import DisplayServer
from ..display.state import DisplayState
from ..io import messages as M
from ..io import pointcloud2
from ..io.outputs import ADD, DELETE, DELETEALL
from .common import SCAN_POSES_KEPT, SNAPSHOT_HISTORY, TlsNode, qos_events, qos_latched, run

ORANGE_G = 0.5


class FieldDisplayNode(TlsNode):
    def __init__(self):
        super().__init__("field_display")
        self.state = DisplayState(max_map_points=int(self.param("max_map_points", 50000)))
        host = str(self.param("host", "127.0.0.1"))
        port = int(self.param("port", 8765))
        self.server = DisplayServer(self.state, host, port, float(self.param("min_interval_s", 0.2))).start()
        self.get_logger().info(f"field display on {self.server.url}")
        self._map_msg = None
        self._map_event = threading.Event()
        self._closing = False
        self._map_thread = threading.Thread(target=self._map_worker, name="field-display-map", daemon=True)
        self._map_thread.start()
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

    def on_markers(self, m):
        pos, deleted, reset = marker_changes(m)
        self.state.on_markers(pos, deleted, reset)

    def close(self):
        self._closing = True
        self._map_event.set()
        self.server.stop()
        self._map_thread.join(timeout=2.0)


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
