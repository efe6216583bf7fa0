"""The scans of a result folder, for export: each placed scan's points (scanner frame), attributes and
adjusted pose.

A result folder (what `tls-registration process` / `run` / the field display write) holds poses.json
(the adjusted ``T_project_scan`` and covariance of every scan, its status), session.mcap (what the graph
published: /tls/scans are the *reduced* scans, voxel centroids in frame ``scan_NNNN``) and timing.json
(the input bag's path, ``process`` only). The points come from, in this order:

1. the input bag given (``bag=``) or named in timing.json: /scanner/points, the scans as measured (chunked
   scans reassembled as the ingest does), matched to poses.json by their header stamp (the scan's
   ``stamp_ns``; scans with equal stamps in the order they came);
2. else session.mcap's /tls/scans (frame id = scan id): the reduced scan, what the registration used.

Attributes kept: ``intensity`` (a field named intensity, i, scalar_Intensity, Intensity), ``reflectance``
(dB: r, reflectance), colour (``rgb`` / ``rgba`` packed as in PCL, or red/green/blue fields) as
``red``/``green``/``blue`` uint8, and the ``ring``/``column`` grid of an organised cloud (PTX needs it).
Points with non-finite coordinates are dropped (a scanner's "no return").
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.chunks import Assembled, ChunkAssembler, parse_chunk_frame
from ..core.scan import PLACED
from . import pointcloud2
from .bags import BagReader
from .messages import stamp_ns as header_stamp_ns
from .results import read_poses

INTENSITY_FIELDS = ("intensity", "Intensity", "scalar_Intensity", "i")
REFLECTANCE_FIELDS = ("r", "reflectance", "Reflectance")


class ExportError(ValueError):
    """A result folder that cannot be exported; the message says why (the CLI prints it, exit 2)."""


@dataclass
class ExportScan:
    """One placed scan: points in its scanner frame, its adjusted pose in ``project``."""

    index: int
    id: str
    stamp_ns: int
    status: str
    T_project_scan: np.ndarray
    covariance: np.ndarray | None
    points: np.ndarray  # (N, 3) float64, scanner frame
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    grid_shape: tuple[int, int] | None = None

    def points_project(self) -> np.ndarray:
        """The registered points: T_project_scan applied (float64)."""
        T = self.T_project_scan
        return self.points @ T[:3, :3].T + T[:3, 3]


def cloud_arrays(msg) -> tuple[np.ndarray, dict[str, np.ndarray], tuple[int, int] | None]:
    """(points float64, attributes, grid) of a PointCloud2 with the attributes an export keeps."""
    pts, _, grid = pointcloud2.decode(msg)
    dt = pointcloud2.field_dtype(msg)
    cols = pointcloud2.decode_fields(msg)
    attrs: dict[str, np.ndarray] = {}
    for nm in INTENSITY_FIELDS:
        if nm in dt.names:
            attrs["intensity"] = cols[nm].astype(np.float32)
            break
    for nm in REFLECTANCE_FIELDS:
        if nm in dt.names:
            attrs["reflectance"] = cols[nm].astype(np.float32)
            break
    packed = next((nm for nm in ("rgb", "rgba") if nm in dt.names), None)
    if packed is not None:
        v = cols[packed]
        u = v.view(np.uint32) if v.dtype.itemsize == 4 else v.astype(np.uint32)
        attrs["red"] = ((u >> 16) & 0xFF).astype(np.uint8)
        attrs["green"] = ((u >> 8) & 0xFF).astype(np.uint8)
        attrs["blue"] = (u & 0xFF).astype(np.uint8)
    elif all(c in dt.names for c in ("red", "green", "blue")):
        for c in ("red", "green", "blue"):
            v = cols[c]
            attrs[c] = (
                (v >> 8).astype(np.uint8) if v.dtype.itemsize > 1 and v.max(initial=0) > 255 else v.astype(np.uint8)
            )
    if grid is not None:
        idx = np.arange(pts.shape[0])
        attrs["ring"] = (idx // grid[1]).astype(np.uint32)
        attrs["column"] = (idx % grid[1]).astype(np.uint32)
    ok = np.all(np.isfinite(pts), axis=1)
    if not ok.all():
        pts = pts[ok]
        attrs = {k: v[ok] for k, v in attrs.items()}
    return np.asarray(pts, np.float64), attrs, grid


def _input_bag(folder: Path, bag) -> Path | None:
    if bag is not None:
        p = Path(bag)
        if not p.exists():
            raise ExportError(f"{p}: no such bag")
        return p
    try:
        named = json.loads((folder / "timing.json").read_text())["summary"]["bag"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    for p in (Path(named), folder / named):
        if p.exists():
            return p
    return None


def _bag_clouds(bag: Path) -> Iterator[tuple[int, object]]:
    """(header stamp, message) of every complete scan of an input bag's /scanner/points, in bag order."""
    asm = ChunkAssembler()
    for m in BagReader(bag, ["/scanner/points"]):
        try:
            msg = m.decode()
            chunk = parse_chunk_frame(msg.header.frame_id)
        except Exception:
            continue  # the ingest failed this scan too: it has no pose
        if chunk is None:
            yield header_stamp_ns(msg.header), msg
            continue
        r = asm.add(msg, m.log_time_ns)
        if isinstance(r, Assembled):
            yield r.stamp_ns, r.msg


def _session_clouds(folder: Path) -> Iterator[tuple[str, object]]:
    mcap = folder / "session.mcap"
    if not mcap.exists():
        return
    for m in BagReader(mcap, ["/tls/scans"]):
        msg = m.decode()
        yield msg.header.frame_id, msg


@dataclass
class ResultFolder:
    """poses.json of a result folder and where its points come from (``source``: 'input bag PATH' or
    'session.mcap /tls/scans (reduced)')."""

    folder: Path
    poses: dict
    bag: Path | None
    source: str

    @classmethod
    def open(cls, folder, bag=None) -> ResultFolder:
        folder = Path(folder)
        if not folder.is_dir():
            raise ExportError(f"{folder}: not a result folder (no such directory)")
        if not (folder / "poses.json").exists():
            raise ExportError(f"{folder}: not a result folder (no poses.json; run `tls-registration process` first)")
        try:
            poses = read_poses(folder / "poses.json")
        except (ValueError, KeyError) as e:
            raise ExportError(f"{folder / 'poses.json'}: unreadable: {e}") from None
        b = _input_bag(folder, bag)
        if b is not None:
            return cls(folder, poses, b, f"input bag {b}")
        if (folder / "session.mcap").exists():
            return cls(folder, poses, None, "session.mcap /tls/scans (reduced scans)")
        raise ExportError(f"{folder}: no points: neither the input bag (--bag) nor session.mcap found")

    def placed(self, ids: list[str] | None = None) -> list[dict]:
        """poses.json entries of the placed scans (registered or flagged), optionally only ``ids``."""
        rows = [s for s in self.poses["scans"] if s["status"] in PLACED and s["T_project_scan"] is not None]
        if ids:
            want = set(ids)
            unknown = want - {s["id"] for s in self.poses["scans"]}
            if unknown:
                raise ExportError(f"unknown scan id(s): {', '.join(sorted(unknown))}")
            unplaced = sorted(want - {s["id"] for s in rows})
            if unplaced:
                status = {s["id"]: s["status"] for s in self.poses["scans"]}
                raise ExportError("not placed, no pose to export: " + ", ".join(f"{i} ({status[i]})" for i in unplaced))
            rows = [s for s in rows if s["id"] in want]
        if not rows:
            raise ExportError(f"{self.folder}: no placed scan to export")
        return rows

    def scans(self, ids: list[str] | None = None) -> Iterator[ExportScan]:
        """The placed scans (one at a time: a campaign's points are never all in memory here)."""
        rows = self.placed(ids)
        if self.bag is not None:
            by_stamp: dict[int, list[dict]] = {}
            for s in sorted(self.poses["scans"], key=lambda s: s["index"]):
                by_stamp.setdefault(int(s["stamp_ns"]), []).append(s)
            want = {s["index"] for s in rows}
            found = set()
            for stamp, msg in _bag_clouds(self.bag):
                q = by_stamp.get(int(stamp))
                if not q:
                    continue
                s = q.pop(0)
                if s["index"] in want:
                    found.add(s["index"])
                    yield self._scan(s, msg)
            missing = want - found
        else:
            want = {s["id"]: s for s in rows}
            found = set()
            for sid, msg in _session_clouds(self.folder):
                s = want.get(sid)
                if s is not None and s["index"] not in found:
                    found.add(s["index"])
                    yield self._scan(s, msg)
            missing = {s["index"] for s in rows} - found
        if missing:
            raise ExportError(
                f"{len(missing)} placed scan(s) not found in {self.source}: "
                + ", ".join(s["id"] for s in rows if s["index"] in missing)
            )

    @staticmethod
    def _scan(s: dict, msg) -> ExportScan:
        pts, attrs, grid = cloud_arrays(msg)
        return ExportScan(
            s["index"], s["id"], int(s["stamp_ns"]), s["status"], s["T_project_scan"], s["covariance"], pts, attrs, grid
        )
