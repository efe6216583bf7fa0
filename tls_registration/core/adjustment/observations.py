"""The observation kinds of the block adjustment, each with its observation equation: residual and Jacobian.

Every observation is linearised at the current poses and targets, all observations of one kind at once
(vectorised over the kind).  ``v`` is *predicted minus observed* (geodetic ``l + v = f(x)``); the Jacobian
``J = dv/dx`` is taken with respect to the perturbation of the unknowns the observation touches: for a
scan pose the project-frame perturbation ``delta = (dt, dphi)``, ``R <- Exp(dphi) R``, ``t <- t + dt``
(6 columns), for a target its coordinates ``X <- X + dX`` (the first 3 of its 6 columns; the other 3 are
padding so that every unknown is a 6-block).

A :class:`LinearisedGroup` holds the observations of one kind with their residuals, their Jacobian blocks
(one slot per unknown they touch) and their whitening ``W`` (``W^T W = C^-1``); the adjustment stacks the
whitened rows ``W J`` and ``W v`` into the design matrix (:mod:`.linear_system`).
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from tls_registration.core.transforms import skew, skew_batch

__all__ = [
    "Registration",
    "Inclination",
    "InclinometerOffsetPrior",
    "CommonTiltPrior",
    "Heading",
    "GnssObservation",
    "TargetObservation",
    "ControlCoordinates",
    "SiteFrame",
    "PosePrior",
    "LinearisedGroup",
    "OBSERVATION_KINDS",
    "as_cov",
    "linearise",
    "whiteners",
]

REG_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")


# ----------------------------------------------------------------------------------------------------
# the linearised observations of one kind
# ----------------------------------------------------------------------------------------------------
@dataclass
class LinearisedGroup:
    obs: list  # observation objects
    d: int  # components per observation
    v: np.ndarray  # (m, d)
    slots: list  # [(block index array (m,) -1 = fixed, J (m, d, 6))]
    W: np.ndarray  # (m, d, d) whitening
    C: np.ndarray  # (m, d, d) covariance

    @classmethod
    def of(cls, obs: list, d: int, v: np.ndarray, slots: list) -> LinearisedGroup:
        """The group of ``obs`` with residuals ``v`` and Jacobian ``slots``; whitening and covariance
        stacked from the observations."""
        return cls(obs, d, v, slots, whiteners(obs), np.stack([o.cov for o in obs]))


def whiteners(obs) -> np.ndarray:
    """Stacked whitening matrices W (W^T W = C^-1, the inverse of the Cholesky factor of C) of observations
    of one kind: cached on the observation while its covariance is the same object; the missing ones
    computed in one batched Cholesky."""
    miss = [o for o in obs if getattr(o, "_W_src", None) is not o.cov]
    if miss:
        C = np.stack([o.cov for o in miss])
        W = np.linalg.inv(np.linalg.cholesky(0.5 * (C + np.transpose(C, (0, 2, 1)))))
        for o, w in zip(miss, W):
            o._W_cache, o._W_src = w, o.cov
    return np.stack([o._W_cache for o in obs])


def as_cov(cov, dim: int, default_sigma: float | None = None) -> np.ndarray:
    """The covariance of an observation from what the caller gives: ``None`` (``default_sigma`` on every
    component), a scalar (a sigma), a vector (one sigma per component) or the matrix itself."""
    if cov is None:
        if default_sigma is None:
            raise ValueError("covariance required")
        return np.eye(dim) * default_sigma**2
    c = np.asarray(cov, float)
    if c.ndim == 0:
        return np.eye(dim) * float(c) ** 2  # a scalar is a sigma
    if c.ndim == 1:
        return np.diag(c**2)  # a vector of sigmas
    return c


def _blocks(keys, bidx: dict) -> np.ndarray:
    """Block index of each unknown (-1: not an unknown, i.e. fixed)."""
    return np.array([bidx.get(k, -1) for k in keys])


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _batch_jl_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of SO(3): log(Exp(d) Exp(phi)) = phi + Jl^-1(phi) d + O(d^2)."""
    th = np.linalg.norm(phi, axis=-1)
    K = skew_batch(phi)
    small = th < 1e-5
    ths = np.where(small, 1.0, th)
    coef = np.where(small, 1.0 / 12.0, 1.0 / ths**2 - (1.0 + np.cos(ths)) / (2.0 * ths * np.sin(ths)))
    return np.eye(3) - 0.5 * K + coef[..., None, None] * (K @ K)


# ----------------------------------------------------------------------------------------------------
# observation kinds
# ----------------------------------------------------------------------------------------------------
@dataclass
class Registration:
    """Pairwise registration ``x_i = T_ij x_j`` with a 6x6 covariance in the parent(i)-frame convention.

    ``v = delta(T_i^-1 T_j, T_ij)`` = (t_P - t_ij, Log(R_P R_ij^T)) with the predicted relative pose
    ``R_P = R_i^T R_j``, ``t_P = R_i^T (t_j - t_i)``.  With ``Jl^-1`` the inverse left Jacobian of SO(3)
    at the rotation residual:
    ``dv/d(dt_i, dphi_i) = [[-R_i^T, R_i^T [t_j - t_i]x], [0, -Jl^-1 R_i^T]]``,
    ``dv/d(dt_j, dphi_j) = [[R_i^T, 0], [0, Jl^-1 R_i^T]]``."""

    id: str
    i: Hashable
    j: Hashable
    T: np.ndarray  # T_i_j, x_i = T x_j
    cov: np.ndarray  # 6x6 parent(i)-frame perturbation covariance
    name: str = ""
    enabled: bool = True
    kind: str = "registration"
    components: tuple = REG_COMPONENTS

    @property
    def scans(self):
        return (self.i, self.j)

    @staticmethod
    def linearise(regs: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup:
        Ti = np.stack([poses[o.i] for o in regs])
        Tj = np.stack([poses[o.j] for o in regs])
        Tm = np.stack([o.T for o in regs])
        Ri, ti, Rj, tj = Ti[:, :3, :3], Ti[:, :3, 3], Tj[:, :3, :3], Tj[:, :3, 3]
        RiT = np.transpose(Ri, (0, 2, 1))
        RP = RiT @ Rj
        dtji = tj - ti
        tP = np.einsum("mab,mb->ma", RiT, dtji)
        v = np.empty((len(regs), 6))
        v[:, :3] = tP - Tm[:, :3, 3]
        v[:, 3:] = Rotation.from_matrix(RP @ np.transpose(Tm[:, :3, :3], (0, 2, 1))).as_rotvec()
        Jl = _batch_jl_inv(v[:, 3:])
        Ji = np.zeros((len(regs), 6, 6))
        Jj = np.zeros((len(regs), 6, 6))
        Ji[:, :3, :3] = -RiT
        Ji[:, :3, 3:] = RiT @ skew_batch(dtji)
        Ji[:, 3:, 3:] = -Jl @ RiT
        Jj[:, :3, :3] = RiT
        Jj[:, 3:, 3:] = Jl @ RiT
        return LinearisedGroup.of(
            regs, 6, v, [(_blocks([o.i for o in regs], bidx_scan), Ji), (_blocks([o.j for o in regs], bidx_scan), Jj)]
        )


@dataclass
class Inclination:
    """Inclinometer: roll and pitch of the scan (``R = Rz(yaw) Ry(pitch) Rx(roll)``), equivalently the
    gravity direction in the sensor frame ``u = R^T e_z`` (``R`` of the sensor: scan @ R_offset), read
    with the instrument's constant tilt offset ``o = (o_x, o_y)`` (its zero error, in the instrument's
    frame; an unknown of the adjustment when ``offset`` names one, :class:`InclinometerOffsetPrior`):
    ``roll_obs = roll + o_x``, ``pitch_obs = pitch + o_y``.

    ``v = (atan2(u_y, u_z), asin(-u_x)) + o - (roll, pitch)`` (roll wrapped to (-pi, pi]).  A rotation
    ``dphi`` of the scan moves ``u`` by ``du = R^T [e_z]x dphi``; the chain rule through the two angles
    gives ``dv/d(dphi)`` (no dependence on the position); ``dv/do = I``.  A common offset shows in the
    project frame turned with each setup's heading, so setups at different headings separate it from
    the tilt of the whole block; without the unknown it is a bias of every inclination that data
    snooping takes for blunders.

    ``common`` names the tilt ``c = (c_x, c_y)`` common to the inclinations of all setups, about the
    *project* axes (:class:`CommonTiltPrior`): the readings are those of the sensor turned by ``Exp(c, 0)``,
    ``dv/dc`` = the first two columns of ``dv/d(dphi)``.  Only its prior determines it - the block's tilt
    and ``c`` enter the inclinations alike - so the estimate stays ``c = 0`` and its variance goes into the
    tilt of the whole block, and with it into every height far from the datum."""

    id: str
    scan: Hashable
    roll: float
    pitch: float
    cov: np.ndarray  # 2x2 rad^2
    R_offset: np.ndarray = field(default_factory=lambda: np.eye(3))  # sensor = scan @ R_offset
    enabled: bool = True
    kind: str = "inclination"
    components: tuple = ("roll", "pitch")
    offset: Hashable | None = None  # the key of the instrument's tilt-offset unknown (None: no offset)
    common: Hashable | None = None  # the key of the inclinations' common tilt unknown (None: none)

    @property
    def scans(self):
        return (self.scan,)

    @staticmethod
    def linearise(incl: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup:
        R = np.stack([poses[o.scan] for o in incl])[:, :3, :3] @ np.stack([o.R_offset for o in incl])
        cb = _blocks([o.common for o in incl], bidx_tgt)
        if np.any(cb >= 0):
            c = np.stack([np.asarray(targets.get(o.common, np.zeros(2)), float)[:2] for o in incl])
            R = Rotation.from_rotvec(np.c_[c, np.zeros(len(incl))]).as_matrix() @ R
        RT = np.transpose(R, (0, 2, 1))
        u = RT[:, :, 2]
        roll = np.arctan2(u[:, 1], u[:, 2])
        pitch = np.arcsin(np.clip(-u[:, 0], -1, 1))
        off = np.stack([np.asarray(targets.get(o.offset, np.zeros(2)), float)[:2] for o in incl])
        v = np.stack([roll - np.array([o.roll for o in incl]), pitch - np.array([o.pitch for o in incl])], 1) + off
        v[:, 0] = _wrap(v[:, 0])
        du = RT @ skew(np.array([0.0, 0.0, 1.0]))  # (m, 3, 3) du/dphi
        dr = np.zeros((len(incl), 2, 3))
        den = u[:, 1] ** 2 + u[:, 2] ** 2
        dr[:, 0, 1] = u[:, 2] / den
        dr[:, 0, 2] = -u[:, 1] / den
        dr[:, 1, 0] = -1.0 / np.sqrt(np.maximum(1 - u[:, 0] ** 2, 1e-12))
        J = np.zeros((len(incl), 2, 6))
        J[:, :, 3:] = dr @ du
        slots = [(_blocks([o.scan for o in incl], bidx_scan), J)]
        ob = _blocks([o.offset for o in incl], bidx_tgt)
        if np.any(ob >= 0):
            Jo = np.zeros((len(incl), 2, 6))
            Jo[:, 0, 0] = Jo[:, 1, 1] = 1.0
            slots.append((ob, Jo))
        if np.any(cb >= 0):
            Jc = np.zeros((len(incl), 2, 6))
            Jc[:, :, :2] = J[:, :, 3:5]
            slots.append((cb, Jc))
        return LinearisedGroup.of(incl, 2, v, slots)


@dataclass
class InclinometerOffsetPrior:
    """What is known of an instrument's inclinometer tilt offset ``o`` (2, rad) before the campaign: zero
    within the instrument's calibration bound (``cov``, 2x2 rad^2).  It makes the offset an unknown of the
    adjustment (the key ``offset``) and keeps it determined when the headings of the setups do not
    separate it from the block's tilt (all setups at one heading): ``v = o``, ``dv/do = I``."""

    id: str
    offset: Hashable
    cov: np.ndarray  # 2x2 rad^2
    enabled: bool = True
    kind: str = "inclinometer_offset"
    components: tuple = ("o_x", "o_y")

    @property
    def scans(self):
        return ()

    @staticmethod
    def linearise(op: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup | None:
        op = [o for o in op if o.offset in bidx_tgt]
        if not op:
            return None
        v = np.stack([np.asarray(targets[o.offset], float)[:2] for o in op])
        J = np.zeros((len(op), 2, 6))
        J[:, 0, 0] = J[:, 1, 1] = 1.0
        return LinearisedGroup.of(op, 2, v, [(np.array([bidx_tgt[o.offset] for o in op]), J)])


@dataclass
class CommonTiltPrior(InclinometerOffsetPrior):
    """What is known of the tilt common to the inclinations of all setups of a campaign (``c``, 2, rad, about
    the project's x and y axes; the key ``offset``): zero within ``cov``.  The inclinations of one campaign
    are not independent: the prealignment filter carries its tilt, its accelerometer bias and the adjusted
    poses it is given from setup to setup (and on a real site the vertical itself is deflected by
    arcseconds), so part of their errors is common to all of them and does not average down with their
    number - the tilt of the whole block, and the height of a setup at distance ``d`` from the datum, is
    known no better than ``sigma_c`` and ``sigma_c d`` from them.  ``v = c``, ``dv/dc = I``."""

    kind: str = "common_tilt"
    components: tuple = ("c_x", "c_y")


@dataclass
class Heading:
    """Heading (compass, or the heading of a prior): yaw of the sensor, ``R = Rz(yaw) Ry(pitch) Rx(roll)``,
    i.e. the azimuth of its x axis ``x = R e_1``, ``atan2(x_1, x_0)`` counter-clockwise from project x.

    ``v = wrap(atan2(x_1, x_0) - yaw)``; a rotation moves ``x`` by ``dx = dphi x x`` and
    ``d atan2(x_1, x_0) = (x_0 dx_1 - x_1 dx_0) / (x_0^2 + x_1^2)``, so
    ``dv/d(dphi) = (-x_0 x_2, -x_1 x_2, x_0^2 + x_1^2) / (x_0^2 + x_1^2)``."""

    id: str
    scan: Hashable
    yaw: float  # rad, atan2(R[1,0], R[0,0]) of the sensor frame
    cov: np.ndarray  # 1x1 rad^2
    R_offset: np.ndarray = field(default_factory=lambda: np.eye(3))  # sensor = scan @ R_offset
    enabled: bool = True
    kind: str = "heading"
    components: tuple = ("yaw",)

    @property
    def scans(self):
        return (self.scan,)

    @staticmethod
    def linearise(hd: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup:
        X = np.stack([(poses[o.scan][:3, :3] @ o.R_offset)[:, 0] for o in hd])
        v = np.arctan2(X[:, 1], X[:, 0]) - np.array([o.yaw for o in hd])
        v = _wrap(v)[:, None]
        den = np.maximum(X[:, 0] ** 2 + X[:, 1] ** 2, 1e-12)
        J = np.zeros((len(hd), 1, 6))
        J[:, 0, 3] = -X[:, 0] * X[:, 2] / den
        J[:, 0, 4] = -X[:, 1] * X[:, 2] / den
        J[:, 0, 5] = 1.0
        return LinearisedGroup.of(hd, 1, v, [(_blocks([o.scan for o in hd], bidx_scan), J)])


@dataclass
class GnssObservation:
    """GNSS position of the scan's antenna (``a`` in the scan frame, the origin by default) in the
    project frame: ``v = t + R a - p``, ``dv/d(dt, dphi) = [I, -[R a]x]``."""

    id: str
    scan: Hashable
    p: np.ndarray  # project coordinates of the antenna (3,)
    cov: np.ndarray  # 3x3
    antenna: np.ndarray = field(default_factory=lambda: np.zeros(3))  # antenna in scan frame
    enabled: bool = True
    kind: str = "gnss"
    components: tuple = ("X", "Y", "Z")

    @property
    def scans(self):
        return (self.scan,)

    @staticmethod
    def linearise(gn: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup:
        T = np.stack([poses[o.scan] for o in gn])
        Ra = np.einsum("mab,mb->ma", T[:, :3, :3], np.stack([o.antenna for o in gn]))
        v = T[:, :3, 3] + Ra - np.stack([o.p for o in gn])
        J = np.zeros((len(gn), 3, 6))
        J[:, :, :3] = np.eye(3)
        J[:, :, 3:] = -skew_batch(Ra)
        return LinearisedGroup.of(gn, 3, v, [(_blocks([o.scan for o in gn], bidx_scan), J)])


@dataclass
class TargetObservation:
    """Target ``c`` (control or tie point) seen in scan ``k`` at ``p_scan``: ``v = R_k^T (X_c - t_k) - p_scan``,
    ``dv/d(dt_k, dphi_k) = [-R_k^T, R_k^T [X_c - t_k]x]``, ``dv/dX_c = R_k^T``."""

    id: str
    scan: Hashable
    target: Hashable
    p: np.ndarray  # target in scan frame (3,)
    cov: np.ndarray  # 3x3, scan frame
    enabled: bool = True
    kind: str = "target"
    components: tuple = ("x", "y", "z")

    @property
    def scans(self):
        return (self.scan,)

    @staticmethod
    def linearise(to: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup:
        T = np.stack([poses[o.scan] for o in to])
        X = np.stack([targets[o.target] for o in to])
        RT = np.transpose(T[:, :3, :3], (0, 2, 1))
        dX = X - T[:, :3, 3]
        v = np.einsum("mab,mb->ma", RT, dX) - np.stack([o.p for o in to])
        Jk = np.zeros((len(to), 3, 6))
        Jk[:, :, :3] = -RT
        Jk[:, :, 3:] = RT @ skew_batch(dX)
        JX = np.zeros((len(to), 3, 6))
        JX[:, :, :3] = RT
        return LinearisedGroup.of(
            to, 3, v, [(_blocks([o.scan for o in to], bidx_scan), Jk), (_blocks([o.target for o in to], bidx_tgt), JX)]
        )


@dataclass
class ControlCoordinates:
    """Known coordinates of a target (total station, a control point of the site): ``v = X_c - X_known``,
    ``dv/dX_c = I``.  ``fixed``: the coordinates are errorless - the target is no unknown and this no
    observation.

    ``frame``: the coordinates are in another frame than the project frame - the site's east-north-up
    frame of a run whose project frame is the levelled first scan - tied to it by the unknown levelled
    transform ``f = (t_x, t_y, t_z, kappa)`` of that key (:class:`SiteFrame`): ``X_site = Rz(kappa) X + t``.
    Then ``v = Rz(kappa) X_c + t - X_known``, ``dv/dX_c = Rz(kappa)``, ``dv/dt = I`` and
    ``dv/dkappa = e_z x (Rz(kappa) X_c)``."""

    id: str
    target: Hashable
    X: np.ndarray  # known coordinates (3,): project frame, or the frame ``frame``
    cov: np.ndarray  # 3x3 (total station); see ``fixed``
    fixed: bool = False  # True: coordinates are errorless (no unknown, no observation)
    enabled: bool = True
    kind: str = "control"
    components: tuple = ("X", "Y", "Z")
    frame: Hashable | None = None  # the key of the levelled transform project -> the frame of X (None: project)

    @property
    def scans(self):
        return ()

    @staticmethod
    def linearise(cc: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup | None:
        # a control point in another frame counts only while that frame is an unknown of the solve
        cc = [o for o in cc if not o.fixed and o.target in bidx_tgt and (o.frame is None or o.frame in bidx_tgt)]
        if not cc:
            return None
        Xc = np.stack([targets[o.target] for o in cc])
        f = np.stack([np.asarray(targets[o.frame], float) if o.frame is not None else np.zeros(4) for o in cc])
        c, s = np.cos(f[:, 3]), np.sin(f[:, 3])
        Rz = np.zeros((len(cc), 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
        Y = np.einsum("mab,mb->ma", Rz, Xc)
        v = Y + f[:, :3] - np.stack([o.X for o in cc])
        J = np.zeros((len(cc), 3, 6))
        J[:, :, :3] = Rz
        Jf = np.zeros((len(cc), 3, 6))
        Jf[:, :, :3] = np.eye(3)
        Jf[:, 0, 3], Jf[:, 1, 3] = -Y[:, 1], Y[:, 0]
        slots = [(np.array([bidx_tgt[o.target] for o in cc]), J)]
        fb = _blocks([o.frame for o in cc], bidx_tgt)
        if np.any(fb >= 0):
            slots.append((fb, Jf))
        return LinearisedGroup.of(cc, 3, v, slots)


@dataclass
class SiteFrame:
    """The levelled transform from the project frame (the levelled first scan) to the site's east-north-up
    frame, the unknowns ``f = (t_x, t_y, t_z, kappa)`` of a key: ``X_site = Rz(kappa) X_project + t``.  Both
    frames are levelled (the project frame by the inclinometers, the site frame by its definition), so a
    translation and a rotation about the vertical are the whole transform; it is determined by two control
    points apart in plan (block_adjustment.py: with fewer it is no unknown, and its control points are not
    used).  The update is additive: ``f <- f + df``."""

    key: Hashable
    value: np.ndarray  # (4,) t_x, t_y, t_z (m), kappa (rad)

    @staticmethod
    def matrix(f) -> np.ndarray:
        """T_site_project (4x4) of ``f = (t_x, t_y, t_z, kappa)``."""
        f = np.asarray(f, float)
        c, s = np.cos(f[3]), np.sin(f[3])
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:3, 3] = f[:3]
        return T


@dataclass
class PosePrior:
    """What the rest of the network knows of some scans and parameters, as one observation: their values
    ``x0`` (poses ``T0`` of ``keys``, 2-vectors ``p0`` of ``params``: an inclinometer offset, the common
    tilt) with their joint covariance ``cov`` (6 per scan, project-frame perturbation (dt, dphi); 2 per
    parameter) - the marginal of a full adjustment's solution on them (:mod:`.local_adjustment`: the
    exact summary of the observations left out, to first order, for the observations that touch only
    them and new unknowns).  ``v = (t - t0, Log(R R0^T))`` per scan, ``p - p0`` per parameter;
    ``dv/d(dt, dphi) = [[I, 0], [0, Jl^-1]]`` (Jl^-1 the inverse left Jacobian at the rotation residual),
    ``dv/dp = I``.  ``U`` (d x r, orthonormal columns): the prior holds only these directions (``v <- U^T v``,
    ``J <- U^T J``, ``cov`` then r x r): a covariance singular in the others - the components of the
    levelled datum scan its minimal constraints hold - leaves them to the datum.  Not a measurement: data
    snooping never removes it (a conflict with it is a misclosure of the whole network, for a full
    adjustment to judge)."""

    id: str
    keys: tuple  # scans
    T0: np.ndarray  # (len(keys), 4, 4)
    params: tuple  # parameter keys (in the adjustment's offsets)
    p0: np.ndarray  # (len(params), 2)
    cov: np.ndarray  # (6 len(keys) + 2 len(params))^2, or r x r with U
    U: np.ndarray | None = None  # (6 len(keys) + 2 len(params)) x r: the directions the prior holds
    enabled: bool = True
    kind: str = "pose_prior"

    @property
    def scans(self):
        return tuple(self.keys)

    @property
    def components(self) -> tuple:
        if self.U is not None:
            return tuple(f"direction {n}" for n in range(self.U.shape[1]))
        return tuple(f"{k}:{c}" for k in self.keys for c in REG_COMPONENTS) + tuple(
            f"{p}:{c}" for p in self.params for c in ("x", "y")
        )

    @staticmethod
    def linearise(pp: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> LinearisedGroup | None:
        if len(pp) != 1:
            raise ValueError("one pose prior per adjustment")
        o = pp[0]
        ns, d = len(o.keys), 6 * len(o.keys) + 2 * len(o.params)
        v = np.zeros((1, d))
        slots = []
        if ns:
            T = np.stack([poses[k] for k in o.keys])
            dv = np.empty((ns, 6))
            dv[:, :3] = T[:, :3, 3] - o.T0[:, :3, 3]
            dv[:, 3:] = Rotation.from_matrix(T[:, :3, :3] @ np.transpose(o.T0[:, :3, :3], (0, 2, 1))).as_rotvec()
            v[0, : 6 * ns] = dv.ravel()
            Jl = _batch_jl_inv(dv[:, 3:])
            for n, k in enumerate(o.keys):
                J = np.zeros((1, d, 6))
                J[0, 6 * n : 6 * n + 3, :3] = np.eye(3)
                J[0, 6 * n + 3 : 6 * n + 6, 3:] = Jl[n]
                slots.append((np.array([bidx_scan.get(k, -1)]), J))
        for n, p in enumerate(o.params):
            r = 6 * ns + 2 * n
            v[0, r : r + 2] = np.asarray(targets.get(p, np.zeros(2)), float)[:2] - o.p0[n]
            J = np.zeros((1, d, 6))
            J[0, r, 0] = J[0, r + 1, 1] = 1.0
            slots.append((np.array([bidx_tgt.get(p, -1)]), J))
        if o.U is not None:
            v = v @ o.U
            slots = [(b, o.U.T @ J) for b, J in slots]
            d = o.U.shape[1]
        return LinearisedGroup.of([o], d, v, slots)


# the order of the groups in the design matrix
OBSERVATION_KINDS = (
    Registration,
    Inclination,
    InclinometerOffsetPrior,
    CommonTiltPrior,
    Heading,
    GnssObservation,
    TargetObservation,
    ControlCoordinates,
    PosePrior,
)


def linearise(active: list, poses: dict, targets: dict, bidx_scan: dict, bidx_tgt: dict) -> list[LinearisedGroup]:
    """The active observations linearised at ``poses`` and ``targets``, one group per kind present (in the
    order of :data:`OBSERVATION_KINDS`).  ``bidx_scan`` / ``bidx_tgt``: block index of each unknown;
    ``targets`` and ``bidx_tgt`` also hold the instruments' inclinometer offsets (2-vectors, keyed by
    their offset keys) and their blocks."""
    by_kind: dict = {}
    for o in active:
        by_kind.setdefault(o.kind, []).append(o)
    groups = []
    for cls in OBSERVATION_KINDS:
        obs = by_kind.get(cls.kind)
        g = cls.linearise(obs, poses, targets, bidx_scan, bidx_tgt) if obs else None
        if g is not None:
            groups.append(g)
    return groups
