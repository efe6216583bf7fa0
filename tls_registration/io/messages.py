"""The ROS 2 messages of the topic contract, built and read with the rosbags typestore.

Pure Python (no rclpy): the offline command, the simulator and the nodes all build the very same
messages here. CDR bytes from :func:`serialize` are what rclpy publishes (``publisher.publish(bytes)``)
and what the MCAP recorder stores.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from functools import cache

import numpy as np
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from . import pointcloud2

TYPESTORE = get_typestore(Stores.ROS2_KILTED)
T = TYPESTORE.types

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMU = "sensor_msgs/msg/Imu"
MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
POSE_WITH_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3


def serialize(msg, msgtype: str) -> bytes:
    if msgtype == POINTCLOUD2:
        return _serialize_pointcloud2(msg)
    return bytes(TYPESTORE.serialize_cdr(msg, msgtype))


def _serialize_pointcloud2(msg) -> bytes:
    """CDR (little-endian) of a PointCloud2, byte for byte what rosbags writes, with one copy of the
    point buffer instead of two (rosbags' buffer, then ``bytes``: 2 x 50 MB for a reduced 20 M-point
    scan).  The point buffer is the last sequence before ``is_dense``: everything before it does not
    depend on the data, so the message is serialised with empty data and the buffer joined in."""
    data = np.ascontiguousarray(msg.data, dtype=np.uint8).reshape(-1)
    head = bytes(TYPESTORE.serialize_cdr(dataclasses.replace(msg, data=np.zeros(0, np.uint8)), POINTCLOUD2))
    if head[:2] != b"\x00\x01" or head[-5:-1] != b"\x00\x00\x00\x00":  # not the expected layout
        return bytes(TYPESTORE.serialize_cdr(msg, POINTCLOUD2))
    return b"".join((head[:-5], struct.pack("<I", data.size), memoryview(data), head[-1:]))


def deserialize(data: bytes, msgtype: str):
    if msgtype == POINTCLOUD2:
        msg = _pointcloud2_view(data)
        if msg is not None:
            return msg
    return TYPESTORE.deserialize_cdr(data, msgtype)


def _pointcloud2_view(data):
    """A little-endian CDR PointCloud2 with ``data`` as a read-only view into ``data`` (rosbags copies
    the point buffer: a second copy of a 20 M-point scan); None when anything is unexpected (the
    caller then uses rosbags, which also reports the error)."""
    try:
        buf = memoryview(data).cast("B")
        if len(buf) < 4 or bytes(buf[:2]) != b"\x00\x01":  # CDR_LE only
            return None
        pos = 4  # alignment is relative to here

        def align(k):
            nonlocal pos
            pos += (-(pos - 4)) % k

        def u32():
            nonlocal pos
            align(4)
            v = int.from_bytes(buf[pos : pos + 4], "little")
            pos += 4
            return v

        def string():
            nonlocal pos
            n = u32()
            if n < 1 or pos + n > len(buf):
                raise ValueError("bad string")
            v = bytes(buf[pos : pos + n - 1]).decode("utf-8")
            pos += n
            return v

        def u8():
            nonlocal pos
            v = buf[pos]
            pos += 1
            return v

        sec = u32()
        sec = sec - (1 << 32) if sec >= 1 << 31 else sec
        nanosec = u32()
        frame = string()
        height, width = u32(), u32()
        fields = []
        for _ in range(u32()):
            name = string()
            offset = u32()
            datatype = u8()
            count = u32()
            fields.append(T["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=datatype, count=count))
        big = u8()
        point_step, row_step = u32(), u32()
        n = u32()
        if pos + n + 1 > len(buf) or big > 1:
            return None
        arr = np.frombuffer(buf, dtype=np.uint8, count=n, offset=pos)
        dense = buf[pos + n]
        if dense > 1:
            return None
    except (ValueError, IndexError, UnicodeDecodeError):
        return None
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame)
    return T[POINTCLOUD2](
        header=header,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=bool(big),
        point_step=point_step,
        row_step=row_step,
        data=arr,
        is_dense=bool(dense),
    )


def cdr_frame_id(data: bytes) -> str:
    """The header frame_id of a CDR message whose first field is a std_msgs/Header, without decoding
    the rest (cheap for a 20 M-point cloud): encapsulation (4), stamp (8), string length (4), string."""
    n = int.from_bytes(data[12:16], "little" if data[1] == 1 else "big")
    return bytes(data[16 : 16 + max(n - 1, 0)]).decode("utf-8", "replace")


@cache
def msgdef(msgtype: str) -> str:
    """The ``ros2msg`` schema text of a type with all its dependencies (MCAP ROS 2 profile)."""
    return TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0]


# ---------------------------------------------------------------- basics
def stamp(ns: int):
    ns = int(ns)
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def header(ns: int, frame_id: str):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame_id)


def _vec3(v):
    return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(R: np.ndarray):
    x, y, z, w = quat_xyzw(R)
    return T["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w))


def quat_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation matrix: for an orthonormal one (to 1e-10) the method of
    scipy's Rotation.from_matrix (the largest of trace and diagonal, then normalised; bit-identical
    results for orthonormal matrices) in plain floats, a tenth of its time: every pose message of the
    outputs takes one; otherwise scipy itself (it finds the nearest rotation first)."""
    m = np.asarray(R, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)) or np.abs(m @ m.T - _I3).max() > 1e-10:
        return tuple(Rotation.from_matrix(m).as_quat())
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    tr = m00 + m11 + m22
    d = (m00, m11, m22, tr)
    c = max(range(4), key=d.__getitem__)
    if c == 3:
        q = [m21 - m12, m02 - m20, m10 - m01, 1.0 + tr]
    else:
        mm = ((m00, m01, m02), (m10, m11, m12), (m20, m21, m22))
        i = c
        j, k = (i + 1) % 3, (i + 2) % 3
        q = [0.0, 0.0, 0.0, mm[k][j] - mm[j][k]]
        q[i] = 1.0 - tr + 2.0 * mm[i][i]
        q[j] = mm[j][i] + mm[i][j]
        q[k] = mm[k][i] + mm[i][k]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q[0] / n, q[1] / n, q[2] / n, q[3] / n


_I3 = np.eye(3)


def pose_msg(Tm: np.ndarray):
    p = Tm[:3, 3]
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=_quat(Tm[:3, :3]),
    )


def pose_to_T(pose) -> np.ndarray:
    q = pose.orientation
    qv = np.array([q.x, q.y, q.z, q.w], dtype=float)
    n = np.linalg.norm(qv)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError("pose has a zero or non-finite quaternion")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(qv / n).as_matrix()
    out[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    if not np.all(np.isfinite(out)):
        raise ValueError("pose has non-finite position")
    return out


def _cov36(cov: np.ndarray | None) -> np.ndarray:
    if cov is None:
        return np.zeros(36)
    c = np.asarray(cov, dtype=float).reshape(6, 6)
    c = np.where(np.isfinite(c), c, 1e12)  # 'unknown' is a huge variance, never inf/NaN on the wire
    return c.reshape(36)


# ---------------------------------------------------------------- poses
def odometry(ns: int, frame_id: str, child_frame_id: str, Tm: np.ndarray, cov: np.ndarray | None):
    """nav_msgs/Odometry: the pose of ``child`` in ``frame`` with 6x6 covariance (twist unused)."""
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=_vec3((0, 0, 0)), angular=_vec3((0, 0, 0))),
        covariance=np.full(36, 0.0),
    )
    return T[ODOMETRY](
        header=header(ns, frame_id),
        child_frame_id=child_frame_id,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose_msg(Tm), covariance=_cov36(cov)),
        twist=twist,
    )


def read_odometry(msg) -> tuple[int, str, str, np.ndarray, np.ndarray]:
    """(stamp_ns, frame_id, child_frame_id, T, covariance 6x6)."""
    return (
        stamp_ns(msg.header),
        msg.header.frame_id,
        msg.child_frame_id,
        pose_to_T(msg.pose.pose),
        np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6),
    )


def pose_with_covariance_stamped(ns: int, frame_id: str, Tm: np.ndarray, cov: np.ndarray | None):
    return T[POSE_WITH_COV_STAMPED](
        header=header(ns, frame_id),
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose_msg(Tm), covariance=_cov36(cov)),
    )


def transform_stamped(ns: int, frame_id: str, child_frame_id: str, Tm: np.ndarray):
    """geometry_msgs/TransformStamped: the pose of ``child_frame_id`` in ``frame_id`` (x_parent = T x_child)."""
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(ns, frame_id),
        child_frame_id=child_frame_id,
        transform=T["geometry_msgs/msg/Transform"](translation=_vec3(Tm[:3, 3]), rotation=_quat(Tm[:3, :3])),
    )


def tf_message(transforms: list):
    """tf2_msgs/TFMessage of TransformStamped messages (/tf, /tf_static)."""
    return T[TF_MESSAGE](transforms=list(transforms))


def read_tf(msg) -> dict[str, tuple[str, np.ndarray]]:
    """child frame -> (parent frame, 4x4) of a TFMessage."""
    out = {}
    for t in msg.transforms:
        tr, q = t.transform.translation, t.transform.rotation
        Tm = np.eye(4)
        Tm[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        Tm[:3, 3] = (tr.x, tr.y, tr.z)
        out[t.child_frame_id] = (t.header.frame_id, Tm)
    return out


def pose_array(ns: int, frame_id: str, poses: list[np.ndarray]):
    return T[POSE_ARRAY](header=header(ns, frame_id), poses=[pose_msg(p) for p in poses])


# ---------------------------------------------------------------- point clouds
def pointcloud(
    ns: int,
    frame_id: str,
    points: np.ndarray,
    attributes: dict | None = None,
    xyz_dtype=np.float32,
    grid_shape: tuple[int, int] | None = None,
    reflectance_name: str = "r",
):
    fields, step, data = pointcloud2.encode_fields(points, attributes, xyz_dtype, reflectance_name)
    n = points.shape[0]
    h, w = grid_shape if grid_shape else (1, n)
    return T[POINTCLOUD2](
        header=header(ns, frame_id),
        height=h,
        width=w,
        fields=[T["sensor_msgs/msg/PointField"](name=nm, offset=off, datatype=dt, count=1) for nm, off, dt in fields],
        is_bigendian=False,
        point_step=step,
        row_step=step * w,
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=bool(np.all(np.isfinite(points))),
    )


# ---------------------------------------------------------------- sensors
_UNKNOWN9 = np.zeros(9)


def imu(ns: int, frame_id: str, gyro, accel, gyro_var: float = 0.0, accel_var: float = 0.0):
    """sensor_msgs/Imu without orientation (REP 145: orientation_covariance[0] = -1)."""
    ocov = np.zeros(9)
    ocov[0] = -1.0
    return T[IMU](
        header=header(ns, frame_id),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=ocov,
        angular_velocity=_vec3(gyro),
        angular_velocity_covariance=np.eye(3).reshape(9) * gyro_var,
        linear_acceleration=_vec3(accel),
        linear_acceleration_covariance=np.eye(3).reshape(9) * accel_var,
    )


def magnetic_field(ns: int, frame_id: str, field, var: float = 0.0):
    return T[MAGNETIC_FIELD](
        header=header(ns, frame_id), magnetic_field=_vec3(field), magnetic_field_covariance=np.eye(3).reshape(9) * var
    )


def navsatfix(ns: int, frame_id: str, llh, cov3: np.ndarray, status: int):
    st = T["sensor_msgs/msg/NavSatStatus"](status=int(status), service=1)
    return T[NAVSATFIX](
        header=header(ns, frame_id),
        status=st,
        latitude=float(llh[0]),
        longitude=float(llh[1]),
        altitude=float(llh[2]),
        position_covariance=np.asarray(cov3, float).reshape(9),
        position_covariance_type=3,
    )


def fluid_pressure(ns: int, frame_id: str, pa: float, var: float = 0.0):
    return T[FLUID_PRESSURE](header=header(ns, frame_id), fluid_pressure=float(pa), variance=float(var))


# ---------------------------------------------------------------- diagnostics and markers
def diagnostic_array(ns: int, statuses: list[dict]):
    """statuses: dicts with level (DIAG_*), name, message, hardware_id, values (dict str->str)."""
    out = []
    for s in statuses:
        kv = [T["diagnostic_msgs/msg/KeyValue"](key=str(k), value=str(v)) for k, v in s.get("values", {}).items()]
        out.append(
            T["diagnostic_msgs/msg/DiagnosticStatus"](
                level=int(s["level"]),
                name=str(s["name"]),
                message=str(s["message"]),
                hardware_id=str(s.get("hardware_id", "")),
                values=kv,
            )
        )
    return T[DIAGNOSTIC_ARRAY](header=header(ns, ""), status=out)


def read_diagnostics(msg) -> list[dict]:
    return [
        {
            "level": int(s.level),
            "name": s.name,
            "message": s.message,
            "hardware_id": s.hardware_id,
            "values": {kv.key: kv.value for kv in s.values},
        }
        for s in msg.status
    ]


def color(r, g, b, a=1.0):
    return T["std_msgs/msg/ColorRGBA"](r=float(r), g=float(g), b=float(b), a=float(a))


def marker(
    ns_stamp: int,
    frame_id: str,
    namespace: str,
    mid: int,
    mtype: int,
    points=None,
    colors=None,
    pose: np.ndarray | None = None,
    scale=(0.2, 0.2, 0.2),
    rgba=(1, 1, 1, 1),
    text: str = "",
    action: int = 0,
):
    """visualization_msgs/Marker (types: 2 sphere, 4 line strip, 5 line list, 7 sphere list, 9 text)."""
    P = T["geometry_msgs/msg/Point"]
    return T["visualization_msgs/msg/Marker"](
        header=header(ns_stamp, frame_id),
        ns=namespace,
        id=int(mid),
        type=int(mtype),
        action=int(action),
        pose=pose_msg(pose if pose is not None else np.eye(4)),
        scale=_vec3(scale),
        color=color(*rgba),
        lifetime=_MARKER_PARTS["lifetime"],
        frame_locked=False,
        points=[P(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in (points if points is not None else [])],
        colors=[color(*c) for c in (colors if colors is not None else [])],
        texture_resource="",
        texture=_MARKER_PARTS["texture"],
        uv_coordinates=[],
        text=text,
        mesh_resource="",
        mesh_file=_MARKER_PARTS["mesh_file"],
        mesh_use_embedded_materials=False,
    )


#: the parts every marker of ours has empty (shared: messages are built, serialised and not changed)
_MARKER_PARTS = {
    "lifetime": T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
    "texture": T["sensor_msgs/msg/CompressedImage"](header=header(0, ""), format="", data=np.zeros(0, np.uint8)),
    "mesh_file": T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
}


def marker_array(markers: list):
    return T[MARKER_ARRAY](markers=markers)
