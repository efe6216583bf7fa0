"""Input fidelity: intensity and colour kept from the scan file through ingest, `process` and `export`;
CloudCompare's PLY ``scalar_Intensity`` recognised; an E57 with 16-bit colour read (scaled to 8 bit), not
rejected."""

import laspy
import numpy as np
import pye57

from tls_registration.app.offline import process_bag
from tls_registration.io.export import export_result
from tls_registration.io.scan_files import read_scan_file
from tls_registration.io.scan_sources import ingest_files
from tls_registration.sim.campaign import simulate_campaign


def _ply(path, p, inten, rgb):
    """A binary PLY the way CloudCompare writes one: float xyz, uchar red/green/blue, float scalar_Intensity."""
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                   ("scalar_Intensity", "<f4")])  # fmt: skip
    a = np.empty(len(p), dt)
    a["x"], a["y"], a["z"] = p.T
    a["red"], a["green"], a["blue"] = rgb.T
    a["scalar_Intensity"] = inten
    hdr = (
        "ply\nformat binary_little_endian 1.0\ncomment CloudCompare\nelement vertex %d\n"
        "property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
        "property uchar blue\nproperty float scalar_Intensity\nend_header\n"
    ).replace("%d", str(len(p)))
    path.write_bytes(hdr.encode() + a.tobytes())


def test_ply_scalar_intensity_and_colour_survive_ingest_process_and_export(tmp_path):
    scan = simulate_campaign("two_rooms", seed=1, points_per_scan=20_000).scans[0]
    p = np.asarray(scan.points, np.float32).astype(np.float64)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (len(p), 3)).astype(np.uint8)
    inten = rng.uniform(0, 1, len(p)).astype(np.float32)
    _ply(tmp_path / "s.ply", p, inten, rgb)
    e = read_scan_file(tmp_path / "s.ply")[0]
    assert "scalar_Intensity" not in e.attributes
    np.testing.assert_array_equal(e.attributes["intensity"], inten)
    np.testing.assert_array_equal(np.column_stack([e.attributes[c] for c in ("red", "green", "blue")]), rgb)
    r = ingest_files([tmp_path / "s.ply"], tmp_path / "in.mcap")
    assert not r["failed"]
    s = process_bag(tmp_path / "in.mcap", tmp_path / "res", progress=False)
    assert s["registered"] == 1
    export_result(tmp_path / "res", "las", tmp_path / "o.las")
    las = laspy.read(str(tmp_path / "o.las"))
    # same points in the same order (the first scan is the datum: T close to identity, levelled)
    assert len(las.points) == len(p)
    got_rgb = np.column_stack([np.asarray(las.red), np.asarray(las.green), np.asarray(las.blue)])
    np.testing.assert_array_equal(got_rgb, rgb.astype(np.uint16) * 257)
    assert np.abs(np.asarray(las.intensity).astype(int) - np.round(inten * 65535.0).astype(int)).max() <= 1
    export_result(tmp_path / "res", "e57", tmp_path / "o.e57")
    f = pye57.E57(str(tmp_path / "o.e57"))
    d = f.read_scan(0, colors=True, intensity=True, ignore_missing_fields=True)
    np.testing.assert_array_equal(np.column_stack([d["colorRed"], d["colorGreen"], d["colorBlue"]]), rgb)
    np.testing.assert_allclose(d["intensity"], inten, atol=1e-6)
    f.close()


def test_e57_with_16_bit_colour_is_read(tmp_path, monkeypatch):
    """Written with pye57 made to declare colour 0..65535 (as FARO / Leica exports do), read back scaled."""
    import pye57.e57 as e57mod

    lib = e57mod.libe57
    orig = lib.IntegerNode

    def wide(imf, value=0, minimum=None, maximum=None):  # the prototype's and colorLimits' 255 -> 65535
        if maximum == 255:
            maximum = 65535
        if minimum is None:
            return orig(imf, 65535 if value == 255 else value)
        return orig(imf, value, minimum, maximum)

    monkeypatch.setattr(lib, "IntegerNode", wide)
    monkeypatch.setitem(e57mod.SUPPORTED_POINT_FIELDS, "colorRed", "H")
    monkeypatch.setitem(e57mod.SUPPORTED_POINT_FIELDS, "colorGreen", "H")
    monkeypatch.setitem(e57mod.SUPPORTED_POINT_FIELDS, "colorBlue", "H")
    n = 1000
    rng = np.random.default_rng(1)
    p = rng.uniform(-5, 5, (n, 3))
    c16 = rng.integers(0, 65536, (n, 3)).astype(np.uint16)
    w = pye57.E57(str(tmp_path / "c16.e57"), mode="w")
    w.write_scan_raw(
        {
            "cartesianX": p[:, 0],
            "cartesianY": p[:, 1],
            "cartesianZ": p[:, 2],
            "colorRed": c16[:, 0],
            "colorGreen": c16[:, 1],
            "colorBlue": c16[:, 2],
        },  # fmt: skip
        name="s16",
    )
    w.close()
    monkeypatch.undo()
    with pye57.E57(str(tmp_path / "c16.e57")) as f:  # the plain pye57 read refuses it
        import pytest

        with pytest.raises(pye57.libe57.E57Exception):
            f.read_scan(0, colors=True, ignore_missing_fields=True)
    with pye57.E57(str(tmp_path / "c16.e57")) as f:
        assert f.get_header(0)["colorLimits"]["colorRedMaximum"].value() == 65535
    e = read_scan_file(tmp_path / "c16.e57")[0]
    got = np.column_stack([e.attributes[c] for c in ("red", "green", "blue")])
    assert got.dtype == np.uint8
    np.testing.assert_array_equal(got, np.round(c16 * 255.0 / 65535.0).astype(np.uint8))
    np.testing.assert_allclose(e.points, p, atol=1e-5)
