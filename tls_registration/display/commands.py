"""What the crew sends from the display, checked and turned into what the graph takes (ROS-free).

* A manual prealignment: the crew drags a failed or doubtful scan on the plan to where it belongs and
  turns it; the page sends the plan position (x, y, m), the heading (yaw, deg, counter-clockwise from
  project x, REP 103) and the precision of the gesture (``sigma_xy_m``: a few screen pixels at the
  current zoom; ``sigma_yaw_deg``: the rotation handle's step). Height, roll and pitch are not given by
  a gesture on a plan: they are kept from the scan's prior (the inclinometer's roll and pitch), with the
  prior's sigma, or 1 m / 2 deg without one. The result is the pose and covariance of a
  ``/tls/manual_prealignment`` message (frame id = scan id), ``(dt, dphi)`` order.
* Excluding a registration the crew knows is wrong (a person walked through, a door moved): its name.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.scan import scan_index

#: what a gesture can state: a plan position within 1 cm .. 100 m, a heading within 0.1 .. 180 deg
SIGMA_XY_RANGE = (0.01, 100.0)
SIGMA_YAW_RANGE = (0.1, 180.0)
#: kept when the scan has no prior: height 1 m, roll and pitch 2 deg
NO_PRIOR_SIGMA = (1.0, 2.0)


def _number(payload: dict, key: str, lo: float, hi: float, default: float | None = None) -> float:
    v = payload.get(key, default)
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: a number in [{lo:g}, {hi:g}] is expected, got {v!r}") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ValueError(f"{key}: {x!r} is outside [{lo:g}, {hi:g}]")
    return x


def _scan(payload: dict, key: str, known) -> str:
    sid = str(payload.get(key, ""))
    try:
        scan_index(sid)
    except ValueError:
        raise ValueError(f"{key}: a scan id (scan_0003) is expected, got {sid[:40]!r}") from None
    if known is not None and sid not in known:
        raise ValueError(f"{key}: no scan {sid} in the network")
    return sid


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return (
        math.atan2(R[2, 1], R[2, 2]),
        math.asin(max(-1.0, min(1.0, -R[2, 0]))),
        math.atan2(R[1, 0], R[0, 0]),
    )


def _R(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def manual_prealignment(payload: dict, prior: tuple | None, known=None) -> tuple[str, np.ndarray, np.ndarray]:
    """(scan id, T_project_scan 4x4, 6x6 covariance) of a dragged scan. ``prior``: the scan's (stamp, T, C)
    prior or None; ``known``: the scan ids the display knows (None: any). Raises ValueError naming the
    field and its valid range."""
    sid = _scan(payload, "scan", known)
    x = _number(payload, "x", -1e6, 1e6)
    y = _number(payload, "y", -1e6, 1e6)
    yaw = math.radians(_number(payload, "yaw_deg", -720.0, 720.0))
    sxy = _number(payload, "sigma_xy_m", *SIGMA_XY_RANGE, default=0.5)
    syaw = math.radians(_number(payload, "sigma_yaw_deg", *SIGMA_YAW_RANGE, default=10.0))
    if prior is not None and np.all(np.isfinite(prior[1])) and np.all(np.isfinite(prior[2])):
        Tp, Cp = np.asarray(prior[1], float), np.asarray(prior[2], float)
        z = float(Tp[2, 3])
        roll, pitch, _ = _rpy(Tp[:3, :3])
        sz = math.sqrt(max(Cp[2, 2], 1e-6))
        srp = [math.sqrt(max(Cp[3, 3], 1e-8)), math.sqrt(max(Cp[4, 4], 1e-8))]
    else:
        z, roll, pitch = 0.0, 0.0, 0.0
        sz, srp = NO_PRIOR_SIGMA[0], [math.radians(NO_PRIOR_SIGMA[1])] * 2
    T = np.eye(4)
    T[:3, :3] = _R(roll, pitch, yaw)
    T[:3, 3] = [x, y, z]
    C = np.diag([sxy**2, sxy**2, sz**2, srp[0] ** 2, srp[1] ** 2, syaw**2])
    return sid, T, C


def excluded_link(payload: dict, regs) -> str:
    """The name of the registration to exclude ('registration scan_0002->scan_0005'); ``regs``: the names
    the display knows. Raises ValueError for an unknown one."""
    a = _scan(payload, "a", None)
    b = _scan(payload, "b", None)
    name = f"registration {a}->{b}"
    if name not in regs:
        alt = f"registration {b}->{a}"
        if alt not in regs:
            raise ValueError(f"no registration between {a} and {b} in the network")
        name = alt
    return name
