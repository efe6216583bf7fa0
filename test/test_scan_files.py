"""Scan file I/O: round trips, multi-scan E57 poses, PTX headers, truncated/corrupt files."""

import numpy as np
import pytest

from tls_registration.core import transforms as tf
from tls_registration.io.scan_files import ScanFileError, read_scan_file, write_scan_file

# pye57 stores single precision; LAS: 0.1 mm grid, read as float32 (+ |p| 2**-24 <= 2.4 um at 40 m)
TOL = {"e57": 1e-5, "las": 5e-5 + 40 * 2.0**-24 + 1e-9, "ply": 0.0, "pcd": 0.0}


@pytest.fixture
def scan():
    rng = np.random.default_rng(1)
    n = 2000
    p = rng.uniform(-40, 40, (n, 3))
    a = {
        "reflectance": rng.uniform(-30, 5, n).astype(np.float32),
        "deviation": rng.uniform(0, 40, n).astype(np.float32),
        "ring": rng.integers(0, 300, n).astype(np.uint16),
        "column": rng.integers(0, 900, n).astype(np.uint32),
    }
    return p, a, tf.from_xyz_rpy([10.0, -4.0, 1.5], [0.01, -0.02, 2.0])


@pytest.mark.parametrize(
    "ext,binary", [("e57", True), ("las", True), ("ply", True), ("ply", False), ("pcd", True), ("pcd", False)]
)
def test_round_trip(tmp_path, scan, ext, binary):
    p, a, T = scan
    f = tmp_path / f"s.{ext}"
    write_scan_file(f, p, a, T, binary=binary)
    entries = read_scan_file(f)
    assert len(entries) == 1
    e = entries[0]
    assert e.points.dtype == (np.float32 if ext == "las" else np.float64) and e.points.shape == p.shape
    assert np.abs(e.points - p).max() <= TOL[ext]
    assert e.pose is not None and np.allclose(e.pose, T, atol=1e-12)
    np.testing.assert_array_equal(e.attributes["reflectance"], a["reflectance"])
    np.testing.assert_array_equal(e.attributes["ring"], a["ring"])
    np.testing.assert_array_equal(e.attributes["column"], a["column"])
    if ext != "e57":  # E57 has no pulse-deviation field
        np.testing.assert_array_equal(e.attributes["deviation"], a["deviation"])


def test_las_far_coordinates_are_read_as_float64(tmp_path, scan):
    # float32 would lose more than a tenth of the 0.1 mm grid beyond about 168 m
    p, a, T = scan
    far = p + np.array([2000.0, 0.0, 0.0])
    f = tmp_path / "far.las"
    write_scan_file(f, far, a, T)
    e = read_scan_file(f)[0]
    assert e.points.dtype == np.float64 and np.abs(e.points - far).max() <= 5.1e-5


def test_las_with_wrong_header_bounds_is_read_again_as_float64(tmp_path, scan):
    # a header whose bounds claim near coordinates while the records hold far ones: the float32 read
    # notices the first far coordinate and reads the file again as float64 (no precision lost)
    p, a, T = scan
    far = p + np.array([2000.0, 0.0, 0.0])
    f = tmp_path / "lying.las"
    write_scan_file(f, far, a, T)
    raw = bytearray(f.read_bytes())
    # LAS 1.4 header: max x, min x, max y, min y, max z, min z as float64 at byte 179
    np.frombuffer(raw, dtype="<f8", count=6, offset=179)[:] = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0]
    f.write_bytes(bytes(raw))
    import laspy

    with laspy.open(str(f)) as r:
        assert np.abs(r.header.maxs).max() == 1.0  # the lie is in place
    e = read_scan_file(f)[0]
    assert e.points.dtype == np.float64 and np.abs(e.points - far).max() <= 5.1e-5


def test_multi_scan_e57_gives_one_entry_per_scan_with_pose(tmp_path, scan):
    p, a, T = scan
    T2 = tf.from_xyz_rpy([-3.0, 7.0, 0.2], [0.0, 0.03, -1.0])
    f = tmp_path / "multi.e57"
    write_scan_file(f, [p, p[:500] * 0.5, p[:100]], [a, None, None], [T, T2, np.eye(4)], name="site")
    entries = read_scan_file(f)
    assert [len(e) for e in entries] == [2000, 500, 100]
    assert np.allclose(entries[0].pose, T, atol=1e-9)
    assert np.allclose(entries[1].pose, T2, atol=1e-9)
    assert np.allclose(entries[2].pose, np.eye(4))
    assert [e.name for e in entries] == ["site_0", "site_1", "site_2"]
    assert np.abs(entries[1].points - p[:500] * 0.5).max() < 1e-5


def test_ptx_header_transform_is_the_prior(tmp_path):
    rows, cols = 6, 8
    ring, col = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    ring, col = ring.ravel(), col.ravel()
    p = np.column_stack([ring + 1.0, col + 2.0, np.full(ring.size, 3.0)])
    keep = np.arange(ring.size) % 7 != 3  # holes: "no return" cells
    T = tf.from_xyz_rpy([100.0, 200.0, 5.0], [0.0, 0.0, 0.5])
    f = tmp_path / "s.ptx"
    write_scan_file(f, [p[keep], p[:5] + 9.0], [{"ring": ring[keep], "column": col[keep]}, None], [T, None])
    e = read_scan_file(f)
    assert len(e) == 2
    assert e[0].grid_shape == (rows, cols) and len(e[0]) == keep.sum()
    order = np.lexsort((e[0].attributes["ring"], e[0].attributes["column"]))
    ref = np.lexsort((ring[keep], col[keep]))
    assert np.allclose(e[0].points[order], p[keep][ref])
    assert np.allclose(e[0].pose, T)
    assert np.allclose(e[1].pose, np.eye(4)) and np.allclose(e[1].points, p[:5] + 9.0)
    # the transform is stored transposed (translation in the last row) as in Leica PTX
    lines = f.read_text().splitlines()
    assert [float(v) for v in lines[9].split()][:3] == [100.0, 200.0, 5.0]


def test_hand_written_ptx(tmp_path):
    f = tmp_path / "leica.ptx"
    f.write_text(
        "2\n2\n1 2 3\n1 0 0\n0 1 0\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n1 2 3 1\n"
        "1 0 0 0.5\n0 0 0 0.5\n2 0 0 0.5\n3 0 0 0.25\n"
    )
    (e,) = read_scan_file(f)
    assert len(e) == 3 and np.allclose(e.pose[:3, 3], [1, 2, 3])
    assert list(e.attributes["ring"]) == [0, 0, 1] and list(e.attributes["column"]) == [0, 1, 1]


@pytest.mark.parametrize(
    "ext,binary",
    [("e57", True), ("las", True), ("ply", True), ("ply", False), ("pcd", True), ("pcd", False), ("ptx", False)],
)
@pytest.mark.parametrize("fraction", [0.0, 0.02, 0.6])
def test_truncated_files_raise_scanfileerror(tmp_path, scan, ext, binary, fraction):
    p, a, T = scan
    f = tmp_path / f"t.{ext}"
    if ext == "ptx":
        write_scan_file(f, [p[:300]], [None], [T])
    else:
        write_scan_file(f, p, a, T, binary=binary)
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(ScanFileError) as err:
        read_scan_file(f)
    assert str(f) in str(err.value)


def test_corrupt_and_unsupported(tmp_path, scan):
    p, a, T = scan
    f = tmp_path / "c.ply"
    f.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty qword x\nend_header\n")
    with pytest.raises(ScanFileError, match="property"):
        read_scan_file(f)
    f = tmp_path / "c.pcd"
    f.write_bytes(b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 2\nDATA binary_compressed\n\x00")
    with pytest.raises(ScanFileError, match="binary_compressed"):
        read_scan_file(f)
    f = tmp_path / "junk.e57"
    f.write_bytes(b"\x00" * 5000)
    with pytest.raises(ScanFileError):
        read_scan_file(f)
    with pytest.raises(ScanFileError, match="no such file"):
        read_scan_file(tmp_path / "missing.las")
    with pytest.raises(ScanFileError, match="unsupported"):
        read_scan_file(tmp_path / "x.xyz")


def test_laz_without_backend_is_a_clear_error(tmp_path, scan):
    import laspy

    p, a, T = scan
    f = tmp_path / "s.laz"
    if laspy.LazBackend.detect_available():
        write_scan_file(f, p, a, T)
        # half the 0.1 mm grid, plus the float32 the reader keeps when within a tenth of the grid
        assert np.abs(read_scan_file(f)[0].points - p).max() < 6e-5
    else:
        with pytest.raises(ScanFileError, match="backend"):
            write_scan_file(f, p, a, T)
        f.write_bytes(b"LASF" + b"\x00" * 400)
        with pytest.raises(ScanFileError, match="backend"):
            read_scan_file(f)
