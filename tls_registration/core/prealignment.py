"""Prealignment: a prior pose with an honest 6x6 covariance for every new scan, from whatever sensors the
scanner has (guide section 5.3, Table 1).

Filter
------
An error-state Kalman filter (the linear algebra of every prediction and update is filterpy's
``KalmanFilter`` with the Joseph-form update) over a nominal state

=========  ==========================================================================================
``R, p``   scanner pose in the project frame (``T_project_scan``), ``v`` its velocity
``bg``     gyro bias (body, includes nothing of the earth rate), ``sf`` gyro scale factors
``ba``     accelerometer bias (body); its horizontal part is what limits levelling (~0.01 deg)
``psi``    heading of the project frame in ENU (``R_enu_project = Rz(psi)``), from the compass/GNSS
``o``      ENU position of the project origin (initialised by the first GNSS fix)
``hb``     barometric height of the project origin (initialised by the first pressure reading)
=========  ==========================================================================================

The 23 error states are ``dp, dv, dtheta (parent frame), dbg, dba, dsf, dpsi, do, dhb``; the pose part uses
the project convention of :mod:`tls_registration.core.transforms` (``R_true = Exp(dtheta) R``).

Per scan (``prior_for_scan``), with all samples up to the scan's end added:

1. the carry since the previous scan: still parts are found from the IMU (gyro / specific-force
   deviation) and skipped, the moving part is integrated strapdown (earth rate compensated) with the
   error covariance propagated in 0.1 s blocks; without IMU data the motion is unknown
   (``unknown_*`` process noise, position stays at the previous pose);
2. the still window (arrival .. scan end): zero-velocity update, the mean specific force (tilt and
   accelerometer bias), the mean angular rate (gyro bias);
3. the compass (mean field direction), after the disturbance tests: field magnitude and dip against
   :class:`SiteReference`, and the innovation gate;
4. GNSS: epochs of the window with a usable fix are averaged and weighted as ONE epoch with the
   reported covariance (errors at one setup are time-correlated: multipath); the horizontal part is used
   only once the project heading ``psi`` is known (compass), the vertical always;
5. the barometer: mean pressure -> standard-atmosphere height (a drift random walk is modelled).

Project frame (``project_frame``): ``first_scan`` (default) = the levelled first scan, its yaw 0 by
definition, ``psi`` and ``o`` estimated; ``enu`` = the local ENU frame of the :class:`SiteReference`:
``psi = 0`` and ``o = 0`` exactly known, the first scan's position unknown until its GNSS fix (then = the
averaged fix with its covariance) and its yaw unknown until the compass (the nominal yaw is first set by a
throw-away levelling + compass pass so the filter is linearised near the truth); ``auto`` = ``enu`` when a
SiteReference is given and the first scan has a usable GNSS fix. Each :class:`Prior` says its ``frame``
and carries the averaged GNSS fix the filter used (``gnss_enu``, ``gnss_cov``, ENU of the SiteReference,
antenna = scanner origin) for the block adjustment.

``set_registered_pose`` is a pose measurement on the state of that scan; later scans are then
re-processed from it (their sensor data is kept), so the next prior is relative to the registered pose.
``set_manual_prior`` replaces the pose (and its covariance) of that scan.

Determined components: a component of the prior is *determined* when its sigma is below
``determined_sigma_m`` / ``determined_sigma_deg``; the others get ``undetermined_var_*`` in the output
covariance (their correlations zeroed) and ICP must search them.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from tls_registration.core import geodesy
from tls_registration.core.config import load_section, section_dict
from tls_registration.core.config_ranges import PREALIGNMENT_RANGES
from tls_registration.core.sensors import GNSS_FIX, GNSS_GBAS_FIX, GNSS_NO_FIX, SensorLog, SiteReference
from tls_registration.core.transforms import delta, exp_so3, make_T, orthonormalize, rotate_cov, rpy_of, skew, skew_batch

__all__ = ["PrealignmentConfig", "Prior", "Prealigner", "N_STATES", "inclination_variance"]

DEG = math.pi / 180.0
Z = np.array([0.0, 0.0, 1.0])

# error-state layout
IP, IV, ITH, IBG, IBA, ISF, IPSI, IO, IHB = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                                              slice(12, 15), slice(15, 18), 18, slice(19, 22), 22)
N_STATES = 23
PROJECT_FRAMES = ("first_scan", "enu", "auto")
_KEEP_REGISTERED = 10
POSE_IDX = np.r_[0:3, 6:9]


def inclination_variance(cov: np.ndarray) -> float:
    """The variance of a prior's roll and pitch as one inclination observation (rad^2, the mean of the
    two): what the block adjustment weights a scan's inclination with (core/network.py
    ``add_inclination``), and so what the filter takes out of that scan's adjusted pose before it is
    fed back (:meth:`Prealigner.set_registered_pose`)."""
    cov = np.asarray(cov, float)
    return 0.5 * float(cov[3, 3] + cov[4, 4])


@dataclass
class PrealignmentConfig:
    """Noise model, gates and thresholds. Defaults: see ``config/prealignment_defaults.yaml``."""

    # IMU (scanner-grade MEMS)
    gyro_arw_deg_sqrt_h: float = 0.15
    gyro_bias_sigma_deg_s: float = 0.1          # turn-on bias, before the first still window
    gyro_bias_rw_deg_h_sqrt_h: float = 10.0
    gyro_scale_sigma: float = 1e-3
    accel_vrw_m_s_sqrt_h: float = 0.06
    accel_bias_sigma_m_s2: float = 1.0e-3       # residual after the compensator calibration
    accel_bias_rw_m_s2_sqrt_s: float = 2.0e-5
    earth_rate: bool = True
    static_accel_floor_m_s2: float = 1e-4       # vibration / model floor of a still-window mean
    static_gyro_floor_rad_s: float = 2e-6
    zupt_sigma_m_s: float = 1e-4
    # stillness detection
    still_gyro_rad_s: float = 0.005             # 0.5 s moving average of |w - bg|
    still_accel_m_s2: float = 0.03              # 0.5 s moving average of ||f - ba| - g|
    still_margin_s: float = 3.0                 # integrated before/after the detected motion
    still_min_s: float = 1.0                    # shortest usable still window
    imu_max_gap_s: float = 0.5                  # larger IMU gaps during a carry: motion unknown
    # no IMU
    tilt_prior_sigma_deg: float = 10.0          # levelled by the tripod bubble, nothing measured
    unknown_position_sigma_m: float = 100.0
    unknown_yaw_sigma_deg: float = 104.0        # uniform heading
    # compass
    compass_heading_sigma_deg: float = 2.0
    mag_magnitude_gate_T: float = 2.0e-6
    mag_dip_gate_deg: float = 1.5
    mag_gate_prob: float = 0.999
    # GNSS
    gnss_min_status: int = GNSS_FIX
    gnss_default_sigma_m: tuple = (3.0, 3.0, 6.0)   # when a fix comes without covariance
    gnss_gate_prob: float = 0.999
    gnss_heading_gate_deg: float = 3.0          # horizontal GNSS needs the project heading to this
    # barometer
    baro_floor_m: float = 0.05
    baro_drift_m_sqrt_h: float = 1.0
    # output
    determined_sigma_m: float = 5.0
    determined_sigma_deg: float = 10.0
    undetermined_var_m2: float = 1.0e6
    undetermined_var_rad2: float = float(math.pi ** 2)
    max_buffer_s: float = 7200.0
    # project frame: 'first_scan' (the levelled first scan: origin, heading), 'enu' (the local ENU frame of
    # the SiteReference: needs one) or 'auto' (ENU when a SiteReference is known and the first scan has a
    # usable GNSS fix, else first_scan). Default first_scan: existing configs keep their frame.
    project_frame: str = "first_scan"
    # the registered (adjusted) pose of a scan is a measurement less the information of the scan's own
    # inclination (the prior's roll and pitch, which the adjustment took as an observation and this
    # filter already has): taken back whole it counted that levelling twice and the relative priors'
    # tilt became over-confident (see set_registered_pose).  True: the whole adjusted pose, as before.
    registered_tilt_feedback: bool = False

    @classmethod
    def from_dict(cls, d: dict | None) -> "PrealignmentConfig":
        d = section_dict(d, "prealignment")
        if "prealignment" in d and isinstance(d["prealignment"], dict):
            d = d["prealignment"]
        return load_section(cls, d, "prealignment",
                            rules={**PREALIGNMENT_RANGES, "project_frame": {"choices": PROJECT_FRAMES}})

    @classmethod
    def from_yaml(cls, path: str | Path) -> "PrealignmentConfig":
        import yaml
        with open(path) as fh:
            return cls.from_dict(yaml.safe_load(fh))


@dataclass
class Prior:
    """The prior pose of one scan in the project frame."""

    index: int
    stamp_ns: int
    T_project_scan: np.ndarray
    covariance: np.ndarray                      # 6x6, (x y z rx ry rz), parent-frame perturbation
    sources: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    determined: np.ndarray = field(default_factory=lambda: np.zeros(6, bool))
    frame: str = "first_scan"                   # the project frame: 'first_scan' or 'enu' (SiteReference)
    gnss_enu: np.ndarray | None = None          # the setup's averaged GNSS fix used by the filter: ENU of the
    gnss_cov: np.ndarray | None = None          # SiteReference (m, antenna = scanner origin) and its 3x3 cov
    # roll and pitch measured at this setup (accelerometer levelling in the still window, or a manual
    # prior); False: only carried by the gyros from the previous scan's pose - not an inclinometer
    # observation (it is that pose again, plus the carry's drift). None: unknown (treated as measured)
    roll_pitch_measured: bool | None = None
    # the prior relative to the scan it was carried from (its predecessor, usually registered):
    # ``T_relative`` = T_pred_scan (x_pred = T x_scan) from the predecessor's filter pose, and the 6x6
    # covariance of that relative pose (the predecessor's axes, (x y z rx ry rz), left perturbation of
    # T_pred_scan): the carry's own uncertainty (IMU between the setups, plus what the absolute sensors
    # at this setup changed: a compass or GNSS update moves the prior independently of the predecessor,
    # then the predecessor's uncertainty enters here too). None for the first scan.
    relative_to: int | None = None
    T_relative: np.ndarray | None = None
    relative_cov: np.ndarray | None = None

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))


@dataclass
class _State:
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
    o_init: bool = False
    hb_init: bool = False
    enu: bool = False          # project frame = ENU of the SiteReference (psi = 0, o = 0 exactly)
    p_init: bool = True        # False: position unknown until the first GNSS fix sets it (ENU frame)
    # cross-covariance of the error state with the predecessor's pose error at the start of the carry
    # (a stochastic clone of the predecessor's pose, tracked through every prediction and update;
    # 23 x 6, None when nothing is cloned): gives the prior relative to the predecessor
    X: np.ndarray | None = None
    clone: tuple | None = None   # (predecessor index, its filter pose T, its 6x6 pose covariance) at the clone

    def copy(self) -> "_State":
        return copy.deepcopy(self)


@dataclass
class _ScanRecord:
    index: int
    start_ns: int
    end_ns: int
    state: _State | None = None          # posterior after this scan (incl. registration / manual)
    prior: Prior | None = None
    registered: tuple | None = None      # (T, cov)
    manual: tuple | None = None          # (T, cov)


class _Buffer:
    """Time-ordered sample buffer: numpy arrays plus a list of single samples appended since."""

    def __init__(self, width: int):
        self.width = width
        self._t = np.zeros(0, np.int64)
        self._v = np.zeros((0, width))
        self._pend_t: list[int] = []
        self._pend_v: list[np.ndarray] = []

    def add(self, t: int, v) -> None:
        self._pend_t.append(int(t))
        self._pend_v.append(np.asarray(v, float).reshape(self.width))

    def extend(self, t: np.ndarray, v: np.ndarray) -> None:
        self._flush()
        self._t = np.concatenate([self._t, np.asarray(t, np.int64)])
        self._v = np.vstack([self._v, np.asarray(v, float).reshape(-1, self.width)])

    @property
    def last_t(self) -> int | None:
        if self._pend_t:
            return self._pend_t[-1]
        return int(self._t[-1]) if len(self._t) else None

    def _flush(self) -> None:
        if self._pend_t:
            self._t = np.concatenate([self._t, np.asarray(self._pend_t, np.int64)])
            self._v = np.vstack([self._v, np.asarray(self._pend_v)])
            self._pend_t, self._pend_v = [], []

    def arrays(self):
        self._flush()
        return self._t, self._v

    def window(self, t0: int, t1: int):
        t, v = self.arrays()
        i0, i1 = np.searchsorted(t, t0, "left"), np.searchsorted(t, t1, "right")
        return t[i0:i1], v[i0:i1]

    def trim_before(self, t0: int) -> None:
        t, _ = self.arrays()
        k = int(np.searchsorted(t, t0, "left"))
        if k > 0:
            self._t, self._v = self._t[k:], self._v[k:]


def _exp_batch(w: np.ndarray) -> np.ndarray:
    """Rodrigues for an (N, 3) array of rotation vectors."""
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-12
    ths = np.where(small, 1.0, th)
    K = skew_batch(w / ths[:, None])
    s = np.where(small, 0.0, np.sin(th))[:, None, None]
    c = np.where(small, 0.0, 1.0 - np.cos(th))[:, None, None]
    return np.eye(3) + s * K + c * (K @ K)


def _cumprod_rot(dR: np.ndarray) -> np.ndarray:
    """Running products dR[0] @ dR[1] @ ... @ dR[k] of an (N, 3, 3) array, for every k (a parallel
    prefix scan: log2(N) batched products instead of N single ones)."""
    P = dR.copy()
    s = 1
    while s < len(P):
        P[s:] = P[:-s] @ P[s:]
        s *= 2
    return P


def _Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _yaw_of(R: np.ndarray) -> float:
    return float(rpy_of(make_T(R))[2])


class Prealigner:
    """Prior poses of scans from IMU, compass, GNSS and barometer (see the module docstring)."""

    def __init__(self, config: PrealignmentConfig | dict | None = None, site: SiteReference | None = None):
        if not isinstance(config, PrealignmentConfig):
            config = PrealignmentConfig.from_dict(config)
        self.cfg = config
        self.site = site
        self._site_known = site is not None
        if config.project_frame == "enu" and site is None:
            raise ValueError("prealignment.project_frame 'enu' needs a SiteReference (the site's lat/lon/height)")
        self._frame: str | None = None      # decided with the first scan ('first_scan' / 'enu')
        self.site_ref = site if site is not None else SiteReference()
        s = self.site_ref
        self.g = geodesy.normal_gravity(s.lat_deg, s.h_m)
        self.w_ie_enu = geodesy.earth_rate_enu(s.lat_deg) if (config.earth_rate and self._site_known) \
            else np.zeros(3)
        dip, dec = s.mag_dip_deg * DEG, s.mag_declination_deg * DEG
        self.B_enu = np.array([math.cos(dip) * math.sin(dec), math.cos(dip) * math.cos(dec), -math.sin(dip)])
        self._imu = _Buffer(6)
        self._mag = _Buffer(3)
        self._gnss = _Buffer(13)     # llh(3), cov(9), status(1)
        self._baro = _Buffer(2)
        self._scans: dict[int, _ScanRecord] = {}
        self._pending_notes: list[str] = []
        self._reject_counts: dict[str, int] = {}
        self._kf = KalmanFilter(dim_x=N_STATES, dim_z=1)
        # noise densities (SI)
        c = config
        self.q_g = (c.gyro_arw_deg_sqrt_h * DEG / 60.0) ** 2
        self.q_a = (c.accel_vrw_m_s_sqrt_h / 60.0) ** 2
        self.q_bg = (c.gyro_bias_rw_deg_h_sqrt_h * DEG / 3600.0 / 60.0) ** 2
        self.q_ba = c.accel_bias_rw_m_s2_sqrt_s ** 2
        self.q_hb = (c.baro_drift_m_sqrt_h / 60.0) ** 2

    # ------------------------------------------------------------------ input
    def _reject(self, what: str, why: str) -> None:
        key = f"{what}: {why}"
        n = self._reject_counts.get(key, 0)
        self._reject_counts[key] = n + 1
        if n == 0:
            self._pending_notes.append(f"{what} sample rejected: {why}")

    def _time_ok(self, buf: _Buffer, t_ns, what: str) -> bool:
        last = buf.last_t
        if last is not None and int(t_ns) <= last:
            self._reject(what, "time not increasing")
            return False
        return True

    def add_imu(self, t_ns: int, gyro, accel) -> None:
        """One IMU sample: angular rate (rad/s) and specific force incl. gravity (m/s^2), scanner frame."""
        g, a = np.asarray(gyro, float), np.asarray(accel, float)
        if g.shape != (3,) or a.shape != (3,) or not (np.all(np.isfinite(g)) and np.all(np.isfinite(a))):
            self._reject("imu", "not finite")
            return
        if np.linalg.norm(a) < 1e-6:
            self._reject("imu", "zero specific force")
            return
        if self._time_ok(self._imu, t_ns, "imu"):
            self._imu.add(t_ns, np.r_[g, a])

    def add_mag(self, t_ns: int, field_T) -> None:
        """One magnetometer sample (tesla, scanner frame)."""
        m = np.asarray(field_T, float)
        if m.shape != (3,) or not np.all(np.isfinite(m)):
            self._reject("magnetometer", "not finite")
            return
        if np.linalg.norm(m) < 1e-9:
            self._reject("magnetometer", "zero field")
            return
        if self._time_ok(self._mag, t_ns, "magnetometer"):
            self._mag.add(t_ns, m)

    def add_gnss(self, t_ns: int, llh, cov, status: int) -> None:
        """One GNSS fix: lat, lon (deg), ellipsoidal height (m), ENU covariance (3x3, m^2), NavSatStatus."""
        llh = np.asarray(llh, float)
        cov = np.zeros((3, 3)) if cov is None else np.asarray(cov, float).reshape(3, 3)
        if int(status) < self.cfg.gnss_min_status or int(status) == GNSS_NO_FIX:
            self._reject("gnss", f"status {int(status)} (no usable fix)")
            return
        if llh.shape != (3,) or not np.all(np.isfinite(llh)) or abs(llh[0]) > 90.0:
            self._reject("gnss", "position not finite / invalid")
            return
        if not np.all(np.isfinite(cov)):
            cov = np.zeros((3, 3))
        if self._time_ok(self._gnss, t_ns, "gnss"):
            self._gnss.add(t_ns, np.r_[llh, cov.ravel(), float(status)])

    def add_pressure(self, t_ns: int, pa: float, var: float = 0.0) -> None:
        """One static pressure sample (Pa) and its variance (Pa^2, 0 = unknown)."""
        if not (np.isfinite(pa) and 1e4 < pa < 2e5):
            self._reject("barometer", "pressure not finite / implausible")
            return
        var = float(var) if np.isfinite(var) and var > 0 else 0.0
        if self._time_ok(self._baro, t_ns, "barometer"):
            self._baro.add(t_ns, [float(pa), var])

    def add_log(self, log: SensorLog) -> None:
        """All samples of a :class:`SensorLog` (bad samples are rejected individually)."""
        def clean(t, *vals):
            t = np.asarray(t, np.int64)
            ok = np.ones(len(t), bool)
            for v in vals:
                v = np.asarray(v, float).reshape(len(t), -1)
                ok &= np.all(np.isfinite(v), axis=1)
            return ok

        if len(log.imu_t):
            ok = clean(log.imu_t, log.imu_gyro, log.imu_accel) & (np.linalg.norm(log.imu_accel, axis=1) > 1e-6)
            if not np.all(ok):
                self._reject("imu", "not finite or zero specific force")
            ok &= self._increasing(log.imu_t, self._imu, "imu")
            self._imu.extend(log.imu_t[ok], np.hstack([log.imu_gyro, log.imu_accel])[ok])
        if len(log.mag_t):
            ok = clean(log.mag_t, log.mag_field) & (np.linalg.norm(log.mag_field, axis=1) > 1e-9)
            if not np.all(ok):
                self._reject("magnetometer", "not finite or zero field")
            ok &= self._increasing(log.mag_t, self._mag, "magnetometer")
            self._mag.extend(log.mag_t[ok], log.mag_field[ok])
        for k in range(len(log.gnss_t)):
            self.add_gnss(log.gnss_t[k], log.gnss_llh[k], log.gnss_cov[k], log.gnss_status[k])
        if len(log.pressure_t):
            pa = np.asarray(log.pressure_pa, float)
            var = np.asarray(log.pressure_var, float) if len(log.pressure_var) else np.zeros(len(pa))
            var = np.where(np.isfinite(var) & (var > 0), var, 0.0)
            ok = np.isfinite(pa) & (pa > 1e4) & (pa < 2e5)
            if not np.all(ok):
                self._reject("barometer", "pressure not finite / implausible")
            ok &= self._increasing(log.pressure_t, self._baro, "barometer")
            self._baro.extend(log.pressure_t[ok], np.c_[pa, var][ok])

    def _increasing(self, t: np.ndarray, buf: _Buffer, what: str) -> np.ndarray:
        last = buf.last_t if buf.last_t is not None else np.iinfo(np.int64).min
        t = np.asarray(t, np.int64)
        prev_max = np.maximum.accumulate(np.r_[last, t[:-1]]) if len(t) else t
        ok = t > prev_max               # keep samples later than everything before them
        if not np.all(ok):
            self._reject(what, "time not increasing")
        return ok

    # ------------------------------------------------------------------ anchors
    def set_registered_pose(self, index: int, T_project_scan: np.ndarray, covariance: np.ndarray) -> None:
        """The registered pose of scan ``index``: later priors are relative to it.  It is a measurement of
        the pose less what this filter already knows of it: where the filter levelled the setup (a still
        window), the block adjustment took the prior's roll and pitch as the scan's inclination
        observation, so the information ``1 / var`` of that inclination is taken out of the adjusted
        pose's before it is measured (``_pose_measurement``); what is left is the pose as the
        registrations and the other scans give it (position and heading, and the tilt where the
        network determines it better than the setup's own levelling).  ``registered_tilt_feedback``:
        the whole adjusted pose (the former behaviour).  Measured on the relative priors of the ICP
        stage against the truth (corridor / two_rooms / courtyard / small_interior seed 1), tilt
        NEES/dof 4.65 / 1.43 / 2.28 / 1.43 with the whole pose, 1.98 / 1.20 / 2.96 / 1.05 without the
        inclination's information; corridor_s1's prior 1->2 (16 mdeg of roll off at 4.1 mdeg stated) had
        rejected a correct registration.  (Feeding back position and heading only was worse: the
        filter's tilt then rests on its accelerometer bias alone, which drifted on interior_200 to a
        roll 97 mdeg off at 3.5 mdeg stated, and a scan whose prior came before its IMU data - tilt
        unknown to 20 deg - took a heading measurement whose correlation turned the tilt by degrees.)"""
        T, C = self._check_pose(T_project_scan, covariance)
        if T is None:
            self._pending_notes.append(f"registered pose of scan {index} rejected: not finite")
            return
        T = orthonormalize(T)   # rounding off SO(3) would pass on to every later prior
        rec = self._record(index)
        rec.registered = (T, C)
        if rec.state is not None:
            # re-processed from its predecessor with this pose: a measurement on the posterior would
            # count a pose given again (after every adjustment) twice, and the scan's last one too
            rec.state = None
            self._invalidate_after(rec)
            self._trim()

    def clear_registered_pose(self, index: int) -> bool:
        """Scan ``index`` is no longer registered (the block adjustment detached it: its registrations were
        removed as blunders): later priors no longer start from its pose. It is re-processed from its
        predecessor with its own sensor data, and so are the scans after it. True if it had a pose."""
        rec = self._scans.get(index)
        if rec is None or rec.registered is None:
            return False
        rec.registered = None
        if rec.state is not None:
            rec.state = None
            self._invalidate_after(rec)
        return True

    def set_manual_prior(self, index: int, T_project_scan: np.ndarray, sigma_xyz_m, sigma_rpy_deg) -> None:
        """Manual prealignment: replaces the pose of scan ``index`` (and its covariance)."""
        sx = np.broadcast_to(np.asarray(sigma_xyz_m, float), (3,))
        sr = np.broadcast_to(np.asarray(sigma_rpy_deg, float), (3,)) * DEG
        T, C = self._check_pose(T_project_scan, np.diag(np.r_[sx, sr] ** 2))
        if T is None:
            self._pending_notes.append(f"manual prior of scan {index} rejected: not finite")
            return
        rec = self._record(index)
        rec.manual = (T, C)
        if rec.state is not None:
            self._pose_override(rec.state, T, C)
            rec.prior = self._make_prior(rec, rec.state, ["manual"], ["manual prealignment"])
            self._invalidate_after(rec)

    def _record(self, index: int) -> _ScanRecord:
        """The record of scan ``index``, created (without times yet) if its scan has not come in."""
        rec = self._scans.get(index)
        if rec is None:
            rec = _ScanRecord(index, -1, -1)
            self._scans[index] = rec
        return rec

    def _check_pose(self, T, C):
        T = np.asarray(T, float)
        C = np.asarray(C, float)
        if T.shape != (4, 4) or C.shape != (6, 6) or not (np.all(np.isfinite(T)) and np.all(np.isfinite(C))):
            return None, None
        C = 0.5 * (C + C.T)
        w, V = np.linalg.eigh(C)
        C = (V * np.maximum(w, 1e-12)) @ V.T
        return T.copy(), C

    def _invalidate_after(self, rec: _ScanRecord) -> None:
        if rec.end_ns < 0:
            return
        for r in self._scans.values():
            if r.start_ns > rec.end_ns and r.state is not None:
                r.state = None

    def _trim(self) -> None:
        # samples are kept for the _KEEP_REGISTERED latest registered scans (from the end of the one
        # before them): a pose the block adjustment moves there re-processes the scans from it with
        # their own sensor data
        reg = sorted(r.end_ns for r in self._scans.values() if (r.registered or r.manual) and r.state is not None)
        keep_from = reg[-_KEEP_REGISTERED - 1] if len(reg) > _KEEP_REGISTERED else None
        last = max((r.end_ns for r in self._scans.values()), default=None)
        if last is not None:
            lim = last - int(self.cfg.max_buffer_s * 1e9)
            keep_from = lim if keep_from is None else max(keep_from - int(1e9), lim)
        if keep_from is not None:
            for b in (self._imu, self._mag, self._gnss, self._baro):
                b.trim_before(keep_from)

    # ------------------------------------------------------------------ prior
    def prior_for_scan(self, index: int, stamp_ns: int, scan_end_ns: int | None = None) -> Prior:
        """Prior of scan ``index`` acquired from ``stamp_ns`` to ``scan_end_ns`` (scanner still)."""
        stamp_ns = int(stamp_ns)
        end = int(scan_end_ns) if scan_end_ns is not None else stamp_ns
        notes = list(self._pending_notes)
        self._pending_notes.clear()
        if end < stamp_ns:
            notes.append("scan end before its start: end set to start")
            end = stamp_ns
        rec = self._scans.get(index)
        if rec is None:
            rec = _ScanRecord(index, stamp_ns, end)
            self._scans[index] = rec
        rec.start_ns, rec.end_ns, rec.state = stamp_ns, end, None
        # re-process scans whose state was invalidated, in time order
        todo = sorted((r for r in self._scans.values() if r.state is None and r.start_ns >= 0),
                      key=lambda r: r.start_ns)
        for r in todo:
            if r.start_ns > stamp_ns:
                continue
            self._process(r, notes if r is rec else [])
        self._trim()
        return rec.prior

    def _predecessor(self, rec: _ScanRecord) -> _ScanRecord | None:
        prev = [r for r in self._scans.values() if r.state is not None and 0 <= r.end_ns <= rec.start_ns
                and r is not rec]
        return max(prev, key=lambda r: r.end_ns) if prev else None

    def _process(self, rec: _ScanRecord, notes: list[str]) -> None:
        prev = self._predecessor(rec)
        sources: list[str] = []
        if prev is None:
            enu = self._enu_frame(rec)
            st = self._initial_state(rec.start_ns, enu)
            notes.append("first scan: project frame = ENU of the site reference (position from GNSS, heading from "
                         "the compass)" if enu else "first scan: defines the project frame (origin, levelled, heading)")
            t_from = None
        else:
            st = prev.state.copy()
            t_from = prev.end_ns
            # clone the predecessor's pose: its error's cross-covariance with the state is tracked
            st.X = st.P[:, POSE_IDX].copy()
            st.clone = (prev.index, make_T(st.R, st.p), st.P[np.ix_(POSE_IDX, POSE_IDX)].copy())
        arrival = self._carry(st, t_from, rec.start_ns, rec.end_ns, notes, sources)
        if prev is None and st.enu:
            self._coarse_heading(st, arrival, rec.end_ns)
        self._still_window(st, arrival, rec.end_ns, notes, sources, first=prev is None)
        self._compass(st, arrival, rec.end_ns, notes, sources)
        gnss = self._gnss_update(st, arrival, rec.end_ns, notes, sources)
        self._baro_update(st, arrival, rec.end_ns, notes, sources)
        st.t_ns = rec.end_ns
        prior_state = st.copy()
        if rec.manual is not None:
            self._pose_override(prior_state, *rec.manual)
            sources.append("manual")
            notes.append("manual prealignment overrides the sensors")
        rec.prior = self._make_prior(rec, prior_state, sources, notes)
        if gnss is not None:
            rec.prior.gnss_enu, rec.prior.gnss_cov = gnss
        if rec.registered is not None:
            # where the filter levelled this setup, the adjustment's inclination observation of it is
            # this prior's tilt: its information is taken out of the adjusted pose; where it did not (no
            # still window) there is no such observation and the whole adjusted pose is measured
            incl = None
            if rec.prior.roll_pitch_measured and not self.cfg.registered_tilt_feedback:
                incl = inclination_variance(rec.prior.covariance)
            self._pose_measurement(prior_state, *rec.registered, incl_var=incl)
        rec.state = prior_state

    def _enu_frame(self, rec: _ScanRecord) -> bool:
        """Whether the project frame is the ENU frame of the SiteReference (decided once, at the first scan)."""
        if self._frame is None:
            mode = self.cfg.project_frame
            if mode == "auto":
                t, _ = self._gnss.window(rec.start_ns, rec.end_ns)
                mode = "enu" if self._site_known and len(t) else "first_scan"
            self._frame = mode
        return self._frame == "enu"

    def _coarse_heading(self, st: _State, t0: int, t1: int) -> None:
        """ENU frame, first scan: the nominal yaw from a throw-away levelling + compass pass, so that the
        filter is linearised near the true heading (with a wrong nominal yaw the earth rate would be mispredicted
        by up to twice its horizontal part, and that error would end up in the gyro bias and the tilt).
        Only the linearisation point moves; the yaw variance stays 'unknown' until the real compass update."""
        tmp = st.copy()
        used: list[str] = []
        self._still_window(tmp, t0, t1, [], used, first=True)
        self._compass(tmp, t0, t1, [], used)
        if "compass" in used:
            st.R = _Rz(_yaw_of(tmp.R)) @ _Rz(-_yaw_of(st.R)) @ st.R

    def _initial_state(self, t_ns: int, enu: bool = False) -> _State:
        """First scan. Project frame 'first_scan': the scan is the origin with yaw 0 exactly, psi and o are
        unknown. 'enu': psi = 0 and o = 0 exactly, the scan's position (until GNSS) and yaw are unknown."""
        c = self.cfg
        P = np.zeros((N_STATES, N_STATES))
        yaw_var = (c.unknown_yaw_sigma_deg * DEG) ** 2
        P[IP, IP] = np.eye(3) * (c.unknown_position_sigma_m ** 2 if enu else 1e-12)
        P[IV, IV] = np.eye(3) * 1e-6
        tilt = (c.tilt_prior_sigma_deg * DEG) ** 2
        P[ITH, ITH] = np.diag([tilt, tilt, yaw_var if enu else 1e-12])
        P[IBG, IBG] = np.eye(3) * (c.gyro_bias_sigma_deg_s * DEG) ** 2
        P[IBA, IBA] = np.eye(3) * c.accel_bias_sigma_m_s2 ** 2
        P[ISF, ISF] = np.eye(3) * c.gyro_scale_sigma ** 2
        P[IPSI, IPSI] = 0.0 if enu else yaw_var
        return _State(R=np.eye(3), p=np.zeros(3), v=np.zeros(3), bg=np.zeros(3), ba=np.zeros(3),
                      sf=np.zeros(3), psi=0.0, o=np.zeros(3), hb=0.0, P=P, t_ns=t_ns,
                      psi_init=enu, o_init=enu, enu=enu, p_init=not enu)

    # ------------------------------------------------------------------ filter core
    def _predict(self, st: _State, Phi: np.ndarray, Q: np.ndarray) -> None:
        kf = self._kf
        kf.x = np.zeros((N_STATES, 1))
        kf.P = st.P
        kf.predict(F=Phi, Q=Q)
        st.P = 0.5 * (kf.P + kf.P.T)
        if st.X is not None:
            st.X = Phi @ st.X
        self._mask_uninit(st)

    def _mask_uninit(self, st: _State) -> None:
        for ok, idx in ((st.o_init, IO), (st.hb_init, IHB)):
            if not ok:
                st.P[idx, :] = 0.0
                st.P[:, idx] = 0.0
                if st.X is not None:
                    st.X[idx, :] = 0.0

    def _nis(self, st: _State, y: np.ndarray, H: np.ndarray, Rm: np.ndarray) -> float:
        S = H @ st.P @ H.T + Rm
        return float(y @ np.linalg.solve(S, y))

    def _update(self, st: _State, y: np.ndarray, H: np.ndarray, Rm: np.ndarray) -> None:
        kf = self._kf
        kf.x = np.zeros((N_STATES, 1))
        kf.P = st.P
        kf.update(np.asarray(y, float).reshape(-1, 1), R=np.atleast_2d(Rm), H=np.atleast_2d(H))
        dx = kf.x[:, 0]
        st.P = 0.5 * (kf.P + kf.P.T)
        if st.X is not None:
            st.X = st.X - kf.K @ (np.atleast_2d(H) @ st.X)      # (I - K H) X
        self._inject(st, dx)

    def _inject(self, st: _State, dx: np.ndarray) -> None:
        st.p = st.p + dx[IP]
        st.v = st.v + dx[IV]
        st.R = exp_so3(dx[ITH]) @ st.R
        st.bg = st.bg + dx[IBG]
        st.ba = st.ba + dx[IBA]
        st.sf = st.sf + dx[ISF]
        st.psi = float(st.psi + dx[IPSI])
        if st.o_init:
            st.o = st.o + dx[IO]
        if st.hb_init:
            st.hb = float(st.hb + dx[IHB])

    def _augment(self, st: _State, idx, value, J: np.ndarray, Rm: np.ndarray) -> None:
        """Initialise an uninitialised state block as ``value`` = z - h(x): P_ss = J P J^T + R."""
        JP = J @ st.P
        idx_arr = np.arange(N_STATES)[idx]
        st.P[idx_arr, :] = JP
        st.P[:, idx_arr] = JP.T
        st.P[np.ix_(idx_arr, idx_arr)] = JP @ J.T + Rm
        if st.X is not None:
            st.X[idx_arr, :] = J @ st.X

    def _pose_measurement(self, st: _State, T: np.ndarray, C: np.ndarray, incl_var: float | None = None) -> None:
        """The registered pose as a measurement of the pose states.  ``incl_var``: the variance of this
        scan's own inclination observation in the adjustment (its prior's roll and pitch, i.e. this
        filter's levelling - already in the state): its information ``diag(0, 0, 0, 1/var, 1/var, 0)``
        is taken out of the adjusted pose's (``C^-1``) so that it is not counted twice; what is left is
        the pose as the other observations (the registrations, the other scans) give it, measured in
        the subspace where it still has information."""
        H = np.zeros((6, N_STATES))
        H[:, POSE_IDX] = np.eye(6)
        y = delta(T, make_T(st.R, st.p))
        if incl_var is None or not (np.isfinite(incl_var) and incl_var > 0):
            self._update(st, y, H, C)
            return
        try:
            Ia = np.linalg.inv(0.5 * (C + C.T))      # (set_registered_pose floors C's eigenvalues at 1e-12)
        except np.linalg.LinAlgError:
            self._update(st, y, H, C)
            return
        Ir = Ia.copy()
        Ir[3, 3] -= 1.0 / incl_var
        Ir[4, 4] -= 1.0 / incl_var
        lam, V = np.linalg.eigh(0.5 * (Ir + Ir.T))
        k = lam > 1e-9 * max(float(lam.max()), 1e-300)
        if not np.any(k):
            return
        Vk, lk = V[:, k], lam[k]
        # the estimate of the other observations, x_r = Ir^-1 (Ia y - I_incl 0), in the kept subspace
        # (the inclination's value is the prior's tilt, the state itself: 0 in y's coordinates)
        z = (Vk.T @ (Ia @ y)) / lk
        self._update(st, z, Vk.T @ H, np.diag(1.0 / lk))

    def _pose_override(self, st: _State, T: np.ndarray, C: np.ndarray) -> None:
        st.R, st.p = T[:3, :3].copy(), T[:3, 3].copy()
        st.P[POSE_IDX, :] = 0.0
        st.P[:, POSE_IDX] = 0.0
        st.P[np.ix_(POSE_IDX, POSE_IDX)] = C
        if st.X is not None:
            st.X[POSE_IDX, :] = 0.0      # an override is independent of the predecessor

    def _w_ie_project(self, st: _State) -> np.ndarray:
        return _Rz(-st.psi) @ self.w_ie_enu

    # ------------------------------------------------------------------ carry
    def _static_time(self, st: _State, dt_s: float) -> None:
        if dt_s <= 0:
            return
        Q = np.zeros((N_STATES, N_STATES))
        Q[IBG, IBG] = np.eye(3) * self.q_bg * dt_s
        Q[IBA, IBA] = np.eye(3) * self.q_ba * dt_s
        if st.hb_init:
            Q[IHB, IHB] = self.q_hb * dt_s
        st.P = st.P + Q

    def _unknown_motion(self, st: _State, dt_s: float) -> None:
        c = self.cfg
        Q = np.zeros((N_STATES, N_STATES))
        Q[IP, IP] = np.eye(3) * c.unknown_position_sigma_m ** 2
        tilt = (c.tilt_prior_sigma_deg * DEG) ** 2
        Q[ITH, ITH] = np.diag([tilt, tilt, (c.unknown_yaw_sigma_deg * DEG) ** 2])
        st.P = st.P + Q
        st.v = np.zeros(3)
        self._static_time(st, dt_s)

    def _carry(self, st: _State, t_from: int | None, start: int, end: int, notes, sources) -> int:
        """Propagate from the previous scan's end to this scan; returns the arrival time (still from then)."""
        if t_from is None:
            return start
        t, x = self._imu.window(t_from, start)
        gap_s = (start - t_from) * 1e-9
        if len(t) < 2 or (t[0] - t_from) * 1e-9 > self.cfg.imu_max_gap_s or \
                (start - t[-1]) * 1e-9 > self.cfg.imu_max_gap_s:
            self._unknown_motion(st, gap_s)
            notes.append("no IMU data for the carry: position and heading from other sensors only")
            return start
        dts = np.diff(t) * 1e-9
        # stillness detection
        gyro, acc = x[:, :3], x[:, 3:]
        dev_w = np.linalg.norm(gyro - st.bg, axis=1)
        dev_a = np.abs(np.linalg.norm(acc - st.ba, axis=1) - self.g)
        nwin = max(1, int(round(0.5 / max(float(np.median(dts)), 1e-4))))
        ker = np.ones(nwin) / nwin
        dev_w = np.convolve(dev_w, ker, "same")
        dev_a = np.convolve(dev_a, ker, "same")
        moving = (dev_w > self.cfg.still_gyro_rad_s) | (dev_a > self.cfg.still_accel_m_s2)
        if not np.any(moving):
            self._static_time(st, gap_s)
            notes.append("no motion detected since the previous scan")
            return t_from
        margin = int(self.cfg.still_margin_s * 1e9)
        i_mv = np.flatnonzero(moving)
        t0 = max(int(t[i_mv[0]]) - margin, int(t[0]))
        t1 = min(int(t[i_mv[-1]]) + margin, int(t[-1]))
        k0, k1 = int(np.searchsorted(t, t0)), int(np.searchsorted(t, t1, "right"))
        seg_dt = dts[k0:k1 - 1] if k1 - 1 > k0 else np.zeros(0)
        if len(seg_dt) and seg_dt.max() > self.cfg.imu_max_gap_s:
            self._unknown_motion(st, gap_s)
            notes.append(f"IMU gap of {seg_dt.max():.1f} s during the carry: motion unknown")
            return t1
        self._static_time(st, (t0 - t_from) * 1e-9)
        self._strapdown(st, gyro[k0:k1], acc[k0:k1], seg_dt)
        sources.append("imu")
        return t1

    def _strapdown(self, st: _State, gyro: np.ndarray, acc: np.ndarray, dts: np.ndarray) -> None:
        n = len(dts)
        if n == 0:
            return
        g_vec = np.array([0.0, 0.0, self.g])
        w_hat = (gyro[:n] - st.bg) / (1.0 + st.sf)
        f_hat = acc[:n] - st.ba
        w_ie_p = self._w_ie_project(st)
        # pass 1 without earth rate to get the attitude history, pass 2 with it
        R_hist = None
        for _pass in range(2):
            w_rel = w_hat.copy()
            if R_hist is not None:
                w_rel -= np.einsum("nji,j->ni", R_hist[:-1], w_ie_p)
            R_hist = np.empty((n + 1, 3, 3))
            R_hist[0] = st.R
            R_hist[1:] = st.R @ _cumprod_rot(_exp_batch(w_rel * dts[:, None]))
        Rm = np.einsum("nij,njk->nik", R_hist[:-1], _exp_batch(w_rel * dts[:, None] * 0.5))
        a = np.einsum("nij,nj->ni", Rm, f_hat) - g_vec
        dv = a * dts[:, None]
        v = st.v + np.vstack([np.zeros(3), np.cumsum(dv, axis=0)])
        dp = v[:-1] * dts[:, None] + 0.5 * a * dts[:, None] ** 2
        st.p = st.p + dp.sum(axis=0)
        st.v = v[-1]
        st.R = R_hist[-1]
        # covariance in blocks of ~0.1 s: the blocks' means of the error dynamics (one vectorised pass),
        # their transition matrices and process noise composed into one (Phi, Q) of the whole carry
        # (Phi_k ... Phi_1 and sum Phi.. Q_k Phi..^T: the same P as predicting block by block, since
        # no block couples the states that are masked while uninitialised)
        Rf = np.einsum("nij,nj->ni", Rm, f_hat)
        block = max(1, int(round(0.1 / max(np.median(dts), 1e-4))))
        b0 = np.arange(0, n, block)
        Dt = np.add.reduceat(dts, b0)
        ok = Dt > 0
        Dts = np.where(ok, Dt, 1.0)
        A = skew_batch(np.add.reduceat(dts[:, None] * Rf, b0)) / Dts[:, None, None]
        B = np.add.reduceat(dts[:, None, None] * Rm, b0) / Dts[:, None, None]
        C = np.add.reduceat(dts[:, None, None] * Rm * w_hat[:, None, :], b0) / Dts[:, None, None]  # mean R diag(w)
        A, B, C, Dt = A[ok], B[ok], C[ok], Dt[ok]
        nb = len(Dt)
        if nb == 0:
            return
        F = np.zeros((nb, N_STATES, N_STATES))
        F[:, IP, IV] = np.eye(3)
        F[:, IV, ITH] = -A
        F[:, IV, IBA] = -B
        F[:, ITH, IBG] = -B
        F[:, ITH, ISF] = -C
        F[:, ITH, ITH] = -skew(w_ie_p)
        F[:, ITH, IPSI] = skew(Z) @ w_ie_p
        M = F * Dt[:, None, None]
        Phi = np.eye(N_STATES) + M + 0.5 * (M @ M)
        I3 = np.eye(3)
        Q = np.zeros((nb, N_STATES, N_STATES))
        Q[:, IP, IP] = I3 * (self.q_a * Dt ** 3 / 3.0)[:, None, None]
        Q[:, IP, IV] = Q[:, IV, IP] = I3 * (self.q_a * Dt ** 2 / 2.0)[:, None, None]
        Q[:, IV, IV] = I3 * (self.q_a * Dt)[:, None, None]
        Q[:, ITH, ITH] = I3 * (self.q_g * Dt)[:, None, None]
        Q[:, IBG, IBG] = I3 * (self.q_bg * Dt)[:, None, None]
        Q[:, IBA, IBA] = I3 * (self.q_ba * Dt)[:, None, None]
        if st.hb_init:
            Q[:, IHB, IHB] = self.q_hb * Dt
        Phi_c, Q_c = Phi[0], Q[0]
        for k in range(1, nb):
            Phi_c = Phi[k] @ Phi_c
            Q_c = Phi[k] @ Q_c @ Phi[k].T + Q[k]
        self._predict(st, Phi_c, Q_c)

    # ------------------------------------------------------------------ still window
    def _still_window(self, st: _State, t0: int, t1: int, notes, sources, first: bool) -> None:
        c = self.cfg
        t, x = self._imu.window(t0, t1)
        if len(t) < 2 or (t[-1] - t[0]) * 1e-9 < c.still_min_s:
            if len(t) == 0:
                notes.append("no IMU: roll and pitch not measured")
            else:
                notes.append("IMU still window too short: roll and pitch not measured")
            return
        gyro, acc = x[:, :3], x[:, 3:]
        dev_w = np.linalg.norm(gyro - st.bg, axis=1)
        if np.percentile(dev_w, 95) > 5.0 * c.still_gyro_rad_s:
            notes.append("scanner not still during the scan: levelling skipped")
            return
        T = (t[-1] - t[0]) * 1e-9
        f_mean = acc.mean(axis=0)
        w_mean = gyro.mean(axis=0)
        if first or st.P[6, 6] > (1.0 * DEG) ** 2 or st.P[7, 7] > (1.0 * DEG) ** 2:
            # coarse levelling (keeps the heading): rotate the nominal so that it explains f_mean
            f_w = st.R @ (f_mean - st.ba)
            axis = np.cross(f_w / np.linalg.norm(f_w), Z)
            sa = np.linalg.norm(axis)
            if sa > 1e-12:
                ang = math.asin(min(1.0, sa))
                st.R = exp_so3(axis / sa * ang) @ st.R
            if first and not st.enu:   # yaw of the first scan is 0 by definition of the project frame
                st.R = _Rz(-_yaw_of(st.R)) @ st.R
        # zero velocity
        H = np.zeros((3, N_STATES))
        H[:, IV] = np.eye(3)
        self._update(st, -st.v, H, np.eye(3) * c.zupt_sigma_m_s ** 2)
        # specific force: f = R^T g z + ba
        g_p = self.g * Z
        H = np.zeros((3, N_STATES))
        H[:, ITH] = st.R.T @ skew(g_p)
        H[:, IBA] = np.eye(3)
        y = f_mean - (st.R.T @ g_p + st.ba)
        Rm = np.eye(3) * (self.q_a / T + c.static_accel_floor_m_s2 ** 2)
        self._update(st, y, H, Rm)
        # angular rate: w = bg + (1+sf) R^T w_ie
        w_ie_p = self._w_ie_project(st)
        H = np.zeros((3, N_STATES))
        H[:, IBG] = np.eye(3)
        H[:, ITH] = st.R.T @ skew(w_ie_p)
        H[:, IPSI] = -st.R.T @ skew(Z) @ w_ie_p
        y = w_mean - (st.bg + (1.0 + st.sf) * (st.R.T @ w_ie_p))
        Rm = np.eye(3) * (self.q_g / T + c.static_gyro_floor_rad_s ** 2)
        self._update(st, y, H, Rm)
        # the whole window elapsed at rest
        self._static_time(st, T)
        sources.append("accelerometer")

    # ------------------------------------------------------------------ compass
    def _compass(self, st: _State, t0: int, t1: int, notes, sources) -> None:
        c = self.cfg
        t, m = self._mag.window(t0, t1)
        if len(t) == 0:
            return
        m_mean = m.mean(axis=0)
        mag = float(np.linalg.norm(m_mean))
        if mag < 1e-9:
            notes.append("compass rejected: zero mean field")
            return
        ref = self.site_ref.mag_total_T
        if abs(mag - ref) > c.mag_magnitude_gate_T:
            notes.append(f"compass rejected: field magnitude {mag * 1e6:.1f} uT vs {ref * 1e6:.1f} expected")
            return
        tilt_known = st.P[6, 6] < (1.0 * DEG) ** 2 and st.P[7, 7] < (1.0 * DEG) ** 2
        m_p = st.R @ (m_mean / mag)
        dip = math.degrees(math.atan2(-m_p[2], math.hypot(m_p[0], m_p[1])))
        if tilt_known and abs(dip - self.site_ref.mag_dip_deg) > c.mag_dip_gate_deg:
            notes.append(f"compass rejected: dip {dip:.1f} deg vs {self.site_ref.mag_dip_deg:.1f} expected")
            return
        # heading of the horizontal field in the project frame (azimuth, clockwise from +y)
        az_p = math.atan2(m_p[0], m_p[1])
        dec = self.site_ref.mag_declination_deg * DEG
        if not st.psi_init:
            st.psi = float(az_p - dec)
            st.psi_init = True
        else:
            # large heading uncertainty of the scanner (no gyro): move the linearisation point
            var_yaw = st.P[8, 8]
            pred = st.psi + dec
            innov = (az_p - pred + math.pi) % (2 * math.pi) - math.pi
            if var_yaw > (20 * DEG) ** 2 and var_yaw > st.P[IPSI, IPSI]:
                st.R = _Rz(innov) @ st.R
        b_p = _Rz(-st.psi) @ self.B_enu
        h = st.R.T @ b_p
        H = np.zeros((3, N_STATES))
        H[:, ITH] = st.R.T @ skew(b_p)
        H[:, IPSI] = -st.R.T @ skew(Z) @ b_p
        sig = c.compass_heading_sigma_deg * DEG * math.cos(self.site_ref.mag_dip_deg * DEG)
        Rm = np.eye(3) * sig ** 2
        y = m_mean / mag - h
        nis = self._nis(st, y, H, Rm)
        if nis > chi2.ppf(c.mag_gate_prob, 2):
            hp = st.R @ h
            yaw_off = math.degrees((math.atan2(m_p[0], m_p[1]) - math.atan2(hp[0], hp[1]) + math.pi)
                                   % (2 * math.pi) - math.pi)
            notes.append(f"compass rejected: heading {yaw_off:+.1f} deg off the prediction (NIS {nis:.0f})")
            return
        self._update(st, y, H, Rm)
        sources.append("compass")

    # ------------------------------------------------------------------ GNSS
    def _gnss_update(self, st: _State, t0: int, t1: int, notes, sources):
        """Returns the setup's averaged fix (ENU, 3x3 covariance) when the filter used it, else None."""
        c = self.cfg
        t, x = self._gnss.window(t0, t1)
        if len(t) == 0:
            return None
        status = x[:, 12].astype(int)
        best = status.max()
        sel = status == best
        ref = (self.site_ref.lat_deg, self.site_ref.lon_deg, self.site_ref.h_m)
        enu = geodesy.llh_to_enu(x[sel, :3], ref)
        covs = x[sel, 3:12].reshape(-1, 3, 3)
        z = enu.mean(axis=0)
        Cz = covs.mean(axis=0)
        if not np.all(np.isfinite(Cz)) or np.min(np.linalg.eigvalsh(0.5 * (Cz + Cz.T))) <= 0:
            Cz = np.diag(np.asarray(c.gnss_default_sigma_m, float) ** 2)
            notes.append("GNSS without covariance: default sigma used")
        Cz = 0.5 * (Cz + Cz.T)
        name = "gnss_rtk" if best >= GNSS_GBAS_FIX else "gnss"
        Rz = _Rz(st.psi)
        levelled = st.P[6, 6] < (1.0 * DEG) ** 2 and st.P[7, 7] < (1.0 * DEG) ** 2
        h_known = st.psi_init and (levelled or st.enu) and st.P[IPSI, IPSI] < (c.gnss_heading_gate_deg * DEG) ** 2
        rows = np.arange(3) if h_known else np.array([2])
        if not h_known:
            notes.append("GNSS horizontal not used: project heading unknown (no compass / not levelled)")
        if not st.p_init:
            # ENU project frame, position unknown so far (first scan): the fix is the position
            st.p = z.copy()
            st.P[IP, :] = 0.0
            st.P[:, IP] = 0.0
            st.P[IP, IP] = Cz
            if st.X is not None:
                st.X[IP, :] = 0.0
            st.p_init = True
            sources.append(name)
            return z, Cz
        if not st.o_init:
            J = np.zeros((3, N_STATES))
            J[:, IP] = -Rz
            J[:, IPSI] = -skew(Z) @ Rz @ st.p
            st.o = z - Rz @ st.p
            st.o_init = True
            if not h_known:   # the horizontal origin is unknown as long as the heading is
                Cz = Cz.copy()
                Cz[:2, :2] += np.eye(2) * c.undetermined_var_m2
            self._augment(st, IO, st.o, J, Cz)
            sources.append(name)
            return z, Cz
        H = np.zeros((3, N_STATES))
        H[:, IO] = np.eye(3)
        H[:, IP] = Rz
        H[:, IPSI] = skew(Z) @ Rz @ st.p
        y = z - (st.o + Rz @ st.p)
        H, y, Rm = H[rows], y[rows], Cz[np.ix_(rows, rows)]
        nis = self._nis(st, y, H, Rm)
        if nis > chi2.ppf(c.gnss_gate_prob, len(rows)):
            notes.append(f"GNSS rejected: {np.linalg.norm(y):.2f} m off the prediction (NIS {nis:.0f})")
            return None
        self._update(st, y, H, Rm)
        sources.append(name)
        return z, Cz

    # ------------------------------------------------------------------ barometer
    def _baro_update(self, st: _State, t0: int, t1: int, notes, sources) -> None:
        c = self.cfg
        t, x = self._baro.window(t0, t1)
        if len(t) == 0:
            return
        p0 = self.site_ref.sea_level_pa
        pa = float(x[:, 0].mean())
        h = float(geodesy.height_from_pressure(pa, p0))
        var_pa = x[:, 1]
        dhdp = float(geodesy.dheight_dpressure(pa, p0))
        var_h = (float(var_pa.mean()) * dhdp ** 2 / len(t) if np.all(var_pa > 0) else 1.0) + c.baro_floor_m ** 2
        if not st.hb_init:
            J = np.zeros((1, N_STATES))
            J[0, 2] = -1.0
            st.hb = h - st.p[2]
            st.hb_init = True
            self._augment(st, [IHB], st.hb, J, np.array([[var_h]]))
            return
        H = np.zeros((1, N_STATES))
        H[0, 2] = 1.0
        H[0, IHB] = 1.0
        y = np.array([h - (st.hb + st.p[2])])
        Rm = np.array([[var_h]])
        if self._nis(st, y, H, Rm) > chi2.ppf(0.999, 1):
            notes.append(f"barometer rejected: {y[0]:+.1f} m off the prediction")
            return
        self._update(st, y, H, Rm)
        sources.append("barometer")

    # ------------------------------------------------------------------ output
    def _make_prior(self, rec: _ScanRecord, st: _State, sources, notes) -> Prior:
        C = st.P[np.ix_(POSE_IDX, POSE_IDX)].copy()
        det = self._mark_undetermined(C)
        T = make_T(st.R, st.p)
        rel_to, T_rel, C_rel = self._relative(st, T)
        return Prior(index=rec.index, stamp_ns=rec.start_ns, T_project_scan=T, covariance=C,
                     sources=list(dict.fromkeys(sources)), notes=list(notes), determined=det,
                     frame="enu" if st.enu else "first_scan",
                     roll_pitch_measured="accelerometer" in sources or "manual" in sources,
                     relative_to=rel_to, T_relative=T_rel, relative_cov=C_rel)

    def _mark_undetermined(self, C: np.ndarray) -> np.ndarray:
        """Components of the 6x6 pose covariance ``C`` whose sigma is not below the determined thresholds
        get the undetermined variance and no correlations (in place); returns the determined mask."""
        c = self.cfg
        sig = np.sqrt(np.maximum(np.diag(C), 0.0))
        det = np.r_[sig[:3] < c.determined_sigma_m, sig[3:] < c.determined_sigma_deg * DEG]
        for k in np.flatnonzero(~det):
            C[k, :] = 0.0
            C[:, k] = 0.0
            C[k, k] = c.undetermined_var_m2 if k < 3 else c.undetermined_var_rad2
        return det

    def _relative(self, st: _State, T: np.ndarray):
        """The prior relative to the cloned predecessor p: T_p_b = inv(T_p) T_b and the covariance of its
        error in p's axes, from the joint covariance of the two pose errors (e_b, e_p; project axes,
        left perturbation, translation additive):  delta = R_p^T (e_b - K e_p), K = [[I, -[t_b - t_p]x],
        [0, I]] (p's rotation error moves b by the lever arm), so C = R_p^T (C_bb + K C_pp K^T - X K^T -
        K X^T) R_p with X = cov(e_b, e_p).  Pure carry (IMU only): the carry's noise alone; a setup whose
        absolute sensors (compass, GNSS, barometer) moved the prior independently of p: p's uncertainty
        enters in those directions - never more than C_bb + K C_pp K^T (uncorrelated) allows.  Components
        above the determined thresholds get the undetermined variance, as in the absolute prior."""
        if st.X is None or st.clone is None:
            return None, None, None
        k, Tp, Cpp = st.clone
        Cbb = st.P[np.ix_(POSE_IDX, POSE_IDX)]
        Xb = st.X[POSE_IDX, :]
        K = np.eye(6)
        K[:3, 3:] = -skew(T[:3, 3] - Tp[:3, 3])
        C = rotate_cov(Cbb + K @ Cpp @ K.T - Xb @ K.T - K @ Xb.T, Tp[:3, :3].T)
        C = 0.5 * (C + C.T)
        w, V = np.linalg.eigh(C)
        C = (V * np.maximum(w, 0.0)) @ V.T
        self._mark_undetermined(C)
        T_rel = np.linalg.inv(Tp) @ T
        return int(k), T_rel, C
