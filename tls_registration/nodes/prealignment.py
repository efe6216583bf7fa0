"""prealignment node: the Kalman-filter prior of every scan on /tls/prealignment (nav_msgs/Odometry,
frame ``project``, child = scan id, 6x6 covariance).

Subscribes the sensor topics, /tls/scans (which scans exist and their stamps), /tls/scan_poses
(registered poses: each prior is relative to where the previous scan really is) and
/tls/manual_prealignment (overrides, frame id = scan id). A prior waits for the registered pose of
the previous scan at most ``wait_for_previous_s`` (then it is published from dead reckoning).
Parameters: ``prealignment.*`` (see config/prealignment_defaults.yaml), ``wait_for_previous_s``.
"""
from __future__ import annotations

import time

import numpy as np

from ..core import prealignment
from ..core.scan import scan_id, status_record
from ..core.sensors import StillnessTracker
from ..io import messages as M
from .common import TlsNode, params_dict, qos_events, qos_sensor, run


class PrealignmentNode(TlsNode):
    def __init__(self):
        super().__init__("prealignment")
        p = params_dict(self)
        self.filter = prealignment.Prealigner(prealignment.PrealignmentConfig.from_dict(p.get("prealignment")))
        self.wait_s = float(p.get("wait_for_previous_s", 10.0))
        self.pending: dict[int, tuple[int, float]] = {}   # index -> (stamp_ns, arrival monotonic)
        self.seen: list[int] = []
        self.registered: set[int] = set()
        self.done: set[int] = set()
        self.stillness = StillnessTracker()
        self.pub = self.raw_publisher("prealignment")
        self.pub_status = self.raw_publisher("status")
        self.raw_subscription("imu", self.on_imu, qos=qos_sensor())
        self.raw_subscription("mag", self.on_mag, qos=qos_sensor())
        self.raw_subscription("gnss", self.on_gnss, qos=qos_sensor())
        self.raw_subscription("pressure", self.on_pressure, qos=qos_sensor())
        self.raw_subscription("scans", self.on_scan, qos=qos_events(10))
        self.raw_subscription("scan_poses", self.on_pose, qos=qos_events(1000))
        self.raw_subscription("manual", self.on_manual)
        self.create_timer(0.2, self.flush)

    def on_imu(self, m):
        a, g = m.linear_acceleration, m.angular_velocity
        t, gyro, acc = M.stamp_ns(m.header), np.array([g.x, g.y, g.z]), np.array([a.x, a.y, a.z])
        self.filter.add_imu(t, gyro, acc)
        self.stillness.add(t, gyro, acc)

    def on_mag(self, m):
        b = m.magnetic_field
        self.filter.add_mag(M.stamp_ns(m.header), np.array([b.x, b.y, b.z]))

    def on_gnss(self, m):
        self.filter.add_gnss(M.stamp_ns(m.header), np.array([m.latitude, m.longitude, m.altitude]),
                             np.asarray(m.position_covariance, float).reshape(3, 3), int(m.status.status))

    def on_pressure(self, m):
        self.filter.add_pressure(M.stamp_ns(m.header), float(m.fluid_pressure), float(m.variance))

    def on_scan(self, m):
        index = int(m.header.frame_id.split("_")[-1])
        self.pending[index] = (M.stamp_ns(m.header), time.monotonic())
        self.seen.append(index)
        self.flush()

    def on_pose(self, m):
        _, _, child, T, C = M.read_odometry(m)
        index = int(child.split("_")[-1])
        self.filter.set_registered_pose(index, T, C)
        self.registered.add(index)
        self.flush()

    def on_manual(self, m):
        try:
            index = int(m.header.frame_id.split("_")[-1])
        except ValueError:
            self.get_logger().warning(f"manual prealignment needs frame_id = scan id, got {m.header.frame_id!r}")
            return
        T = M.pose_to_T(m.pose.pose)
        sd = np.sqrt(np.maximum(np.diag(np.asarray(m.pose.covariance, float).reshape(6, 6)), 0.0))
        self.filter.set_manual_prior(index, T, sd[:3].tolist(), np.degrees(sd[3:]).tolist())

    def flush(self):
        for index in sorted(self.pending):
            stamp, arrived = self.pending[index]
            earlier = [i for i in self.seen if i < index]
            prev = max(earlier) if earlier else None
            ready = prev is None or prev in self.registered or time.monotonic() - arrived > self.wait_s
            if not ready:
                break  # keep arrival order
            del self.pending[index]
            try:
                prior = self.filter.prior_for_scan(index, stamp, self.stillness.still_end(stamp))
            except Exception as e:
                self.get_logger().error(f"{scan_id(index)}: prior failed: {type(e).__name__}: {e}")
                self.pub_status(M.diagnostic_array(stamp, [status_record(
                    scan_id(index), "failed", f"prealignment error: {type(e).__name__}: {e}", "prealignment", stamp)]))
                continue
            self.pub(M.odometry(stamp, "project", scan_id(index), prior.T_project_scan, prior.covariance))
            note = "; ".join(prior.notes) if prior.notes else "sources: " + ", ".join(prior.sources or ["none"])
            sd = prior.sigma if hasattr(prior, "sigma") else np.sqrt(np.diag(prior.covariance))
            self.pub_status(M.diagnostic_array(stamp, [status_record(
                scan_id(index), "pending", f"prior from {', '.join(prior.sources) or 'no sensor'}", "prealignment",
                stamp, {"notes": note, "sigma_xyz_m": " ".join(f"{x:.4f}" for x in sd[:3]),
                        "sigma_rpy_deg": " ".join(f"{np.degrees(x):.4f}" for x in sd[3:])})]))
            self.get_logger().info(f"{scan_id(index)}: prior published ({note})")


def main(args=None):
    return run(PrealignmentNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
