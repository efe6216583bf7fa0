"""sensor_msgs/PointCloud2 <-> numpy, for any sane field layout, without sensor_msgs_py.

Decoding accepts float32/float64 (and integer) x, y, z; reflectance as ``r`` (dB, RIEGL VZ driver layout),
``reflectance`` or ``intensity``; optional ``deviation``; organised (height > 1) or not; big- or
little-endian; padded point_step and row_step. Anything inconsistent raises :class:`PointCloudError`
with the reason, so the caller can record a failed status instead of crashing.

The message object is duck-typed: rosbags typestore messages and rclpy messages both work.
"""

from __future__ import annotations

import numpy as np

# sensor_msgs/PointField datatypes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
_TYPE_NAMES = {INT8: "INT8", UINT8: "UINT8", INT16: "INT16", UINT16: "UINT16", INT32: "INT32", UINT32: "UINT32"}
_TYPE_NAMES.update({FLOAT32: "FLOAT32", FLOAT64: "FLOAT64"})
_DTYPES = {INT8: "i1", UINT8: "u1", INT16: "i2", UINT16: "u2", INT32: "i4", UINT32: "u4", FLOAT32: "f4", FLOAT64: "f8"}
_FROM_NUMPY = {np.dtype(v).str[1:]: k for k, v in _DTYPES.items()}

#: attribute name in a Scan -> accepted PointCloud2 field names (first found wins)
ATTRIBUTE_FIELDS = {
    "reflectance": ("r", "reflectance", "intensity"),
    "deviation": ("deviation",),
    "ring": ("ring",),
    "label": ("label",),
}


class PointCloudError(ValueError):
    """A PointCloud2 that cannot be decoded; the message says why."""


def _as_bytes(data) -> memoryview:
    if isinstance(data, np.ndarray):
        return memoryview(np.ascontiguousarray(data).view(np.uint8).reshape(-1))
    return memoryview(data).cast("B")


def field_dtype(msg) -> np.dtype:
    """The structured numpy dtype of one point of ``msg`` (respecting offsets and point_step)."""
    names, formats, offsets = [], [], []
    end = ">" if msg.is_bigendian else "<"
    for f in msg.fields:
        if f.datatype not in _DTYPES:
            raise PointCloudError(f"field '{f.name}' has unknown datatype {f.datatype}")
        if f.name in ("x", "y", "z") and int(f.count) != 1:
            raise PointCloudError(f"field '{f.name}' must have count 1 (a coordinate; it has count {f.count})")
        if f.name in ("x", "y", "z") and f.datatype not in (FLOAT32, FLOAT64):
            raise PointCloudError(
                f"field '{f.name}' is {_TYPE_NAMES[f.datatype]}: coordinates must be FLOAT32 or FLOAT64 (metres)"
            )
        count = max(int(f.count), 1)  # an attribute declared with count 0: read as one element
        if f.name in names:
            raise PointCloudError(f"field '{f.name}' appears twice")
        names.append(f.name)
        base = np.dtype(end + _DTYPES[f.datatype])
        formats.append(base if count == 1 else (base, (count,)))
        offsets.append(int(f.offset))
    if not names:
        raise PointCloudError("no fields")
    spans = sorted((off, off + np.dtype(fmt).itemsize, n) for n, fmt, off in zip(names, formats, offsets))
    for (a0, a1, a), (b0, _, b) in zip(spans, spans[1:]):
        if b0 < a1 and {a, b} & {"x", "y", "z"}:  # a coordinate read over another field's bytes is garbage
            raise PointCloudError(f"fields '{a}' (bytes {a0}-{a1 - 1}) and '{b}' (from byte {b0}) overlap")
    try:
        dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)})
    except ValueError as e:  # overlapping fields or itemsize too small
        raise PointCloudError(f"fields do not fit point_step {msg.point_step}: {e}") from None
    return dt


def decode(msg, views: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray], tuple[int, int] | None]:
    """Decode a PointCloud2 into (points (N,3) float64, attributes, grid_shape or None).

    Points with non-finite coordinates are kept (the ingest filter removes and counts them), so
    nothing disappears without a record. For an organised cloud the attributes include ``ring`` and
    ``column`` grid indices.

    ``views=True`` (the ingest): no copies where the layout allows. x, y, z that are consecutive
    native-endian float32 fields come as a read-only float32 (N, 3) *strided view* into
    ``msg.data`` (other float32 layouts as a float32 copy, anything else float64), and native float32
    reflectance / deviation as views too. The message must then outlive the arrays (it does: they
    hold a reference to its buffer).
    """
    h, w = int(msg.height), int(msg.width)
    step, row = int(msg.point_step), int(msg.row_step)
    if h < 0 or w < 0:
        raise PointCloudError(f"negative size {h}x{w}")
    if h * w == 0:
        raise PointCloudError("empty point cloud (zero points)")
    if step <= 0:
        raise PointCloudError(f"point_step {step} must be positive")
    if row < w * step:
        raise PointCloudError(f"row_step {row} smaller than width*point_step = {w * step}")
    dt = field_dtype(msg)
    for name in ("x", "y", "z"):
        if name not in dt.names:
            raise PointCloudError(f"required field '{name}' missing (fields: {', '.join(dt.names)})")
    raw = _as_bytes(msg.data)
    if len(raw) < row * h:
        raise PointCloudError(f"data has {len(raw)} bytes, expected row_step*height = {row * h}")
    buf = np.frombuffer(raw, dtype=np.uint8, count=row * h)
    if row == w * step:
        arr = buf.view(dt)
    else:  # padded rows: take the first width*point_step bytes of each row
        arr = np.ascontiguousarray(buf.reshape(h, row)[:, : w * step]).reshape(-1).view(dt)
    for name in "xyz":
        if arr[name].ndim != 1:
            raise PointCloudError(f"field '{name}' must have count 1")
    f32 = np.dtype(np.float32)
    xyz = [dt.fields[c] for c in "xyz"]
    if views and all(t == f32 for t, _ in xyz) and xyz[1][1] == xyz[0][1] + 4 and xyz[2][1] == xyz[0][1] + 8:
        pts = np.lib.stride_tricks.as_strided(
            arr["x"], shape=(arr.shape[0], 3), strides=(dt.itemsize, 4), writeable=False
        )
    else:
        out_dt = np.float32 if views and all(t.kind == "f" and t.itemsize == 4 for t, _ in xyz) else np.float64
        pts = np.empty((arr.shape[0], 3), dtype=out_dt)
        for i, name in enumerate("xyz"):
            pts[:, i] = arr[name]
    attrs: dict[str, np.ndarray] = {}
    for attr, candidates in ATTRIBUTE_FIELDS.items():
        for c in candidates:
            if c in dt.names and arr[c].ndim == 1:
                col = arr[c]
                if attr in ("reflectance", "deviation"):
                    attrs[attr] = col if views and col.dtype == f32 else col.astype(np.float32)
                else:
                    attrs[attr] = col.astype(col.dtype.newbyteorder("="))
                break
    grid = None
    if h > 1:
        grid = (h, w)
        idx = np.arange(h * w)
        attrs.setdefault("ring", (idx // w).astype(np.uint32))
        attrs["column"] = (idx % w).astype(np.uint32)
    return pts, attrs, grid


def encode_fields(
    points: np.ndarray,
    attributes: dict[str, np.ndarray] | None = None,
    xyz_dtype=np.float32,
    reflectance_name: str = "r",
) -> tuple[list[tuple[str, int, int]], int, bytes]:
    """Pack points (+ attributes) into PointCloud2 field tuples (name, offset, datatype), point_step, data."""
    attributes = attributes or {}
    cols: list[tuple[str, np.ndarray]] = [("x", points[:, 0]), ("y", points[:, 1]), ("z", points[:, 2])]
    for name, values in attributes.items():
        if name == "column":
            continue
        out = reflectance_name if name == "reflectance" else name
        cols.append((out, values))
    names, formats = [], []
    for name, values in cols:
        dt = np.dtype(xyz_dtype) if name in "xyz" else np.asarray(values).dtype
        if dt.kind == "f" and dt.itemsize not in (4, 8):
            dt = np.dtype(np.float32)
        if dt.kind == "b":
            dt = np.dtype(np.uint8)
        if dt.itemsize == 8 and dt.kind in "iu":
            dt = np.dtype(np.int32 if dt.kind == "i" else np.uint32)
        names.append(name)
        formats.append(dt.newbyteorder("<"))
    rec = np.dtype({"names": names, "formats": formats})  # packed, offsets in order
    arr = np.empty(points.shape[0], dtype=rec)
    for name, values in cols:
        arr[name] = values
    fields = [(n, rec.fields[n][1], _FROM_NUMPY[rec.fields[n][0].str[1:]]) for n in names]
    return fields, rec.itemsize, arr.tobytes()


def decode_fields(msg) -> dict[str, np.ndarray]:
    """Every field of a PointCloud2 as a native-endian array (for our own reduced-scan layouts)."""
    dt = field_dtype(msg)
    h, w, row, step = int(msg.height), int(msg.width), int(msg.row_step), int(msg.point_step)
    raw = _as_bytes(msg.data)
    if len(raw) < row * h or row < w * step:
        raise PointCloudError("data size does not match row_step*height")
    buf = np.frombuffer(raw, dtype=np.uint8, count=row * h)
    arr = np.ascontiguousarray(buf.reshape(h, row)[:, : w * step]).reshape(-1).view(dt)
    return {n: np.ascontiguousarray(arr[n]).astype(arr[n].dtype.newbyteorder("=")) for n in dt.names}
