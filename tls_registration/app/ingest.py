"""The ingest stage fed with PointCloud2 messages: the cheap checks of a cloud's declared size, its
decoding (io/pointcloud2.py) and the scan into the core stage (core/ingest.py ``ScanIngest``). The
offline command and the scan_ingest node both ingest through it."""

from __future__ import annotations

import time

import numpy as np

from ..core.ingest import IngestResult, ScanIngest
from ..core.scan import Scan
from ..io import pointcloud2


class CloudIngest(ScanIngest):
    """:class:`~tls_registration.core.ingest.ScanIngest` for PointCloud2 messages (rosbags, rclpy or
    duck-typed): a cloud that cannot be decoded gives a FAILED scan with the reason, never an exception."""

    def precheck_cloud(self, msg) -> str | None:
        """Cheap checks on a PointCloud2's declared size, before anything is decoded or allocated:
        the reason it must fail, or None. A scan declaring more than ``max_points`` points fails here
        ('scan too large') in microseconds, whatever its data holds."""
        h, w = int(msg.height), int(msg.width)
        step, row = int(msg.point_step), int(msg.row_step)
        n = h * w
        if n > self.max_points:
            return (
                f"scan too large: {n} points declared ({h}x{w}) > max_points {self.max_points} "
                "(raise max_points or send the scan in chunks, see README 'Topic contract')"
            )
        data = msg.data
        size = data.nbytes if isinstance(data, np.ndarray) else len(memoryview(data).cast("B"))
        if n > 0 and step > 0 and row >= w * step and size != row * h:
            return (
                f"malformed PointCloud2: data has {size} bytes but height*row_step = {h}*{row} = {row * h} "
                f"(height x width {h}x{w} do not match the data)"
            )
        return None

    def process_cloud(
        self, index: int, msg, stamp_ns: int | None = None, frame_id: str | None = None
    ) -> tuple[IngestResult, int]:
        """A PointCloud2 (rosbags, rclpy or duck-typed) -> (IngestResult, points in). Never raises for
        bad content: a cloud that cannot be decoded gives a FAILED scan with the reason."""
        t0 = time.perf_counter()
        if stamp_ns is None:
            stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        frame = msg.header.frame_id if frame_id is None else frame_id
        empty = Scan(index=index, stamp_ns=stamp_ns, points=np.zeros((0, 3)), frame_id=frame)
        why = self.precheck_cloud(msg)
        if why is not None:
            return IngestResult(empty.fail(why), None, time.perf_counter() - t0), 0
        try:
            pts, attrs, grid = pointcloud2.decode(msg, views=True)
        except pointcloud2.PointCloudError as e:
            return IngestResult(empty.fail(f"malformed PointCloud2: {e}"), None, time.perf_counter() - t0), 0
        scan = Scan(index=index, stamp_ns=stamp_ns, points=pts, frame_id=frame, attributes=attrs, grid_shape=grid)
        res = self.process(scan)
        res.seconds = time.perf_counter() - t0
        return res, len(pts)
