"""The Prealigner: the prior pose of every new scan from the sensors, composed of the filter's steps.

Per scan (:meth:`Prealigner.prior_for_scan`), with all samples up to the scan's end added, the filter
state of its predecessor (the latest scan processed before it; the first scan starts the project frame)
is carried to the setup (:mod:`.carry`), levelled in the still window (:mod:`.levelling`), and updated
by the compass, GNSS and the barometer (:mod:`.compass`, :mod:`.gnss`, :mod:`.barometer`); the prior
is read from that state (:mod:`.prior`).  The predecessor's pose is cloned first, so the prior relative
to it comes out too.

A registered pose (:meth:`Prealigner.set_registered_pose`) is a measurement on the state of that scan
(:mod:`.feedback`); later scans are then re-processed from it (their sensor data is kept), so the next
prior is relative to the registered pose.  :meth:`Prealigner.set_manual_prior` replaces the pose (and
its covariance) of that scan.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tls_registration.core.sensors import SensorLog, SiteReference
from tls_registration.core.transforms import make_T, orthonormalize

from .barometer import baro_update
from .carry import carry
from .compass import compass_update
from .config import PrealignmentConfig
from .feedback import check_pose, inclination_variance, pose_measurement
from .gnss import gnss_update
from .inputs import SensorInputs
from .kalman import ErrorStateKalman
from .levelling import still_window
from .model import SensorModel
from .prior import Prior, make_prior
from .state import DEG, POSE_IDX, FilterState, Rz, initial_state, yaw_of

#: samples are kept for this many latest registered scans (a pose the block adjustment moves there
#: re-processes the scans from it with their own sensor data)
_KEEP_REGISTERED = 10


@dataclass
class _ScanRecord:
    """One scan as the prealigner keeps it: its acquisition times, its posterior state (None: to be
    (re-)processed), its prior, and the registered or manual pose given for it."""

    index: int
    start_ns: int
    end_ns: int
    state: FilterState | None = None  # posterior after this scan (incl. registration / manual)
    prior: Prior | None = None
    registered: tuple | None = None  # (T, cov)
    manual: tuple | None = None  # (T, cov)
    reset_notes: list = field(default_factory=list)  # the registered pose reset the filter (noted once)


class Prealigner:
    """Prior poses of scans from IMU, compass, GNSS and barometer (see the package docstring)."""

    def __init__(self, config: PrealignmentConfig | dict | None = None, site: SiteReference | None = None):
        if not isinstance(config, PrealignmentConfig):
            config = PrealignmentConfig.from_dict(config)
        self.cfg = config
        self.site = site
        self._site_known = site is not None
        if config.project_frame == "enu" and site is None:
            raise ValueError("prealignment.project_frame 'enu' needs a SiteReference (the site's lat/lon/height)")
        self._frame: str | None = None  # decided with the first scan ('first_scan' / 'enu')
        self.model = SensorModel.build(config, site)
        self.site_ref = self.model.site_ref
        self._scans: dict[int, _ScanRecord] = {}
        self._pending_notes: list[str] = []
        self.inputs = SensorInputs(config, self._pending_notes)
        self._kf = ErrorStateKalman()

    # ------------------------------------------------------------------ input
    def add_imu(self, t_ns: int, gyro, accel) -> None:
        """One IMU sample: angular rate (rad/s) and specific force incl. gravity (m/s^2), scanner frame."""
        self.inputs.add_imu(t_ns, gyro, accel)

    def add_mag(self, t_ns: int, field_T) -> None:
        """One magnetometer sample (tesla, scanner frame)."""
        self.inputs.add_mag(t_ns, field_T)

    def add_gnss(self, t_ns: int, llh, cov, status: int) -> None:
        """One GNSS fix: lat, lon (deg), ellipsoidal height (m), ENU covariance (3x3, m^2), NavSatStatus."""
        self.inputs.add_gnss(t_ns, llh, cov, status)

    def add_pressure(self, t_ns: int, pa: float, var: float = 0.0) -> None:
        """One static pressure sample (Pa) and its variance (Pa^2, 0 = unknown)."""
        self.inputs.add_pressure(t_ns, pa, var)

    def add_log(self, log: SensorLog) -> None:
        """All samples of a :class:`SensorLog` (bad samples are rejected individually)."""
        self.inputs.add_log(log)

    # ------------------------------------------------------------------ anchors
    def set_registered_pose(self, index: int, T_project_scan: np.ndarray, covariance: np.ndarray) -> None:
        """The registered pose of scan ``index``: later priors are relative to it.  It is a measurement of
        the pose less what this filter already knows of it: where the filter levelled the setup (a still
        window), the block adjustment took the prior's roll and pitch as the scan's inclination
        observation, so the information ``1 / var`` of that inclination is taken out of the adjusted
        pose's before it is measured (:func:`~.feedback.pose_measurement`); what is left is the pose as
        the registrations and the other scans give it (position and heading, and the tilt where the
        network determines it better than the setup's own levelling).  ``registered_tilt_feedback``:
        the whole adjusted pose.  See :mod:`.feedback` for why neither the whole pose nor position and
        heading alone."""
        T, C = check_pose(T_project_scan, covariance)
        if T is None:
            self._pending_notes.append(f"registered pose of scan {index} rejected: not finite")
            return
        T = orthonormalize(T)  # rounding off SO(3) would pass on to every later prior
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
        T, C = check_pose(T_project_scan, np.diag(np.r_[sx, sr] ** 2))
        if T is None:
            self._pending_notes.append(f"manual prior of scan {index} rejected: not finite")
            return
        rec = self._record(index)
        rec.manual = (T, C)
        if rec.state is not None:
            self._kf.pose_override(rec.state, T, C)
            rec.state.absolute = True
            rec.prior = make_prior(self.cfg, rec.index, rec.start_ns, rec.state, ["manual"], ["manual prealignment"])
            self._invalidate_after(rec)

    def _record(self, index: int) -> _ScanRecord:
        """The record of scan ``index``, created (without times yet) if its scan has not come in."""
        rec = self._scans.get(index)
        if rec is None:
            rec = _ScanRecord(index, -1, -1)
            self._scans[index] = rec
        return rec

    def _invalidate_after(self, rec: _ScanRecord) -> None:
        """The scans acquired after ``rec`` are to be re-processed (their states dropped)."""
        if rec.end_ns < 0:
            return
        for r in self._scans.values():
            if r.start_ns > rec.end_ns and r.state is not None:
                r.state = None

    def _trim(self) -> None:
        """Drop the samples no re-processing can need: before the end of the scan before the
        ``_KEEP_REGISTERED`` latest registered ones (less a second), and older than ``max_buffer_s``."""
        reg = sorted(r.end_ns for r in self._scans.values() if (r.registered or r.manual) and r.state is not None)
        keep_from = reg[-_KEEP_REGISTERED - 1] if len(reg) > _KEEP_REGISTERED else None
        last = max((r.end_ns for r in self._scans.values()), default=None)
        if last is not None:
            lim = last - int(self.cfg.max_buffer_s * 1e9)
            keep_from = lim if keep_from is None else max(keep_from - int(1e9), lim)
        if keep_from is not None:
            for b in self.inputs.buffers():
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
        todo = sorted(
            (r for r in self._scans.values() if r.state is None and r.start_ns >= 0), key=lambda r: r.start_ns
        )
        for r in todo:
            if r.start_ns > stamp_ns:
                continue
            self._process(r, notes if r is rec else [])
        self._trim()
        return rec.prior

    def _predecessor(self, rec: _ScanRecord) -> _ScanRecord | None:
        """The scan the filter carries ``rec``'s prior from: the latest processed one that ended before it."""
        prev = [
            r for r in self._scans.values() if r.state is not None and 0 <= r.end_ns <= rec.start_ns and r is not rec
        ]
        return max(prev, key=lambda r: r.end_ns) if prev else None

    def _process(self, rec: _ScanRecord, notes: list[str]) -> None:
        """The filter steps of one scan from its predecessor's state (or the first scan's): carry,
        levelling, compass, GNSS, barometer; its prior, then its registered pose as a measurement."""
        prev = self._predecessor(rec)
        sources: list[str] = []
        if prev is None:
            enu = self._enu_frame(rec)
            st = initial_state(self.cfg, rec.start_ns, enu)
            notes.append(
                "first scan: project frame = ENU of the site reference (position from GNSS, heading from the compass)"
                if enu
                else "first scan: defines the project frame (origin, levelled, heading)"
            )
            t_from = None
        else:
            st = prev.state.copy()
            st.carry_s, st.inflation = 0.0, 1.0
            t_from = prev.end_ns
            # clone the predecessor's pose: its error's cross-covariance with the state is tracked
            st.X = st.P[:, POSE_IDX].copy()
            st.clone = (prev.index, make_T(st.R, st.p), st.P[np.ix_(POSE_IDX, POSE_IDX)].copy())
        arrival = carry(self._kf, self.model, self.inputs.imu, st, t_from, rec.start_ns, rec.end_ns, notes, sources)
        if prev is None and st.enu:
            self._coarse_heading(st, arrival, rec.end_ns)
        elif prev is None:
            self._coarse_psi(st, arrival, rec.end_ns)
        still_window(self._kf, self.model, self.inputs.imu, st, arrival, rec.end_ns, notes, sources, first=prev is None)
        compass_update(self._kf, self.model, self.inputs.mag, st, arrival, rec.end_ns, notes, sources)
        gnss = gnss_update(self._kf, self.model, self.inputs.gnss, st, arrival, rec.end_ns, notes, sources)
        baro_update(self._kf, self.model, self.inputs.baro, st, arrival, rec.end_ns, notes, sources)
        st.t_ns = rec.end_ns
        prior_state = st.copy()
        if rec.manual is not None:
            self._kf.pose_override(prior_state, *rec.manual)
            prior_state.absolute = True
            sources.append("manual")
            notes.append("manual prealignment overrides the sensors")
        rec.prior = make_prior(self.cfg, rec.index, rec.start_ns, prior_state, sources, notes)
        if gnss is not None:
            rec.prior.gnss_enu, rec.prior.gnss_cov = gnss
        if rec.registered is not None:
            # where the filter levelled this setup, the adjustment's inclination observation of it is
            # this prior's tilt: its information is taken out of the adjusted pose; where it did not (no
            # still window) there is no such observation and the whole adjusted pose is measured
            incl = None
            if rec.prior.roll_pitch_measured and not self.cfg.registered_tilt_feedback:
                incl = inclination_variance(rec.prior.covariance)
            reset = pose_measurement(
                self._kf, prior_state, *rec.registered, incl_var=incl, reset_prob=self.cfg.registered_reset_prob
            )
            prior_state.absolute = False  # later priors carried from the registered pose: the project frame
            if reset and reset not in rec.reset_notes:
                rec.reset_notes.append(reset)
                self._pending_notes.append(f"scan {rec.index}: {reset}")
        rec.state = prior_state

    def _enu_frame(self, rec: _ScanRecord) -> bool:
        """Whether the project frame is the ENU frame of the SiteReference (decided once, at the first scan)."""
        if self._frame is None:
            mode = self.cfg.project_frame
            if mode == "auto":
                t, _ = self.inputs.gnss.window(rec.start_ns, rec.end_ns)
                mode = "enu" if self._site_known and len(t) else "first_scan"
            self._frame = mode
        return self._frame == "enu"

    def _coarse_psi(self, st: FilterState, t0: int, t1: int) -> None:
        """First scan, project frame 'first_scan': the nominal heading ``psi`` of the project frame from a
        throw-away levelling + compass pass, so that the still window's earth rate points the right way
        (within the compass's error, :meth:`SensorModel.w_ie_unknown`); ``psi`` itself stays unknown until
        the real compass update."""
        tmp = st.copy()
        used: list[str] = []
        still_window(self._kf, self.model, self.inputs.imu, tmp, t0, t1, [], used, first=True)
        compass_update(self._kf, self.model, self.inputs.mag, tmp, t0, t1, [], used)
        if "compass" in used:
            st.psi, st.psi_coarse = tmp.psi, True

    def _coarse_heading(self, st: FilterState, t0: int, t1: int) -> None:
        """ENU frame, first scan: the nominal yaw from a throw-away levelling + compass pass, so that the
        filter is linearised near the true heading (with a wrong nominal yaw the earth rate would be mispredicted
        by up to twice its horizontal part, and that error would end up in the gyro bias and the tilt).
        Only the linearisation point moves; the yaw variance stays 'unknown' until the real compass update."""
        tmp = st.copy()
        used: list[str] = []
        still_window(self._kf, self.model, self.inputs.imu, tmp, t0, t1, [], used, first=True)
        compass_update(self._kf, self.model, self.inputs.mag, tmp, t0, t1, [], used)
        if "compass" in used:
            st.R = Rz(yaw_of(tmp.R)) @ Rz(-yaw_of(st.R)) @ st.R
