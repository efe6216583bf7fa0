"""Scan ingest stage: a decoded scan -> filtered -> voxel-reduced, with a status and reason always."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .config import ConfigError, voxel_size_of
from .filters import FilterConfig, apply_filters
from .scan import Scan, ScanStatus
from .voxels import VoxelCloud, reduce


@dataclass
class IngestResult:
    scan: Scan                    # filtered; status FAILED with a reason if unusable
    reduced: VoxelCloud | None    # None when failed
    seconds: float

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
        self.voxel_size = voxel_size_of(params)
        self.max_points = int(params.get("max_points", 60_000_000))
        self.min_voxels = int(params.get("min_voxels", 200))

    def process(self, scan: Scan, registered_neighbours=None) -> IngestResult:
        t0 = time.perf_counter()
        if scan.status == ScanStatus.FAILED:
            return IngestResult(scan, None, time.perf_counter() - t0)
        n = len(scan)
        if n > self.max_points:
            scan.fail(f"scan too large: {n} points > max_points {self.max_points} "
                      "(raise max_points or split the scan into chunks)")
            return IngestResult(scan, None, time.perf_counter() - t0)
        out = apply_filters(scan, self.filters, registered_neighbours)
        if out.status == ScanStatus.FAILED:
            return IngestResult(out, None, time.perf_counter() - t0)
        reduced = reduce(out.points, self.voxel_size, viewpoint=np.zeros(3))
        if len(reduced) < self.min_voxels:
            out.fail(f"too little left to register: {len(reduced)} voxels of {self.voxel_size} m "
                     f"(< min_voxels {self.min_voxels}) from {len(out)} points")
            return IngestResult(out, None, time.perf_counter() - t0)
        return IngestResult(out, reduced, time.perf_counter() - t0)

    @staticmethod
    def summary(result: IngestResult, n_in: int) -> str:
        rep = ", ".join(f"{k} {v}" for k, v in result.scan.filter_report.items() if v)
        vox = f"{len(result.reduced)} voxels" if result.reduced is not None else "no voxels"
        return f"{n_in} points in, {len(result.scan)} kept ({rep or 'nothing removed'}), {vox}"
