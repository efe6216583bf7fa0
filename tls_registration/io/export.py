"""`tls-registration export DIR --to FORMAT`: a result folder's registered scans into the user's tools.

Formats (``FORMATS``): ``e57`` (one file, every scan with its pose), ``las`` / ``laz`` (one merged cloud),
``ptx`` (a file per scan, the registration in its header), ``cloudcompare`` (a 4x4 matrix .txt per scan),
``csv`` (one row per scan: position, omega/phi/kappa, sigmas). Writers: io/export_clouds.py and
io/export_poses.py; the points and poses: io/export_source.py.

Output frame: ``project`` (the adjusted poses of poses.json), or with ``crs='EPSG:nnnn'`` the projected CRS
through core/georeference.py (needs an ENU project frame: poses.json ``project_frame: enu`` with its
``site_reference``, or a first-scan frame the control points tied to the site: its
``site_reference.T_enu_project``). LAS/LAZ and the CSV positions are transformed exactly; the per-scan rigid
poses of E57, PTX and CloudCompare are exact at the scan origin, and an export whose rigid pose departs from
the exact transform by more than ``rigid_tolerance_m`` at any exported point (E57, PTX) is refused, the
figure named.

Beside the output an ``.export.json`` (a folder's ``export.json``) states the source of the points, the
frame, the CRS (WKT) and the transformation, the scans exported and, for a CRS, each scan's scale factor and
rigid-pose error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.georeference import GeoreferenceError, ProjectToCrs, crs_of
from . import export_clouds as C
from . import export_poses as P
from .export_source import ExportError, ExportScan, ResultFolder
from .results import write_json

FORMATS = ("e57", "las", "laz", "ptx", "cloudcompare", "csv")
_DEFAULT_NAMES = {
    "e57": "registered.e57",
    "las": "registered.las",
    "laz": "registered.laz",
    "ptx": "ptx",
    "cloudcompare": "cloudcompare",
    "csv": "poses.csv",
}


def thin(s: ExportScan, voxel: float | None) -> ExportScan:
    """One measured point per ``voxel`` cube (the first in scan order; in the scanner frame): a point
    keeps its own coordinates and attributes, never a centroid."""
    if not voxel:
        return s
    keys = np.floor(s.points / float(voxel)).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    first.sort()
    s.points = s.points[first]
    s.attributes = {k: v[first] for k, v in s.attributes.items()}
    return s


def _georeference(rf: ResultFolder, crs: str | None) -> ProjectToCrs | None:
    if not crs:
        return None
    frame = rf.poses.get("project_frame")
    ref = rf.poses.get("site_reference")
    if crs == "site":
        crs = (ref or {}).get("crs")
        if not crs:
            raise ExportError("--crs site: this result's site has no crs (params site.crs: 'EPSG:nnnn')")
    tied = (ref or {}).get("T_enu_project")  # a first-scan frame the control points tied to the site
    if not ref or (frame != "enu" and tied is None):
        raise ExportError(
            f"--crs {crs}: the project frame of this result is {frame!r}, not tied to the Earth; georeferencing "
            "needs a run in an east-north-up project frame (prealignment.project_frame: enu and a site section) "
            "or control points of role 'control' in the site's CRS (two apart in plan)"
        )
    try:
        geo = ProjectToCrs(crs_of(crs), (ref["lat_deg"], ref["lon_deg"], ref["h_m"]))
        return geo if frame == "enu" else geo.with_site_transform(np.asarray(tied, float))
    except GeoreferenceError as e:
        raise ExportError(str(e)) from None


def _far_points(p: np.ndarray, k: int = 2000) -> np.ndarray:
    """The ``k`` points farthest from the scanner (where a rigid pose's error is largest) plus an even
    subset: enough to bound the rigid error without transforming a whole scan twice."""
    if len(p) <= 2 * k:
        return p
    r = np.einsum("ij,ij->i", p, p)
    far = np.argpartition(r, -k)[-k:]
    even = np.linspace(0, len(p) - 1, k).astype(int)
    return p[np.concatenate([far, even])]


def export_result(
    folder,
    fmt: str,
    out=None,
    crs: str | None = None,
    scan_ids: list[str] | None = None,
    voxel: float | None = None,
    bag=None,
    rigid_tolerance_m: float = 0.002,
    las_scale: float = 1e-4,
    log=None,
) -> dict:
    """Export a result folder; returns a summary (what the CLI prints and .export.json holds)."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r} (formats: {', '.join(FORMATS)})")
    if voxel is not None and not voxel > 0:
        raise ExportError(f"--voxel must be > 0 (got {voxel})")
    rf = ResultFolder.open(folder, bag)
    geo = _georeference(rf, crs)
    out = Path(out) if out else Path(folder) / "export" / _DEFAULT_NAMES[fmt]
    to_dir = fmt in ("ptx", "cloudcompare")
    if to_dir:
        out.mkdir(parents=True, exist_ok=True)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
    rows = rf.placed(scan_ids)
    info = _summary(rf, fmt, out, geo, rows, scan_ids)
    poses = _OutputPoses(geo, info, fmt, rigid_tolerance_m)
    if fmt in ("cloudcompare", "csv"):
        info["source"] = "poses.json"
        _export_poses(rf, fmt, out, geo, rows, info, poses)
        info["points"] = 0
    else:
        info["source"] = rf.source
        info["points"] = _export_points(rf, fmt, out, geo, scan_ids, voxel, las_scale, log or (lambda _m: None), poses)
        info["voxel_m"] = voxel
    if geo is not None and fmt in ("e57", "ptx", "cloudcompare"):  # the CRS beside a format without a field for it
        prj = out / "crs.prj" if to_dir else out.with_suffix(".prj")
        prj.write_text(geo.crs.to_wkt() + "\n")
        info["crs_file"] = str(prj)
    side = out / "export.json" if to_dir else out.with_name(out.name + ".export.json")
    write_json(side, info)
    return info


def _summary(rf: ResultFolder, fmt: str, out: Path, geo: ProjectToCrs | None, rows, scan_ids) -> dict:
    """The export's summary as far as it is known before writing: format, output, result folder, frame,
    the scans exported and (without a selection) the scans not placed; for a CRS its WKT, the
    transformation and the per-scan figures filled in while writing."""
    info: dict = {
        "format": fmt,
        "out": str(out),
        "result": str(rf.folder),
        "frame": geo.crs.to_string() if geo else "project",
        "scans": [s["id"] for s in rows],
        "not_placed": [s["id"] for s in rf.poses["scans"] if s["id"] not in {r["id"] for r in rows} and not scan_ids],
    }
    if geo is not None:
        info["crs_wkt"] = geo.crs.to_wkt()
        info["transformation"] = geo.description
        info["per_scan"] = {}
    return info


class _OutputPoses:
    """A scan's pose in the output frame: the project pose, or with a CRS the rigid pose exact at the scan
    origin, its scale factor recorded in the summary's ``per_scan``; :meth:`checked` also measures the
    rigid pose's departure from the exact transformation at the scan's far points and refuses the export
    beyond ``rigid_tolerance_m`` (the formats that hold one rigid pose per scan)."""

    def __init__(self, geo: ProjectToCrs | None, info: dict, fmt: str, rigid_tolerance_m: float):
        self.geo, self.info, self.fmt, self.tol = geo, info, fmt, rigid_tolerance_m

    def pose_out(self, s_id: str, T: np.ndarray) -> np.ndarray:
        geo = self.geo
        if geo is None:
            return T
        Tc = geo.rigid_at(T)
        k, _ = geo.scale_and_rotation(T[:3, 3])
        self.info["per_scan"].setdefault(s_id, {})["scale_factor"] = k
        return Tc

    def checked(self, s: ExportScan) -> tuple[ExportScan, np.ndarray]:
        geo, info, rigid_tolerance_m = self.geo, self.info, self.tol
        T = self.pose_out(s.id, s.T_project_scan)
        if geo is not None:
            err = geo.rigid_error(s.T_project_scan, _far_points(s.points))
            info["per_scan"][s.id]["rigid_error_m"] = err
            if err > rigid_tolerance_m:
                raise ExportError(
                    f"{s.id}: in {geo.crs.to_string()} a rigid {self.fmt.upper()} pose departs from the exact "
                    f"transformation by {err * 1000:.1f} mm at the scan's far points (scale factor "
                    f"{info['per_scan'][s.id]['scale_factor']:.6f}) > {rigid_tolerance_m * 1000:.1f} mm: "
                    "export LAS/LAZ (exact per point), or raise --rigid-tolerance"
                )
        return s, T


def _export_poses(rf: ResultFolder, fmt: str, out: Path, geo, rows, info: dict, poses: _OutputPoses) -> None:
    """The pose-only formats from poses.json: a CloudCompare matrix per scan, or the CSV (a row per scan,
    its orientation through the local Jacobian's rotation for a CRS, the frame in the comments)."""
    if fmt == "cloudcompare":
        for s in rows:
            P.write_cloudcompare(out, s["id"], poses.pose_out(s["id"], s["T_project_scan"]))
        return
    lines = []
    for s in rows:
        T = poses.pose_out(s["id"], s["T_project_scan"])
        R = np.eye(3) if geo is None else geo.scale_and_rotation(s["T_project_scan"][:3, 3])[1]
        lines.append(P.csv_row(s, T, s["covariance"], R))
    comments = [f"tls_registration export of {rf.folder}", f"frame: {info['frame']}"]
    if geo is not None:
        comments.append(f"transformation: {geo.description}")
        comments.append("orientation: rigid pose exact at the scan origin (local Jacobian's rotation)")
    P.write_csv(out, lines, comments)


def _export_points(rf: ResultFolder, fmt, out: Path, geo, scan_ids, voxel, las_scale, say, poses: _OutputPoses) -> int:
    """The point formats, scan by scan (thinned to ``voxel``): E57 (one file, rigid poses checked), LAS/LAZ
    (one merged cloud, every point transformed exactly) or PTX (a file per scan, rigid poses checked).
    Returns the number of points written."""

    def scans():
        for s in rf.scans(scan_ids):
            s = thin(s, voxel)
            say(f"  {s.id}: {len(s.points)} points")
            yield s

    n_points = 0
    if fmt == "e57":
        counted = []

        def counting():
            for s, T in map(poses.checked, scans()):
                counted.append(len(s.points))
                yield s, T

        C.write_e57(out, counting())
        n_points = sum(counted)
    elif fmt in ("las", "laz"):
        first_rgb = _any_rgb(rf, scan_ids)
        n_points = C.write_las(
            out,
            scans(),
            (lambda s: geo.points(s.points_project())) if geo else (lambda s: s.points_project()),
            first_rgb,
            geo.crs if geo else None,
            las_scale,
        )
    else:
        for s in scans():
            s, T = poses.checked(s)
            C.write_ptx(out / f"{s.id}.ptx", s, T)
            n_points += len(s.points)
    return n_points


def _any_rgb(rf: ResultFolder, scan_ids) -> bool:
    """Whether the first placed scan carries colour (the LAS point format is fixed before the first point):
    a cheap look at the source's first cloud."""
    for s in rf.scans(scan_ids):
        return C.has_rgb(s.attributes)
    return False
