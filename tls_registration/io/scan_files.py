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

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["ScanFileError", "ScanFileEntry", "read_scan_file", "write_scan_file", "SUPPORTED_EXTENSIONS"]

SUPPORTED_EXTENSIONS = (".e57", ".las", ".laz", ".ply", ".pcd", ".ptx")


class ScanFileError(Exception):
    """A scan file that cannot be read or written (truncated, corrupt, unsupported)."""


@dataclass
class ScanFileEntry:
    points: np.ndarray  # (N, 3) float64, scan frame
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    pose: np.ndarray | None = None  # 4x4 T_file_scan prior, or None
    name: str = ""
    grid_shape: tuple[int, int] | None = None  # (rows, cols) when the file is organised

    def __len__(self) -> int:
        return int(self.points.shape[0])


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
        ".e57": _read_e57,
        ".las": _read_las,
        ".laz": _read_las,
        ".ply": _read_ply,
        ".pcd": _read_pcd,
        ".ptx": _read_ptx,
    }[ext]
    try:
        entries = reader(path)
    except ScanFileError:
        raise
    except Exception as exc:  # any decoder failure becomes a clear error
        raise ScanFileError(f"{path}: cannot read {ext[1:].upper()} file: {type(exc).__name__}: {exc}") from exc
    for e in entries:
        _common_names(e.attributes)
        p = np.asarray(e.points)
        # float32 stays float32 (the binary PLY / PCD readers give it only where it is exact)
        e.points = np.ascontiguousarray(
            p, dtype=p.dtype if p.dtype in (np.float32, np.float64) else np.float64
        ).reshape(-1, 3)
        if not e.name:
            e.name = path.stem
    return entries


#: per-point field names of other tools -> ours (CloudCompare's PLY "scalar_Intensity", PCL's "rgb", ...)
INTENSITY_ALIASES = ("scalar_Intensity", "scalar_intensity", "Intensity", "intensities", "i")
COLOUR_ALIASES = {
    "r": "red",
    "g": "green",
    "b": "blue",
    "diffuse_red": "red",
    "diffuse_green": "green",
    "diffuse_blue": "blue",
    "Red": "red",
    "Green": "green",
    "Blue": "blue",
}


def _common_names(attrs: dict) -> None:
    """Rename (in place) the intensity and colour fields of other tools to ``intensity`` and
    ``red``/``green``/``blue`` (uint8; 16-bit colour scaled), and unpack a PCL ``rgb``/``rgba`` (packed in a
    float32 or uint32). A PLY/PCD ``r`` is a colour only with ``g`` and ``b`` beside it."""
    if "intensity" not in attrs:
        for k in INTENSITY_ALIASES:
            if k in attrs:
                attrs["intensity"] = np.asarray(attrs.pop(k), np.float32)
                break
    if not all(c in attrs for c in ("red", "green", "blue")):
        if all(k in attrs for k in ("r", "g", "b")) or any(k in attrs for k in ("diffuse_red", "Red")):
            for k, v in list(COLOUR_ALIASES.items()):
                if k in attrs and v not in attrs:
                    attrs[v] = attrs.pop(k)
    packed = next((k for k in ("rgb", "rgba") if k in attrs and np.asarray(attrs[k]).dtype.itemsize == 4), None)
    if packed is not None and "red" not in attrs:
        u = np.ascontiguousarray(attrs.pop(packed)).view(np.uint32)
        attrs["red"], attrs["green"], attrs["blue"] = (((u >> s) & 0xFF).astype(np.uint8) for s in (16, 8, 0))
    if all(c in attrs for c in ("red", "green", "blue")):
        cols = [np.asarray(attrs[c]) for c in ("red", "green", "blue")]
        deep = any(c.dtype.itemsize > 1 and c.size and float(c.max()) > 255 for c in cols)
        for c, v in zip(("red", "green", "blue"), cols):
            attrs[c] = (np.round(v.astype(np.float64) / 257.0) if deep else v).astype(np.uint8)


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
        _write_e57(path, norm, name)
    elif ext in (".las", ".laz"):
        _write_las(path, *norm[0], laz=ext == ".laz")
    elif ext == ".ply":
        _write_ply(path, *norm[0], binary=binary)
    elif ext == ".pcd":
        _write_pcd(path, *norm[0], binary=binary)
    else:
        _write_ptx(path, norm)


# ------------------------------------------------------------------------------------------- E57


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _read_e57(path: Path) -> list[ScanFileEntry]:
    import pye57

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
    from pye57 import libe57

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


def _write_e57(path: Path, scans, name: str) -> None:
    import pye57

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
            rot = _quat_wxyz(T[:3, :3]) if T is not None else np.array([1.0, 0.0, 0.0, 0.0])
            tr = T[:3, 3].copy() if T is not None else np.zeros(3)
            nm = (f"{name}_{i}" if len(scans) > 1 else name) if name else f"scan_{i:04d}"
            f.write_scan_raw(data, name=nm, rotation=rot, translation=tr)
    finally:
        f.close()


# ------------------------------------------------------------------------------------------- LAS

_LAS_POSE_USER = "TLS_REG"  # user ids hold at most 15 characters
_LAS_SCALE = 1e-4


def _laz_backend_or_raise(path: Path):
    import laspy

    if not laspy.LazBackend.detect_available():
        raise ScanFileError(
            f"{path}: LAZ needs a laspy compression backend, none is installed "
            "(pip install 'laspy[lazrs]' or 'laspy[laszip]'), or convert the file to LAS"
        )


def _read_las(path: Path, float32: bool | None = None) -> list[ScanFileEntry]:
    """LAS/LAZ in chunks (laspy's chunk_iterator) into preallocated arrays: the file is never held
    as a whole next to its decoded copy.

    Coordinates are float32 when that keeps them to a tenth of the file's own resolution (``scale``
    x 0.1; |coordinate| x 2**-24 bounds the float32 rounding: +-168 m at our 0.1 mm grid), float64
    otherwise (georeferenced files, coarse...). ``float32=None`` decides from the header's bounds and
    reads again as float64 should a coordinate exceed them."""
    import laspy

    if path.suffix.lower() == ".laz":
        _laz_backend_or_raise(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head != b"LASF":
        raise ScanFileError(f"{path}: not a LAS file (signature {head!r})")
    try:
        with laspy.open(str(path)) as reader:
            hdr = reader.header
            n_hdr = int(hdr.point_count)
            limit = 0.1 * float(np.min(hdr.scales)) * 2.0**24  # |coordinate| keeping float32 within scale / 10
            if float32 is None:
                float32 = max(np.abs(hdr.mins).max(), np.abs(hdr.maxs).max()) <= limit
            pf = hdr.point_format
            std = set(pf.standard_dimension_names)
            names = (
                (["intensity"] if "intensity" in std else [])
                + [c for c in ("red", "green", "blue") if c in std]
                + list(pf.extra_dimension_names)
            )
            pts = np.empty((n_hdr, 3), dtype=np.float32 if float32 else np.float64)
            attrs: dict[str, np.ndarray] = {}
            done = 0
            if path.suffix.lower() == ".las" and not getattr(hdr, "are_points_compressed", False):
                # uncompressed: fixed-size records straight from the file (laspy's own record dtype)
                done = _read_las_records(path, hdr, names, pts, attrs, limit if float32 else None)
                if done < 0:
                    return _read_las(path, float32=False)  # the header's bounds were wrong
                chunks = ()
            else:
                chunks = reader.chunk_iterator(1 << 20)
            for chunk in chunks:
                k = len(chunk)
                if done + k > n_hdr:
                    raise ScanFileError(f"{path}: corrupt LAS file: more points than the header's {n_hdr}")
                for i, c in enumerate((chunk.x, chunk.y, chunk.z)):
                    c = np.asarray(c, dtype=np.float64)
                    if float32 and np.abs(c).max(initial=0.0) > limit:
                        return _read_las(path, float32=False)  # the header's bounds were wrong
                    pts[done : done + k, i] = c
                for nm in names:
                    col = np.asarray(chunk[nm])
                    if nm not in attrs:
                        attrs[nm] = np.empty((n_hdr,) + col.shape[1:], dtype=col.dtype)
                    attrs[nm][done : done + k] = col
                done += k
    except ScanFileError:
        raise
    except Exception as exc:
        raise ScanFileError(f"{path}: truncated or corrupt LAS file ({size} bytes): {exc}") from exc
    if done != n_hdr:
        raise ScanFileError(f"{path}: truncated LAS file: header says {n_hdr} points, {done} read")
    if "intensity" in attrs and not np.any(attrs["intensity"]):
        del attrs["intensity"]  # LAS always has the field; all zero = not recorded
    pose = None
    for v in hdr.vlrs:
        if getattr(v, "user_id", "") == _LAS_POSE_USER and getattr(v, "record_id", -1) == 1:
            raw = bytes(v.record_data)
            if len(raw) != 128:
                raise ScanFileError(f"{path}: corrupt pose VLR ({len(raw)} bytes, 128 expected)")
            pose = np.frombuffer(raw, dtype="<f8").reshape(4, 4).copy()
    grid = None
    if "ring" in attrs and "column" in attrs and attrs["ring"].size:
        grid = (int(attrs["ring"].max()) + 1, int(attrs["column"].max()) + 1)
    return [ScanFileEntry(pts, attrs, pose, path.stem, grid)]


def _read_las_records(path: Path, hdr, names: list[str], pts: np.ndarray, attrs: dict, limit: float | None) -> int:
    """The point records of an uncompressed LAS file, read in blocks of laspy's record dtype into one
    reused buffer and scaled into ``pts`` (and ``attrs``): about 2.5x less CPU than laspy's chunk
    iterator, which builds a new scaled float64 array per coordinate and chunk; only one block is in
    memory (a memory map of the file would count the whole file in the peak RSS). Returns the number
    of records read, -1 if a coordinate exceeds ``limit`` (float32 would lose precision); raises on a
    truncated file."""
    dt = hdr.point_format.dtype()
    n = int(hdr.point_count)
    off = int(hdr.offset_to_point_data)
    size = path.stat().st_size
    if dt.itemsize != int(hdr.point_format.size):
        raise ScanFileError(
            f"{path}: point record size {hdr.point_format.size} B does not match its "
            f"format {hdr.point_format.id} with extra bytes ({dt.itemsize} B)"
        )
    have = max(size - off, 0) // dt.itemsize
    if have < n:
        raise ScanFileError(f"{path}: truncated LAS file: header says {n} points, {have} in the file")
    scales, offsets = np.asarray(hdr.scales, float), np.asarray(hdr.offsets, float)
    for nm in names:
        attrs[nm] = np.empty((n,) + dt[nm].shape, dtype=dt[nm].base)
    step = min(n, 1 << 20)
    buf = np.empty(step, dtype=dt)
    raw = buf.view(np.uint8)
    tmp = np.empty(step)
    with open(path, "rb", buffering=0) as fh:
        fh.seek(off)
        for s in range(0, n, step):
            k = min(n, s + step) - s
            want = k * dt.itemsize
            got = fh.readinto(memoryview(raw)[:want])
            while got < want:
                more = fh.readinto(memoryview(raw)[got:want])
                if not more:
                    raise ScanFileError(
                        f"{path}: truncated LAS file: header says {n} points, {s + got // dt.itemsize} read"
                    )
                got += more
            blk, t = buf[:k], tmp[:k]
            for i, c in enumerate("XYZ"):
                np.multiply(blk[c], scales[i], out=t)
                t += offsets[i]
                if limit is not None and np.abs(t).max(initial=0.0) > limit:
                    return -1
                pts[s : s + k, i] = t
            for nm in names:
                attrs[nm][s : s + k] = blk[nm]
    return n


def _write_las(path: Path, p, a, T, laz: bool) -> None:
    import laspy

    if laz:
        _laz_backend_or_raise(path)
    has_rgb = all(c in a for c in ("red", "green", "blue"))
    hdr = laspy.LasHeader(point_format=7 if has_rgb else 6, version="1.4")
    lo = p.min(axis=0) if len(p) else np.zeros(3)
    hdr.offsets = np.floor(lo)
    hdr.scales = np.array([_LAS_SCALE] * 3)
    extra = {k: v for k, v in a.items() if k not in ("intensity", "red", "green", "blue")}
    for k, v in extra.items():
        dt = np.asarray(v).dtype
        if dt == np.bool_:
            dt = np.dtype(np.uint8)
        hdr.add_extra_dim(laspy.ExtraBytesParams(name=k, type=dt))
    if T is not None:
        hdr.vlrs.append(
            laspy.VLR(
                user_id=_LAS_POSE_USER,
                record_id=1,
                description="T_file_scan 4x4 f8",
                record_data=np.asarray(T, dtype="<f8").tobytes(),
            )
        )
    las = laspy.LasData(hdr)
    las.x, las.y, las.z = p[:, 0], p[:, 1], p[:, 2]
    if "intensity" in a:
        las.intensity = np.clip(np.asarray(a["intensity"]), 0, 65535).astype(np.uint16)
    if has_rgb:
        for c in ("red", "green", "blue"):
            las[c] = np.asarray(a[c]).astype(np.uint16)
    for k, v in extra.items():
        las[k] = np.asarray(v)
    las.write(str(path))


# ------------------------------------------------------------------------------------------- PLY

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


def _read_header_lines(fh, path, end_token: bytes, max_bytes=1 << 20) -> list[str]:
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


def _read_ply(path: Path) -> list[ScanFileEntry]:
    with open(path, "rb") as fh:
        magic = fh.readline(16)
        if magic.strip() != b"ply":
            raise ScanFileError(f"{path}: not a PLY file (missing 'ply' magic)")
        lines = _read_header_lines(fh, path, b"end_header")
        body_start = fh.tell()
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
        if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
            raise ScanFileError(f"{path}: unknown PLY format {fmt!r}")
        vi = next((i for i, e in enumerate(elements) if e[0] == "vertex"), None)
        if vi is None:
            raise ScanFileError(f"{path}: no vertex element")
        _, n, props, has_list = elements[vi]
        names = [p for p, _ in props]
        if not {"x", "y", "z"} <= set(names):
            raise ScanFileError(f"{path}: vertex element lacks x, y, z")
        if has_list:
            raise ScanFileError(f"{path}: list properties in the vertex element are not supported")
        for e in elements[:vi]:
            if e[1] and (e[3] or fmt == "ascii"):
                raise ScanFileError(f"{path}: element {e[0]!r} with lists before the vertices is not supported")
        if fmt == "ascii":
            for e in elements[:vi]:
                for _ in range(e[1]):
                    fh.readline()
            dt = np.dtype([(p, d) for p, d in props])
            text = fh.read()
            rows = text.split(b"\n")
            rows = [r for r in rows[: n + len(rows)] if r.strip()][:n]
            if len(rows) < n:
                raise ScanFileError(f"{path}: truncated PLY: {len(rows)} of {n} vertices")
            try:
                vals = (
                    np.loadtxt(io.BytesIO(b"\n".join(rows)), dtype=np.float64, ndmin=2)
                    if n
                    else np.zeros((0, len(props)))
                )
            except ValueError as exc:
                raise ScanFileError(f"{path}: corrupt ascii vertex data: {exc}") from exc
            if vals.shape[1] < len(props):
                raise ScanFileError(f"{path}: vertex rows have {vals.shape[1]} values, {len(props)} expected")
            arr = np.zeros(n, dtype=dt)
            for k, p in enumerate(names):
                arr[p] = vals[:, k]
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
            pts, attrs = _read_records(fh, dt, n, [k for k in names if k not in ("x", "y", "z")])
            return [ScanFileEntry(pts, attrs, pose, path.stem, _grid(attrs))]
    pts = np.column_stack([arr["x"], arr["y"], arr["z"]]).astype(np.float64)
    attrs = {k: v.astype(v.dtype.newbyteorder("=")) for k, v in _attrs_from_struct(arr, names).items()}
    return [ScanFileEntry(pts, attrs, pose, path.stem, _grid(attrs))]


def _read_records(fh, dt: np.dtype, n: int, attr_names, chunk: int = 1 << 18):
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


def _grid(attrs):
    if "ring" in attrs and "column" in attrs and np.asarray(attrs["ring"]).size:
        return (int(np.max(attrs["ring"])) + 1, int(np.max(attrs["column"])) + 1)
    return None


def _fields(p, a):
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


def _write_ply(path: Path, p, a, T, binary: bool) -> None:
    cols = _fields(p, a)
    dt = np.dtype([(k, "<" + v.dtype.str[1:]) for k, v in cols])
    hdr = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", "comment tls_registration"]
    if T is not None:
        hdr.append("comment tls_pose " + " ".join(repr(float(x)) for x in np.asarray(T).ravel()))
    hdr.append(f"element vertex {len(p)}")
    hdr += [f"property {_NP_TO_PLY[dt[k].str[1:]]} {k}" for k, _ in cols]
    hdr.append("end_header")
    _write_table(path, hdr, dt, cols, binary)


def _write_table(path, hdr: list[str], dt: np.dtype, cols, binary: bool) -> None:
    """Header lines, then the columns as one table (binary records or ascii rows): PLY and PCD alike."""
    arr = np.empty(len(cols[0][1]) if cols else 0, dtype=dt)
    for k, v in cols:
        arr[k] = v
    with open(path, "wb") as fh:
        fh.write(("\n".join(hdr) + "\n").encode("ascii"))
        if binary:
            fh.write(arr.tobytes())
        else:
            _write_ascii_rows(fh, arr, cols)


def _write_ascii_rows(fh, arr, cols):
    """One line per point; floats with 17 significant digits (exact round trip), integers as is."""
    if len(arr):
        fmts = ["%.17g" if v.dtype.kind == "f" else "%d" for _, v in cols]
        np.savetxt(fh, np.column_stack([arr[k].astype(np.float64) for k, _ in cols]), fmt=fmts, delimiter=" ")


# ------------------------------------------------------------------------------------------- PCD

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


def _read_pcd(path: Path) -> list[ScanFileEntry]:
    with open(path, "rb") as fh:
        lines = _read_header_lines(fh, path, b"DATA")
        body_start = fh.tell()
        hdr: dict[str, list[str]] = {}
        for ln in lines:
            if not ln or ln.startswith("#"):
                continue
            tok = ln.split()
            hdr[tok[0].upper()] = tok[1:]
        for key in ("FIELDS", "SIZE", "TYPE", "DATA"):
            if key not in hdr:
                raise ScanFileError(f"{path}: PCD header lacks {key}")
        names = hdr["FIELDS"]
        try:
            sizes = [int(s) for s in hdr["SIZE"]]
            counts = [int(c) for c in hdr.get("COUNT", ["1"] * len(names))]
            width = int(hdr.get("WIDTH", ["0"])[0])
            height = int(hdr.get("HEIGHT", ["1"])[0])
            n = int(hdr["POINTS"][0]) if "POINTS" in hdr else width * height
        except (ValueError, IndexError) as exc:
            raise ScanFileError(f"{path}: bad PCD header: {exc}") from exc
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
        pose = None
        if "VIEWPOINT" in hdr:
            vp = [float(v) for v in hdr["VIEWPOINT"]]
            if len(vp) != 7:
                raise ScanFileError(f"{path}: VIEWPOINT needs 7 numbers")
            if vp != [0, 0, 0, 1, 0, 0, 0]:
                from scipy.spatial.transform import Rotation

                pose = np.eye(4)
                pose[:3, :3] = Rotation.from_quat([vp[4], vp[5], vp[6], vp[3]]).as_matrix()
                pose[:3, 3] = vp[:3]
        mode = hdr["DATA"][0].lower() if hdr["DATA"] else ""
        dt = np.dtype([(nm, "<" + d, (ct,)) if ct > 1 else (nm, "<" + d) for nm, d, ct in parts])
        if mode == "ascii":
            text = fh.read()
            rows = [r for r in text.split(b"\n") if r.strip()]
            if len(rows) < n:
                raise ScanFileError(f"{path}: truncated PCD: {len(rows)} of {n} points")
            ncol = sum(ct for _, _, ct in parts)
            try:
                vals = (
                    np.loadtxt(io.BytesIO(b"\n".join(rows[:n])), dtype=np.float64, ndmin=2)
                    if n
                    else np.zeros((0, ncol))
                )
            except ValueError as exc:
                raise ScanFileError(f"{path}: corrupt ascii PCD data: {exc}") from exc
            if vals.shape[1] != ncol:
                raise ScanFileError(f"{path}: PCD rows have {vals.shape[1]} values, {ncol} expected")
            arr = np.zeros(n, dtype=dt)
            k = 0
            for nm, _, ct in parts:
                arr[nm] = vals[:, k] if ct == 1 else vals[:, k : k + ct]
                k += ct
        elif mode == "binary":
            fh.seek(body_start)
            have = path.stat().st_size - body_start
            if have < n * dt.itemsize:
                raise ScanFileError(f"{path}: truncated PCD: {max(have, 0)} of {n * dt.itemsize} data bytes")
            pts, attrs = _read_records(
                fh, dt, n, [nm for nm, _, _ in parts if nm not in ("x", "y", "z") and not nm.startswith("_pad")]
            )
            grid = _grid(attrs)
            if grid is None and height > 1 and width * height == n:
                grid = (height, width)
            return [ScanFileEntry(pts, attrs, pose, path.stem, grid)]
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
    grid = _grid(attrs)
    if grid is None and height > 1 and width * height == n:
        grid = (height, width)
    return [ScanFileEntry(pts, attrs, pose, path.stem, grid)]


def _write_pcd(path: Path, p, a, T, binary: bool) -> None:
    cols = _fields(p, a)
    kinds = {"f": "F", "i": "I", "u": "U"}
    vp = "0 0 0 1 0 0 0"
    if T is not None:
        q = _quat_wxyz(T[:3, :3])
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
    _write_table(path, hdr, dt, cols, binary)


# ------------------------------------------------------------------------------------------- PTX


def _read_ptx(path: Path) -> list[ScanFileEntry]:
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


def _write_ptx(path: Path, scans) -> None:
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
