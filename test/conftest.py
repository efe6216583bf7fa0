"""Test set-up: DDS discovery stays on loopback and every test session gets its own ROS domain; the
undisturbed result the live graph tests compare with."""

import os
import random

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(30, 200)))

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


@pytest.fixture(scope="session", autouse=True)
def release_fast_dds_segments():
    """The shared memory of the nodes the tests killed (test_node_restart, test_supervision,
    test_recorder_crash: tls_registration/dds_shm.py), removed at the end of the session: files made during
    it whose owner is dead (those of live processes, another session's too, are locked and kept)."""
    import time

    from tls_registration.dds_shm import release_dead_participants

    t0 = time.time()
    yield
    release_dead_participants(newer_than=t0 - 1.0)
