"""Scan ingest stage: a decoded scan -> filtered -> voxel-reduced, with a status and reason always;
the retro-reflective targets (core/targets.py) are extracted from the filtered full-resolution scan."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .config import ConfigError, voxel_size_of
from .filters import FilterConfig, apply_filters
from .scan import Scan, ScanStatus
from .targets import Target, TargetConfig, extract_targets
from .voxels import VoxelCloud, reduce


@dataclass
class IngestResult:
    scan: Scan                    # filtered; status FAILED with a reason if unusable
    reduced: VoxelCloud | None    # None when failed
    seconds: float
    targets: list[Target] = field(default_factory=list)          # scan frame (core/targets.py)
    rejected_targets: list[dict] = field(default_factory=list)   # bright clusters that are no target, with reasons

    @property
    def ok(self) -> bool:
        return self.scan.status != ScanStatus.FAILED


class ScanIngest:
    """Filters (guide 3.3) and voxel reduction (guide 5.5, Table 2) of each incoming scan."""

    def __init__(self, params: dict | None = None):
        params = params or {}
        try:
            self.filters = FilterConfig.from_dict(params.get("filters"))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"filters: {e}") from None
        try:
            self.targets = TargetConfig.from_dict(params.get("targets"))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"targets: {e}") from None
        self.voxel_size = voxel_size_of(params)
        self.max_points = int(params.get("max_points", 60_000_000))
        self.min_voxels = int(params.get("min_voxels", 200))
        # scanner-frame coordinates beyond this are not measurements (byte order, units, georeferenced
        # files); also bounded by what the voxel keys can hold (2**20 cells each way)
        self.max_coordinate_m = min(float(params.get("max_coordinate_m", 20_000.0)),
                                    0.99 * self.voxel_size * 2 ** 20)

    def process(self, scan: Scan, registered_neighbours=None) -> IngestResult:
        t0 = time.perf_counter()
        if scan.status == ScanStatus.FAILED:
            return IngestResult(scan, None, time.perf_counter() - t0)
        n = len(scan)
        if n > self.max_points:
            scan.fail(f"scan too large: {n} points > max_points {self.max_points} "
                      "(raise max_points or split the scan into chunks)")
            return IngestResult(scan, None, time.perf_counter() - t0)
        scan = self._gate_implausible(scan)
        if scan.status == ScanStatus.FAILED:
            return IngestResult(scan, None, time.perf_counter() - t0)
        out = apply_filters(scan, self.filters, registered_neighbours)
        if out.status == ScanStatus.FAILED:
            return IngestResult(out, None, time.perf_counter() - t0)
        reduced = reduce(out.points, self.voxel_size, viewpoint=np.zeros(3))
        if len(reduced) < self.min_voxels:
            out.fail(f"too little left to register: {len(reduced)} voxels of {self.voxel_size} m "
                     f"(< min_voxels {self.min_voxels}) from {len(out)} points")
            return IngestResult(out, None, time.perf_counter() - t0)
        targets, rejected = extract_targets(out.points, out.attributes.get("reflectance"), self.targets)
        return IngestResult(out, reduced, time.perf_counter() - t0, targets, rejected)

    def _gate_implausible(self, scan: Scan) -> Scan:
        """Finite coordinates beyond ``max_coordinate_m`` become NaN (the ``invalid`` filter removes and
        counts them; ``filter_report['implausible']`` says how many); a scan made mostly of them fails."""
        lim = self.max_coordinate_m
        with np.errstate(invalid="ignore"):
            bad = np.abs(scan.points).max(axis=1) > lim if len(scan) else np.zeros(0, bool)
        k = int(bad.sum())
        if k == 0:
            return scan
        scan.filter_report = {**scan.filter_report, "implausible": k}
        finite = int(np.isfinite(scan.points).all(axis=1).sum())
        if 2 * k > finite:
            big = float(np.nanmax(np.abs(scan.points[bad])))
            return scan.fail(f"implausible coordinates: {k} of {len(scan)} points beyond +-{lim:.0f} m "
                             f"(max |coordinate| {big:.3g} m): wrong byte order (is_bigendian), units or a "
                             "georeferenced cloud (subtract an offset first)")
        pts = scan.points.copy()
        pts[bad] = np.nan
        scan.points = pts
        return scan

    def precheck_cloud(self, msg) -> str | None:
        """Cheap checks on a PointCloud2's declared size, before anything is decoded or allocated:
        the reason it must fail, or None. A scan declaring more than ``max_points`` points fails here
        ('scan too large') in microseconds, whatever its data holds."""
        h, w = int(msg.height), int(msg.width)
        step, row = int(msg.point_step), int(msg.row_step)
        n = h * w
        if n > self.max_points:
            return (f"scan too large: {n} points declared ({h}x{w}) > max_points {self.max_points} "
                    "(raise max_points or send the scan in chunks, see README 'Topic contract')")
        data = msg.data
        size = data.nbytes if isinstance(data, np.ndarray) else len(memoryview(data).cast("B"))
        if n > 0 and step > 0 and row >= w * step and size != row * h:
            return (f"malformed PointCloud2: data has {size} bytes but height*row_step = {h}*{row} = {row * h} "
                    f"(height x width {h}x{w} do not match the data)")
        return None

    def process_cloud(self, index: int, msg, stamp_ns: int | None = None,
                      frame_id: str | None = None) -> tuple[IngestResult, int]:
        """A PointCloud2 (rosbags, rclpy or duck-typed) -> (IngestResult, points in). Never raises for
        bad content: a cloud that cannot be decoded gives a FAILED scan with the reason."""
        from ..io import pointcloud2
        t0 = time.perf_counter()
        if stamp_ns is None:
            stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        frame = msg.header.frame_id if frame_id is None else frame_id
        empty = Scan(index=index, stamp_ns=stamp_ns, points=np.zeros((0, 3)), frame_id=frame)
        why = self.precheck_cloud(msg)
        if why is not None:
            return IngestResult(empty.fail(why), None, time.perf_counter() - t0), 0
        try:
            pts, attrs, grid = pointcloud2.decode(msg)
        except pointcloud2.PointCloudError as e:
            return IngestResult(empty.fail(f"malformed PointCloud2: {e}"), None, time.perf_counter() - t0), 0
        scan = Scan(index=index, stamp_ns=stamp_ns, points=pts, frame_id=frame, attributes=attrs, grid_shape=grid)
        res = self.process(scan)
        res.seconds = time.perf_counter() - t0
        return res, len(pts)

    @staticmethod
    def summary(result: IngestResult, n_in: int) -> str:
        rep = ", ".join(f"{k} {v}" for k, v in result.scan.filter_report.items() if v)
        vox = f"{len(result.reduced)} voxels" if result.reduced is not None else "no voxels"
        tg = f", {len(result.targets)} targets" if result.targets else ""
        return f"{n_in} points in, {len(result.scan)} kept ({rep or 'nothing removed'}), {vox}{tg}"
