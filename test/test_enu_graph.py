"""The block_adjuster node in the ENU project frame over real DDS: it takes the project frame and the GNSS
fix of each prior from the prealignment's status record (core.pipeline.prior_values), waits for the first
scan's record before the datum, and writes poses in ENU held by the fixes (datum 'control')."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest
from live import read_json, spin_until

from tls_registration.app.priors import prior_values
from tls_registration.core.prealignment import Prior
from tls_registration.core.transforms import from_xyz_rpy
from tls_registration.io import messages as M
from tls_registration.launcher import Graph, graph_env

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


def test_adjuster_enters_the_gnss_fix_in_the_enu_frame(tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from tls_registration.core.scan import status_record
    from tls_registration.nodes.common import msg_class, qos_latched

    T0 = from_xyz_rpy([12.0, -30.0, 1.5], [0.001, -0.002, np.radians(40.0)])
    C0 = np.diag([0.008, 0.008, 0.015, 1e-4, 1e-4, np.radians(2.0)]) ** 2
    prior = Prior(
        0,
        1_700_000_000_000_000_000,
        T0,
        C0,
        frame="enu",
        gnss_enu=T0[:3, 3] + [0.004, -0.003, 0.01],
        gnss_cov=np.diag([0.008, 0.008, 0.015]) ** 2,
    )
    domain = (int(os.environ.get("ROS_DOMAIN_ID", "60")) * 11 + 3) % 90 + 120
    g = Graph(graph_env(domain), log_dir=tmp_path / "logs")
    out = tmp_path / "out"
    g.start(
        "block_adjuster", params={"output_dir": str(out), "adjust_period_s": 0.2, "prealignment.project_frame": "auto"}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("enu_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pubs = {
        # as the stages publish them: latched (the adjuster subscribes transient local, nodes/rejoin.py)
        t: node.create_publisher(msg_class(mt), t, qos_latched(10))
        for t, mt in (("/tls/prealignment", M.ODOMETRY), ("/tls/network/status", M.DIAGNOSTIC_ARRAY))
    }

    def spin(seconds, until):
        return spin_until(ex, seconds, until)

    def poses():
        return read_json(out / "poses.json")

    stamp = prior.stamp_ns
    try:
        assert spin(30, lambda: all(p.get_subscription_count() >= 1 for p in pubs.values())), "adjuster did not come up"
        pubs["/tls/prealignment"].publish(M.serialize(M.odometry(stamp, "project", "scan_0000", T0, C0), M.ODOMETRY))
        # the datum record first: the adjuster must wait for the prealignment's record of the prior
        pubs["/tls/network/status"].publish(
            M.serialize(
                M.diagnostic_array(
                    stamp,
                    [status_record("scan_0000", "pending", "datum", "icp_registration", stamp, {"role": "datum"})],
                ),
                M.DIAGNOSTIC_ARRAY,
            )
        )
        assert not spin(1.5, lambda: poses() is not None)
        pubs["/tls/network/status"].publish(
            M.serialize(
                M.diagnostic_array(
                    stamp, [status_record("scan_0000", "pending", "prior", "prealignment", stamp, prior_values(prior))]
                ),
                M.DIAGNOSTIC_ARRAY,
            )
        )
        assert spin(30, lambda: (poses() or {}).get("project_frame") == "enu"), "no ENU poses"
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = g.stop(timeout=5.0)
    p = poses()
    s0 = p["scans"][0]
    T = np.array(s0["T_project_scan"])
    # held by its GNSS fix (not at identity), heading by the prior's heading observation
    assert np.allclose(T[:3, 3], prior.gnss_enu, atol=1e-6)
    sig = np.sqrt(np.diag(np.array(s0["covariance"])))
    assert np.allclose(sig[:3], [0.008, 0.008, 0.015], rtol=1e-3) and sig[5] == pytest.approx(np.radians(2.0), rel=1e-2)
    assert all(c == 0 for c in codes.values()), codes
