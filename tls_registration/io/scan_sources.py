"""Scan files as a source: E57 / PTX / LAS / PLY / PCD -> the input contract (ROS-free).

* :func:`scans_from_file` reads one file into :class:`FileScan` s: one per scan in the file (E57 and
  PTX hold several), each with its stamp and, when the file gives one, its pose as a prior.
* :func:`ingest_files` writes them as a bag that ``tls-registration process`` / ``run --bag`` consume:
  ``/scanner/points`` (sensor_msgs/PointCloud2, one per scan) and, for every scan whose file holds a
  pose, ``/tls/manual_prealignment`` (geometry_msgs/PoseWithCovarianceStamped, frame id = the scan id
  ``scan_NNNN`` it will get, logged 1 ms before its cloud).
* :class:`DirWatcher` finds new files in a folder in arrival order, once each file has stopped
  growing (used by ``ingest-files --watch DIR`` and by the scan_ingest node's ``watch_dir``).

Stamps (header stamp = scan start): E57 ``acquisitionStart`` (GPS time, converted to UTC with 18 leap
seconds), LAS: the smallest non-zero point GPS time (adjusted standard GPS time when the header says
so), otherwise the file's modification time; scans without their own time get strictly increasing stamps
(1 s apart). Log times in a written bag are synthetic: the first scan at its stamp + ``period_s``, then
one scan every ``period_s`` (a replay does not wait for the real gaps between setups).

Poses (E57 scan pose, PTX header transform, PCD VIEWPOINT, our PLY comment / LAS VLR) are ``T_file_scan``
and become the prior ``T_project_scan``: with priors on every scan the project frame is the file's
frame. Their sigma is ``sigma_xyz_m`` / ``sigma_rpy_deg`` (defaults as for ``--priors``).
Scan ids in the bag's priors assume the bag is the session's only scan source (index = order in the bag).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .scan_files import SUPPORTED_EXTENSIONS, ScanFileEntry, ScanFileError, read_scan_file

__all__ = [
    "FileScan",
    "scans_from_file",
    "file_scan_cloud",
    "prior_message",
    "ingest_files",
    "DirWatcher",
    "GPS_UNIX_OFFSET_S",
    "DEFAULT_SIGMA_XYZ_M",
    "DEFAULT_SIGMA_RPY_DEG",
]

GPS_UNIX_OFFSET_S = 315_964_800 - 18  # GPS epoch 1980-01-06 in Unix time, minus the leap seconds
DEFAULT_SIGMA_XYZ_M = (0.1, 0.1, 0.1)
DEFAULT_SIGMA_RPY_DEG = (1.0, 1.0, 5.0)
_STEP_NS = 1_000_000_000


@dataclass
class FileScan:
    path: Path
    entry_index: int  # position of the scan in its file
    entry: ScanFileEntry
    stamp_ns: int
    stamp_source: str  # 'e57 acquisitionStart' | 'las gps_time' | 'file mtime'

    @property
    def name(self) -> str:
        return self.entry.name or f"{self.path.stem}_{self.entry_index}"

    @property
    def pose(self) -> np.ndarray | None:
        return self.entry.pose


def _e57_starts(path: Path) -> list[int | None]:
    try:
        import pye57

        f = pye57.E57(str(path), mode="r")
    except Exception:
        return []
    out: list[int | None] = []
    try:
        for i in range(f.scan_count):
            try:
                t = float(f.get_header(i).acquisitionStart_dateTimeValue)
                out.append(int(round((t + GPS_UNIX_OFFSET_S) * 1e9)) if t > 0 and math.isfinite(t) else None)
            except Exception:
                out.append(None)
    finally:
        f.close()
    return out


def _las_start(path: Path, entry: ScanFileEntry) -> int | None:
    t = entry.attributes.get("gps_time")
    if t is None:
        try:
            import laspy

            with laspy.open(str(path)) as fh:
                hdr = fh.header
                if "gps_time" not in set(hdr.point_format.dimension_names):
                    return None
                las = fh.read()
                t = np.asarray(las.gps_time)
                adjusted = (
                    bool(int(hdr.global_encoding.value) & 1)
                    if hasattr(hdr.global_encoding, "value")
                    else bool(getattr(hdr.global_encoding, "gps_time_type", 0))
                )
        except Exception:
            return None
    else:
        adjusted = False
    t = np.asarray(t, dtype=np.float64)
    t = t[np.isfinite(t) & (t > 0)]
    if t.size == 0:
        return None
    s = float(t.min()) + (1e9 if adjusted else 0.0)
    if s < 1e8:  # GPS week seconds (legacy LAS): not an absolute time
        return None
    return int(round((s + GPS_UNIX_OFFSET_S) * 1e9))


def scans_from_file(path, prev_stamp_ns: int | None = None) -> list[FileScan]:
    """Every scan in ``path`` with its stamp (raises :class:`ScanFileError` for a bad file).

    ``prev_stamp_ns``: the previous scan's stamp in the sequence; a scan without its own time gets
    ``max(file mtime, previous + 1 s)`` so that stamps increase in arrival order."""
    path = Path(path)
    entries = read_scan_file(path)
    ext = path.suffix.lower()
    starts: list[int | None] = _e57_starts(path) if ext == ".e57" else []
    mtime = path.stat().st_mtime_ns
    out = []
    prev = prev_stamp_ns
    for k, e in enumerate(entries):
        stamp, src = None, "file mtime"
        if ext == ".e57" and k < len(starts) and starts[k] is not None:
            stamp, src = starts[k], "e57 acquisitionStart"
        elif ext in (".las", ".laz"):
            stamp = _las_start(path, e)
            src = "las gps_time" if stamp is not None else src
        if stamp is None:
            stamp = mtime if prev is None else max(mtime, prev + _STEP_NS)
        out.append(FileScan(path, k, e, int(stamp), src))
        prev = stamp
    return out


def _organised(e: ScanFileEntry):
    """(order, (rows, cols)) when the scan fills its grid, else None."""
    a = e.attributes
    if e.grid_shape is None or "ring" not in a or "column" not in a:
        return None
    rows, cols = e.grid_shape
    if rows < 2 or rows * cols != len(e):
        return None
    lin = np.asarray(a["ring"], np.int64) * cols + np.asarray(a["column"], np.int64)
    order = np.argsort(lin, kind="stable")
    if not np.array_equal(lin[order], np.arange(rows * cols)):
        return None
    return order, (rows, cols)


def file_scan_cloud(fs: FileScan, frame_id: str = "scanner"):
    """The scan as a PointCloud2 of the contract: x, y, z (float32, float64 when a coordinate exceeds
    1 km: georeferenced points), ``r`` reflectance (dB) when the file has it, intensity, deviation,
    colour as PCL's packed ``rgb`` (float32), ring/column grid indices; organised when the file's grid is
    complete."""
    from . import messages as M

    e = fs.entry
    pts = e.points
    attrs = {}
    for k in ("reflectance", "intensity", "deviation", "ring", "column"):
        if k in e.attributes:
            attrs[k] = np.asarray(e.attributes[k])
    if "reflectance" in attrs and "intensity" in attrs and np.shares_memory(attrs["reflectance"], attrs["intensity"]):
        del attrs["intensity"]
    if "intensity" in attrs and "reflectance" not in attrs:
        attrs["intensity"] = attrs["intensity"].astype(np.float32)
    if all(c in e.attributes for c in ("red", "green", "blue")):  # PCL's packed rgb (float32 bits 0x00RRGGBB)
        rgb = sum(np.asarray(e.attributes[c], np.uint32) << s for c, s in (("red", 16), ("green", 8), ("blue", 0)))
        attrs["rgb"] = rgb.astype(np.uint32).view(np.float32)
    big = pts.size and float(np.nanmax(np.abs(pts))) > 1000.0
    org = _organised(e)
    grid = None
    if org is not None:
        order, grid = org
        pts = pts[order]
        attrs = {k: v[order] for k, v in attrs.items() if k not in ("ring", "column")}
    return M.pointcloud(
        fs.stamp_ns,
        frame_id,
        pts,
        attrs,
        xyz_dtype=np.float64 if big else np.float32,
        grid_shape=grid,
        reflectance_name="r",
    )


def prior_message(fs: FileScan, scan_index: int, sigma_xyz_m=DEFAULT_SIGMA_XYZ_M, sigma_rpy_deg=DEFAULT_SIGMA_RPY_DEG):
    """/tls/manual_prealignment for a scan whose file holds a pose (None otherwise)."""
    from ..core.scan import scan_id
    from . import messages as M

    if fs.pose is None:
        return None
    sd = np.r_[
        np.broadcast_to(np.asarray(sigma_xyz_m, float), (3,)),
        np.radians(np.broadcast_to(np.asarray(sigma_rpy_deg, float), (3,))),
    ]
    return M.pose_with_covariance_stamped(fs.stamp_ns, scan_id(scan_index), np.asarray(fs.pose, float), np.diag(sd**2))


class _BagSink:
    """Writes scans (and priors) to an MCAP in arrival order with synthetic, increasing log times."""

    def __init__(self, out, frame_id, period_s, sigma_xyz_m, sigma_rpy_deg, chunk_points=None):
        from .bags import BagWriter

        self.w = BagWriter(out)
        self.frame_id, self.period_ns = frame_id, int(period_s * 1e9)
        self.sigma = (sigma_xyz_m, sigma_rpy_deg)
        self.chunk_points = chunk_points
        self.index = 0
        self.log_ns: int | None = None
        self.prev_stamp: int | None = None
        self.scans: list[dict] = []

    def add(self, fs: FileScan):
        from . import messages as M

        log = fs.stamp_ns + self.period_ns if self.log_ns is None else self.log_ns + self.period_ns
        self.log_ns = log
        prior = prior_message(fs, self.index, *self.sigma)
        if prior is not None:
            self.w.write_msg("/tls/manual_prealignment", M.POSE_WITH_COV_STAMPED, prior, log - 1_000_000)
        msg = file_scan_cloud(fs, self.frame_id)
        n_chunks = 1
        if self.chunk_points and len(fs.entry) > self.chunk_points:
            from ..core.chunks import split_cloud

            n_chunks = -(-len(fs.entry) // int(self.chunk_points))
            for j, c in enumerate(split_cloud(msg, n_chunks, _chunk_maker(msg))):
                self.w.write_msg("/scanner/points", M.POINTCLOUD2, c, log + j * 1000)
        else:
            self.w.write_msg("/scanner/points", M.POINTCLOUD2, msg, log)
        self.scans.append(
            {
                "index": self.index,
                "file": str(fs.path),
                "entry": fs.entry_index,
                "name": fs.name,
                "points": len(fs.entry),
                "stamp_ns": fs.stamp_ns,
                "stamp_source": fs.stamp_source,
                "prior": prior is not None,
                "chunks": n_chunks,
            }
        )
        self.index += 1
        self.prev_stamp = fs.stamp_ns

    def close(self):
        self.w.close()


def _chunk_maker(proto):
    from . import messages as M

    def make(frame_id, height, width, row_step, data):
        return M.T[M.POINTCLOUD2](
            header=M.header(M.stamp_ns(proto.header), frame_id),
            height=int(height),
            width=int(width),
            fields=proto.fields,
            is_bigendian=proto.is_bigendian,
            point_step=proto.point_step,
            row_step=int(row_step),
            data=np.ascontiguousarray(data),
            is_dense=proto.is_dense,
        )

    return make


def _add_file(sink: _BagSink, p, failed: list, log) -> None:
    """Every scan of file ``p`` into the bag; an unreadable file is listed in ``failed`` with the reason."""
    try:
        scans = scans_from_file(p, sink.prev_stamp)
    except ScanFileError as e:
        failed.append({"file": str(p), "reason": str(e)})
        if log:
            log(f"FAILED {p}: {e}")
        return
    for fs in scans:
        sink.add(fs)
        if log:
            s = sink.scans[-1]
            log(
                f"scan_{s['index']:04d}: {p} [{fs.entry_index}] {s['points']} points, stamp from "
                f"{fs.stamp_source}" + (", pose prior" if s["prior"] else "")
            )


def ingest_files(
    paths,
    out,
    *,
    frame_id: str = "scanner",
    period_s: float = 1.0,
    sigma_xyz_m=DEFAULT_SIGMA_XYZ_M,
    sigma_rpy_deg=DEFAULT_SIGMA_RPY_DEG,
    chunk_points: int | None = None,
    log=None,
) -> dict:
    """Scan files -> an input bag at ``out``. Files are taken in the given order, the scans of one file
    in file order. A file that cannot be read is listed under ``failed`` with the reason (the others
    are still written). Returns ``{"out", "scans": [...], "failed": [{"file", "reason"}]}``."""
    sink = _BagSink(out, frame_id, period_s, sigma_xyz_m, sigma_rpy_deg, chunk_points)
    failed = []
    try:
        for p in paths:
            _add_file(sink, p, failed, log)
    finally:
        sink.close()
    return {"out": str(out), "scans": sink.scans, "failed": failed}


def watch_to_bag(
    folder,
    out,
    *,
    settle_s: float = 2.0,
    poll_s: float = 0.5,
    idle_exit_s: float | None = None,
    existing: bool = True,
    stop=None,
    log=None,
    **kw,
) -> dict:
    """``ingest-files --watch DIR``: append every new file of ``folder`` to the bag ``out`` until
    ``stop()`` is true, Ctrl-C, or ``idle_exit_s`` without a new file. Unreadable files are listed
    under ``failed`` (a file that changes later is read again)."""
    sink = _BagSink(
        out,
        kw.pop("frame_id", "scanner"),
        kw.pop("period_s", 1.0),
        kw.pop("sigma_xyz_m", DEFAULT_SIGMA_XYZ_M),
        kw.pop("sigma_rpy_deg", DEFAULT_SIGMA_RPY_DEG),
        kw.pop("chunk_points", None),
    )
    watcher = DirWatcher(folder, settle_s=settle_s, existing=existing)
    failed = []
    last_new = time.monotonic()
    try:
        while not (stop and stop()):
            for p in watcher.poll():
                last_new = time.monotonic()
                _add_file(sink, p, failed, log)
            if idle_exit_s is not None and time.monotonic() - last_new > idle_exit_s:
                break
            time.sleep(poll_s)
    except KeyboardInterrupt:
        pass
    finally:
        sink.close()
    return {"out": str(out), "scans": sink.scans, "failed": failed}


class DirWatcher:
    """New scan files in a folder, in arrival order, each once it has stopped changing.

    ``poll()`` returns the paths that became ready since the last call: a file is ready when its size
    and modification time have not changed for ``settle_s`` seconds. Order: first seen, then mtime,
    then name. Hidden files (``.name``) and names ending in ``.part``/``.tmp`` (copy in progress) are
    ignored, so a writer that renames into place is never read early. A file that changes after it
    was handed out (rewritten, or completed after a pause) is handed out again.
    ``existing=False`` skips the files present at the first poll.
    """

    def __init__(self, folder, settle_s: float = 2.0, existing: bool = True, clock=time.monotonic):
        self.folder = Path(folder)
        self.settle_s = float(settle_s)
        self.clock = clock
        self._first_poll = True
        self.existing = existing
        self._seen: dict[str, tuple] = {}  # name -> (size, mtime_ns, stable_since, first_seen, done_sig)
        self._order = 0

    def _candidates(self):
        try:
            it = list(os.scandir(self.folder))
        except FileNotFoundError:
            return []
        out = []
        for d in it:
            n = d.name
            if (
                n.startswith(".")
                or n.lower().endswith((".part", ".tmp"))
                or not n.lower().endswith(SUPPORTED_EXTENSIONS)
            ):
                continue
            try:
                st = d.stat()
            except FileNotFoundError:
                continue
            if d.is_file():
                out.append((n, st.st_size, st.st_mtime_ns))
        return out

    def poll(self) -> list[Path]:
        now = self.clock()
        ready = []
        for name, size, mtime in self._candidates():
            rec = self._seen.get(name)
            if rec is None:
                self._order += 1
                done = (size, mtime) if (self._first_poll and not self.existing) else None
                self._seen[name] = [size, mtime, now, self._order, done]
                continue
            if (size, mtime) != (rec[0], rec[1]):
                rec[0], rec[1], rec[2] = size, mtime, now
                continue
            if rec[4] != (size, mtime) and now - rec[2] >= self.settle_s:
                rec[4] = (size, mtime)
                ready.append((rec[3], mtime, name))
        self._first_poll = False
        return [self.folder / n for _, _, n in sorted(ready)]
