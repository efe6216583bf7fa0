"""PLY (own reader/writer): ascii and binary little/big endian, element ``vertex``, the pose as a
``comment tls_pose`` line of 16 numbers (row-major)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .common import ScanFileEntry, ScanFileError
from .table import grid_shape, read_header_lines, read_records, table_fields, write_table

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_NP_TO_PLY = {
    "i1": "char",
    "u1": "uchar",
    "i2": "short",
    "u2": "ushort",
    "i4": "int",
    "u4": "uint",
    "f4": "float",
    "f8": "double",
}


def _attrs_from_struct(arr: np.ndarray, names) -> dict[str, np.ndarray]:
    out = {}
    for nm in names:
        if nm in ("x", "y", "z"):
            continue
        out[nm] = np.ascontiguousarray(arr[nm])
    return out


def _pose_from_numbers(vals, path, what) -> np.ndarray:
    if len(vals) != 16:
        raise ScanFileError(f"{path}: {what} needs 16 numbers, got {len(vals)}")
    try:
        return np.array([float(v) for v in vals]).reshape(4, 4)
    except ValueError as exc:
        raise ScanFileError(f"{path}: {what}: {exc}") from exc


def read_ply(path: Path) -> list[ScanFileEntry]:
    """The header (format, elements with their properties, our pose comment), then the vertex element:
    ascii rows, or binary records after skipping the elements that come before it."""
    with open(path, "rb") as fh:
        magic = fh.readline(16)
        if magic.strip() != b"ply":
            raise ScanFileError(f"{path}: not a PLY file (missing 'ply' magic)")
        lines = read_header_lines(fh, path, b"end_header")
        body_start = fh.tell()
        fmt, elements, pose = _ply_header(lines, path)
        vi = _ply_vertex_element(elements, fmt, path)
        _, n, props, _ = elements[vi]
        names = [p for p, _ in props]
        if fmt == "ascii":
            arr = _ply_ascii_vertices(fh, path, elements[:vi], props, n)
        else:
            bo = "<" if fmt == "binary_little_endian" else ">"
            skip = 0
            for e in elements[:vi]:
                skip += e[1] * np.dtype([(p, bo + d) for p, d in e[2]]).itemsize
            dt = np.dtype([(p, bo + d) for p, d in props])
            fh.seek(body_start + skip)
            have = path.stat().st_size - body_start - skip
            if have < n * dt.itemsize:
                raise ScanFileError(f"{path}: truncated PLY: {max(have, 0)} of {n * dt.itemsize} vertex bytes")
            pts, attrs = read_records(fh, dt, n, [k for k in names if k not in ("x", "y", "z")])
            return [ScanFileEntry(pts, attrs, pose, path.stem, grid_shape(attrs))]
    pts = np.column_stack([arr["x"], arr["y"], arr["z"]]).astype(np.float64)
    attrs = {k: v.astype(v.dtype.newbyteorder("=")) for k, v in _attrs_from_struct(arr, names).items()}
    return [ScanFileEntry(pts, attrs, pose, path.stem, grid_shape(attrs))]


def _ply_header(lines: list[str], path: Path) -> tuple[str | None, list[list], np.ndarray | None]:
    """(format, elements as [name, count, [(property, dtype or None for a list)], has_list], pose)."""
    fmt = None
    elements: list[list] = []  # [name, count, [(prop, dtype)], has_list]
    pose = None
    for ln in lines:
        tok = ln.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] == "comment" and len(tok) > 1 and tok[1] == "tls_pose":
            pose = _pose_from_numbers(tok[2:], path, "comment tls_pose")
        elif tok[0] == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise ScanFileError(f"{path}: bad element line {ln!r}")
            elements.append([tok[1], int(tok[2]), [], False])
        elif tok[0] == "property":
            if not elements:
                raise ScanFileError(f"{path}: property before any element")
            if len(tok) >= 2 and tok[1] == "list":
                elements[-1][3] = True
                elements[-1][2].append((tok[-1], None))
            elif len(tok) == 3 and tok[1] in _PLY_TYPES:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
            else:
                raise ScanFileError(f"{path}: bad property line {ln!r}")
    return fmt, elements, pose


def _ply_vertex_element(elements: list[list], fmt: str | None, path: Path) -> int:
    """Index of the vertex element, after checking what this reader supports: a known format, x/y/z,
    no list properties in the vertices, none in (or, for ascii, any) element before them."""
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ScanFileError(f"{path}: unknown PLY format {fmt!r}")
    vi = next((i for i, e in enumerate(elements) if e[0] == "vertex"), None)
    if vi is None:
        raise ScanFileError(f"{path}: no vertex element")
    _, _, props, has_list = elements[vi]
    if not {"x", "y", "z"} <= {p for p, _ in props}:
        raise ScanFileError(f"{path}: vertex element lacks x, y, z")
    if has_list:
        raise ScanFileError(f"{path}: list properties in the vertex element are not supported")
    for e in elements[:vi]:
        if e[1] and (e[3] or fmt == "ascii"):
            raise ScanFileError(f"{path}: element {e[0]!r} with lists before the vertices is not supported")
    return vi


def _ply_ascii_vertices(fh, path: Path, before: list[list], props, n: int) -> np.ndarray:
    """The ``n`` ascii vertex rows (after the lines of the elements ``before`` them) as a structured array."""
    for e in before:
        for _ in range(e[1]):
            fh.readline()
    dt = np.dtype([(p, d) for p, d in props])
    text = fh.read()
    rows = text.split(b"\n")
    rows = [r for r in rows[: n + len(rows)] if r.strip()][:n]
    if len(rows) < n:
        raise ScanFileError(f"{path}: truncated PLY: {len(rows)} of {n} vertices")
    try:
        vals = np.loadtxt(io.BytesIO(b"\n".join(rows)), dtype=np.float64, ndmin=2) if n else np.zeros((0, len(props)))
    except ValueError as exc:
        raise ScanFileError(f"{path}: corrupt ascii vertex data: {exc}") from exc
    if vals.shape[1] < len(props):
        raise ScanFileError(f"{path}: vertex rows have {vals.shape[1]} values, {len(props)} expected")
    arr = np.zeros(n, dtype=dt)
    for k, (p, _) in enumerate(props):
        arr[p] = vals[:, k]
    return arr


def write_ply(path: Path, p, a, T, binary: bool) -> None:
    cols = table_fields(p, a)
    dt = np.dtype([(k, "<" + v.dtype.str[1:]) for k, v in cols])
    hdr = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", "comment tls_registration"]
    if T is not None:
        hdr.append("comment tls_pose " + " ".join(repr(float(x)) for x in np.asarray(T).ravel()))
    hdr.append(f"element vertex {len(p)}")
    hdr += [f"property {_NP_TO_PLY[dt[k].str[1:]]} {k}" for k, _ in cols]
    hdr.append("end_header")
    write_table(path, hdr, dt, cols, binary)
