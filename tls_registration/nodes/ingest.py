"""scan_ingest node: /scanner/points -> filtered, voxel-reduced /tls/scans, with a status for every scan.

Scan ids are given in arrival order (scan_0000, scan_0001, ...), also to scans that fail: a malformed
message still gets an id and a failed status with the reason on /tls/network/status.
Parameters: see config/*.yaml (``filters.*``, ``voxel_size`` / ``scene_preset``, ``max_points``).
"""
from __future__ import annotations

from ..core.ingest import ScanIngest
from ..core.scan import Scan, scan_id, status_record
from ..io import messages as M
from ..io import pointcloud2, reduced
from .common import TlsNode, params_dict, qos_events, run


class ScanIngestNode(TlsNode):
    def __init__(self):
        super().__init__("scan_ingest")
        self.ingest = ScanIngest(params_dict(self))
        self.next_index = 0
        self.pub_scans = self.raw_publisher("scans", qos=qos_events(10))
        self.pub_status = self.raw_publisher("status")
        self.raw_subscription("points", self.on_points, qos=qos_events(10))
        self.get_logger().info(f"ingest ready: voxel {self.ingest.voxel_size} m")

    def _new_index(self) -> int:
        i = self.next_index
        self.next_index += 1
        return i

    def on_bad_message(self, topic, reason):
        super().on_bad_message(topic, reason)
        if topic.endswith("points"):
            i = self._new_index()
            self._status(scan_id(i), "failed", f"malformed PointCloud2: {reason}", 0)

    def _status(self, sid, status, reason, stamp, values=None):
        rec = status_record(sid, status, reason, "scan_ingest", stamp, values)
        self.pub_status(M.diagnostic_array(self.get_clock().now().nanoseconds, [rec]))

    def on_points(self, msg):
        i = self._new_index()
        stamp = M.stamp_ns(msg.header)
        try:
            self._ingest(i, stamp, msg)
        except Exception as e:  # never lose a scan silently, never take the node down
            self.get_logger().error(f"{scan_id(i)}: {type(e).__name__}: {e}")
            self._status(scan_id(i), "failed", f"ingest error: {type(e).__name__}: {e}", stamp)

    def _ingest(self, i, stamp, msg):
        try:
            pts, attrs, grid = pointcloud2.decode(msg)
        except pointcloud2.PointCloudError as e:
            self._status(scan_id(i), "failed", f"malformed PointCloud2: {e}", stamp)
            return
        scan = Scan(index=i, stamp_ns=stamp, points=pts, frame_id=msg.header.frame_id, attributes=attrs,
                    grid_shape=grid)
        res = self.ingest.process(scan)
        if not res.ok:
            self._status(scan.id, "failed", res.scan.reason, stamp, res.scan.filter_report)
            return
        self.pub_scans(reduced.to_msg(stamp, scan.id, res.reduced))
        summary = ScanIngest.summary(res, len(pts))
        self._status(scan.id, "pending", f"ingested: {summary}", stamp,
                     {**res.scan.filter_report, "ingest_s": f"{res.seconds:.3f}", "source_frame": msg.header.frame_id})
        self.get_logger().info(f"{scan.id}: {summary} in {res.seconds:.2f} s")


def main(args=None):
    return run(ScanIngestNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
