"""Registered point clouds out: E57 (every scan with its pose), a merged LAS 1.4 / LAZ, PTX per scan.

Each writer takes the scans one at a time (:class:`~tls_registration.io.export_source.ExportScan`) and the
pose each scan gets in the output frame (``T_out_scan``: the adjusted ``T_project_scan``, or its rigid pose
in a CRS); the merged LAS/LAZ takes a function giving each scan's points in the output frame (exact, point by
point, for a CRS).

* E57 (pye57 / libE57): one Data3D per scan, named by its scan id, points in the scanner frame (as measured,
  float32 as the bag holds them), the registration in the E57 ``pose`` (quaternion w, x, y, z + translation):
  readers that apply poses (pye57 ``transform=True``, CloudCompare, Cyclone, SCENE) place the scans.
  ``intensity`` is the scan's intensity or, without one, its reflectance (dB) with the E57 intensityLimits
  of the values; colour 0-255; rowIndex/columnIndex for an organised scan. The CRS, when given, goes into
  a ``.prj`` (WKT) beside the file: pye57 fixes the E57 root's ``coordinateMetadata`` to an empty string
  when it creates a file (libE57 lets a node be set only once).
* LAS 1.4 / LAZ (laspy; LAZ by lazrs): point format 6, 7 with RGB; coordinates at ``scale`` (0.1 mm
  default) from an offset at the first scan's origin; point source id = scan index; GPS time = the scan's
  stamp as adjusted standard GPS time (GPS seconds - 1e9, global encoding bit 0 set; every point of a scan
  gets the scan's start: the bag has no per-point time); intensity (uint16): an intensity in [0, 1] x 65535,
  an integer intensity as is, a reflectance (dB) mapped linearly from ``REFLECTANCE_RANGE_DB`` to
  0..65535 and kept exactly as the extra-bytes dimension ``reflectance`` (float32); RGB 8 -> 16 bit (x 257).
  The CRS as OGC WKT (LAS 1.4 WKT VLR, global encoding bit 4).
* PTX (Leica): one file per scan, ascii: columns, rows, the registered scanner position, its three axes,
  the 4x4 transformation (transposed, translation in the last row), then the points in the scanner frame
  (x y z intensity [r g b]), column by column; intensity in [0, 1] (as for LAS, / 65535). An organised
  scan keeps its grid (missing points 0 0 0 0: PTX's "no return"), an unorganised one is one column.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from .export_source import ExportError, ExportScan

#: reflectance (dB) mapped to LAS/PTX intensity 0..1 linearly over this range (clipped): RIEGL's
#: reflectance of natural targets lies within it (a white diffuse target = 0 dB)
REFLECTANCE_RANGE_DB = (-30.0, 10.0)
#: GPS epoch (1980-01-06) in Unix seconds, and GPS - UTC (leap seconds since 2017-01-01)
GPS_EPOCH_UNIX_S = 315_964_800
GPS_LEAP_S = 18


def intensity01(attrs: dict) -> np.ndarray | None:
    """The scan's intensity in [0, 1] (see the module's docstring), or None without intensity/reflectance."""
    if "intensity" in attrs:
        v = np.asarray(attrs["intensity"], np.float64)
        hi = float(np.max(v, initial=0.0))
        if hi <= 1.0 and float(np.min(v, initial=0.0)) >= 0.0:
            return v
        if float(np.min(v, initial=0.0)) >= 0.0 and hi <= 65535.0:
            return v / (255.0 if hi <= 255.0 else 65535.0)
    if "reflectance" in attrs or "intensity" in attrs:
        v = np.asarray(attrs.get("reflectance", attrs.get("intensity")), np.float64)
        lo, hi = REFLECTANCE_RANGE_DB
        return np.clip((v - lo) / (hi - lo), 0.0, 1.0)
    return None


def has_rgb(attrs: dict) -> bool:
    return all(c in attrs for c in ("red", "green", "blue"))


def adjusted_gps_time(stamp_ns: int) -> float:
    """A Unix stamp (UTC, ns) as LAS adjusted standard GPS time (s)."""
    return stamp_ns * 1e-9 - GPS_EPOCH_UNIX_S + GPS_LEAP_S - 1e9


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


# ------------------------------------------------------------------------------------------------ E57
def write_e57(path: Path, scans: Iterable[tuple[ExportScan, np.ndarray]]) -> int:
    """Every scan into one E57 with its pose ``T_out_scan``; returns the number of scans."""
    import pye57

    path.unlink(missing_ok=True)
    f = pye57.E57(str(path), mode="w")
    n = 0
    try:
        for s, T in scans:
            p = s.points
            if len(p) == 0:
                continue
            data = {"cartesianX": p[:, 0].copy(), "cartesianY": p[:, 1].copy(), "cartesianZ": p[:, 2].copy()}
            inten = s.attributes.get("intensity", s.attributes.get("reflectance"))
            if inten is not None:
                data["intensity"] = np.asarray(inten, np.float64)
            if has_rgb(s.attributes):
                for c, k in (("red", "colorRed"), ("green", "colorGreen"), ("blue", "colorBlue")):
                    data[k] = np.asarray(s.attributes[c], np.uint8)
            if "ring" in s.attributes and s.grid_shape is not None and max(s.grid_shape) <= 65536:
                data["rowIndex"] = np.asarray(s.attributes["ring"], np.int64)
                data["columnIndex"] = np.asarray(s.attributes["column"], np.int64)
            f.write_scan_raw(data, name=s.id, rotation=_quat_wxyz(T[:3, :3]), translation=T[:3, 3].copy())
            n += 1
    finally:
        f.close()
    return n


# ------------------------------------------------------------------------------------------------ LAS
class LasWriter:
    """A merged LAS 1.4 / LAZ written scan by scan (laspy's chunked writer: one scan in memory)."""

    def __init__(self, path: Path, origin: np.ndarray, rgb: bool, crs=None, scale: float = 1e-4):
        import laspy

        self.path = Path(path)
        laz = self.path.suffix.lower() == ".laz"
        if laz and not laspy.LazBackend.detect_available():
            raise ExportError("LAZ needs lazrs (pip install lazrs): not installed")
        hdr = laspy.LasHeader(point_format=7 if rgb else 6, version="1.4")
        hdr.offsets = np.floor(np.asarray(origin, float))
        hdr.scales = np.array([scale] * 3)
        hdr.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
        hdr.add_extra_dim(laspy.ExtraBytesParams(name="reflectance", type=np.float32, description="dB"))
        hdr.generating_software = "tls_registration export"
        hdr.system_identifier = "TLS registration"
        if crs is not None:
            hdr.add_crs(crs)
        self.header = hdr
        self.rgb = rgb
        self.scale = scale
        self._w = laspy.open(str(self.path), mode="w", header=hdr, do_compress=laz)
        self.count = 0
        self.limit = scale * 2.0**31 * 0.999  # int32 coordinates from the offset

    def add(self, s: ExportScan, points_out: np.ndarray) -> None:
        import laspy

        if not 0 <= s.index <= 65535:
            raise ExportError(f"{s.id}: scan index {s.index} does not fit LAS point source id (0..65535)")
        d = np.abs(points_out - self.header.offsets).max(initial=0.0)
        if d > self.limit:
            raise ExportError(f"{s.id}: {d:.0f} m from the LAS offset: beyond the int32 grid at scale {self.scale}")
        rec = laspy.ScaleAwarePointRecord.zeros(len(points_out), header=self.header)
        rec.x, rec.y, rec.z = points_out[:, 0], points_out[:, 1], points_out[:, 2]
        rec.point_source_id = np.full(len(points_out), s.index, np.uint16)
        rec.gps_time = np.full(len(points_out), adjusted_gps_time(s.stamp_ns))
        i01 = intensity01(s.attributes)
        if i01 is not None:
            rec.intensity = np.round(i01 * 65535.0).astype(np.uint16)
        if "reflectance" in s.attributes:
            rec.reflectance = np.asarray(s.attributes["reflectance"], np.float32)
        else:
            rec.reflectance = np.full(len(points_out), np.nan, np.float32)
        if self.rgb:
            for c in ("red", "green", "blue"):
                v = s.attributes.get(c)
                rec[c] = np.zeros(len(points_out), np.uint16) if v is None else np.asarray(v, np.uint16) * 257
        self._w.write_points(rec)
        self.count += len(points_out)

    def close(self) -> None:
        self._w.close()


def write_las(
    path: Path,
    scans: Iterable[ExportScan],
    points_out: Callable[[ExportScan], np.ndarray],
    rgb: bool,
    crs=None,
    scale: float = 1e-4,
) -> int:
    """The scans merged into one LAS/LAZ; returns the number of points."""
    w = None
    try:
        for s in scans:
            p = points_out(s)
            if w is None:
                origin = p.min(axis=0) if len(p) else np.zeros(3)
                w = LasWriter(path, origin, rgb, crs, scale)
            w.add(s, p)
    finally:
        if w is not None:
            w.close()
    return 0 if w is None else w.count


# ------------------------------------------------------------------------------------------------ PTX
def write_ptx(path: Path, s: ExportScan, T: np.ndarray) -> None:
    """One scan as a PTX file with its registration ``T_out_scan`` in the header."""
    p = s.points
    a = s.attributes
    if s.grid_shape is not None and "ring" in a:
        rows, cols = s.grid_shape
        slot = np.asarray(a["column"], np.int64) * rows + np.asarray(a["ring"], np.int64)
    else:
        rows, cols = len(p), 1
        slot = np.arange(len(p))
    rgb = has_rgb(a)
    grid = np.zeros((rows * cols, 7 if rgb else 4))
    grid[slot, :3] = p
    i01 = intensity01(a)
    grid[slot, 3] = 0.5 if i01 is None else i01
    if rgb:
        for k, c in enumerate(("red", "green", "blue")):
            grid[slot, 4 + k] = a[c]
    with open(path, "w") as fh:
        fh.write(f"{cols}\n{rows}\n")
        fh.write(" ".join(f"{x:.6f}" for x in T[:3, 3]) + "\n")
        for k in range(3):
            fh.write(" ".join(f"{x:.9f}" for x in T[:3, k]) + "\n")
        for k in range(4):
            fh.write(" ".join(f"{x:.9f}" if k < 3 or j == 3 else f"{x:.6f}" for j, x in enumerate(T.T[k])) + "\n")
        fmt = ["%.6f"] * 3 + ["%.6f"] + (["%d"] * 3 if rgb else [])
        np.savetxt(fh, grid, fmt=fmt)
