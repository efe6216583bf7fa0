"""Scan files: E57, LAS/LAZ, PLY, PCD, PTX -> points in the scanner frame + attributes + pose prior.

``read_scan_file(path) -> list[ScanFileEntry]`` (one entry per scan in the file) and
``write_scan_file(path, points, attributes=None, pose=None)``; the format follows the extension.

* Points are (N, 3) float64 (float32 from binary PLY / PCD when that is exact, and from LAS when it
  keeps a tenth of the file's resolution) in the file's scan (scanner) frame; ``pose`` is the 4x4 ``T_file_scan``
  stored with the scan (E57 scan pose, PTX header transform, PCD VIEWPOINT, our LAS VLR / PLY comment)
  and becomes a *prior* for registration, or ``None`` when the file holds none.
* Attributes: ``reflectance`` (dB, float32), ``intensity``, ``deviation``, ``ring``/``column`` grid
  indices, colours ``red``/``green``/``blue``, and any further per-point field by its name.
* E57: several scans per file (pye57).  Points are read in the scan's own frame (``transform=False``),
  the scan pose is the prior.  E57 has no reflectance field: ``reflectance`` is written as
  ``intensity``; on reading, an intensity with negative values is also offered as ``reflectance``
  (dB values; a linear intensity is never negative).  ``ring``/``column`` <-> rowIndex/columnIndex.
* LAS/LAZ (laspy): coordinates with a 0.1 mm scale (the format's integer grid), other attributes as
  extra bytes, the pose in a VLR (user id ``TLS_REG``, record 1, 16 little-endian float64).
  LAZ needs a laspy backend (lazrs or laszip); without one a clear ``ScanFileError`` is raised.
* PLY: ascii and binary little/big endian, element ``vertex`` (our own reader/writer); the pose as a
  ``comment tls_pose`` line of 16 numbers (row-major).
* PCD: ascii and binary (``binary_compressed`` raises ``ScanFileError``); VIEWPOINT <-> pose.
* PTX: one or more scans, each with its header (columns, rows, scanner position, axes, 4x4
  transform with the translation in the last row -> pose = its transpose); points with all-zero
  coordinates are "no return" and dropped, ``ring``/``column`` keep the grid position.

Truncated or corrupt files raise ``ScanFileError`` naming the file and the reason.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import COLOUR_ALIASES, INTENSITY_ALIASES, SUPPORTED_EXTENSIONS, ScanFileEntry, ScanFileError, common_names
from .e57 import read_e57, write_e57
from .las import read_las, write_las
from .pcd import read_pcd, write_pcd
from .ply import read_ply, write_ply
from .ptx import read_ptx, write_ptx

__all__ = [
    "ScanFileError",
    "ScanFileEntry",
    "read_scan_file",
    "write_scan_file",
    "SUPPORTED_EXTENSIONS",
    "INTENSITY_ALIASES",
    "COLOUR_ALIASES",
]


def _ext(path) -> str:
    p = str(path).lower()
    for e in SUPPORTED_EXTENSIONS:
        if p.endswith(e):
            return e
    raise ScanFileError(f"{path}: unsupported scan file type (supported: {', '.join(SUPPORTED_EXTENSIONS)})")


def read_scan_file(path) -> list[ScanFileEntry]:
    """All scans in ``path``; raises ``ScanFileError`` for a missing, truncated or corrupt file."""
    path = Path(path)
    ext = _ext(path)
    if not path.is_file():
        raise ScanFileError(f"{path}: no such file")
    reader = {
        ".e57": read_e57,
        ".las": read_las,
        ".laz": read_las,
        ".ply": read_ply,
        ".pcd": read_pcd,
        ".ptx": read_ptx,
    }[ext]
    try:
        entries = reader(path)
    except ScanFileError:
        raise
    except Exception as exc:  # any decoder failure becomes a clear error
        raise ScanFileError(f"{path}: cannot read {ext[1:].upper()} file: {type(exc).__name__}: {exc}") from exc
    for e in entries:
        common_names(e.attributes)
        p = np.asarray(e.points)
        # float32 stays float32 (the binary PLY / PCD readers give it only where it is exact)
        e.points = np.ascontiguousarray(
            p, dtype=p.dtype if p.dtype in (np.float32, np.float64) else np.float64
        ).reshape(-1, 3)
        if not e.name:
            e.name = path.stem
    return entries


def write_scan_file(path, points, attributes=None, pose=None, *, binary: bool = True, name: str = "") -> None:
    """Write one scan (for E57 several: pass lists of points / attributes / poses)."""
    path = Path(path)
    ext = _ext(path)
    multi = isinstance(points, (list, tuple))
    if multi and ext != ".e57" and ext != ".ptx":
        raise ScanFileError(f"{path}: only E57 and PTX hold several scans")
    if multi:
        scans = list(points)
        attrs = list(attributes) if attributes is not None else [None] * len(scans)
        poses = list(pose) if pose is not None else [None] * len(scans)
    else:
        scans, attrs, poses = [points], [attributes], [pose]
    norm = []
    for p, a, T in zip(scans, attrs, poses):
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        a = {k: np.asarray(v) for k, v in (a or {}).items()}
        for k, v in a.items():
            if v.shape[0] != p.shape[0]:
                raise ScanFileError(f"{path}: attribute {k!r} has {v.shape[0]} values for {p.shape[0]} points")
        if T is not None:
            T = np.asarray(T, dtype=np.float64)
            if T.shape != (4, 4):
                raise ScanFileError(f"{path}: pose must be 4x4")
        norm.append((p, a, T))
    if ext == ".e57":
        write_e57(path, norm, name)
    elif ext in (".las", ".laz"):
        write_las(path, *norm[0], laz=ext == ".laz")
    elif ext == ".ply":
        write_ply(path, *norm[0], binary=binary)
    elif ext == ".pcd":
        write_pcd(path, *norm[0], binary=binary)
    else:
        write_ptx(path, norm)


# ------------------------------------------------------------------------------------------- E57
