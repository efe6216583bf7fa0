"""The sensor samples the filter keeps: one time-ordered buffer per sensor (IMU, magnetometer, GNSS,
barometer), and the acceptance of each sample (finite, plausible, in time order: a sample delivered late,
up to ``reorder_window_s`` behind the newest, is put in order; older ones are rejected).  A rejected sample
is counted; the first rejection of each kind becomes a note of the next prior."""

from __future__ import annotations

import numpy as np

from tls_registration.core.sensors import GNSS_NO_FIX, SensorLog

from .config import PrealignmentConfig


class SampleBuffer:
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

    def insert(self, t: np.ndarray, v: np.ndarray) -> None:
        """Late samples (older than the newest): put in time order."""
        self._flush()
        t = np.asarray(t, np.int64)
        v = np.asarray(v, float).reshape(-1, self.width)
        tt = np.concatenate([self._t, t])
        order = np.argsort(tt, kind="stable")
        self._t, self._v = tt[order], np.vstack([self._v, v])[order]

    def has(self, t: int) -> bool:
        """A sample with exactly this stamp is buffered."""
        tt, _ = self.arrays()
        k = int(np.searchsorted(tt, int(t)))
        return k < len(tt) and int(tt[k]) == int(t)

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


class SensorInputs:
    """The four sample buffers (``imu``: gyro + accel, ``mag``, ``gnss``: llh(3), cov(9), status(1),
    ``baro``: pressure and its variance) and the acceptance of new samples; ``notes`` is the list the
    rejections are noted in (the prealigner's pending notes)."""

    def __init__(self, config: PrealignmentConfig, notes: list[str]):
        self.cfg = config
        self.imu = SampleBuffer(6)
        self.mag = SampleBuffer(3)
        self.gnss = SampleBuffer(13)  # llh(3), cov(9), status(1)
        self.baro = SampleBuffer(2)
        self._notes = notes
        self._reject_counts: dict[str, int] = {}

    def buffers(self) -> tuple[SampleBuffer, ...]:
        """All four buffers (imu, mag, gnss, baro)."""
        return self.imu, self.mag, self.gnss, self.baro

    def _reject(self, what: str, why: str) -> None:
        key = f"{what}: {why}"
        n = self._reject_counts.get(key, 0)
        self._reject_counts[key] = n + 1
        if n == 0:
            self._notes.append(f"{what} sample rejected: {why}")

    def _put(self, buf: SampleBuffer, t_ns, v, what: str) -> None:
        """A sample later than the newest is appended; one up to ``reorder_window_s`` older than the
        newest (a driver that delivers out of order) is put in time order; older ones and repeated
        stamps are rejected."""
        last = buf.last_t
        t = int(t_ns)
        if last is None or t > last:
            buf.add(t, v)
        elif t < last and last - t <= self.cfg.reorder_window_s * 1e9 and not buf.has(t):
            buf.insert(np.array([t]), np.asarray(v, float)[None, :])
        else:
            self._reject(what, "time not increasing")

    def add_imu(self, t_ns: int, gyro, accel) -> None:
        """One IMU sample: angular rate (rad/s) and specific force incl. gravity (m/s^2), scanner frame."""
        g, a = np.asarray(gyro, float), np.asarray(accel, float)
        if g.shape != (3,) or a.shape != (3,) or not (np.all(np.isfinite(g)) and np.all(np.isfinite(a))):
            self._reject("imu", "not finite")
            return
        if np.linalg.norm(a) < 1e-6:
            self._reject("imu", "zero specific force")
            return
        self._put(self.imu, t_ns, np.r_[g, a], "imu")

    def add_mag(self, t_ns: int, field_T) -> None:
        """One magnetometer sample (tesla, scanner frame)."""
        m = np.asarray(field_T, float)
        if m.shape != (3,) or not np.all(np.isfinite(m)):
            self._reject("magnetometer", "not finite")
            return
        if np.linalg.norm(m) < 1e-9:
            self._reject("magnetometer", "zero field")
            return
        self._put(self.mag, t_ns, m, "magnetometer")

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
        self._put(self.gnss, t_ns, np.r_[llh, cov.ravel(), float(status)], "gnss")

    def add_pressure(self, t_ns: int, pa: float, var: float = 0.0) -> None:
        """One static pressure sample (Pa) and its variance (Pa^2, 0 = unknown)."""
        if not (np.isfinite(pa) and 1e4 < pa < 2e5):
            self._reject("barometer", "pressure not finite / implausible")
            return
        var = float(var) if np.isfinite(var) and var > 0 else 0.0
        self._put(self.baro, t_ns, np.array([float(pa), var]), "barometer")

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
            ok &= self._increasing(log.imu_t, self.imu, "imu")
            self._extend(self.imu, log.imu_t[ok], np.hstack([log.imu_gyro, log.imu_accel])[ok])
        if len(log.mag_t):
            ok = clean(log.mag_t, log.mag_field) & (np.linalg.norm(log.mag_field, axis=1) > 1e-9)
            if not np.all(ok):
                self._reject("magnetometer", "not finite or zero field")
            ok &= self._increasing(log.mag_t, self.mag, "magnetometer")
            self._extend(self.mag, log.mag_t[ok], log.mag_field[ok])
        for k in range(len(log.gnss_t)):
            self.add_gnss(log.gnss_t[k], log.gnss_llh[k], log.gnss_cov[k], log.gnss_status[k])
        if len(log.pressure_t):
            pa = np.asarray(log.pressure_pa, float)
            var = np.asarray(log.pressure_var, float) if len(log.pressure_var) else np.zeros(len(pa))
            var = np.where(np.isfinite(var) & (var > 0), var, 0.0)
            ok = np.isfinite(pa) & (pa > 1e4) & (pa < 2e5)
            if not np.all(ok):
                self._reject("barometer", "pressure not finite / implausible")
            ok &= self._increasing(log.pressure_t, self.baro, "barometer")
            self._extend(self.baro, log.pressure_t[ok], np.c_[pa, var][ok])

    def _increasing(self, t: np.ndarray, buf: SampleBuffer, what: str) -> np.ndarray:
        """Which samples of a batch (in delivery order) to keep: those later than everything delivered
        before them, and late ones up to ``reorder_window_s`` behind (put in order by :meth:`_extend`);
        not repeated stamps."""
        last = buf.last_t if buf.last_t is not None else np.iinfo(np.int64).min
        t = np.asarray(t, np.int64)
        if not len(t):
            return np.zeros(0, bool)
        prev_max = np.maximum.accumulate(np.r_[last, t[:-1]])
        late = prev_max - t
        ok = (t > prev_max) | ((late > 0) & (late <= self.cfg.reorder_window_s * 1e9))
        srt = np.sort(t[ok])
        if len(srt) > 1 and np.any(np.diff(srt) == 0):
            # a repeated stamp: only its first delivery
            _, first = np.unique(t, return_index=True)
            keep_first = np.zeros(len(t), bool)
            keep_first[first] = True
            ok &= keep_first
        if buf.last_t is not None:
            ok &= ~np.isin(t, buf.window(int(t.min()), int(buf.last_t))[0])
        if not np.all(ok):
            self._reject(what, "time not increasing")
        return ok

    @staticmethod
    def _extend(buf: SampleBuffer, t: np.ndarray, v: np.ndarray) -> None:
        """Append a batch, in time order (late samples of it, or older than the buffer's newest, inserted)."""
        t = np.asarray(t, np.int64)
        if not len(t):
            return
        last = buf.last_t
        if np.all(np.diff(t) > 0) and (last is None or t[0] > last):
            buf.extend(t, v)
        else:
            buf.insert(t, v)
