"""The supervised graph (launcher.py, issue 22/19): a node that dies is restarted and reported, nothing
outlives the launcher, `run` stops on SIGTERM with no child left, ROS_DOMAIN_ID from the environment."""

import os
import signal
import subprocess
import sys
import time

import pytest
from supervision import Run, alive, cut_demo, domain, wait_for

from tls_registration.launcher import Graph, NodeProcess, RestartPolicy, domain_from_env, graph_env

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


def _dying_node(g: Graph, code: int) -> NodeProcess:
    """A supervised 'node' that exits with ``code`` at once (the restart logic without DDS)."""
    cmd = [sys.executable, "-c", f"import sys; sys.exit({code})"]
    p = NodeProcess("fake_node", g._spawn("fake_node", cmd), None, cmd, supervised=True)
    g.procs.append(p)
    return p


def test_a_dying_node_is_restarted_with_back_off_up_to_the_limit(tmp_path):
    g = Graph(graph_env(), log_dir=tmp_path, policy=RestartPolicy(max_restarts=2, backoff_s=0.2, backoff_max_s=0.3))
    p = _dying_node(g, 3)
    events = []
    t0 = time.monotonic()
    while not g.given_up() and time.monotonic() - t0 < 20:
        events += g.supervise()
        time.sleep(0.05)
    kinds = [e.kind for e in events]
    assert kinds == ["died", "restarted", "died", "restarted", "given_up"], kinds
    assert p.restarts == 2 and g.given_up() == ["fake_node"]
    assert all(e.exit_code == 3 for e in events)
    st = events[-1].status()
    assert st["hardware_id"] == "launcher" and st["name"] == "node fake_node" and st["level"] == 2
    assert "died (exit code 3) after 2 restarts" in st["message"]
    assert time.monotonic() - t0 >= 0.2 + 0.3  # the back-off: 0.2 s, then doubled to the 0.3 s cap


def test_no_restart_while_the_graph_is_stopped(tmp_path):
    g = Graph(graph_env(), log_dir=tmp_path, policy=RestartPolicy(backoff_s=0.0))
    p = _dying_node(g, 0)
    p.proc.wait()
    g.stop()
    assert g.supervise() == [] and p.restarts == 0


def test_run_takes_ros_domain_id_from_the_environment(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "131")
    assert domain_from_env() == 131
    from tls_registration.cli import _run_domain

    class A:
        domain_id = None

    assert _run_domain(A()) == 131
    A.domain_id = 5
    assert _run_domain(A()) == 5  # --domain-id wins
    monkeypatch.setenv("ROS_DOMAIN_ID", "300")
    with pytest.raises(ValueError, match="out of range"):
        domain_from_env()
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert domain_from_env() is None


def _ready(run: Run, nodes) -> bool:
    """Every node started and has reached its loop (its log says it is ready, or has any line)."""
    pids = run.pids()
    if not all(n in pids for n in nodes):
        return False
    return all(
        (run.out / "logs" / f"{n}.log").exists() and (run.out / "logs" / f"{n}.log").stat().st_size > 0 for n in nodes
    )


GRAPH_NODES = ("scan_ingest", "prealignment", "icp_registration", "block_adjuster")


def test_sigkill_of_the_launcher_leaves_no_node_alive(tmp_path):
    """The nodes ask for SIGTERM when the launcher dies (prctl PR_SET_PDEATHSIG) and exit within 5 s."""
    bag = cut_demo(tmp_path / "cut.mcap", 2)
    run = Run(bag, tmp_path / "out", domain(1), rate=1.0, record=True)
    try:
        wait_for(lambda: _ready(run, GRAPH_NODES + ("mcap_recorder",)), 120, "the graph up")
        pids = run.pids()
        run.proc.send_signal(signal.SIGKILL)
        run.proc.wait()
        t0 = time.monotonic()
        left = [n for n, pid in pids.items() if alive(pid)]
        while left and time.monotonic() - t0 < 5.0:
            time.sleep(0.1)
            left = [n for n, pid in pids.items() if alive(pid)]
        assert not left, f"alive 5 s after the launcher's SIGKILL: {left}"
    finally:
        for pid in run.pids().values():
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_run_stops_on_sigterm_mid_run_and_no_child_survives(tmp_path):
    bag = cut_demo(tmp_path / "cut.mcap", 3)
    run = Run(bag, tmp_path / "out", domain(2), rate=2.0, record=True)
    try:
        wait_for(lambda: "bag_player" in run.pids(), 180, "the replay to start")
        wait_for(lambda: _ready(run, GRAPH_NODES + ("bag_player",)), 60, "the player to run")
        pids = run.pids()
        run.proc.send_signal(signal.SIGTERM)
        rc = run.wait(60)
        assert "stopping (SIGTERM)" in run.text, run.text[-2000:]
        assert rc == 1  # stopped before every scan was done: not a success
        left = [n for n, pid in pids.items() if alive(pid)]
        assert not left, f"alive after `run` exited on SIGTERM: {left}\n{run.text[-2000:]}"
        stopped = [line for line in run.lines if line.startswith("stopped:")][-1]
        for n in GRAPH_NODES:
            assert f"{n} rc=0" in stopped, stopped  # each stopped cleanly (SIGINT from the launcher)
    finally:
        run.stop()
        for pid in run.pids().values():
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_a_node_exits_zero_on_sigterm_and_sighup(tmp_path, sig):
    env = graph_env(int(domain(3 + int(sig))))
    p = subprocess.Popen(
        [sys.executable, "-m", "tls_registration.nodes.adjuster", "--ros-args", "-p", f"output_dir:={tmp_path}"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        time.sleep(4.0)  # up (or still importing: the handlers are installed first either way)
        p.send_signal(sig)
        assert p.wait(timeout=20) == 0, p.stdout.read().decode()[-2000:]
    finally:
        if p.poll() is None:
            p.kill()


def test_a_restart_is_reported_on_the_status_topic(tmp_path):
    """SIGKILL of a node of a running graph: the launcher's records (hardware_id 'launcher') on
    /tls/network/status say it died and was restarted; the new process is up."""
    import rclpy
    from live import spin_until

    from tls_registration.io import messages as M
    from tls_registration.nodes.common import msg_class, qos_latched

    dom = domain(6)
    run = Run(None, tmp_path / "out", dom)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(dom))
    node = rclpy.create_node("restart_probe", context=ctx)
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = []
    node.create_subscription(
        msg_class(M.DIAGNOSTIC_ARRAY),
        "/tls/network/status",
        lambda d: got.extend(
            r for r in M.read_diagnostics(M.deserialize(d, M.DIAGNOSTIC_ARRAY)) if r["hardware_id"] == "launcher"
        ),
        qos_latched(100),
        raw=True,
    )
    try:
        wait_for(lambda: _ready(run, GRAPH_NODES), 120, "the graph up")
        old = run.kill_node("icp_registration")

        def states():
            return {r["values"]["node_state"] for r in got if r["name"] == "node icp_registration"}

        assert spin_until(ex, 60, lambda: states() >= {"died", "restarted"}), (got, run.text[-2000:])
        new = run.pids()["icp_registration"]
        assert new != old and alive(new)
        died = next(r for r in got if r["values"]["node_state"] == "died")
        assert died["values"]["exit_code"] == "-9" and "killed by SIGKILL" in died["message"]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        run.proc.send_signal(signal.SIGTERM)
        run.wait(60)
    assert not [n for n, pid in run.pids().items() if alive(pid)]
