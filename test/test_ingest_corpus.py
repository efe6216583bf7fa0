"""A corpus of malformed scan inputs, each with its expected status and reason (issue 7).

Clouds go through ScanIngest.process_cloud (the node's path, without DDS), scan files through
io.scan_sources.scans_from_file, chunked scans through core.chunks.ChunkAssembler. Everything is
built here in code (no binary fixtures)."""

from __future__ import annotations

import resource
import time
import warnings

import numpy as np
import pytest

from tls_registration.app.ingest import CloudIngest as ScanIngest
from tls_registration.core.chunks import (
    Assembled,
    ChunkAssembler,
    ChunkError,
    ChunkFailure,
    chunk_frame_id,
    parse_chunk_frame,
    split_cloud,
)
from tls_registration.io import messages as M
from tls_registration.io.scan_files import ScanFileError, write_scan_file
from tls_registration.io.scan_sources import scans_from_file

STAMP = 1_700_000_000_000_000_000
PF = M.T["sensor_msgs/msg/PointField"]


def room(n=30_000, seed=0):
    """Points on the walls, floor and ceiling of a 10 x 8 x 3 m box around the scanner."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-3.0, -2.0, -1.5]), np.array([7.0, 6.0, 1.5])
    p = rng.uniform(lo, hi, (n, 3))
    ax, side = rng.integers(0, 3, n), rng.integers(0, 2, n)
    p[np.arange(n), ax] = np.where(side == 1, hi[ax], lo[ax])
    return p


def good(n=30_000, frame="riegl_vz_socs", **attrs):
    p = room(n)
    a = {"reflectance": np.full(n, -10.0, np.float32), "deviation": np.full(n, 2.0, np.float32)}
    a.update(attrs)
    return M.pointcloud(STAMP, frame, p, a)


def fields(*spec):
    return [PF(name=n, offset=o, datatype=d, count=c) for n, o, d, c in spec]


def raw_cloud(h, w, flds, step, row, data, big=False, frame="riegl_vz_socs"):
    return M.T[M.POINTCLOUD2](
        header=M.header(STAMP, frame),
        height=h,
        width=w,
        fields=flds,
        is_bigendian=big,
        point_step=step,
        row_step=row,
        data=np.frombuffer(bytes(data), np.uint8),
        is_dense=False,
    )


XYZ = (("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1))


def _nan_all():
    return M.pointcloud(STAMP, "s", np.full((2000, 3), np.nan))


def _inf_some():
    p = room(30_000)
    p[::10, 1] = np.inf
    p[5::10, 2] = np.nan
    return M.pointcloud(STAMP, "s", p)


def _big_endian_unflagged():
    m = good(20_000)
    dt_le = np.dtype({"names": ["x", "y", "z", "r", "deviation"], "formats": ["<f4"] * 5})
    arr = np.frombuffer(bytes(m.data), dt_le).astype(dt_le.newbyteorder(">"))
    m.data = np.frombuffer(arr.tobytes(), np.uint8)
    return m


def _little_endian_flagged_big():
    m = good(20_000)
    m.is_bigendian = True
    return m


def _organised_wrong_shape():
    m = M.pointcloud(STAMP, "s", room(2000))
    m.height, m.width, m.row_step = 10, 100, 100 * m.point_step  # 1000 declared, 2000 in data
    return m


def _all_too_close():
    return M.pointcloud(STAMP, "s", np.random.default_rng(1).uniform(-0.2, 0.2, (5000, 3)))


def _all_dark():
    return good(5000, reflectance=np.full(5000, -40.0, np.float32))


def _short_data():
    m = good(1000)
    m.data = m.data[: len(m.data) // 3]
    return m


def _padded_rows_short():
    m = good(1000)
    m.row_step = m.width * m.point_step + 64
    return m


#: name -> (builder, expected ok, substring of the reason or summary)
CLOUDS = {
    "nan_everywhere": (_nan_all, False, "all 2000 points removed by the filters (invalid 2000"),
    "some_inf_and_nan": (_inf_some, True, ""),
    "zero_points": (lambda: raw_cloud(1, 0, fields(*XYZ), 12, 0, b""), False, "empty point cloud"),
    "zero_height": (lambda: raw_cloud(0, 100, fields(*XYZ), 12, 1200, b""), False, "empty point cloud"),
    "point_step_too_small": (
        lambda: raw_cloud(1, 100, fields(*XYZ), 8, 800, bytes(800)),
        False,
        "do not fit point_step 8",
    ),
    "point_step_zero": (
        lambda: raw_cloud(1, 100, fields(*XYZ), 0, 0, bytes(0)),
        False,
        "point_step 0 must be positive",
    ),
    "row_step_too_small": (
        lambda: raw_cloud(1, 100, fields(*XYZ), 12, 600, bytes(1200)),
        False,
        "row_step 600 smaller than width*point_step = 1200",
    ),
    "row_step_padded_data_short": (_padded_rows_short, False, "malformed PointCloud2: data has"),
    "unknown_datatype_9": (
        lambda: raw_cloud(1, 100, fields(*XYZ, ("r", 12, 9, 1)), 16, 1600, bytes(1600)),
        False,
        "field 'r' has unknown datatype 9",
    ),
    "unknown_datatype_0": (
        lambda: raw_cloud(1, 100, fields(("x", 0, 0, 1), *XYZ[1:]), 12, 1200, bytes(1200)),
        False,
        "field 'x' has unknown datatype 0",
    ),
    "missing_x": (
        lambda: raw_cloud(1, 100, fields(*XYZ[1:]), 12, 1200, bytes(1200)),
        False,
        "required field 'x' missing",
    ),
    "duplicate_field": (
        lambda: raw_cloud(1, 100, fields(*XYZ, ("y", 12, 7, 1)), 16, 1600, bytes(1600)),
        False,
        "field 'y' appears twice",
    ),
    "no_fields": (lambda: raw_cloud(1, 100, [], 12, 1200, bytes(1200)), False, "no fields"),
    "field_past_point_step": (
        lambda: raw_cloud(1, 100, fields(*XYZ, ("r", 12, 7, 1)), 12, 1200, bytes(1200)),
        False,
        "do not fit point_step 12",
    ),
    "x_with_count_3": (
        lambda: raw_cloud(1, 100, fields(("x", 0, 7, 3), ("y", 12, 7, 1), ("z", 16, 7, 1)), 20, 2000, bytes(2000)),
        False,
        "field 'x' must have count 1",
    ),
    "truncated_data": (_short_data, False, "malformed PointCloud2: data has"),
    "extra_data": (
        lambda: raw_cloud(1, 100, fields(*XYZ), 12, 1200, bytes(2400)),
        False,
        "data has 2400 bytes but height*row_step = 1*1200 = 1200",
    ),
    "big_endian_data_flagged_little": (_big_endian_unflagged, False, "implausible coordinates"),
    "little_endian_data_flagged_big": (_little_endian_flagged_big, False, "implausible coordinates"),
    "organised_wrong_height_width": (_organised_wrong_shape, False, "height x width 10x100 do not match the data"),
    "huge_width_small_data": (
        lambda: raw_cloud(1, 10_000_000, fields(*XYZ), 12, 120_000_000, bytes(1200)),
        False,
        "data has 1200 bytes but height*row_step",
    ),
    "width_4e9_declared": (
        lambda: raw_cloud(1, 4_000_000_000, fields(*XYZ), 12, 48_000_000_000 % 2**32, bytes(1200)),
        False,
        "scan too large: 4000000000 points declared",
    ),
    "empty_frame_id": (lambda: good(20_000, frame=""), True, ""),
    "every_point_within_range_gate": (_all_too_close, False, "all 5000 points removed by the filters (range_gate 5000"),
    "every_point_too_dark": (_all_dark, False, "all 5000 points removed by the filters (reflectance 5000"),
    "too_few_points": (lambda: M.pointcloud(STAMP, "s", room(60)), False, "too little left to register"),
    "int16_coordinates": (
        lambda: raw_cloud(
            1, 100, fields(("x", 0, 3, 1), ("y", 2, 3, 1), ("z", 4, 3, 1)), 6, 600, np.ones(300, "<i2").tobytes()
        ),
        False,
        "field 'x' is INT16: coordinates must be FLOAT32 or FLOAT64",
    ),
}


@pytest.fixture(scope="module")
def ingest():
    return ScanIngest({})


@pytest.mark.parametrize("name", sorted(CLOUDS))
def test_malformed_cloud_gets_expected_status(ingest, name):
    build, ok, reason = CLOUDS[name]
    msg = build()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # casts of garbage values
        res, n_in = ingest.process_cloud(7, msg)
    assert res.scan.index == 7 and res.scan.stamp_ns == STAMP
    assert res.ok == ok, (name, res.scan.reason)
    if ok:
        assert res.reduced is not None and len(res.reduced) >= ingest.min_voxels
        assert res.scan.reason == ""
    else:
        assert res.reduced is None and reason in res.scan.reason, (name, res.scan.reason)


def test_inf_and_nan_points_are_counted(ingest):
    res, n_in = ingest.process_cloud(0, _inf_some())
    assert n_in == 30_000 and res.scan.filter_report["invalid"] == 6000


def test_corpus_has_at_least_20_inputs():
    assert len(CLOUDS) + len(FILES) + len(CHUNK_CASES) >= 40


def test_50M_point_scan_is_too_large_at_once_without_allocating(ingest):
    """50 M points declared with the full 800 MB of (untouched, lazily mapped) data: 'too large' in
    well under a second and without the memory of the points (decoding would need 1.2 GB)."""
    n = 50_000_000
    data = np.zeros(n * 16, np.uint8)  # calloc'd: not resident until touched
    msg = raw_cloud(1, 1, fields(*XYZ, ("r", 12, 7, 1)), 16, 16, b"\0" * 16)
    msg.width, msg.row_step, msg.data = n, n * 16, data
    ing = ScanIngest({"max_points": 20_000_000})
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    res, n_in = ing.process_cloud(3, msg)
    dt = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    assert not res.ok and "scan too large: 50000000 points declared" in res.scan.reason
    assert "max_points 20000000" in res.scan.reason
    assert dt < 1.0, dt  # not decoded: decoding 50 M points takes many seconds
    assert (rss1 - rss0) * 1024 < 100e6, rss1 - rss0
    assert n_in == 0


def test_default_max_points_is_60M(ingest):
    assert ingest.max_points == 60_000_000


# ---------------------------------------------------------------------------------------- scan files


def _file(tmp, ext, **kw):
    p = tmp / f"scan{ext}"
    pts = room(3000)
    attrs = {"intensity": np.linspace(0, 1, 3000).astype(np.float32)}
    pose = np.eye(4)
    pose[:3, 3] = [1.0, 2.0, 0.5]
    if ext == ".ptx":
        write_scan_file(p, [pts], [attrs], [pose])
    else:
        write_scan_file(p, pts, attrs, pose, **kw)
    return p


def _truncate(frac):
    def f(tmp, ext):
        p = _file(tmp, ext)
        b = p.read_bytes()
        p.write_bytes(b[: int(len(b) * frac)])
        return p

    return f


def _garbage(tmp, ext):
    p = tmp / f"garbage{ext}"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    return p


def _empty(tmp, ext):
    p = tmp / f"empty{ext}"
    p.write_bytes(b"")
    return p


def _pcd_compressed(tmp, ext):
    p = _file(tmp, ".pcd")
    p.write_bytes(p.read_bytes().replace(b"DATA binary", b"DATA binary_compressed"))
    return p


def _ply_ascii_truncated(tmp, ext):
    p = tmp / "a.ply"
    write_scan_file(p, room(500), binary=False)
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 2])
    return p


def _ptx_bad_header(tmp, ext):
    p = _file(tmp, ".ptx")
    lines = p.read_bytes().split(b"\n")
    lines[2] = b"0.0 zero"
    p.write_bytes(b"\n".join(lines))
    return p


#: name -> (builder(tmp, ext), ext, substring of the ScanFileError)
FILES = {
    "e57_truncated": (_truncate(0.5), ".e57", "E57"),
    "e57_garbage": (_garbage, ".e57", "E57"),
    "e57_empty": (_empty, ".e57", "E57"),
    "las_truncated": (_truncate(0.6), ".las", "LAS"),
    "las_garbage": (_garbage, ".las", "not a LAS file"),
    "ply_binary_truncated": (_truncate(0.7), ".ply", "truncated PLY"),
    "ply_ascii_truncated": (_ply_ascii_truncated, ".ply", "truncated PLY"),
    "ply_garbage": (_garbage, ".ply", "not a PLY file"),
    "pcd_binary_truncated": (_truncate(0.7), ".pcd", "truncated PCD"),
    "pcd_binary_compressed": (_pcd_compressed, ".pcd", "binary_compressed"),
    "pcd_empty": (_empty, ".pcd", "truncated header"),
    "ptx_truncated": (_truncate(0.5), ".ptx", "truncated PTX"),
    "ptx_bad_header": (_ptx_bad_header, ".ptx", "PTX line 3"),
    "ptx_empty": (_empty, ".ptx", "empty PTX"),
}


@pytest.mark.parametrize("name", sorted(FILES))
def test_bad_scan_file_raises_with_reason(tmp_path, name):
    build, ext, reason = FILES[name]
    p = build(tmp_path, ext)
    with pytest.raises(ScanFileError) as ei:
        scans_from_file(p)
    assert reason in str(ei.value) and str(p) in str(ei.value), str(ei.value)


@pytest.mark.parametrize("ext", [".e57", ".las", ".ply", ".pcd", ".ptx"])
def test_intact_file_of_each_format_reads(tmp_path, ext):
    scans = scans_from_file(_file(tmp_path, ext))
    assert len(scans) == 1 and len(scans[0].entry) == 3000 and scans[0].pose is not None


# ---------------------------------------------------------------------------------------- chunks


def _chunks(n_points=30_000, n=3, frame="riegl_vz_socs", organised=False):
    p = room(n_points)
    msg = M.pointcloud(
        STAMP,
        frame,
        p,
        {"reflectance": np.full(n_points, -10.0, np.float32)},
        grid_shape=(100, n_points // 100) if organised else None,
    )

    def make(fid, h, w, row, data):
        return M.T[M.POINTCLOUD2](
            header=M.header(STAMP, fid),
            height=h,
            width=w,
            fields=msg.fields,
            is_bigendian=False,
            point_step=msg.point_step,
            row_step=row,
            data=np.ascontiguousarray(data),
            is_dense=False,
        )

    return msg, split_cloud(msg, n, make)


def _feed(asm, parts, t0=0, dt=10**6):
    outs = []
    for k, c in enumerate(parts):
        outs.append(asm.add(c, t0 + k * dt))
    return [o for o in outs if o is not None]


def case_complete_out_of_order():
    whole, parts = _chunks()
    asm = ChunkAssembler(timeout_s=1.0)
    outs = _feed(asm, [parts[2], parts[0], parts[1]])
    assert len(outs) == 1 and isinstance(outs[0], Assembled) and len(asm) == 0
    a = outs[0]
    assert a.msg.header.frame_id == "riegl_vz_socs" and a.msg.width == 30_000 and a.msg.height == 1
    assert bytes(a.msg.data) == bytes(whole.data)
    res, n = ScanIngest({}).process_cloud(0, a.msg)
    assert res.ok and n == 30_000


def case_organised_by_rows():
    whole, parts = _chunks(organised=True, n=4)
    outs = _feed(ChunkAssembler(), parts)
    assert outs[0].msg.height == 100 and outs[0].msg.width == 300 and bytes(outs[0].msg.data) == bytes(whole.data)


def case_missing_chunk_times_out():
    _, parts = _chunks()
    asm = ChunkAssembler(timeout_s=1.0)
    assert _feed(asm, [parts[0], parts[2]]) == []
    assert asm.expire(int(0.5e9)) == []
    fails = asm.expire(int(1.1e9))
    assert len(fails) == 1 and fails[0].reason.startswith("incomplete: 2 of 3 chunks")
    assert fails[0].stamp_ns == STAMP and fails[0].frame == "riegl_vz_socs"
    assert asm.add(parts[1], int(1.2e9)) is None and "already failed" in asm.notes[-1]  # no phantom scan
    assert asm.expire(int(10e9)) == []


def case_layout_mismatch_fails():
    _, parts = _chunks()
    other = _chunks(frame="riegl_vz_socs")[1][1]
    other.point_step = other.point_step + 4
    other.row_step = other.width * other.point_step
    asm = ChunkAssembler()
    out = _feed(asm, [parts[0], other])
    assert isinstance(out[0], ChunkFailure) and "different fields or point_step" in out[0].reason
    assert out[0].reason.startswith("incomplete: 1 of 3 chunks")


def case_count_mismatch_fails():
    _, parts = _chunks()
    _, parts4 = _chunks(n=4)
    out = _feed(ChunkAssembler(), [parts[0], parts4[1]])
    assert isinstance(out[0], ChunkFailure) and "says n = 4" in out[0].reason


def case_duplicate_chunk_ignored():
    _, parts = _chunks()
    asm = ChunkAssembler()
    outs = _feed(asm, [parts[0], parts[0], parts[1], parts[2]])
    assert len(outs) == 1 and isinstance(outs[0], Assembled) and any("duplicate" in n for n in asm.notes)


def case_too_large_running_total():
    _, parts = _chunks()
    out = _feed(ChunkAssembler(max_points=15_000), parts)
    assert isinstance(out[0], ChunkFailure) and "scan too large" in out[0].reason


def case_truncated_chunk():
    _, parts = _chunks()
    parts[1].data = parts[1].data[:100]
    out = _feed(ChunkAssembler(), parts)
    assert isinstance(out[0], ChunkFailure) and "chunk 1/3" in out[0].reason and "data has 100 bytes" in out[0].reason


def case_bad_suffix():
    for fid in ("s#chunk=3/3", "s#chunk=0/0", "s#chunk=a/2", "s#chunk=1"):
        with pytest.raises(ChunkError):
            parse_chunk_frame(fid)
    assert parse_chunk_frame("riegl_vz_socs") is None
    assert parse_chunk_frame(chunk_frame_id("a#b", 1, 2)).frame == "a#b"


def case_interleaved_scans_and_flush():
    _, a = _chunks()
    _, b = _chunks()
    for c in b:
        c.header.stamp = M.stamp(STAMP + 10**9)
    asm = ChunkAssembler()
    outs = _feed(asm, [a[0], b[0], b[1], a[1], b[2]])
    assert len(outs) == 1 and outs[0].stamp_ns == STAMP + 10**9
    fl = asm.flush()
    assert len(fl) == 1 and fl[0].reason.startswith("incomplete: 2 of 3 chunks") and fl[0].stamp_ns == STAMP


CHUNK_CASES = {k: v for k, v in globals().items() if k.startswith("case_")}


@pytest.mark.parametrize("name", sorted(CHUNK_CASES))
def test_chunks(name):
    CHUNK_CASES[name]()
