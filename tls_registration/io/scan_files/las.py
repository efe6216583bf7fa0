"""LAS/LAZ (laspy): coordinates on the format's integer grid, other attributes as extra bytes, the pose in a VLR."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import ScanFileEntry, ScanFileError

_LAS_POSE_USER = "TLS_REG"  # user ids hold at most 15 characters
_LAS_SCALE = 1e-4


def _laz_backend_or_raise(path: Path):
    import laspy  # kept out of start-up: only LAS/LAZ files need it

    if not laspy.LazBackend.detect_available():
        raise ScanFileError(
            f"{path}: LAZ needs a laspy compression backend, none is installed "
            "(pip install 'laspy[lazrs]' or 'laspy[laszip]'), or convert the file to LAS"
        )


def read_las(path: Path, float32: bool | None = None) -> list[ScanFileEntry]:
    """LAS/LAZ in chunks (laspy's chunk_iterator) into preallocated arrays: the file is never held
    as a whole next to its decoded copy.

    Coordinates are float32 when that keeps them to a tenth of the file's own resolution (``scale``
    x 0.1; |coordinate| x 2**-24 bounds the float32 rounding: +-168 m at our 0.1 mm grid), float64
    otherwise (georeferenced files, coarse...). ``float32=None`` decides from the header's bounds and
    reads again as float64 should a coordinate exceed them."""
    import laspy  # kept out of start-up: only LAS/LAZ files need it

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
                    return read_las(path, float32=False)  # the header's bounds were wrong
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
                        return read_las(path, float32=False)  # the header's bounds were wrong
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


def write_las(path: Path, p, a, T, laz: bool) -> None:
    import laspy  # kept out of start-up: only LAS/LAZ files need it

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
