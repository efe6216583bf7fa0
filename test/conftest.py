"""Test set-up: DDS discovery stays on loopback and every test session gets its own ROS domain; the
undisturbed result the live graph tests compare with; the split of the suite over two pytest-xdist workers.

`make test` runs the suite on two workers (``-n 2 --dist loadgroup``): the tests that start ROS nodes (the
files of :data:`GRAPH_FILES`) form one group, run one after the other by one worker - two node graphs at
once on two cores make each other's timing fail -, while the other worker takes the offline tests. Those
run at nice 10 (:func:`pytest_runtest_setup`): the graph's nodes, which keep up with a replay in real time,
get the CPU first, and the offline tests, which only count CPU, the rest. With the kernel's autogroups
(``/proc/sys/kernel/sched_autogroup_enabled``, on in most distributions) a process's nice counts only within
its session, and the graphs run in sessions of their own: each worker therefore starts a session of its own
(:func:`pytest_configure`) and sets the nice of that session's autogroup too. Without it a busy offline
worker took half the CPU from a replaying graph, whose nodes then lost IMU samples (12 % in one run)."""

import os
import random
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(30, 200)))

#: the test files that start ROS nodes or DDS participants (test_suite_split.py checks that every file doing
#: so is listed): one xdist group, on one worker, in order
GRAPH_FILES = frozenset(
    {
        "test_config.py",
        "test_display_browser.py",
        "test_display_late_join.py",
        "test_display_qos.py",
        "test_display_retry.py",
        "test_enu_graph.py",
        "test_graph_e2e.py",
        "test_ingest_node.py",
        "test_live_determinism.py",
        "test_namespace.py",
        "test_node_restart.py",
        "test_nodes_sigint.py",
        "test_player_recorder.py",
        "test_recorder_crash.py",
        "test_rejoin.py",
        "test_supervision.py",
        "test_targets_graph.py",
    }
)
#: the niceness of a worker while it runs an offline test (graph tests: 0)
OFFLINE_NICE = 10


#: whether this process ran a test of the graph group (the Fast DDS files of its killed nodes are its to remove)
_RAN_GRAPH_TESTS = []


def _group(item) -> str:
    """The xdist group of a test: the graph group, the group of the tests that share the offline demo run
    (a session fixture: made once, not once per worker), or its file (a module's fixtures made once)."""
    if item.path.name in GRAPH_FILES:
        return "graph"
    if "demo_offline" in getattr(item, "fixturenames", ()):
        return "demo_offline"
    return item.path.name


def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))


def pytest_configure(config):
    if os.environ.get("PYTEST_XDIST_WORKER"):
        try:
            os.setsid()  # a session, so an autogroup, of this worker's own (the module docstring)
        except OSError:  # already a session leader
            pass


def _set_nice(value: int) -> None:
    """This worker's nice, and that of its autogroup where the kernel has them (lowering either needs root:
    without it a worker stays at the highest value it was given)."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, value)
    except OSError:
        pass
    try:
        with open("/proc/self/autogroup", "w") as f:
            f.write(str(value))
    except OSError:
        pass


def pytest_runtest_setup(item):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return  # one process runs everything: no one to yield to
    graph = item.path.name in GRAPH_FILES
    if graph and not _RAN_GRAPH_TESTS:
        _RAN_GRAPH_TESTS.append(True)
    _set_nice(0 if graph else OFFLINE_NICE)


#: the scans of the demo cut the live graph tests replay
DEMO_CUT_SCANS = 5


@pytest.fixture(scope="session")
def demo_cut(tmp_path_factory):
    """The first DEMO_CUT_SCANS scans of the demo bag (test/supervision.py ``cut_demo``) and the poses
    `process` computes for them (``poses_of``): the undisturbed run that a live graph run of the same bag,
    with or without a node killed, must reproduce within 0.1 mm (test_live_determinism.py,
    test_node_restart.py). Made once per test session."""
    from supervision import PARAMS, cut_demo, poses_of

    from tls_registration.app.offline import process_bag

    tmp = tmp_path_factory.mktemp("demo_cut")
    bag = cut_demo(tmp / "cut.mcap", DEMO_CUT_SCANS)
    process_bag(bag, tmp / "offline", params_file=PARAMS, progress=False)
    return bag, poses_of(tmp / "offline")


REPO = Path(__file__).resolve().parent.parent
DEMO = REPO / "bags" / "demo_two_rooms.mcap"
SMALL_INTERIOR = REPO / "config" / "small_interior.yaml"


@pytest.fixture(scope="session")
def demo_offline(tmp_path_factory):
    """`process` of the bundled demo bag with config/small_interior.yaml, once per session: (summary, result
    folder). Shared by the tests that check that run (test_scan_sources, test_display_demo); the offline
    run is deterministic (test_process), so one run stands for each of them. Tests must not write into it."""
    from tls_registration.app.offline import process_bag

    out = tmp_path_factory.mktemp("demo_offline")
    summary = process_bag(DEMO, out, params_file=SMALL_INTERIOR, progress=False)
    return summary, out


@pytest.fixture(scope="session")
def targets_bag(tmp_path_factory):
    """`tls-registration simulate --scene targets --seed 5 --points-per-scan 30000` (5 setups), made once per
    session by the command itself: the small second acquisition the live display tests replay
    (test_display_browser's graph restart, test_display_late_join's idle graph). Read only."""
    import subprocess
    import sys

    bag = tmp_path_factory.mktemp("targets") / "targets.mcap"
    cmd = [sys.executable, "-m", "tls_registration.cli", "simulate", "--scene", "targets", "--seed", "5"]
    cmd += ["--points-per-scan", "30000", "--out", str(bag)]
    sim = subprocess.run(
        cmd, capture_output=True, text=True, env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    )
    assert sim.returncode == 0, sim.stderr
    return bag


@pytest.fixture(scope="session")
def demo_graph(tmp_path_factory):
    """One live graph run of the demo bag (plus a malformed scan) with the field display beside it
    (live.LiveDemo), started on first use: test_display_browser watches it, test_graph_e2e checks its outputs
    once it has ended. Every process it started is stopped at the end of the session."""
    from live import LiveDemo

    domain = int(os.environ.get("ROS_DOMAIN_ID", "77")) % 100 + 100
    run = LiveDemo(tmp_path_factory.mktemp("demo_graph"), DEMO, SMALL_INTERIOR, domain)
    try:
        yield run
    finally:
        run.stop()


@pytest.fixture(scope="session", autouse=True)
def release_fast_dds_segments():
    """The shared memory of the nodes the tests killed (test_node_restart, test_supervision,
    test_recorder_crash: tls_registration/dds_shm.py), removed at the end of the session: files made during
    it whose owner is dead (those of live processes, another session's too, are locked and kept)."""
    import time

    from tls_registration.dds_shm import release_dead_participants

    t0 = time.time()
    yield
    if _RAN_GRAPH_TESTS or not os.environ.get("PYTEST_XDIST_WORKER"):  # not the other worker's, still running
        release_dead_participants(newer_than=t0 - 1.0)
