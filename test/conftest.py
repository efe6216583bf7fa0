"""Test set-up: DDS discovery stays on loopback and every test session gets its own ROS domain."""

import os
import random
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(30, 200)))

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

