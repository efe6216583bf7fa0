"""The graph path of the control-point check over real DDS: scan_ingest extracts the targets of a scan
and publishes them on /tls/targets; block_adjuster (``control_points.file``) matches them and writes the
residual table into registrations.json and report.html - the same core code as the offline command."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest
from live import read_json, spin_until

from tls_registration.io import messages as M
from tls_registration.launcher import Graph, graph_env

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


def test_targets_reach_the_block_adjuster_and_its_table(tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from tls_registration.core.scan import status_record
    from tls_registration.io import target_cloud
    from tls_registration.nodes.common import msg_class, qos_events, qos_latched
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    scene = load_scene("targets")
    scene.setups = scene.setups[:1]
    camp = simulate_campaign(scene, seed=4, points_per_scan=200_000)
    camp.write_control_points_csv(tmp_path / "cp.csv")
    scan, T = camp.scans[0], camp.truth[0]
    cloud = M.pointcloud(
        scan.stamp_ns,
        "riegl_vz_socs",
        scan.points,
        {"reflectance": scan.attributes["reflectance"], "deviation": scan.attributes["deviation"]},
    )

    domain = (int(os.environ.get("ROS_DOMAIN_ID", "60")) * 7 + 5) % 90 + 120
    g = Graph(graph_env(domain), log_dir=tmp_path / "logs")
    out = tmp_path / "out"
    g.start("scan_ingest")
    g.start(
        "block_adjuster",
        params={"output_dir": str(out), "control_points.file": str(tmp_path / "cp.csv"), "adjust_period_s": 0.2},
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("targets_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    targets = []
    node.create_subscription(
        msg_class(M.POINTCLOUD2),
        "/tls/targets",
        lambda d: targets.append(M.deserialize(d, M.POINTCLOUD2)),
        qos_events(10),
        raw=True,
    )
    pubs = {
        # as the stages publish them: latched (the adjuster subscribes transient local, nodes/rejoin.py)
        t: node.create_publisher(msg_class(mt), t, qos_latched(10) if t.startswith("/tls/") else qos_events(10))
        for t, mt in (
            ("/scanner/points", M.POINTCLOUD2),
            ("/tls/prealignment", M.ODOMETRY),
            ("/tls/network/status", M.DIAGNOSTIC_ARRAY),
        )
    }

    def spin(seconds, until):
        return spin_until(ex, seconds, until)

    def table():
        return (read_json(out / "registrations.json") or {}).get("control_points")

    try:
        assert spin(
            30,
            lambda: (
                all(p.get_subscription_count() >= 1 for p in pubs.values())
                and node.count_publishers("/tls/targets") >= 1
            ),
        ), "nodes did not come up"
        # the scan first, as the graph has it (a prior already on the graph before the scan would tell a
        # starting scan_ingest that it rejoined a running graph, nodes/rejoin.py: it would skip the scan)
        pubs["/scanner/points"].publish(M.serialize(cloud, M.POINTCLOUD2))
        assert spin(60, lambda: targets), "no targets from scan_ingest"
        # what prealignment and icp_registration would publish for the first scan (the datum)
        pubs["/tls/prealignment"].publish(
            M.serialize(M.odometry(scan.stamp_ns, "project", "scan_0000", T, np.zeros((6, 6))), M.ODOMETRY)
        )
        pubs["/tls/network/status"].publish(
            M.serialize(
                M.diagnostic_array(
                    scan.stamp_ns,
                    [
                        status_record(
                            "scan_0000", "registered", "datum", "icp_registration", scan.stamp_ns, {"role": "datum"}
                        )
                    ],
                ),
                M.DIAGNOSTIC_ARRAY,
            )
        )
        assert spin(60, lambda: targets and (table() or {}).get("ok")), (
            "no table: "
            + str(table())
            + "\n"
            + "".join(
                (tmp_path / "logs" / f).read_text(errors="replace")[-2000:]
                for f in ("scan_ingest.log", "block_adjuster.log")
            )
        )
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = g.stop(timeout=5.0)
    assert targets[0].header.frame_id == "scan_0000" and len(target_cloud.from_msg(targets[0])) >= 10
    cp = table()
    assert cp["table"]["n"] >= 10 and cp["fit"]["redundancy"] == 3 * cp["table"]["n"] - 6
    sph = [r["dist"] for r in cp["rows"] if r["kind"] == "sphere"]
    print({r["target"]: round(1000 * r["dist"], 1) for r in cp["rows"]})
    assert len(sph) >= 5 and max(sph) < 0.008
    assert "Fig. 31" in (out / "report.html").read_text()
    assert all(c == 0 for c in codes.values()), codes
