"""PCD: ascii and binary (``binary_compressed`` is refused), VIEWPOINT <-> pose."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .common import ScanFileEntry, ScanFileError, quat_wxyz
from .table import grid_shape, read_header_lines, read_records, table_fields, write_table

_PCD_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("I", 8): "i8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("U", 8): "u8",
}


def read_pcd(path: Path) -> list[ScanFileEntry]:
    """The header (fields, sizes, types, counts, grid, VIEWPOINT), then the body as ascii rows or binary records."""
    with open(path, "rb") as fh:
        lines = read_header_lines(fh, path, b"DATA")
        body_start = fh.tell()
        hdr = _pcd_header(lines, path)
        names, sizes, counts, n, width, height = _pcd_layout(hdr, path)
        parts = _pcd_parts(hdr, names, sizes, counts, path)
        pose = _pcd_pose(hdr, path)
        mode = hdr["DATA"][0].lower() if hdr["DATA"] else ""
        dt = np.dtype([(nm, "<" + d, (ct,)) if ct > 1 else (nm, "<" + d) for nm, d, ct in parts])
        if mode == "ascii":
            arr = _pcd_ascii_rows(fh, path, parts, dt, n)
        elif mode == "binary":
            fh.seek(body_start)
            have = path.stat().st_size - body_start
            if have < n * dt.itemsize:
                raise ScanFileError(f"{path}: truncated PCD: {max(have, 0)} of {n * dt.itemsize} data bytes")
            pts, attrs = read_records(
                fh, dt, n, [nm for nm, _, _ in parts if nm not in ("x", "y", "z") and not nm.startswith("_pad")]
            )
            return [ScanFileEntry(pts, attrs, pose, path.stem, _pcd_grid(attrs, width, height, n))]
        elif mode == "binary_compressed":
            raise ScanFileError(
                f"{path}: PCD binary_compressed (LZF) is not supported; "
                "re-save as binary or ascii (pcl_convert_pcd_ascii_binary)"
            )
        else:
            raise ScanFileError(f"{path}: unknown PCD DATA mode {mode!r}")
    pts = np.column_stack([arr["x"], arr["y"], arr["z"]]).astype(np.float64)
    attrs = {
        nm: np.ascontiguousarray(arr[nm])
        for nm, _, _ in parts
        if nm not in ("x", "y", "z") and not nm.startswith("_pad")
    }
    return [ScanFileEntry(pts, attrs, pose, path.stem, _pcd_grid(attrs, width, height, n))]


def _pcd_header(lines: list[str], path: Path) -> dict[str, list[str]]:
    """Header keywords (upper case) -> their tokens; FIELDS, SIZE, TYPE and DATA are required."""
    hdr: dict[str, list[str]] = {}
    for ln in lines:
        if not ln or ln.startswith("#"):
            continue
        tok = ln.split()
        hdr[tok[0].upper()] = tok[1:]
    for key in ("FIELDS", "SIZE", "TYPE", "DATA"):
        if key not in hdr:
            raise ScanFileError(f"{path}: PCD header lacks {key}")
    return hdr


def _pcd_layout(hdr: dict[str, list[str]], path: Path) -> tuple[list[str], list[int], list[int], int, int, int]:
    """(field names, sizes, counts, point count, width, height); the count is POINTS, else WIDTH x HEIGHT."""
    names = hdr["FIELDS"]
    try:
        sizes = [int(s) for s in hdr["SIZE"]]
        counts = [int(c) for c in hdr.get("COUNT", ["1"] * len(names))]
        width = int(hdr.get("WIDTH", ["0"])[0])
        height = int(hdr.get("HEIGHT", ["1"])[0])
        n = int(hdr["POINTS"][0]) if "POINTS" in hdr else width * height
    except (ValueError, IndexError) as exc:
        raise ScanFileError(f"{path}: bad PCD header: {exc}") from exc
    return names, sizes, counts, n, width, height


def _pcd_parts(hdr: dict[str, list[str]], names, sizes, counts, path: Path) -> list[tuple[str, str, int]]:
    """[(field name, numpy type code, count)] for the record; PCL's padding fields ``_`` get unique names."""
    types = hdr["TYPE"]
    if not (len(names) == len(sizes) == len(types) == len(counts)):
        raise ScanFileError(f"{path}: FIELDS, SIZE, TYPE and COUNT disagree in length")
    if not {"x", "y", "z"} <= set(names):
        raise ScanFileError(f"{path}: PCD lacks x, y, z fields")
    parts = []
    for nm, sz, ty, ct in zip(names, sizes, types, counts):
        if (ty.upper(), sz) not in _PCD_TYPES:
            raise ScanFileError(f"{path}: unsupported PCD field type {ty}{sz} for {nm!r}")
        parts.append((nm if nm != "_" else f"_pad{len(parts)}", _PCD_TYPES[(ty.upper(), sz)], ct))
    return parts


def _pcd_pose(hdr: dict[str, list[str]], path: Path) -> np.ndarray | None:
    """VIEWPOINT (tx ty tz qw qx qy qz) as the 4x4 pose; the identity viewpoint means no pose."""
    if "VIEWPOINT" not in hdr:
        return None
    vp = [float(v) for v in hdr["VIEWPOINT"]]
    if len(vp) != 7:
        raise ScanFileError(f"{path}: VIEWPOINT needs 7 numbers")
    if vp == [0, 0, 0, 1, 0, 0, 0]:
        return None
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat([vp[4], vp[5], vp[6], vp[3]]).as_matrix()
    pose[:3, 3] = vp[:3]
    return pose


def _pcd_ascii_rows(fh, path: Path, parts, dt: np.dtype, n: int) -> np.ndarray:
    """The first ``n`` non-blank ascii rows as a structured array of ``dt``."""
    text = fh.read()
    rows = [r for r in text.split(b"\n") if r.strip()]
    if len(rows) < n:
        raise ScanFileError(f"{path}: truncated PCD: {len(rows)} of {n} points")
    ncol = sum(ct for _, _, ct in parts)
    try:
        vals = np.loadtxt(io.BytesIO(b"\n".join(rows[:n])), dtype=np.float64, ndmin=2) if n else np.zeros((0, ncol))
    except ValueError as exc:
        raise ScanFileError(f"{path}: corrupt ascii PCD data: {exc}") from exc
    if vals.shape[1] != ncol:
        raise ScanFileError(f"{path}: PCD rows have {vals.shape[1]} values, {ncol} expected")
    arr = np.zeros(n, dtype=dt)
    k = 0
    for nm, _, ct in parts:
        arr[nm] = vals[:, k] if ct == 1 else vals[:, k : k + ct]
        k += ct
    return arr


def _pcd_grid(attrs: dict, width: int, height: int, n: int) -> tuple[int, int] | None:
    """(rows, cols) from ring/column, else from an organised cloud's HEIGHT x WIDTH."""
    grid = grid_shape(attrs)
    if grid is None and height > 1 and width * height == n:
        grid = (height, width)
    return grid


def write_pcd(path: Path, p, a, T, binary: bool) -> None:
    cols = table_fields(p, a)
    kinds = {"f": "F", "i": "I", "u": "U"}
    vp = "0 0 0 1 0 0 0"
    if T is not None:
        q = quat_wxyz(T[:3, :3])
        vp = " ".join(repr(float(x)) for x in list(T[:3, 3]) + list(q))
    hdr = [
        "# .PCD v0.7 - tls_registration",
        "VERSION 0.7",
        "FIELDS " + " ".join(k for k, _ in cols),
        "SIZE " + " ".join(str(v.dtype.itemsize) for _, v in cols),
        "TYPE " + " ".join(kinds[v.dtype.kind] for _, v in cols),
        "COUNT " + " ".join("1" for _ in cols),
        f"WIDTH {len(p)}",
        "HEIGHT 1",
        f"VIEWPOINT {vp}",
        f"POINTS {len(p)}",
        f"DATA {'binary' if binary else 'ascii'}",
    ]
    dt = np.dtype([(k, "<" + v.dtype.str[1:]) for k, v in cols])
    write_table(path, hdr, dt, cols, binary)


# ------------------------------------------------------------------------------------------- PTX
