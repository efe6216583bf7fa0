"""Decoded sensor messages into the prealignment filter: one place for the offline command and the
prealignment node."""

from __future__ import annotations

import numpy as np

from ..core import prealignment
from ..core.sample_checks import SampleCheck, check_gnss, check_imu, check_mag, check_pressure
from ..core.scan import scan_index
from ..core.sensors import StillnessTracker
from ..io import messages as M


class SensorFeed:
    """Decoded sensor messages (``/scanner/imu``, ``mag``, ``gnss``, ``pressure``) into the prealignment
    filter, and the IMU into the stillness tracker that finds the end of each scan's still window: one
    place for the offline command and the prealignment node.

    Every sample is checked first (core/sample_checks.py): a non-finite or impossible one is rejected,
    counted in ``checks`` (per topic, with the first reason) and never reaches the filter.

    A scan's prior is a function of the sensor data, not of when its message came in: the offline command
    and the prealignment node both take it once :meth:`ready` (the IMU shows where the scan's still window
    ends, and the other sensor streams have reached that end), or at the end of the data (offline) / after
    a bounded wait (the node), from the samples there are then."""

    #: a stream whose newest sample is older than this before a window's end is not waited for (it stopped)
    STALE_NS = 30 * 10**9

    TOPICS = {"imu": "/scanner/imu", "mag": "/scanner/mag", "gnss": "/scanner/gnss", "pressure": "/scanner/pressure"}

    def __init__(self, prealigner: prealignment.Prealigner):
        self.prealigner = prealigner
        self.stillness = StillnessTracker()
        self.checks = SampleCheck()
        self.newest: dict[str, int] = {}  # kind -> the newest sample stamp that came in (accepted or not)
        self.scan_starts: list[int] = []  # the start stamps of the scans that came in, sorted

    def reject(self, kind: str, stamp_ns: int, reason: str) -> None:
        self.checks.reject(self.TOPICS.get(kind, kind), stamp_ns, reason)

    def feed(self, kind: str, msg) -> bool:
        """One decoded sample into the filter; False (and counted) when it was rejected."""
        t = M.stamp_ns(msg.header)
        if kind in self.TOPICS:
            self.newest[kind] = max(t, self.newest.get(kind, t))
        if kind == "imu":
            a, g = msg.linear_acceleration, msg.angular_velocity
            gyro, acc = np.array([g.x, g.y, g.z], float), np.array([a.x, a.y, a.z], float)
            why = check_imu(gyro, acc)
            if why is None:
                self.prealigner.add_imu(t, gyro, acc)
                self.stillness.add(t, gyro, acc)
        elif kind == "mag":
            b = msg.magnetic_field
            field_T = np.array([b.x, b.y, b.z], float)
            why = check_mag(field_T)
            if why is None:
                self.prealigner.add_mag(t, field_T)
        elif kind == "gnss":
            llh = np.array([msg.latitude, msg.longitude, msg.altitude], float)
            cov = np.asarray(msg.position_covariance, float).reshape(3, 3)
            why = check_gnss(llh, cov)
            if why is None:
                self.prealigner.add_gnss(t, llh, cov, int(msg.status.status))
        elif kind == "pressure":
            pa, var = float(msg.fluid_pressure), float(msg.variance)
            why = check_pressure(pa, var)
            if why is None:
                self.prealigner.add_pressure(t, pa, var)
        else:
            return False
        if why is not None:
            self.reject(kind, t, why)
            return False
        return True

    def manual(self, msg) -> None:
        """/tls/manual_prealignment (PoseWithCovarianceStamped, frame id = scan id): overrides the prior
        of that scan with its own sigma. Raises ValueError (naming the field and the valid range) for a
        frame id that is no scan id, a non-finite pose or covariance, or a quaternion that is not of
        unit length (within 1 %). Returns (scan index, T_project_scan, 6x6 covariance: the message's
        variances, as the filter takes them)."""
        try:
            index = scan_index(msg.header.frame_id)
        except ValueError:
            raise ValueError(f"manual prealignment needs frame_id = scan id, got {msg.header.frame_id!r}") from None
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        q = np.array([o.x, o.y, o.z, o.w], float)
        t = np.array([p.x, p.y, p.z], float)
        C = np.asarray(msg.pose.covariance, float).reshape(6, 6)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t)) and np.all(np.isfinite(C))):
            raise ValueError(
                f"manual prealignment of {msg.header.frame_id}: non-finite position, orientation or covariance"
            )
        if np.linalg.norm(q) < 1e-9:
            raise ValueError(f"manual prealignment of {msg.header.frame_id}: a zero or non-finite quaternion")
        if abs(np.linalg.norm(q) - 1.0) > 0.01:
            raise ValueError(
                f"manual prealignment of {msg.header.frame_id}: orientation quaternion {q.round(6).tolist()} has "
                f"length {np.linalg.norm(q):.6g} (must be 1 within 0.01)"
            )
        sd = np.sqrt(np.maximum(np.diag(C), 0.0))
        T = M.pose_to_T(msg.pose.pose)
        self.prealigner.set_manual_prior(index, T, sd[:3].tolist(), np.degrees(sd[3:]).tolist())
        return index, T, np.diag(sd**2)

    def retry_prior(self, earlier, T: np.ndarray, C: np.ndarray):
        """The prior of a scan the crew placed by hand after its first registration (a manual prealignment
        for a scan whose prior was already made): core.prealignment.manual_retry_prior."""
        return prealignment.manual_retry_prior(self.prealigner.cfg, earlier, T, C)

    def note_scan(self, stamp_ns: int) -> None:
        """A scan (start ``stamp_ns``) came in: the still window of the scan before it ends before it."""
        stamp_ns = int(stamp_ns)
        if stamp_ns not in self.scan_starts:
            self.scan_starts.append(stamp_ns)
            self.scan_starts.sort()

    def _next_start(self, stamp_ns: int) -> int | None:
        later = [s for s in self.scan_starts if s > stamp_ns]
        return min(later) if later else None

    def ready(self, stamp_ns: int) -> bool:
        """Whether the data determine the prior of the scan that started at ``stamp_ns``: the end of its
        still window is known (core/sensors.py ``StillnessTracker.window_end``: the IMU shows the motion
        after the scan, or reached the next scan's start) and every other stream that is still coming in
        has a sample at or after that end. Without any IMU sample there is nothing to wait for."""
        if "imu" not in self.newest:
            return True
        end = self.stillness.window_end(int(stamp_ns), self._next_start(int(stamp_ns)))
        if end is None:
            return False
        return all(t >= end or t < end - self.STALE_NS for k, t in self.newest.items() if k != "imu")

    def prior(self, index: int, stamp_ns: int):
        """The prior of a finished scan: its still window ends where the IMU first moves after it (or at
        the next scan's start), once :meth:`ready`; before that (the end of the data, a wait given up) at
        the newest IMU sample."""
        end = self.stillness.still_end(int(stamp_ns), self._next_start(int(stamp_ns)))
        return self.prealigner.prior_for_scan(index, stamp_ns, end)
