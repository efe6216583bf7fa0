"""The suite's split over two workers (conftest.py): every test file that starts ROS nodes or a DDS
participant is in the graph group, so that no two node graphs run at once."""

import re
from pathlib import Path

from conftest import GRAPH_FILES

HERE = Path(__file__).resolve().parent
#: what starts nodes or a participant: the launcher's environment, rclpy's init, the shared live runs
STARTS_NODES = re.compile(r"graph_env\(|rclpy\.init\(|LiveDemo\(|\bdemo_graph\b|\bdemo_cut\b|supervision import")


def test_every_file_that_starts_nodes_is_in_the_graph_group():
    starting = {p.name for p in HERE.glob("test_*.py") if STARTS_NODES.search(p.read_text())}
    starting.discard(Path(__file__).name)
    assert starting - GRAPH_FILES == set(), "add these to conftest.GRAPH_FILES"
    assert GRAPH_FILES <= {p.name for p in HERE.glob("test_*.py")}, "conftest.GRAPH_FILES names a missing file"
