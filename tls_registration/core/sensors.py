"""Sensor streams in plain arrays: the ROS-free form of the input topics.

All stamps are integer nanoseconds. Frames follow REP 103/145: the IMU and magnetometer are in the
scanner frame; specific force includes gravity (a levelled scanner at rest reads about +9.81 m/s^2 on z).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# sensor_msgs/NavSatStatus status values
GNSS_NO_FIX, GNSS_FIX, GNSS_SBAS_FIX, GNSS_GBAS_FIX = -1, 0, 1, 2


def _empty(*shape):
    return np.zeros((0, *shape))


@dataclass
class SensorLog:
    """Time-ordered sensor samples. Any stream may be empty (that sensor is absent)."""

    imu_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    imu_gyro: np.ndarray = field(default_factory=lambda: _empty(3))  # rad/s, scanner frame
    imu_accel: np.ndarray = field(default_factory=lambda: _empty(3))  # m/s^2 specific force incl. gravity
    mag_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mag_field: np.ndarray = field(default_factory=lambda: _empty(3))  # tesla, scanner frame
    gnss_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    gnss_llh: np.ndarray = field(default_factory=lambda: _empty(3))  # lat deg, lon deg, ellipsoidal h m
    gnss_cov: np.ndarray = field(default_factory=lambda: _empty(3, 3))  # ENU covariance m^2 (NavSatFix order)
    gnss_status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # GNSS_* above
    pressure_t: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pressure_pa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pressure_var: np.ndarray = field(default_factory=lambda: np.zeros(0))  # Pa^2 (0 = unknown)


@dataclass
class SiteReference:
    """Where on Earth the site is: the origin of the local east-north-up frame and the local
    geomagnetic field (used by the compass and its disturbance test). Params section ``site``; the
    valid ranges are in the fields' metadata (core/config.py ``load_section``)."""

    lat_deg: float = field(default=49.99, metadata={"min": -90, "max": 90})
    lon_deg: float = field(default=8.27, metadata={"min": -180, "max": 180})
    h_m: float = 120.0
    mag_total_T: float = field(default=48.9e-6, metadata={"min": 0, "exclusive_min": True})
    mag_dip_deg: float = field(default=64.5, metadata={"min": -90, "max": 90})  # inclination, positive down
    mag_declination_deg: float = field(default=3.0, metadata={"min": -180, "max": 180})  # east of true north
    sea_level_pa: float = field(default=101325.0, metadata={"min": 0, "exclusive_min": True})
    #: the site's projected CRS ('EPSG:nnnn': UTM, a national grid, compound with a height system), or ''
    #: for none: poses.json then also gives every scan in it (core/georeference.py, through pyproj) and
    #: `export --crs site` uses it
    crs: str = ""


class StillnessTracker:
    """Finds the end of the still period in which a scan was taken, from the IMU stream.

    A scan message arrives when the scan is finished, but it carries only its start stamp. The
    scanner stands still from the start of the scan until the crew lifts it: the end of the scan's
    still window is the last IMU sample before the first moving one after the start. It is taken once the
    IMU shows that motion (:meth:`window_end`: a function of the data, not of when the scan message came
    in relative to the IMU samples), or the start of the next scan; at the end of the data, the newest
    sample (:meth:`still_end`). Moving = angular rate above ``gyro_thresh_rad_s`` or
    specific force off gravity by more than ``accel_thresh_m_s2``; since a lift starts gently, the
    window ends ``margin_s`` before the first moving sample (a second less of still data costs
    nothing, a second of motion in the still window spoils the levelling and the zero-velocity update).

    Motion must persist to count: a lift moves every sample for seconds, while the noise of a MEMS IMU
    standing still crosses the thresholds in single samples (a gyro whose noise peaks at 0.19 deg/s
    against 0.2). The first moving sample whose following ``persist_s`` holds at least ``persist_frac``
    moving samples (and at least two samples) starts the motion; an isolated spike does not. Taking a
    spike for the lift cut a 20 s still window to 0.7 s: the filter then integrated 19 s of standing
    still as a carry, and the next prior was 0.9 m off (interior_200, scan 35).
    """

    def __init__(
        self,
        gyro_thresh_rad_s: float = np.radians(0.2),
        accel_thresh_m_s2: float = 0.05,
        gravity: float = 9.80665,
        keep_s: float = 600.0,
        margin_s: float = 1.0,
        persist_s: float = 0.5,
        persist_frac: float = 0.5,
    ):
        self.g_th, self.a_th, self.g = gyro_thresh_rad_s, accel_thresh_m_s2, gravity
        self.margin_ns = int(margin_s * 1e9)
        self.persist_ns, self.persist_frac = int(persist_s * 1e9), float(persist_frac)
        self.keep_ns = int(keep_s * 1e9)
        self.t: list[int] = []
        self.moving: list[bool] = []

    def add(self, t_ns: int, gyro, accel) -> None:
        g, a = np.asarray(gyro, float), np.asarray(accel, float)
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(a))):
            return
        if self.t and t_ns <= self.t[-1]:
            return
        self.t.append(int(t_ns))
        self.moving.append(bool(np.linalg.norm(g) > self.g_th or abs(np.linalg.norm(a) - self.g) > self.a_th))
        if len(self.t) > 4096 and self.t[-1] - self.t[0] > 2 * self.keep_ns:
            cut = int(np.searchsorted(np.asarray(self.t), self.t[-1] - self.keep_ns))
            del self.t[:cut]
            del self.moving[:cut]

    def still_end(self, start_ns: int, next_start_ns: int | None = None) -> int | None:
        """End of the still window that contains ``start_ns`` from the samples seen so far (None without
        IMU data after it): :meth:`window_end` once the data determine it, else the newest sample (the
        scanner has not moved yet: the end of the data, or a wait that was given up). ``next_start_ns``:
        the start of the next scan, if known (the window ends before it)."""
        end = self.window_end(start_ns, next_start_ns, final=True)
        if end is not None:
            return end
        if not self.t or self.t[-1] < start_ns:
            return None
        return int(self.t[-1])

    def window_end(self, start_ns: int, next_start_ns: int | None = None, final: bool = False) -> int | None:
        """End of the still window that contains ``start_ns`` if the samples seen so far determine it,
        else None (wait for more): a function of the IMU stream alone, so that it does not depend on when
        the samples arrived (the graph's prealignment and the offline command compute the same window).

        Determined by a persistent motion onset after ``start_ns`` whose whole persistence span has been
        seen (the window ends ``margin_s`` before it), or - the scanner standing still through the start
        of the next scan (``next_start_ns``; two scans from one setup) - by samples reaching that start:
        the window then ends at the last sample before it. A candidate onset whose persistence span is not
        complete yet leaves the window undetermined (its verdict could change with the next samples);
        ``final`` (no more samples will come): it is judged on the samples there are."""
        if not self.t:
            return None
        t = np.asarray(self.t)
        mv = np.asarray(self.moving)
        k = int(np.searchsorted(t, start_ns))
        if k >= len(t):
            return None
        nxt = int(next_start_ns) if next_start_ns is not None and next_start_ns > start_ns else None
        # a short settle after the scan start may still shake: skip moving samples in the first 0.5 s
        cand = k + np.flatnonzero(mv[k:])
        cand = cand[t[cand] > start_ns + 500_000_000]
        if nxt is not None:
            cand = cand[t[cand] < nxt]
        for j in cand:
            if t[-1] < t[j] + self.persist_ns and not final:
                return None  # its persistence span is not all in yet
            if self._persists(t, mv, int(j)):
                return max(int(start_ns), int(t[j - 1]) - self.margin_ns) if j > k else int(start_ns)
        if nxt is not None and t[-1] >= nxt:
            return max(int(start_ns), int(t[np.searchsorted(t, nxt) - 1]))
        return None

    def _persists(self, t: np.ndarray, mv: np.ndarray, j: int) -> bool:
        """Whether the motion of moving sample ``j`` persists (see the class docstring)."""
        m = int(np.searchsorted(t, t[j] + self.persist_ns, side="right"))
        w = mv[j:m]
        return len(w) >= 2 and w.mean() >= self.persist_frac
