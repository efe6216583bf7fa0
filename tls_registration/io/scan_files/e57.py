"""E57 (pye57): several scans per file, points in each scan's own frame, the scan pose as prior."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import ScanFileEntry, ScanFileError, quat_wxyz


def read_e57(path: Path) -> list[ScanFileEntry]:
    import pye57  # kept out of start-up: only E57 files need it

    try:
        f = pye57.E57(str(path), mode="r")
    except Exception as exc:
        raise ScanFileError(f"{path}: not a readable E57 file (truncated or corrupt?): {exc}") from exc
    out = []
    try:
        for i in range(f.scan_count):
            h = f.get_header(i)
            fields = set(h.point_fields)
            data = f.read_scan(
                i,
                intensity="intensity" in fields,
                colors=False,  # read below: pye57's 8-bit buffers reject 16-bit colour
                row_column="rowIndex" in fields and "columnIndex" in fields,
                transform=False,
                ignore_missing_fields=True,
            )
            pts = np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]])
            attrs: dict[str, np.ndarray] = {}
            if "intensity" in data:
                inten = np.asarray(data["intensity"], dtype=np.float32)
                attrs["intensity"] = inten
                if inten.size and float(inten.min()) < 0:
                    attrs["reflectance"] = inten
            if "rowIndex" in data:
                attrs["ring"] = np.asarray(data["rowIndex"]).astype(np.uint32)
                attrs["column"] = np.asarray(data["columnIndex"]).astype(np.uint32)
            if {"colorRed", "colorGreen", "colorBlue"} <= fields:
                attrs.update(_e57_colours(f, h))
            pose = None
            if h.has_pose():
                pose = np.eye(4)
                pose[:3, :3] = h.rotation_matrix
                pose[:3, 3] = np.asarray(h.translation, dtype=np.float64)
            try:
                name = str(h["name"].value())
            except Exception:
                name = f"{path.stem}_{i}"
            grid = None
            if "ring" in attrs and attrs["ring"].size:
                grid = (int(attrs["ring"].max()) + 1, int(attrs["column"].max()) + 1)
            out.append(ScanFileEntry(pts, attrs, pose, name, grid))
    finally:
        f.close()
    return out


def _e57_colours(f, h) -> dict[str, np.ndarray]:
    """red/green/blue (uint8) of an E57 scan whatever its colour depth: read into 16-bit buffers (libE57
    converts), scaled from the scan's colorLimits maximum (65535 when a value exceeds 255 and the limits
    are missing or smaller) to 0..255."""
    from pye57 import libe57  # kept out of start-up: only E57 files need it

    n = int(h.point_count)
    names = {"colorRed": "red", "colorGreen": "green", "colorBlue": "blue"}
    bufs = libe57.VectorSourceDestBuffer()
    arrs = {}
    for c in names:
        a = np.empty(n, np.uint16)
        arrs[c] = a
        bufs.append(libe57.SourceDestBuffer(f.image_file, c, a, n, True, True))
    reader = h.points.reader(bufs)
    try:
        reader.read()
    finally:
        reader.close()
    try:
        limit = max(float(h["colorLimits"][f"{c}Maximum"].value()) for c in names)
    except Exception:
        limit = 0.0
    top = max(int(a.max(initial=0)) for a in arrs.values())
    if limit <= 0 or top > limit:  # no limits, or limits that the values exceed: the depth from the values
        limit = 65535.0 if top > 255 else 255.0
    out = {}
    for c, dst in names.items():
        v = arrs[c].astype(np.float64)
        out[dst] = (np.clip(np.round(v * 255.0 / limit), 0, 255) if limit != 255.0 else v).astype(np.uint8)
    return out


def write_e57(path: Path, scans, name: str) -> None:
    import pye57  # kept out of start-up: only E57 files need it

    if path.exists():
        path.unlink()
    f = pye57.E57(str(path), mode="w")
    try:
        for i, (p, a, T) in enumerate(scans):
            if len(p) == 0:
                raise ScanFileError(f"{path}: E57 cannot hold an empty scan (scan {i})")
            data = {"cartesianX": p[:, 0].copy(), "cartesianY": p[:, 1].copy(), "cartesianZ": p[:, 2].copy()}
            inten = a.get("intensity", a.get("reflectance"))
            if inten is not None:
                data["intensity"] = np.asarray(inten, dtype=np.float32)
            if "ring" in a and "column" in a:
                ring = np.asarray(a["ring"], dtype=np.int64)
                col = np.asarray(a["column"], dtype=np.int64)
                if ring.min() < 0 or col.min() < 0 or max(ring.max(), col.max()) > 65535:
                    raise ScanFileError(f"{path}: E57 row/column indices must be in 0..65535 (pye57)")
                data["rowIndex"] = ring.astype(np.uint16)
                data["columnIndex"] = col.astype(np.uint16)
            if all(c in a for c in ("red", "green", "blue")):
                data["colorRed"] = np.asarray(a["red"], dtype=np.uint8)
                data["colorGreen"] = np.asarray(a["green"], dtype=np.uint8)
                data["colorBlue"] = np.asarray(a["blue"], dtype=np.uint8)
            rot = quat_wxyz(T[:3, :3]) if T is not None else np.array([1.0, 0.0, 0.0, 0.0])
            tr = T[:3, 3].copy() if T is not None else np.zeros(3)
            nm = (f"{name}_{i}" if len(scans) > 1 else name) if name else f"scan_{i:04d}"
            f.write_scan_raw(data, name=nm, rotation=rot, translation=tr)
    finally:
        f.close()
