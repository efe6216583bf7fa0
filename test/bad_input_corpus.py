"""The bad-input corpus of issue 22: >= 100 small bags, each the same good campaign plus one bad item,
through `tls-registration process` (a subprocess each, as a user runs it), with the outcome checked:

* no traceback on stderr (and no "internal error"), exit code as documented (0 / 1 / 2),
* no hang: each case under ``CASE_TIMEOUT_S``,
* no good scan lost: every good scan's pose within 0.1 mm (translation, and rotation x 10 m) of the
  same bag without the bad item, matched by stamp,
* the bad item named: a failed scan with a reason in poses.json, an input warning, or the stderr line
  naming the file, field or parameter.

``python test/bad_input_corpus.py [--only SUBSTR] [--write-doc]`` runs the whole corpus and (with
``--write-doc``) writes the table docs/BAD_INPUT.md; test/test_bad_input.py runs a stratified subset.
One simulated campaign (two_rooms, 3 setups, 20 000 points per scan) is shared by every case.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tls_registration.io import messages as M  # noqa: E402
from tls_registration.io.bags import BagReader, BagWriter  # noqa: E402

CASE_TIMEOUT_S = 60.0  # CPU seconds a case may take (the machine may be shared: wall time follows the load)
WALL_TIMEOUT_S = 600.0  # a case still running after this is killed and counted as a hang
TOL_M = 1e-4  # 0.1 mm
LEVER_M = 10.0  # a rotation difference counts as its displacement at 10 m
PF = M.T["sensor_msgs/msg/PointField"]
POINTS = "/scanner/points"
WILD_NS = (2**31 - 1) * 1_000_000_000


@dataclass
class Case:
    name: str
    group: str
    what: str  # the bad item in plain words
    build: Callable  # (base messages, case dir) -> dict(bag=..., params=..., priors=...)
    expect_rc: tuple[int, ...] = (0, 1)
    named: tuple[str, ...] = ()  # one of these must appear in stderr or poses.json (case-insensitive)
    bad_scan: bool = False  # the bad item is a /scanner/points message: a failed scan in poses.json
    good: str = "all"  # which good scans must be kept: "all", "none" (refused input), "before_cut"
    cut: float | None = None


@dataclass
class Outcome:
    case: Case
    rc: int | None
    seconds: float  # wall
    cpu_s: float
    stderr: str
    poses: dict | None
    problems: list[str] = field(default_factory=list)
    note: str = ""

    @property
    def ok(self) -> bool:
        return not self.problems


# ---------------------------------------------------------------- the shared campaign
def make_base(d: Path) -> Path:
    from tls_registration.sim.bag import write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign

    bag = d / "base.mcap"
    if not bag.exists():
        camp = simulate_campaign(
            "two_rooms", seed=7, points_per_scan=20_000, sensor_config={"imu_rate_hz": 25.0}
        ).first(3)
        write_campaign_bag(camp, bag)
    return bag


def read_all(bag: Path) -> list:
    return [m for m in BagReader(bag) if not m.topic.startswith("/ground_truth")]


def write(path: Path, msgs) -> Path:
    with BagWriter(path) as w:
        for m in msgs:
            w.write(m.topic, m.msgtype, m.data, m.log_time_ns)
    return path


def pm(topic, msgtype, data, t):
    from tls_registration.io.bags import BagMessage

    return BagMessage(topic, msgtype, int(t), bytes(data))


def points_msgs(msgs):
    return [m for m in msgs if m.topic == POINTS]


def insert_after(msgs, k: int, extra, dt_ns: int = 1_000_000):
    """msgs with ``extra`` (a list) right after the k-th /scanner/points message (k = -1: at the end)."""
    pts = [i for i, m in enumerate(msgs) if m.topic == POINTS]
    at = len(msgs) if k == -1 else pts[k] + 1
    t = msgs[at - 1].log_time_ns
    ex = [dataclasses.replace(e, log_time_ns=t + (j + 1) * dt_ns) for j, e in enumerate(extra)]
    return msgs[:at] + ex + msgs[at:]


# ---------------------------------------------------------------- bad scans
def _cloud(msgs, k=0):
    return points_msgs(msgs)[k].decode()


def scan_variant(fn):
    """A bad scan made from the first good one by ``fn(msg) -> msg`` (or raw CDR bytes)."""

    def make(msgs):
        src = points_msgs(msgs)[0]
        msg = src.decode()
        # the bad scan's own stamp: between the good ones' (its stamp must not collide with a good scan)
        msg = dataclasses.replace(msg, header=M.header(M.stamp_ns(msg.header) + 5_000_000_000, msg.header.frame_id))
        out = fn(msg)
        data = out if isinstance(out, (bytes, bytearray)) else M.serialize(out, M.POINTCLOUD2)
        return [pm(POINTS, M.POINTCLOUD2, data, 0)]

    return make


def set_field(name, **kw):
    def f(msg):
        return dataclasses.replace(
            msg, fields=[dataclasses.replace(x, **kw) if x.name == name else x for x in msg.fields]
        )

    return f


def with_points(fn_pts):
    """A scan whose xyz are replaced (same layout)."""

    def f(msg):
        from tls_registration.io import pointcloud2

        pts, attrs, _ = pointcloud2.decode(msg)
        p = fn_pts(np.asarray(pts, float).copy())
        n = len(p)
        a = {k: np.asarray(v)[:n] for k, v in attrs.items()} if len(p) <= len(pts) else {}
        return M.pointcloud(M.stamp_ns(msg.header), msg.header.frame_id, p, a)

    return f


def _data(msg, data):
    return dataclasses.replace(msg, data=np.frombuffer(bytes(data), np.uint8))


SCAN_BAD: dict[str, tuple[str, Callable]] = {}


def _scan(name, what, fn):
    SCAN_BAD[name] = (what, fn)


for _f in ("x", "y", "z"):
    for _dt, _dn in ((3, "INT16"), (2, "UINT8"), (8, "FLOAT64"), (0, "0 (no type)"), (42, "42 (unknown)")):
        _scan(
            f"field_{_f}_{_dn.split()[0]}", f"field {_f} declared {_dn} over float32 bytes", set_field(_f, datatype=_dt)
        )
    _scan(f"field_{_f}_offset_out", f"field {_f} offset beyond point_step", set_field(_f, offset=4096))
    _scan(f"field_{_f}_count0", f"field {_f} count 0", set_field(_f, count=0))
    _scan(
        f"field_{_f}_missing",
        f"no field {_f}",
        lambda m, _f=_f: dataclasses.replace(m, fields=[x for x in m.fields if x.name != _f]),
    )
_scan("no_fields", "no fields at all", lambda m: dataclasses.replace(m, fields=[]))
_scan("dup_field_x", "field x twice", lambda m: dataclasses.replace(m, fields=[*m.fields, m.fields[0]]))
_scan("point_step_0", "point_step 0", lambda m: dataclasses.replace(m, point_step=0))
_scan("point_step_huge", "point_step 1 000 000", lambda m: dataclasses.replace(m, point_step=1_000_000))
_scan("row_step_wrong", "row_step 7", lambda m: dataclasses.replace(m, row_step=7))
_scan("data_truncated", "data cut to half", lambda m: _data(m, bytes(m.data)[: len(m.data) // 2]))
_scan("data_empty", "no data bytes", lambda m: _data(m, b""))
_scan("height0", "height 0", lambda m: dataclasses.replace(m, height=0))
_scan("width0", "width 0, no data", lambda m: _data(dataclasses.replace(m, width=0, row_step=0), b""))
_scan("width_huge", "width 2^31-1 declared", lambda m: dataclasses.replace(m, width=2**31 - 1))
_scan("height_huge", "height 2^20 declared", lambda m: dataclasses.replace(m, height=2**20))
_scan("bigendian", "is_bigendian flipped", lambda m: dataclasses.replace(m, is_bigendian=True))
_scan("all_nan", "every coordinate NaN", with_points(lambda p: np.full_like(p, np.nan)))
_scan("all_inf", "every coordinate +Inf", with_points(lambda p: np.full_like(p, np.inf)))
_scan(
    "half_nan",
    "every second point NaN, rest 1e30",
    with_points(lambda p: np.where(np.arange(len(p))[:, None] % 2 == 1, np.nan, np.full_like(p, 1e30))),
)
_scan("far_1e30", "coordinates 1e30 m", with_points(lambda p: p * 1e30))
_scan("km_units", "coordinates in mm (x1000)", with_points(lambda p: p * 1000.0))
_scan("all_zero", "every point at the origin", with_points(lambda p: np.zeros_like(p)))
_scan("one_point", "a single point", with_points(lambda p: p[:1]))
_scan("ten_points", "ten points", with_points(lambda p: p[:10]))
_scan("collinear", "all points on one line", with_points(lambda p: np.c_[p[:, 0], 0 * p[:, 0], 0 * p[:, 0]]))
_scan("plane_only", "all points on one plane", with_points(lambda p: np.c_[p[:, 0], p[:, 1], 0 * p[:, 0] - 1.5]))
_scan(
    "random_cube_50km",
    "points uniform in a 50 km cube",
    with_points(lambda p: np.random.default_rng(1).uniform(-25e3, 25e3, p.shape)),
)
_scan(
    "chunk_bad_suffix",
    "frame id '#chunk=5/3'",
    lambda m: dataclasses.replace(m, header=M.header(M.stamp_ns(m.header), "s#chunk=5/3")),
)
_scan(
    "chunk_nonnum",
    "frame id '#chunk=a/b'",
    lambda m: dataclasses.replace(m, header=M.header(M.stamp_ns(m.header), "s#chunk=a/b")),
)
_scan(
    "chunk_lonely",
    "chunk 0 of 2, the other never sent",
    lambda m: dataclasses.replace(m, header=M.header(M.stamp_ns(m.header), "s#chunk=0/2")),
)
_scan(
    "wild_stamp", "header.stamp 2^31-1 s", lambda m: dataclasses.replace(m, header=M.header(WILD_NS, m.header.frame_id))
)
_scan("stamp_zero", "header.stamp 0", lambda m: dataclasses.replace(m, header=M.header(0, m.header.frame_id)))
_scan(
    "stamp_future_1d",
    "header.stamp one day ahead",
    lambda m: dataclasses.replace(m, header=M.header(M.stamp_ns(m.header) + 86400 * 10**9, m.header.frame_id)),
)
_scan("cdr_garbage", "random bytes as the CDR message", lambda m: np.random.default_rng(2).bytes(4000))
_scan("cdr_empty", "an empty CDR message", lambda m: b"")
_scan("cdr_cut", "the CDR message cut to 100 bytes", lambda m: M.serialize(m, M.POINTCLOUD2)[:100])
_scan(
    "wrong_type_imu",
    "Imu bytes under the PointCloud2 schema",
    lambda m: M.serialize(M.imu(M.stamp_ns(m.header), "imu", [0, 0, 0], [0, 0, 9.8]), M.IMU),
)


AT_END = (
    "field_x_INT16",
    "field_z_missing",
    "data_truncated",
    "width_huge",
    "all_nan",
    "ten_points",
    "chunk_lonely",
    "chunk_bad_suffix",
    "wild_stamp",
    "cdr_garbage",
    "cdr_empty",
    "wrong_type_imu",
)


def wrong_schema_case(where):
    """An Imu message (with the Imu schema) on /scanner/points."""

    def build(msgs, d):
        t = points_msgs(msgs)[0]
        imu = M.serialize(M.imu(M.stamp_ns(t.decode().header) + 5_000_000_000, "imu", [0, 0, 0], [0, 0, 9.8]), M.IMU)
        return {
            "bag": write(
                d / "case.mcap", insert_after(msgs, {"middle": 0, "end": -1}[where], [pm(POINTS, M.IMU, imu, 0)])
            )
        }

    return Case(
        f"scan/imu_schema@{where}", "scan", f"an Imu message on /scanner/points ({where})", build, (1,), bad_scan=True
    )


def scan_case(name, what, fn, where):
    k = {"middle": 0, "end": -1}[where]

    def build(msgs, d):
        return {"bag": write(d / "case.mcap", insert_after(msgs, k, scan_variant(fn)(msgs)))}

    return Case(f"scan/{name}@{where}", "scan", f"{what} ({where} of the bag)", build, (1,), bad_scan=True)


# ---------------------------------------------------------------- bad sensor samples
def sensor_case(name, what, topic, make_msg, msgtype, burst=1):
    def build(msgs, d):
        ts = [m for m in msgs if m.topic == topic]
        t0 = ts[len(ts) // 3].log_time_ns
        extra = [pm(topic, msgtype, M.serialize(make_msg(t0 + 1000 + j), msgtype), t0 + 1000 + j) for j in range(burst)]
        out = sorted(msgs + extra, key=lambda m: m.log_time_ns)
        return {"bag": write(d / "case.mcap", out)}

    return Case(
        f"sensor/{name}" + (f"x{burst}" if burst > 1 else ""),
        "sensor",
        what + (f" ({burst} samples)" if burst > 1 else ""),
        build,
        (0,),
        named=(f"of {topic} rejected",),
    )


def _imu(g, a):
    return lambda t: M.imu(t, "imu", g, a)


SENSOR_BAD = [
    ("imu_nan_gyro", "IMU angular velocity NaN", "/scanner/imu", _imu([np.nan, 0, 0], [0, 0, 9.81]), M.IMU),
    ("imu_inf_acc", "IMU acceleration +Inf", "/scanner/imu", _imu([0, 0, 0], [0, np.inf, 9.81]), M.IMU),
    ("imu_acc_1e6", "IMU acceleration 1e6 m/s^2", "/scanner/imu", _imu([0, 0, 0], [0, 0, 1e6]), M.IMU),
    ("imu_gyro_1e3", "IMU angular velocity 1000 rad/s", "/scanner/imu", _imu([1e3, 0, 0], [0, 0, 9.81]), M.IMU),
    (
        "mag_nan",
        "magnetometer NaN",
        "/scanner/mag",
        lambda t: M.magnetic_field(t, "mag", [np.nan, 0, 0]),
        M.MAGNETIC_FIELD,
    ),
    (
        "mag_1T",
        "magnetometer 1 T (unit error)",
        "/scanner/mag",
        lambda t: M.magnetic_field(t, "mag", [1.0, 0, 0]),
        M.MAGNETIC_FIELD,
    ),
    (
        "gnss_nan",
        "GNSS latitude NaN",
        "/scanner/gnss",
        lambda t: M.navsatfix(t, "gnss", [np.nan, 8.0, 400.0], np.eye(3), 0),
        M.NAVSATFIX,
    ),
    (
        "gnss_lat_100",
        "GNSS latitude 100 deg",
        "/scanner/gnss",
        lambda t: M.navsatfix(t, "gnss", [100.0, 8.0, 400.0], np.eye(3), 0),
        M.NAVSATFIX,
    ),
    (
        "gnss_alt_1e7",
        "GNSS altitude 1e7 m",
        "/scanner/gnss",
        lambda t: M.navsatfix(t, "gnss", [47.0, 8.0, 1e7], np.eye(3), 0),
        M.NAVSATFIX,
    ),
    (
        "gnss_cov_nan",
        "GNSS covariance NaN",
        "/scanner/gnss",
        lambda t: M.navsatfix(t, "gnss", [47.0, 8.0, 400.0], np.full((3, 3), np.nan), 0),
        M.NAVSATFIX,
    ),
    (
        "pressure_nan",
        "pressure NaN",
        "/scanner/pressure",
        lambda t: M.fluid_pressure(t, "baro", np.nan),
        M.FLUID_PRESSURE,
    ),
    (
        "pressure_neg",
        "pressure -5 Pa",
        "/scanner/pressure",
        lambda t: M.fluid_pressure(t, "baro", -5.0),
        M.FLUID_PRESSURE,
    ),
    (
        "pressure_1e9",
        "pressure 1e9 Pa",
        "/scanner/pressure",
        lambda t: M.fluid_pressure(t, "baro", 1e9),
        M.FLUID_PRESSURE,
    ),
    (
        "pressure_var_neg",
        "pressure variance -1",
        "/scanner/pressure",
        lambda t: M.fluid_pressure(t, "baro", 96000.0, -1.0),
        M.FLUID_PRESSURE,
    ),
]


def garbage_sensor_case(topic):
    def build(msgs, d):
        t0 = [m for m in msgs if m.topic == topic][5].log_time_ns + 1000
        ms = sorted(
            msgs + [pm(topic, dict((m.topic, m.msgtype) for m in msgs)[topic], b"\x00\x01\x00\x00garbage", t0)],
            key=lambda m: m.log_time_ns,
        )
        return {"bag": write(d / "case.mcap", ms)}

    return Case(
        f"sensor/garbage_{topic.split('/')[-1]}",
        "sensor",
        f"undecodable bytes on {topic}",
        build,
        (0,),
        named=(f"of {topic} rejected",),
    )


# ---------------------------------------------------------------- manual prealignment messages
def manual_case(name, what, frame, q, named, pos=(0.0, 0.0, 0.0)):
    def build(msgs, d):
        t0 = points_msgs(msgs)[0].log_time_ns - 1000
        P = M.T["geometry_msgs/msg/Pose"](
            position=M.T["geometry_msgs/msg/Point"](x=pos[0], y=pos[1], z=pos[2]),
            orientation=M.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        msg = M.T[M.POSE_WITH_COV_STAMPED](
            header=M.header(t0, frame),
            pose=M.T["geometry_msgs/msg/PoseWithCovariance"](pose=P, covariance=np.eye(6).reshape(36) * 0.01),
        )
        ms = sorted(
            msgs
            + [pm("/tls/manual_prealignment", M.POSE_WITH_COV_STAMPED, M.serialize(msg, M.POSE_WITH_COV_STAMPED), t0)],
            key=lambda m: m.log_time_ns,
        )
        return {"bag": write(d / "case.mcap", ms)}

    return Case(f"manual/{name}", "manual", what, build, (0,), named=named)


# ---------------------------------------------------------------- priors files
def priors_case(name, what, content, named, rc=(2,), good="none"):
    def build(msgs, d):
        p = d / "priors.json"
        p.write_text(content if isinstance(content, str) else json.dumps(content))
        return {"bag": write(d / "case.mcap", msgs), "priors": p}

    return Case(f"priors/{name}", "priors", what, build, rc, named=named, good=good)


_T = np.eye(4).tolist()
_SKEW = (np.eye(4) + np.diag([0.1, 0, 0, 0])).tolist()
PRIORS_BAD = [
    ("top_list", "top level a list", [{"index": 1, "T_project_scan": _T}], ("top level",)),
    ("no_scans_key", "no 'scans' key", {"priors": []}, ("top level",)),
    ("missing_T", "an entry without T_project_scan", {"scans": [{"index": 1}]}, ("T_project_scan",)),
    ("T_3x3", "T_project_scan 3x3", {"scans": [{"index": 1, "T_project_scan": np.eye(3).tolist()}]}, ("4x4",)),
    (
        "T_nonortho",
        "T_project_scan not orthonormal",
        {"scans": [{"index": 1, "T_project_scan": _SKEW}]},
        ("orthonormal",),
    ),
    (
        "T_reflection",
        "T_project_scan a reflection",
        {"scans": [{"index": 1, "T_project_scan": np.diag([1, 1, -1, 1.0]).tolist()}]},
        ("orthonormal",),
    ),
    (
        "T_nan",
        "T_project_scan with NaN",
        '{"scans": [{"index": 1, "T_project_scan": [[NaN,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}',
        ("finite",),
    ),
    (
        "T_strings",
        "T_project_scan of strings",
        {"scans": [{"index": 1, "T_project_scan": [["a"] * 4] * 4}]},
        ("T_project_scan",),
    ),
    ("no_index", "an entry with neither index nor stamp_ns", {"scans": [{"T_project_scan": _T}]}, ("index",)),
    ("index_neg", "index -1", {"scans": [{"index": -1, "T_project_scan": _T}]}, ("index",)),
    (
        "sigma_zero",
        "sigma_xyz_m 0",
        {"scans": [{"index": 1, "T_project_scan": _T, "sigma_xyz_m": [0, 0, 0]}]},
        ("sigma_xyz_m",),
    ),
    ("unknown_key", "unknown key 'T'", {"scans": [{"index": 1, "T": _T}]}, ("unknown key",)),
    (
        "duplicate",
        "two priors for scan 1",
        {"scans": [{"index": 1, "T_project_scan": _T}, {"index": 1, "T_project_scan": _T}]},
        ("second prior",),
    ),
    ("not_json", "not JSON", "{scans: [", ("not JSON",)),
]


# ---------------------------------------------------------------- params files
def params_case(name, what, body, named, raw=False):
    def build(msgs, d):
        p = d / "params.yaml"
        head, pad = ("", "") if raw else ("/**:\n  ros__parameters:\n", "    ")
        p.write_text(head + "".join(f"{pad}{line}\n" for line in body.splitlines()))
        return {"bag": write(d / "case.mcap", msgs), "params": p}

    return Case(f"params/{name}", "params", what, build, (2,), named=named, good="none")


PARAMS_BAD = [
    ("max_points_neg", "max_points: -1", "max_points: -1", ("max_points",)),
    ("max_points_str", "max_points: lots", "max_points: lots", ("max_points",)),
    ("voxel_0", "voxel_size: 0", "voxel_size: 0.0", ("voxel_size",)),
    ("voxel_neg", "voxel_size: -0.1", "voxel_size: -0.1", ("voxel_size",)),
    ("voxel_typo", "voxel_sise: 0.05 (unknown key)", "voxel_sise: 0.05", ("voxel_sise",)),
    ("filters_typo", "filters: {no_such_filter: 1}", "filters: {no_such_filter: 1.0}", ("no_such_filter",)),
    ("preset_unknown", "scene_preset: moon_base", "scene_preset: moon_base", ("moon_base",)),
    ("min_voxels_float", "min_voxels: [1, 2]", "min_voxels: [1, 2]", ("min_voxels",)),
    # a plain YAML file, no node section: its keys were ignored without a word
    ("plain_yaml", "scene_preset: auto without '/**: ros__parameters:'", "scene_preset: auto", ("scene_preset",), True),
]


# ---------------------------------------------------------------- bags
def bag_case(name, what, make, named, rc=(2,), good="none", cut=None):
    return Case(f"bag/{name}", "bag", what, lambda msgs, d: {"bag": make(msgs, d)}, rc, named=named, good=good, cut=cut)


def _file(name, data):
    def make(msgs, d):
        p = d / name
        p.write_bytes(data)
        return p

    return make


def _truncated(frac):
    def make(msgs, d):
        full = write(d / "full.mcap", msgs)
        b = full.read_bytes()
        p = d / "case.mcap"
        p.write_bytes(b[: int(len(b) * frac)])
        return p

    return make


def _dir(with_meta):
    def make(msgs, d):
        p = d / "bagdir"
        p.mkdir(exist_ok=True)
        if with_meta:
            (p / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
        return p

    return make


BAGS_BAD = [
    ("empty", "an empty file", _file("case.mcap", b""), ("empty file",)),
    ("text", "a text file", _file("case.mcap", b"hello, this is no bag\n"), ("not an MCAP",)),
    ("png", "a PNG image", _file("case.mcap", b"\x89PNG\r\n\x1a\n" + bytes(200)), ("not an MCAP",)),
    ("magic_only", "only the MCAP magic", _file("case.mcap", b"\x89MCAP0\r\n"), ("no scans", "damaged")),
    ("directory", "a directory", _dir(False), ("no rosbag2 folder",)),
    ("dir_bad_meta", "a folder with a useless metadata.yaml", _dir(True), ("no scans", "bagdir")),
    ("missing", "a path that does not exist", lambda msgs, d: d / "nothing.mcap", ("not found",)),
    (
        "no_scans",
        "a bag without /scanner/points",
        lambda msgs, d: write(d / "case.mcap", [m for m in msgs if m.topic != POINTS]),
        ("no scans",),
    ),
    (
        "only_points_garbage",
        "a bag whose only scan is garbage",
        lambda msgs, d: write(d / "case.mcap", scan_variant(lambda m: b"junk")(msgs)),
        ("cannot decode",),
        (1,),
    ),
]
for _frac in (0.9, 0.5, 0.1, 0.02):
    BAGS_BAD.append(
        (
            f"truncated_{int(_frac * 100)}",
            f"the bag cut to {int(_frac * 100)} % of its bytes",
            _truncated(_frac),
            ("damaged", "no scans"),
            (1, 2),
            "before_cut",
            1 - _frac,
        )
    )


def all_cases() -> list[Case]:
    cases = []
    for row in BAGS_BAD:
        name, what, make, named, *rest = row
        rc = rest[0] if rest else (2,)
        good = rest[1] if len(rest) > 1 else "none"
        cut = rest[2] if len(rest) > 2 else None
        cases.append(bag_case(name, what, make, named, rc, good, cut))
    for name, (what, fn) in SCAN_BAD.items():
        cases.append(scan_case(name, what, fn, "middle"))
    for name in AT_END:  # the last message of the bag is the bad one: still a scan with its status
        cases.append(scan_case(name, *SCAN_BAD[name], "end"))
    for where in ("middle", "end"):
        cases.append(wrong_schema_case(where))
    for row in SENSOR_BAD:
        cases.append(sensor_case(*row))
    cases.append(sensor_case(*SENSOR_BAD[0], burst=200))
    cases.append(sensor_case(*SENSOR_BAD[10], burst=50))
    for topic in ("/scanner/imu", "/scanner/mag", "/scanner/gnss", "/scanner/pressure"):
        cases.append(garbage_sensor_case(topic))
    cases += [
        manual_case(
            "quat_zero",
            "manual prior with a zero quaternion",
            "scan_0001",
            (0, 0, 0, 0),
            ("quaternion", "manual_prealignment"),
        ),
        manual_case(
            "quat_nan",
            "manual prior with a NaN quaternion",
            "scan_0001",
            (np.nan, 0, 0, 1),
            ("non-finite", "manual_prealignment"),
        ),
        manual_case(
            "quat_long", "manual prior with a quaternion of length 2", "scan_0001", (0, 0, 0, 2.0), ("quaternion",)
        ),
        manual_case("frame_no_scan", "manual prior for frame 'map'", "map", (0, 0, 0, 1), ("scan id",)),
        manual_case(
            "pos_inf", "manual prior at +Inf", "scan_0001", (0, 0, 0, 1), ("non-finite",), pos=(np.inf, 0.0, 0.0)
        ),
    ]
    for row in PRIORS_BAD:
        cases.append(priors_case(*row))
    cases.append(
        priors_case(
            "unknown_scan",
            "a prior for scan 99 (no such scan)",
            {"scans": [{"index": 99, "T_project_scan": _T}]},
            ("scan index 99 unused",),
            (0,),
            "all",
        )
    )
    for row in PARAMS_BAD:
        cases.append(params_case(*row))
    return cases


# ---------------------------------------------------------------- running and judging
def run_process(
    args: dict, out: Path, timeout: float = WALL_TIMEOUT_S
) -> tuple[int | None, float, float, str, dict | None]:
    """`tls-registration process` on a case: (exit code or None if killed at ``timeout``, wall s, CPU s
    of the process (user + system, from its rusage: the work, whatever else loads the machine), stderr,
    poses.json or None)."""
    cmd = [sys.executable, "-m", "tls_registration.cli", "process", str(args["bag"]), "--out", str(out), "--quiet"]
    if args.get("params"):
        cmd += ["--params", str(args["params"])]
    if args.get("priors"):
        cmd += ["--priors", str(args["priors"])]
    env = {**os.environ, "PYTHONPATH": str(REPO), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with open(out.parent / "stdout.txt", "w") as fo, open(out.parent / "stderr.txt", "w") as fe:
        p = subprocess.Popen(cmd, stdout=fo, stderr=fe, env=env, cwd=REPO)
        rc, cpu = None, 0.0
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid == p.pid:
                rc, cpu = os.waitstatus_to_exitcode(status), ru.ru_utime + ru.ru_stime
                p.returncode = rc
                break
            if time.monotonic() - t0 > timeout:
                p.kill()
                _, status, ru = os.wait4(p.pid, 0)
                p.returncode, cpu = -9, ru.ru_utime + ru.ru_stime
                break
            time.sleep(0.05)
    dt = time.monotonic() - t0
    err = (out.parent / "stderr.txt").read_text(errors="replace")
    poses = None
    pj = out / "poses.json"
    if rc is not None and pj.exists():
        poses = json.loads(pj.read_text())
    return rc, dt, cpu, err, poses


def placed_by_stamp(poses: dict | None) -> dict[int, np.ndarray]:
    if not poses:
        return {}
    return {
        int(s["stamp_ns"]): np.asarray(s["T_project_scan"], float)
        for s in poses["scans"]
        if s["status"] in ("registered", "flagged") and s["T_project_scan"] is not None
    }


def pose_diff_m(A: np.ndarray, B: np.ndarray) -> float:
    dt = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
    c = np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1)
    return max(dt, float(np.arccos(c)) * LEVER_M)


def judge(case: Case, rc, dt, cpu, err, poses, ref: dict[int, np.ndarray], ref_msgs) -> Outcome:
    o = Outcome(case, rc, dt, cpu, err, poses)
    if rc is None:
        o.problems.append(f"hang: killed after {WALL_TIMEOUT_S:.0f} s ({cpu:.0f} s CPU)")
        return o
    if cpu > CASE_TIMEOUT_S:
        o.problems.append(f"too slow: {cpu:.0f} s CPU > {CASE_TIMEOUT_S:.0f} s")
    if "Traceback" in err:
        o.problems.append("traceback on stderr")
    if "internal error" in err:
        o.problems.append("internal error")
    if rc not in case.expect_rc:
        o.problems.append(f"exit {rc}, expected {'/'.join(map(str, case.expect_rc))}")
    if rc == 2 and len([ln for ln in err.strip().splitlines() if ln.strip()]) != 1:
        o.problems.append("refused input without exactly one stderr line")
    # the good scans
    got = placed_by_stamp(poses)
    if case.good == "all":
        want = ref
    elif case.good == "before_cut":
        want = {}
        if poses:
            n_kept = {int(s["stamp_ns"]) for s in poses["scans"]}
            # every scan whose message survived the cut with 20 s of sensor data after it
            total = len(ref_msgs)
            keep = ref_msgs[: int(total * (1 - case.cut))] if case.cut else ref_msgs
            t_end = keep[-1].log_time_ns if keep else 0
            for m in points_msgs(ref_msgs):
                st = M.stamp_ns(m.decode().header)
                if m.log_time_ns + 20e9 < t_end and st in ref:
                    want[st] = ref[st]
            del n_kept
    else:
        want = {}
    lost = [st for st in want if st not in got]
    moved = [
        (st, pose_diff_m(want[st], got[st])) for st in want if st in got and pose_diff_m(want[st], got[st]) > TOL_M
    ]
    if lost:
        o.problems.append(f"{len(lost)} good scan(s) lost")
    if moved:
        o.problems.append("good scan moved by " + ", ".join(f"{d * 1e3:.3f} mm" for _, d in moved))
    # the bad item named
    text = err.lower()
    if poses:
        text += " " + json.dumps(poses.get("input_warnings", [])).lower()
        text += " " + " ".join(s["reason"].lower() for s in poses["scans"] if s["status"] == "failed")
    if case.bad_scan:
        extra = [s for s in (poses or {}).get("scans", []) if int(s["stamp_ns"]) not in ref]
        failed = [s for s in extra if s["status"] == "failed" and s["reason"]]
        if len(extra) != 1:
            o.problems.append(f"{len(extra)} entries for the bad scan in poses.json (1 expected)")
        elif not failed:
            o.problems.append(f"bad scan ended {extra[0]['status']}, not failed")
        else:
            o.note = f"{failed[0]['id']} failed: {failed[0]['reason']}"
        if poses and case.name.endswith("@end") and poses["scans"][-1]["id"] != (extra[0]["id"] if extra else None):
            o.problems.append("the last message is not the last scan in poses.json")
    elif case.named and not any(n.lower() in text for n in case.named):
        o.problems.append(f"bad item not named (looked for {case.named})")
    if not o.note:
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        o.note = lines[0] if lines else ""
        if poses and case.good == "all" and rc == 0:
            o.note = "; ".join(poses.get("input_warnings", [])) or o.note
    if poses is not None:
        n = len(poses["scans"])
        summary_line = [ln for ln in err.splitlines() if "scans placed" in ln]
        if summary_line and f"of {n} scans" not in summary_line[0]:
            o.problems.append("summary does not count what poses.json holds")
    return o


def run_cases(cases: list[Case], work: Path, log=print, jobs: int = 1, resume: bool = False) -> list[Outcome]:
    work.mkdir(parents=True, exist_ok=True)
    base = make_base(work)
    msgs = read_all(base)
    ref_bag = write(work / "ref.mcap", msgs)
    rc, dt, cpu, err, ref_poses = run_process({"bag": ref_bag}, work / "ref" / "out")
    if rc != 0:
        raise RuntimeError(f"the reference run failed (rc {rc}): {err}")
    ref = placed_by_stamp(ref_poses)

    def one(c: Case) -> Outcome:
        d = case_dir(work, c)
        if resume and (d / "result.json").exists():
            r = json.loads((d / "result.json").read_text())
            o = Outcome(c, r["rc"], r["wall_s"], r["cpu_s"], "", None, r["problems"], r["note"])
            log(f"{'ok  ' if o.ok else 'FAIL'} {c.name:38s} (earlier result)")
            return o
        d.mkdir(parents=True, exist_ok=True)
        try:
            args = c.build(msgs, d)
        except Exception as e:  # a defect of the corpus itself: reported, the others still run
            o = Outcome(c, None, 0.0, 0.0, "", None, [f"case build failed: {type(e).__name__}: {e}"])
            log(f"FAIL {c.name:38s} {o.problems[0]}")
            return o
        o = judge(c, *run_process(args, d / "out"), ref, msgs)
        row = {"name": c.name, "what": c.what, "rc": o.rc, "wall_s": o.seconds, "cpu_s": o.cpu_s}
        (d / "result.json").write_text(json.dumps(row | {"problems": o.problems, "note": o.note}))
        log(
            f"{'ok  ' if o.ok else 'FAIL'} {c.name:38s} rc={o.rc} {o.cpu_s:5.1f} s CPU {o.seconds:5.1f} s  "
            + ("; ".join(o.problems) or o.note[:110])
        )
        return o

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max(1, jobs)) as ex:  # each case is its own process: threads only wait
        return list(ex.map(one, cases))


def case_dir(work: Path, c: Case) -> Path:
    return work / c.name.replace("/", "__").replace("@", "_")


def doc_table(cases: list[Case], work: Path) -> str:
    """docs/BAD_INPUT.md from the results each case left in its directory (result.json)."""
    rows = []
    for c in cases:
        f = case_dir(work, c) / "result.json"
        rows.append(
            json.loads(f.read_text())
            if f.exists()
            else {
                "name": c.name,
                "what": c.what,
                "rc": None,
                "wall_s": 0.0,
                "cpu_s": 0.0,
                "problems": ["not run"],
                "note": "",
            }
        )
    n_ok = sum(not r["problems"] for r in rows)
    lines = [
        "# The bad-input corpus (issue 22)",
        "",
        "Generated by `python test/bad_input_corpus.py --write-doc` (do not edit). Each case is the same",
        "simulated campaign (two_rooms, seed 7, 3 setups of 20 000 points, IMU at 25 Hz) plus one bad item,",
        "run through `tls-registration process` in a subprocess. A case passes when stderr holds no",
        f"traceback, it ends within {CASE_TIMEOUT_S:.0f} s of CPU time with the documented exit code (0 all",
        "placed, 1 some scan failed or the bag damaged, 2 bad input: one line), every good scan is placed",
        "within 0.1 mm (translation; rotation x 10 m) of the run without the bad item, and the bad item is",
        "named (a bad scan: its own entry in poses.json, failed, with the reason; else an input warning in",
        "poses.json or the one-line error naming the file, field or parameter). CPU s: user + system time",
        "of the process (the wall time on the shared machine that produced this table was up to 10 x more).",
        "",
        f"**{n_ok} of {len(rows)} cases pass**; {sum(r['rc'] is None and r['problems'] != ['not run'] for r in rows)} "
        f"hangs, {sum('traceback on stderr' in r['problems'] for r in rows)} tracebacks, "
        f"{sum(any('lost' in p or 'moved' in p for p in r['problems']) for r in rows)} cases with a good scan "
        f"lost or moved; the most CPU a case took: {max(r['cpu_s'] for r in rows):.1f} s, the whole corpus "
        f"{sum(r['cpu_s'] for r in rows) / 60:.1f} CPU min.",
        "",
        "| case | bad item | exit | CPU s | outcome |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        res = "**" + "; ".join(r["problems"]) + "**" if r["problems"] else r["note"]
        res = res.replace("|", "\\|").replace("\n", " ")[:220]
        lines.append(f"| `{r['name']}` | {r['what']} | {r['rc']} | {r['cpu_s']:.1f} | {res} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="/tmp/bad_input_corpus")
    ap.add_argument("--only", help="run the cases whose name contains this")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--write-doc", action="store_true", help="write docs/BAD_INPUT.md")
    ap.add_argument("--jobs", type=int, default=1, help="cases run at the same time")
    ap.add_argument("--resume", action="store_true", help="keep the results of cases already run in --work")
    ap.add_argument("--doc-only", action="store_true", help="only write the table from the results in --work")
    a = ap.parse_args(argv)
    cases = all_cases()
    if a.only:
        cases = [c for c in cases if a.only in c.name]
    if a.list:
        for c in cases:
            print(c.name, "-", c.what)
        print(len(cases), "cases")
        return 0
    if a.doc_only:
        (REPO / "docs" / "BAD_INPUT.md").write_text(doc_table(all_cases(), Path(a.work)))
        return 0
    t0 = time.monotonic()
    outs = run_cases(cases, Path(a.work), log=lambda s: print(s, flush=True), jobs=a.jobs, resume=a.resume)
    dt = time.monotonic() - t0
    print(f"{sum(o.ok for o in outs)} of {len(outs)} cases pass in {dt / 60:.1f} min")
    if a.write_doc:
        (REPO / "docs" / "BAD_INPUT.md").write_text(doc_table(all_cases(), Path(a.work)))
    return 0 if all(o.ok for o in outs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
