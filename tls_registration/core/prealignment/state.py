"""The error state of the prealignment filter: its layout, the nominal state it corrects, and the state
of the first scan.

Nominal state: the scanner pose ``R, p`` in the project frame (``T_project_scan``) and its velocity
``v``; the gyro bias ``bg`` (body, includes nothing of the earth rate) and scale factors ``sf``; the
accelerometer bias ``ba`` (body; its horizontal part is what limits levelling); the heading ``psi`` of
the project frame in ENU (``R_enu_project = Rz(psi)``); the ENU position ``o`` of the project origin
(initialised by the first GNSS fix) and the barometric height ``hb`` of the project origin
(initialised by the first pressure reading).  The 23 error states are
``dp, dv, dtheta (parent frame), dbg, dba, dsf, dpsi, do, dhb``; the pose part uses the project
convention of :mod:`tls_registration.core.transforms` (``R_true = Exp(dtheta) R``).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from tls_registration.core.transforms import make_T, rpy_of

from .config import PrealignmentConfig

DEG = math.pi / 180.0
Z = np.array([0.0, 0.0, 1.0])

# error-state layout
IP, IV, ITH, IBG, IBA, ISF, IPSI, IO, IHB = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
    slice(12, 15),
    slice(15, 18),
    18,
    slice(19, 22),
    22,
)
N_STATES = 23
POSE_IDX = np.r_[0:3, 6:9]  # the pose's error states (dp, dtheta): the 6x6 pose covariance


@dataclass
class FilterState:
    """The nominal state (see the module docstring), its error covariance ``P`` (23 x 23) at ``t_ns``, and
    which of the frame's unknowns are initialised."""

    R: np.ndarray
    p: np.ndarray
    v: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    sf: np.ndarray
    psi: float
    o: np.ndarray
    hb: float
    P: np.ndarray
    t_ns: int
    psi_init: bool = False
    psi_coarse: bool = False  # the nominal psi is a compass's (first scan's throw-away pass), not yet estimated
    o_init: bool = False
    hb_init: bool = False
    enu: bool = False  # project frame = ENU of the SiteReference (psi = 0, o = 0 exactly)
    p_init: bool = True  # False: position unknown until the first GNSS fix sets it (ENU frame)
    # cross-covariance of the error state with the predecessor's pose error at the start of the carry
    # (a stochastic clone of the predecessor's pose, tracked through every prediction and update;
    # 23 x 6, None when nothing is cloned): gives the prior relative to the predecessor
    X: np.ndarray | None = None
    clone: tuple | None = None  # (predecessor index, its filter pose T, its 6x6 pose covariance) at the clone
    # this scan's carry: its integrated (moving) time in seconds (the relative prior's floor), and the
    # largest inflation a failed innovation test of its arrival applied (1: none)
    carry_s: float = 0.0
    inflation: float = 1.0
    # the pose is the crew's manual prior, or carried from one: its error against the plan's frame, not the
    # project frame (the first scan's, or a registered pose's); Prior.absolute
    absolute: bool = False

    def copy(self) -> FilterState:
        return copy.deepcopy(self)


def initial_state(cfg: PrealignmentConfig, t_ns: int, enu: bool = False) -> FilterState:
    """First scan. Project frame 'first_scan': the scan is the origin with yaw 0 exactly, psi and o are
    unknown. 'enu': psi = 0 and o = 0 exactly, the scan's position (until GNSS) and yaw are unknown."""
    c = cfg
    P = np.zeros((N_STATES, N_STATES))
    yaw_var = (c.unknown_yaw_sigma_deg * DEG) ** 2
    P[IP, IP] = np.eye(3) * (c.unknown_position_sigma_m**2 if enu else 1e-12)
    P[IV, IV] = np.eye(3) * 1e-6
    tilt = (c.tilt_prior_sigma_deg * DEG) ** 2
    P[ITH, ITH] = np.diag([tilt, tilt, yaw_var if enu else 1e-12])
    P[IBG, IBG] = np.eye(3) * (c.gyro_bias_sigma_deg_s * DEG) ** 2
    P[IBA, IBA] = np.eye(3) * c.accel_bias_sigma_m_s2**2
    P[ISF, ISF] = np.eye(3) * c.gyro_scale_sigma**2
    P[IPSI, IPSI] = 0.0 if enu else yaw_var
    return FilterState(
        R=np.eye(3),
        p=np.zeros(3),
        v=np.zeros(3),
        bg=np.zeros(3),
        ba=np.zeros(3),
        sf=np.zeros(3),
        psi=0.0,
        o=np.zeros(3),
        hb=0.0,
        P=P,
        t_ns=t_ns,
        psi_init=enu,
        o_init=enu,
        enu=enu,
        p_init=not enu,
    )


def heading_gauge(st: FilterState) -> np.ndarray:
    """The error-state direction of a turn of the project frame about the vertical (its heading ``psi`` in
    ENU up by 1 rad, the scanner's attitude, position and velocity in the project frame turned back by
    it): what none of the setup's own sensors can tell - GNSS (``o + Rz(psi) p``), the compass, the
    gyrocompass and the levelling see the scanner in ENU, the zero velocity sees no velocity in any
    frame.  Only what ties the scanner to the first scan (the gyros' carry from it, a registered pose)
    tells psi apart: a measurement Jacobian ``H`` of the setup's own sensors with ``H u != 0`` claims psi
    information it does not have, and so does a covariance whose ``u`` is that of a nominal state far
    from the truth (the zero velocity, :func:`~.levelling._zero_velocity`)."""
    u = np.zeros(N_STATES)
    u[IPSI] = 1.0
    u[ITH] = -Z
    u[IP] = -np.cross(Z, st.p)
    u[IV] = -np.cross(Z, st.v)
    return u


def Rz(a: float) -> np.ndarray:
    """Rotation by ``a`` (rad) about z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(R: np.ndarray) -> float:
    """The yaw (rad) of a rotation matrix (its z-y-x Euler angle about z)."""
    return float(rpy_of(make_T(R))[2])
