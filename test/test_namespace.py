"""Relative topic names (issue 19): the graph under a namespace publishes under it, and a remapping
reaches the node's topic."""

import signal

import pytest
from live import spin_until
from supervision import Run, cut_demo, domain

from tls_registration.io import messages as M
from tls_registration.launcher import Graph, graph_env

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


class Probe:
    def __init__(self, dom: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=dom)
        self.node = rclpy.create_node("ns_probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.got: dict[str, list] = {}

    def listen(self, topic, msgtype, depth=100):
        from tls_registration.nodes.common import msg_class, qos_latched

        self.got[topic] = []
        self.node.create_subscription(
            msg_class(msgtype),
            topic,
            lambda d: self.got[topic].append(M.deserialize(d, msgtype)),
            qos_latched(depth),
            raw=True,
        )

    def publishers(self, topic) -> int:
        return self.node.count_publishers(topic)

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def test_the_graph_under_a_namespace_publishes_under_it(tmp_path):
    dom = domain(15)
    bag = cut_demo(tmp_path / "cut.mcap", 2)
    probe = Probe(int(dom))
    probe.listen("/site_a/tls/scans", M.POINTCLOUD2)
    probe.listen("/site_a/tls/network/status", M.DIAGNOSTIC_ARRAY, 5000)
    run = Run(bag, tmp_path / "out", dom, "--namespace", "/site_a", rate=5.0)
    try:
        assert spin_until(probe.ex, 240, lambda: probe.got["/site_a/tls/scans"]), run.text[-3000:]
        assert spin_until(
            probe.ex,
            120,
            lambda: any(
                s.hardware_id == "block_adjuster" for m in probe.got["/site_a/tls/network/status"] for s in m.status
            ),
        ), run.text[-3000:]
        assert probe.got["/site_a/tls/scans"][0].header.frame_id == "scan_0000"
        names = {n for n, _ in probe.node.get_topic_names_and_types()}
        for t in ("/site_a/scanner/points", "/site_a/tls/prealignment", "/site_a/tls/scan_poses"):
            assert t in names, sorted(names)
        # nothing of the graph outside the namespace (tf2's /tf_static stays absolute by convention)
        assert not [n for n in names if n.startswith(("/tls/", "/scanner/"))], sorted(names)
        assert probe.publishers("/site_a/tls/network/status") >= 4
    finally:
        run.proc.send_signal(signal.SIGTERM)
        run.wait(60)
        probe.close()


def test_a_remapped_topic_reaches_the_node(tmp_path):
    dom = int(domain(16))
    g = Graph(graph_env(dom), log_dir=tmp_path / "logs")
    g.start("block_adjuster", params={"output_dir": str(tmp_path)}, remaps={"tls/map": "tls/site_map"})
    probe = Probe(dom)
    try:
        assert spin_until(probe.ex, 60, lambda: probe.publishers("/tls/site_map") >= 1)
        assert probe.publishers("/tls/map") == 0
        assert probe.publishers("/tls/poses") >= 1  # the others keep their names
    finally:
        probe.close()
        codes = g.stop(timeout=15)
    assert codes == {"block_adjuster": 0}
