"""Decoded sensor messages into the prealignment filter: one place for the offline command and the
prealignment node."""

from __future__ import annotations

import numpy as np

from ..core import prealignment
from ..core.scan import scan_index
from ..core.sensors import StillnessTracker
from ..io import messages as M


class SensorFeed:
    """Decoded sensor messages (``/scanner/imu``, ``mag``, ``gnss``, ``pressure``) into the prealignment
    filter, and the IMU into the stillness tracker that finds the end of each scan's still window: one
    place for the offline command and the prealignment node."""

    def __init__(self, prealigner: prealignment.Prealigner):
        self.prealigner = prealigner
        self.stillness = StillnessTracker()

    def feed(self, kind: str, msg) -> None:
        t = M.stamp_ns(msg.header)
        if kind == "imu":
            a, g = msg.linear_acceleration, msg.angular_velocity
            gyro, acc = np.array([g.x, g.y, g.z]), np.array([a.x, a.y, a.z])
            self.prealigner.add_imu(t, gyro, acc)
            self.stillness.add(t, gyro, acc)
        elif kind == "mag":
            b = msg.magnetic_field
            self.prealigner.add_mag(t, np.array([b.x, b.y, b.z]))
        elif kind == "gnss":
            self.prealigner.add_gnss(
                t,
                np.array([msg.latitude, msg.longitude, msg.altitude]),
                np.asarray(msg.position_covariance, float).reshape(3, 3),
                int(msg.status.status),
            )
        elif kind == "pressure":
            self.prealigner.add_pressure(t, float(msg.fluid_pressure), float(msg.variance))

    def manual(self, msg) -> None:
        """/tls/manual_prealignment (PoseWithCovarianceStamped, frame id = scan id): overrides the prior
        of that scan with its own sigma. Raises ValueError for a frame id that is no scan id."""
        try:
            index = scan_index(msg.header.frame_id)
        except ValueError:
            raise ValueError(f"manual prealignment needs frame_id = scan id, got {msg.header.frame_id!r}") from None
        sd = np.sqrt(np.maximum(np.diag(np.asarray(msg.pose.covariance, float).reshape(6, 6)), 0.0))
        self.prealigner.set_manual_prior(
            index, M.pose_to_T(msg.pose.pose), sd[:3].tolist(), np.degrees(sd[3:]).tolist()
        )

    def prior(self, index: int, stamp_ns: int):
        """The prior of a finished scan (its still window ends where the IMU first moves after it)."""
        return self.prealigner.prior_for_scan(index, stamp_ns, self.stillness.still_end(stamp_ns))
