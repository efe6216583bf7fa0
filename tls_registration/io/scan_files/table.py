"""Header lines and fixed-size point records: the parts the PLY and PCD readers and writers share."""

from __future__ import annotations

import numpy as np

from .common import ScanFileError


def read_header_lines(fh, path, end_token: bytes, max_bytes=1 << 20) -> list[str]:
    lines = []
    total = 0
    while True:
        line = fh.readline(max_bytes)
        if not line:
            raise ScanFileError(f"{path}: truncated header (no {end_token.decode()} line)")
        total += len(line)
        if total > max_bytes:
            raise ScanFileError(f"{path}: header larger than {max_bytes} bytes: corrupt file")
        try:
            s = line.decode("ascii").strip()
        except UnicodeDecodeError as exc:
            raise ScanFileError(f"{path}: non-ascii bytes in the header: corrupt file") from exc
        lines.append(s)
        if end_token is not None and s.split()[:1] == [end_token.decode()]:
            return lines


def read_records(fh, dt: np.dtype, n: int, attr_names, chunk: int = 1 << 18):
    """Binary records (``dt``) from ``fh`` in chunks, without holding the whole body: (points, attributes).
    Points are float32 when that loses nothing (float32 fields, or float64 values that are all exact
    in float32, as a float32 scanner's data written as double), else float64; attributes keep their
    type in native byte order. One read buffer for all chunks (a fresh multi-MB buffer per chunk is
    page-faulted in every time)."""
    xyz32 = all(dt.fields[c][0].kind == "f" and dt.fields[c][0].itemsize <= 4 for c in "xyz")
    pts = np.empty((n, 3), dtype=np.float32)
    exact32 = True
    attrs = {
        k: np.empty(n, dtype=dt.fields[k][0].newbyteorder("="))
        if dt.fields[k][0].shape == ()
        else np.empty((n,) + dt.fields[k][0].shape, dtype=dt.fields[k][0].base.newbyteorder("="))
        for k in attr_names
    }
    buf = np.empty(min(chunk, max(n, 1)) * dt.itemsize, dtype=np.uint8)
    done = 0
    while done < n:
        k = min(chunk, n - done)
        got = fh.readinto(memoryview(buf)[: k * dt.itemsize])
        if got < k * dt.itemsize:
            raise ScanFileError(f"{getattr(fh, 'name', '?')}: truncated: {done + got // dt.itemsize} of {n} records")
        arr = buf[: k * dt.itemsize].view(dt)
        for i, c in enumerate("xyz"):
            col = arr[c]
            if exact32 and not xyz32:
                with np.errstate(invalid="ignore"):
                    if not np.array_equal(col.astype(np.float32), col, equal_nan=True):
                        exact32 = False
                        pts = pts.astype(np.float64)  # the rows so far were exact
            pts[done : done + k, i] = col
        for name, out in attrs.items():
            out[done : done + k] = arr[name]
        done += k
        del arr
    return pts, attrs


def grid_shape(attrs):
    if "ring" in attrs and "column" in attrs and np.asarray(attrs["ring"]).size:
        return (int(np.max(attrs["ring"])) + 1, int(np.max(attrs["column"])) + 1)
    return None


def table_fields(p, a):
    """[(name, np.ndarray 1-D)] with x, y, z first."""
    cols = [("x", p[:, 0]), ("y", p[:, 1]), ("z", p[:, 2])]
    for k, v in a.items():
        v = np.asarray(v)
        if v.ndim != 1:
            raise ScanFileError(f"attribute {k!r}: only 1-D per-point attributes can be written")
        if v.dtype == np.bool_:
            v = v.astype(np.uint8)
        if v.dtype.kind not in "iuf" or v.dtype.itemsize > 8:
            raise ScanFileError(f"attribute {k!r}: unsupported type {v.dtype}")
        if v.dtype.itemsize == 8 and v.dtype.kind in "iu":
            v = v.astype(np.float64)
        cols.append((k, v))
    return cols


def write_table(path, hdr: list[str], dt: np.dtype, cols, binary: bool) -> None:
    """Header lines, then the columns as one table (binary records or ascii rows): PLY and PCD alike."""
    arr = np.empty(len(cols[0][1]) if cols else 0, dtype=dt)
    for k, v in cols:
        arr[k] = v
    with open(path, "wb") as fh:
        fh.write(("\n".join(hdr) + "\n").encode("ascii"))
        if binary:
            fh.write(arr.tobytes())
        else:
            write_ascii_rows(fh, arr, cols)


def write_ascii_rows(fh, arr, cols):
    """One line per point; floats with 17 significant digits (exact round trip), integers as is."""
    if len(arr):
        fmts = ["%.17g" if v.dtype.kind == "f" else "%d" for _, v in cols]
        np.savetxt(fh, np.column_stack([arr[k].astype(np.float64) for k, _ in cols]), fmt=fmts, delimiter=" ")
