"""Write a simulated campaign as an MCAP bag in the input topic contract (what a scanner driver publishes).

Topics: /scanner/points (one PointCloud2 per finished scan: header stamp = scan start, logged at scan
end, fields x y z r [deviation] float32, frame ``riegl_vz_socs``), /scanner/imu, /scanner/mag,
/scanner/gnss, /scanner/pressure, and /ground_truth/scan_poses (nav_msgs/Odometry, frame ``project``,
child = scan id) which no node subscribes to.
"""

from __future__ import annotations

import heapq
from pathlib import Path

import numpy as np

from ..core.scan import scan_id, scan_index
from ..io import messages as M
from ..io.bags import BagWriter

SCANNER_FRAME = "riegl_vz_socs"
TRUTH_TOPIC = "/ground_truth/scan_poses"


def write_campaign_bag(
    campaign,
    path: str | Path,
    scanner_frame: str = SCANNER_FRAME,
    with_deviation: bool = True,
    extra_attributes: tuple[str, ...] = (),
) -> dict:
    """Write ``campaign`` (``sim.campaign.Campaign``) to ``path``; returns message counts per topic."""
    log = campaign.sensors
    f = scanner_frame
    streams = []
    # each stream yields (log_time, seq, topic, type, builder); merged in time order
    streams.append(
        (
            (int(t), "/scanner/imu", M.IMU, (lambda t=t, g=g, a=a: M.imu(int(t), f, g, a)))
            for t, g, a in zip(log.imu_t, log.imu_gyro, log.imu_accel)
        )
    )
    streams.append(
        (
            (int(t), "/scanner/mag", M.MAGNETIC_FIELD, (lambda t=t, b=b: M.magnetic_field(int(t), f, b)))
            for t, b in zip(log.mag_t, log.mag_field)
        )
    )
    streams.append(
        (
            (
                int(t),
                "/scanner/gnss",
                M.NAVSATFIX,
                (lambda t=t, x=x, c=c, s=s: M.navsatfix(int(t), "gnss", x, c, int(s))),
            )
            for t, x, c, s in zip(log.gnss_t, log.gnss_llh, log.gnss_cov, log.gnss_status)
        )
    )
    streams.append(
        (
            (int(t), "/scanner/pressure", M.FLUID_PRESSURE, (lambda t=t, p=p, v=v: M.fluid_pressure(int(t), f, p, v)))
            for t, p, v in zip(log.pressure_t, log.pressure_pa, log.pressure_var)
        )
    )

    def scans():
        for scan, setup, T in zip(campaign.scans, campaign.setups, campaign.truth):
            attrs = {"reflectance": scan.attributes["reflectance"].astype(np.float32)}
            if with_deviation and "deviation" in scan.attributes:
                attrs["deviation"] = scan.attributes["deviation"].astype(np.float32)
            for name in extra_attributes:
                attrs[name] = scan.attributes[name]
            t_end = int(setup.t_end_ns)
            yield (
                t_end,
                "/scanner/points",
                M.POINTCLOUD2,
                (lambda s=scan, a=attrs: M.pointcloud(s.stamp_ns, f, s.points, a, xyz_dtype=np.float32)),
            )
            yield (
                t_end + 1,
                TRUTH_TOPIC,
                M.ODOMETRY,
                (lambda s=scan, T=T: M.odometry(s.stamp_ns, "project", scan_id(s.index), T, np.zeros((6, 6)))),
            )

    streams.append(scans())

    counts: dict[str, int] = {}
    with BagWriter(path) as w:
        for t, topic, mtype, build in heapq.merge(*streams, key=lambda x: x[0]):
            w.write_msg(topic, mtype, build(), t)
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def read_truth(path: str | Path) -> dict[int, np.ndarray]:
    """Ground-truth T_project_scan per scan index from a bag's /ground_truth/scan_poses."""
    from ..io.bags import BagReader

    out = {}
    for m in BagReader(path, [TRUTH_TOPIC]):
        _, _, child, T, _ = M.read_odometry(m.decode())
        out[scan_index(child)] = T
    return out
