"""PTX: one or more scans, each with its header (grid size, scanner position and axes, 4x4 transform stored
transposed); all-zero points are "no return" and dropped, ``ring``/``column`` keep the grid position."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .common import ScanFileEntry, ScanFileError


def read_ptx(path: Path) -> list[ScanFileEntry]:
    out = []
    with open(path, "rb") as fh:
        data = fh.read()
    lines = data.split(b"\n")
    i = 0
    nlines = len(lines)

    def nums(line_no, k, what):
        if line_no >= nlines:
            raise ScanFileError(f"{path}: truncated PTX header ({what} missing at line {line_no + 1})")
        tok = lines[line_no].split()
        if len(tok) != k:
            raise ScanFileError(f"{path}: PTX line {line_no + 1} ({what}): {k} numbers expected, got {len(tok)}")
        try:
            return [float(t) for t in tok]
        except ValueError as exc:
            raise ScanFileError(f"{path}: PTX line {line_no + 1} ({what}): {exc}") from exc

    while i < nlines and lines[i].strip():
        try:
            cols = int(lines[i].strip())
            rows = int(lines[i + 1].strip()) if i + 1 < nlines else None
        except ValueError as exc:
            raise ScanFileError(f"{path}: PTX line {i + 1}: column/row count expected: {exc}") from exc
        if rows is None:
            raise ScanFileError(f"{path}: truncated PTX header (row count missing)")
        if cols < 0 or rows < 0:
            raise ScanFileError(f"{path}: negative PTX grid size")
        origin = nums(i + 2, 3, "scanner position")
        axes = [nums(i + 3 + k, 3, "scanner axis") for k in range(3)]
        M = np.array([nums(i + 6 + k, 4, "transform row") for k in range(4)])
        i += 10
        n = cols * rows
        block = lines[i : i + n]
        if len(block) < n:
            raise ScanFileError(f"{path}: truncated PTX: scan {len(out)} has {len(block)} of {n} point lines")
        try:
            vals = np.loadtxt(io.BytesIO(b"\n".join(block)), dtype=np.float64, ndmin=2) if n else np.zeros((0, 4))
        except ValueError as exc:
            raise ScanFileError(f"{path}: corrupt PTX point data in scan {len(out)}: {exc}") from exc
        if vals.shape[0] != n or vals.shape[1] not in (3, 4, 7):
            raise ScanFileError(f"{path}: PTX points must have 3, 4 or 7 values per line")
        i += n
        idx = np.arange(n)
        col = idx // rows
        row = idx % rows
        valid = np.any(vals[:, :3] != 0.0, axis=1)
        pts = vals[valid, :3]
        attrs = {"ring": row[valid].astype(np.uint32), "column": col[valid].astype(np.uint32)}
        if vals.shape[1] >= 4:
            attrs["intensity"] = vals[valid, 3].astype(np.float32)
        if vals.shape[1] == 7:
            for k, c in enumerate(("red", "green", "blue")):
                attrs[c] = vals[valid, 4 + k].astype(np.uint8)
        pose = M.T.copy()  # PTX stores the transform transposed (translation in the last row)
        extra = {"ptx_scanner_position": np.asarray(origin), "ptx_scanner_axes": np.asarray(axes)}
        e = ScanFileEntry(pts, attrs, pose, f"{path.stem}_{len(out)}", (rows, cols))
        e.header = extra  # type: ignore[attr-defined]
        out.append(e)
        while i < nlines and not lines[i].strip():
            i += 1
    if not out:
        raise ScanFileError(f"{path}: empty PTX file")
    return out


def write_ptx(path: Path, scans) -> None:
    with open(path, "w") as fh:
        for p, a, T in scans:
            T = np.eye(4) if T is None else T
            if "ring" in a and "column" in a and len(p):
                ring = np.asarray(a["ring"], dtype=np.int64)
                col = np.asarray(a["column"], dtype=np.int64)
                rows, cols = int(ring.max()) + 1, int(col.max()) + 1
            else:
                rows, cols = len(p), 1
                ring, col = np.arange(len(p)), np.zeros(len(p), dtype=np.int64)
            grid = np.zeros((cols * rows, 4))
            inten = np.asarray(a.get("intensity", np.full(len(p), 0.5)), dtype=np.float64)
            grid[col * rows + ring, :3] = p
            grid[col * rows + ring, 3] = inten
            fh.write(f"{cols}\n{rows}\n")
            fh.write(" ".join(repr(float(x)) for x in T[:3, 3]) + "\n")
            for k in range(3):
                fh.write(" ".join(repr(float(x)) for x in T[:3, k]) + "\n")
            for k in range(4):
                fh.write(" ".join(repr(float(x)) for x in T.T[k]) + "\n")
            np.savetxt(fh, grid, fmt="%.17g")
