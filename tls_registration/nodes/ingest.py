"""scan_ingest node: /scanner/points -> filtered, voxel-reduced /tls/scans, with a status for every scan,
and the retro-reflective targets of every ingested scan on /tls/targets (io/target_cloud.py, frame id =
scan id; parameters ``targets.*``, core/targets.py).

Scan ids are given in arrival order (scan_0000, scan_0001, ...), also to scans that fail: a malformed
message still gets an id and a failed status with the reason on /tls/network/status.
Parameters: see config/*.yaml (``filters.*``, ``voxel_size`` / ``scene_preset``, ``max_points``), and

* ``chunk_timeout_s`` (10.0): a chunked scan (frame id ``<frame>#chunk=i/n``, see core/chunks.py)
  whose chunks stop arriving this long fails with ``incomplete: k of n chunks``; it gets its id when it
  is complete (or fails);
* ``watch_dir`` (''): a folder whose scan files (E57, PTX, LAS/LAZ, PLY, PCD) are ingested as scans in
  arrival order once they stop changing for ``watch_settle_s`` (2.0) s, polled every ``watch_period_s``
  (0.5); ``watch_existing`` (true) also takes the files present at start. A file's pose is published
  on /tls/manual_prealignment (frame id = scan id, sigma ``watch_prior_sigma_xyz_m`` /
  ``watch_prior_sigma_rpy_deg``) before its scan; a file that cannot be read (truncated, corrupt) gets a
  scan id and a failed status with the reason. ``watch_frame_id`` ('scanner') is the source frame.
"""

from __future__ import annotations

import time
import zlib
from collections import deque

from ..app import records
from ..app.ingest import CloudIngest
from ..app.sensor_history import recorded_project_voxel
from ..core.chunks import Assembled, ChunkAssembler, ChunkError, parse_chunk_frame
from ..core.scan import scan_id, status_record
from ..io import messages as M
from ..io.qos import SCANS_KEPT, STATUS_KEPT
from .common import (
    TARGETS_KEPT,
    TOPIC_KEYS,
    TOPICS,
    TlsNode,
    node_config,
    params_dict,
    qos_events,
    qos_latched,
    ros_name,
    run,
)
from .rejoin import GraphRecord, RejoinWindow


class _Undecodable:
    """A /scanner/points message that could not be decoded, waiting for its scan id like the others."""

    def __init__(self, reason: str):
        self.reason = reason


class ScanIngestNode(TlsNode):
    interrupt_on_stop = True  # a stop signal may cut a scan's work short (nodes/common.py run)

    def __init__(self):
        super().__init__("scan_ingest")
        p = params_dict(self)
        cfg = node_config(p)
        self.ingest = CloudIngest(p)
        self.next_index = 0
        # a restarted ingest goes on after the last scan id the graph knows (nodes/rejoin.py): scans that
        # come in meanwhile wait in ``held`` (as many as the subscription's queue keeps), then go one per
        # timer tick (a stop request is honoured between two scans)
        self.rejoin = RejoinWindow(cfg.rejoin_wait_s)
        self.graph = GraphRecord()
        self.held: deque = deque(maxlen=10)
        self.create_timer(0.05, self._take_held)
        self.had_stamps: set[int] = set()
        sub = self.raw_subscription("status", self.on_network_status, qos=qos_latched(STATUS_KEPT))
        # where a restarted node finds the project voxel when no live record names it: the graph's recording
        self.recording, self.status_topic = cfg.sensor_history, sub.topic_name
        # latched (deep): a node that (re)joins the running graph gets every reduced scan so far
        self.pub_scans = self.raw_publisher("scans", qos=qos_latched(SCANS_KEPT))
        # latched: a block adjuster that matches this publisher late (discovery, a restart) still gets
        # the targets of the scans so far (one small message per scan)
        self.pub_targets = self.raw_publisher("targets", qos=qos_latched(TARGETS_KEPT))
        self.pub_status = self.raw_publisher("status", qos=qos_latched(STATUS_KEPT))
        self.chunks = ChunkAssembler(timeout_s=cfg.chunk_timeout_s, max_points=self.ingest.max_points)
        self.watch_dir = cfg.watch_dir
        self.watcher = None
        if self.watch_dir:
            from ..io.scan_sources import DirWatcher

            self.pub_manual = self.raw_publisher("manual")
            self.watch_frame = cfg.watch_frame_id
            self.watch_sigma = (
                list(cfg.watch_prior_sigma_xyz_m),
                list(cfg.watch_prior_sigma_rpy_deg),
            )
            self.watcher = DirWatcher(
                self.watch_dir,
                settle_s=cfg.watch_settle_s,
                existing=cfg.watch_existing,
            )
            self.last_file_stamp = None
            self.create_timer(cfg.watch_period_s, self.on_watch)
        # twice: volatile (a scanner driver) and transient local (bag_player keeps its last scans latched, so a
        # restarted ingest gets those sent while it was down); a message delivered on both is taken once
        self.recent: deque = deque(maxlen=64)
        self.raw_subscription("points", self.on_points, qos=qos_events(10))
        self.points_latched = None  # the transient-local one, once a publisher offers it (no QoS warnings
        self.create_timer(0.5, self._latched_points)  # at a volatile driver otherwise)
        self.create_timer(0.5, self.on_chunk_timer)
        self.get_logger().info(
            f"ingest ready: voxel {self.ingest.voxel_size} m"
            + (f", watching {self.watch_dir}" if self.watch_dir else "")
        )

    def on_network_status(self, m):
        if not self.rejoin.closed:
            self.rejoin.note()
            self.graph.status(M.read_diagnostics(m))

    def _rejoined(self) -> bool:
        """Whether the rejoin window is over (at its end: the next scan id after the graph's last one,
        and the scans held meanwhile go on, one per :meth:`_take_held`)."""
        if self.rejoin.closed:
            return True
        if not self.rejoin.closing():
            return False
        known = self.graph.known()
        if known:
            self.next_index = max(self.next_index, max(known) + 1)
            # the scans the graph already has (a latched scan topic delivers them again): skipped by stamp
            self.had_stamps = set(self.graph.stamps)
            self.get_logger().info(f"rejoined the running graph: scan ids continue at {scan_id(self.next_index)}")
            self._adopt_voxel()
        return True

    def _adopt_voxel(self) -> None:
        """scene_preset auto in a running graph: the project voxel its first scan decided (core/ingest.py
        ``adopt_voxel``), from the other stages' latched records or the graph's recording; never decided again."""
        if not self.ingest.scene.auto:
            return
        pv, where = self.graph.voxel, "the graph's records"
        if pv is None and self.recording:
            pv, where = recorded_project_voxel(self.recording, self.status_topic), self.recording
        if pv is None:
            self.get_logger().warning(
                "the running graph's project voxel is unknown (no ingest record, no recording): "
                "the next scan decides it again"
            )
            return
        self.ingest.adopt_voxel(*pv)
        self.get_logger().info(f"project voxel {pv[0]:g} m, decided by {scan_id(pv[1])} (from {where})")

    def _take_held(self):
        if self.held and self._rejoined():
            item = self.held.popleft()
            if isinstance(item, _Undecodable):
                self._status(scan_id(self._new_index()), "failed", f"malformed PointCloud2: {item.reason}", 0)
            else:
                self._on_points(item)

    def _new_index(self) -> int:
        i = self.next_index
        self.next_index += 1
        return i

    def on_bad_message(self, topic, reason):
        super().on_bad_message(topic, reason)
        if topic.endswith("points"):
            if self.held or not self._rejoined():  # its id in arrival order, behind the held scans
                self.held.append(_Undecodable(reason))
                return
            i = self._new_index()
            self._status(scan_id(i), "failed", f"malformed PointCloud2: {reason}", 0)

    def _status(self, sid, status, reason, stamp, values=None):
        rec = status_record(sid, status, reason, "scan_ingest", stamp, values)
        self.pub_status(M.diagnostic_array(self.get_clock().now().nanoseconds, [rec]))

    # ------------------------------------------------------------ topic source (whole or chunked scans)
    def _latched_points(self):
        if self.points_latched is not None:
            return
        from rclpy.qos import DurabilityPolicy

        topic = self.resolve_topic_name(ros_name(TOPICS["points"][0]))
        if any(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            for i in self.get_publishers_info_by_topic(topic)
        ):
            self.points_latched = self.raw_subscription("points", self.on_points, qos=qos_latched(10))

    @staticmethod
    def _key(msg) -> tuple:
        """What tells one message on /scanner/points from another (not the same delivered twice)."""
        data = memoryview(bytes(msg.data[:65536])), memoryview(bytes(msg.data[-65536:]))
        return msg.header.frame_id, M.stamp_ns(msg.header), len(msg.data), zlib.crc32(data[0]), zlib.crc32(data[1])

    def on_points(self, msg):
        key = self._key(msg)
        if key in self.recent:
            return  # the same message from the other subscription
        self.recent.append(key)
        if self.held or not self._rejoined():  # arrival order: behind the held ones
            if len(self.held) == self.held.maxlen:
                self.get_logger().warning("more scans waiting than the queue keeps (10): the oldest is dropped")
            self.held.append(msg)
            return
        self._on_points(msg)

    def _on_points(self, msg):
        stamp = M.stamp_ns(msg.header)
        if stamp in self.had_stamps and "#chunk=" not in msg.header.frame_id:
            self.had_stamps.discard(stamp)
            self.get_logger().info(f"scan of {msg.header.frame_id}@{stamp} already in the graph: skipped")
            return
        try:
            info = parse_chunk_frame(msg.header.frame_id)
        except ChunkError as e:
            self._status(scan_id(self._new_index()), "failed", f"malformed PointCloud2: {e}", stamp)
            return
        if info is not None:
            self._on_chunk(msg, stamp)
            return
        i = self._new_index()
        self._guarded(i, stamp, lambda: self._ingest(i, stamp, msg))

    def _guarded(self, i, stamp, fn):
        try:
            fn()
        except Exception as e:  # never lose a scan silently, never take the node down
            self.get_logger().error(f"{scan_id(i)}: {type(e).__name__}: {e}")
            self._status(scan_id(i), "failed", f"ingest error: {type(e).__name__}: {e}", stamp)

    def _on_chunk(self, msg, stamp):
        out = self.chunks.add(msg, time.monotonic_ns(), stamp)
        self._chunk_notes()
        for f in self.chunks.take_evicted():
            self._chunk_failed(f)
        if out is None:
            return
        if isinstance(out, Assembled):
            i = self._new_index()
            self.get_logger().info(f"{scan_id(i)}: assembled from {out.n_chunks} chunks")
            self._guarded(i, stamp, lambda: self._ingest(i, stamp, out.msg, {"chunks": out.n_chunks}))
        else:
            self._chunk_failed(out)

    def _chunk_failed(self, f):
        i = self._new_index()
        self.get_logger().warning(f"{scan_id(i)}: {f.frame}@{f.stamp_ns}: {f.reason}")
        self._status(scan_id(i), "failed", f.reason, f.stamp_ns, {"source_frame": f.frame})

    def _chunk_notes(self):
        for n in self.chunks.notes:
            self.get_logger().warning(n)
        self.chunks.notes.clear()

    def on_chunk_timer(self):
        self._rejoined()
        for f in self.chunks.expire(time.monotonic_ns()):
            self._chunk_failed(f)
        self._chunk_notes()

    def close(self):
        for f in self.chunks.flush("node shut down before the last chunk"):
            try:
                self._chunk_failed(f)
            except Exception:
                pass

    def _ingest(self, i, stamp, msg, extra=None):
        res, n_in = self.ingest.process_cloud(i, msg, stamp)
        self._publish_result(res, n_in, stamp, msg.header.frame_id, extra)

    def _publish_result(self, res, n_in, stamp, frame, extra=None):
        values = dict(extra or {})
        if res.ok:
            values.update({"ingest_s": f"{res.seconds:.3f}", "source_frame": frame})
        pubs = {"scans": self.pub_scans, "targets": self.pub_targets, "status": self.pub_status}
        for out in records.ingest_outputs(res, n_in, stamp, values, frame):
            pubs[TOPIC_KEYS[out.topic]](out.msg)
        if res.ok:
            self.get_logger().info(f"{res.scan.id}: {CloudIngest.summary(res, n_in)} in {res.seconds:.2f} s")

    # ------------------------------------------------------------ watched folder source
    def on_watch(self):
        from ..io.scan_sources import ScanFileError, prior_message, scans_from_file

        if not self._rejoined():
            return
        for path in self.watcher.poll():
            try:
                scans = scans_from_file(path, self.last_file_stamp)
            except ScanFileError as e:
                i = self._new_index()
                self.get_logger().error(f"{scan_id(i)}: {e}")
                self._status(scan_id(i), "failed", f"scan file unreadable: {e}", 0, {"file": str(path)})
                continue
            except Exception as e:
                i = self._new_index()
                self._status(scan_id(i), "failed", f"scan file error: {type(e).__name__}: {e}", 0, {"file": str(path)})
                continue
            for fs in scans:
                i = self._new_index()
                self.last_file_stamp = fs.stamp_ns
                prior = prior_message(fs, i, *self.watch_sigma)
                if prior is not None:
                    self.pub_manual(prior)
                extra = {"file": str(path), "file_entry": fs.entry_index, "stamp_source": fs.stamp_source}
                self._guarded(i, fs.stamp_ns, lambda i=i, fs=fs, extra=extra: self._ingest_file_scan(i, fs, extra))

    def _ingest_file_scan(self, i, fs, extra):
        # the very cloud `ingest-files` writes to a bag: the same decoding, attributes and result
        from ..io.scan_sources import file_scan_cloud

        self._ingest(i, fs.stamp_ns, file_scan_cloud(fs, self.watch_frame), extra)


def main(args=None):
    return run(ScanIngestNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
