"""PointCloud2 decoding for the layouts a driver may send, and clear errors for bad ones."""

import numpy as np
import pytest

from tls_registration.io import messages as M
from tls_registration.io import pointcloud2 as pc

T = M.T


def _cloud(arr: np.ndarray, fields, height=1, width=None, bigendian=False, row_pad=0, frame="riegl_vz_socs"):
    width = width if width is not None else len(arr) // height
    step = arr.dtype.itemsize
    rows = arr.tobytes()
    if row_pad:
        rs = step * width
        rows = b"".join(rows[i * rs : (i + 1) * rs] + b"\0" * row_pad for i in range(height))
    return T[M.POINTCLOUD2](
        header=M.header(5, frame),
        height=height,
        width=width,
        fields=[T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=bigendian,
        point_step=step,
        row_step=step * width + row_pad,
        data=np.frombuffer(rows, np.uint8),
        is_dense=True,
    )


def _roundtrip(msg):
    return pc.decode(M.deserialize(M.serialize(msg, M.POINTCLOUD2), M.POINTCLOUD2))


def test_riegl_vz_layout_xyzr_float32():
    rng = np.random.default_rng(1)
    a = np.zeros(1000, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "<f4")])
    for n in "xyz":
        a[n] = rng.normal(size=1000) * 10
    a["r"] = rng.uniform(-20, 0, 1000)
    pts, attrs, grid = _roundtrip(_cloud(a, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("r", 12, 7)]))
    assert np.allclose(pts[:, 0], a["x"]) and np.allclose(pts[:, 2], a["z"])
    assert np.allclose(attrs["reflectance"], a["r"]) and grid is None


def test_float64_bigendian_padded_organised_with_intensity():
    h, w = 4, 50
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "intensity"],
            "formats": [">f8", ">f8", ">f8", ">u2"],
            "offsets": [0, 8, 16, 28],
            "itemsize": 32,
        }
    )
    a = np.zeros(h * w, dtype=dt)
    a["x"] = np.arange(h * w) * 0.001 + 100.0
    a["y"] = -3.25
    a["z"] = 1.5
    a["intensity"] = np.arange(h * w) % 1000
    msg = _cloud(
        a, [("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("intensity", 28, 4)], height=h, width=w, bigendian=True, row_pad=8
    )
    pts, attrs, grid = _roundtrip(msg)
    assert grid == (h, w)
    assert np.array_equal(pts[:, 0], a["x"].astype("<f8"))  # float64 kept exactly
    assert np.allclose(attrs["reflectance"], a["intensity"])
    assert attrs["ring"][w] == 1 and attrs["column"][w + 3] == 3


def test_encoder_roundtrip_keeps_attributes():
    pts = np.random.default_rng(2).normal(size=(500, 3))
    msg = M.pointcloud(
        7,
        "s",
        pts,
        {"reflectance": np.full(500, -4.0, np.float32), "deviation": np.arange(500, dtype=np.float32)},
        xyz_dtype=np.float64,
    )
    p, attrs, _ = _roundtrip(msg)
    assert np.array_equal(p, pts) and np.array_equal(attrs["deviation"], np.arange(500, dtype=np.float32))


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda m: setattr(m, "point_step", 8), "point_step"),
        (lambda m: setattr(m, "row_step", 4), "row_step"),
        (lambda m: setattr(m, "width", 0), "zero points"),
        (lambda m: setattr(m, "data", m.data[:100]), "bytes"),
        (lambda m: setattr(m, "fields", m.fields[1:]), "'x' missing"),
        (lambda m: setattr(m.fields[0], "datatype", 42), "unknown datatype"),
    ],
)
def test_malformed_clouds_raise_clear_errors(mutate, words):
    a = np.zeros(100, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "<f4")])
    msg = _cloud(a, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("r", 12, 7)])
    mutate(msg)
    with pytest.raises(pc.PointCloudError, match=words):
        pc.decode(msg)


def test_pointcloud2_serialisation_is_byte_identical_to_rosbags():
    """messages.serialize joins the point buffer into the CDR once (not rosbags' copy plus bytes());
    the bytes are exactly rosbags', for empty, unorganised, organised, non-dense clouds and frame ids
    of every length modulo 4 (the alignment before the data's length)."""
    rng = np.random.default_rng(5)
    for n, grid, frame in (
        (0, None, ""),
        (3, None, "a"),
        (1001, None, "riegl_vz_socs"),
        (12, (3, 4), "abc"),
        (7, None, "abcd"),
    ):
        p = rng.normal(size=(n, 3))
        if n:
            p[0] = np.nan
        m = M.pointcloud(123_456, frame, p, {"reflectance": rng.normal(size=n).astype(np.float32)}, grid_shape=grid)
        assert M.serialize(m, M.POINTCLOUD2) == bytes(M.TYPESTORE.serialize_cdr(m, M.POINTCLOUD2)), (n, frame)
        back = M.deserialize(M.serialize(m, M.POINTCLOUD2), M.POINTCLOUD2)
        assert back.width * back.height == n and np.array_equal(np.asarray(back.data), np.asarray(m.data))


def test_coordinates_of_an_integer_type_or_over_another_field_are_refused():
    """x declared UINT8 / INT16 (integers: no unit, no scale), or FLOAT64 over the float32 bytes of x and y,
    decode as garbage that looks like a scan (issue 22's corpus: such scans were placed, flagged, and moved
    the good scans): refused at decoding, naming the field."""
    import dataclasses

    from tls_registration.io.pointcloud2 import PointCloudError, decode

    msg = M.pointcloud(0, "s", np.random.default_rng(1).uniform(-5, 5, (100, 3)))
    decode(msg)  # the valid cloud

    def retyped(name, datatype):
        fields = [dataclasses.replace(f, datatype=datatype) if f.name == name else f for f in msg.fields]
        return dataclasses.replace(msg, fields=fields)

    with pytest.raises(PointCloudError, match="field 'x' is UINT8: coordinates must be FLOAT32 or FLOAT64"):
        decode(retyped("x", 2))
    with pytest.raises(PointCloudError, match="field 'z' is INT16"):
        decode(retyped("z", 3))
    with pytest.raises(PointCloudError, match=r"fields 'x' \(bytes 0-7\) and 'y' \(from byte 4\) overlap"):
        decode(retyped("x", 8))
