"""The field display started on its own against a graph that is already running and idle (every scan
adjusted, no further adjustment coming): it must show the network at once from the adjuster's latched
topics (last status snapshot, last scan poses, map, markers), not wait for an adjustment that never comes.
Real nodes over real DDS on this test's own ROS_DOMAIN_ID."""

import json
import os
import time
import urllib.request
from pathlib import Path

import pytest
from live import free_port, read_json, wait_for

REPO = Path(__file__).resolve().parent.parent


def _api(url):
    try:
        with urllib.request.urlopen(url, timeout=2) as r:
            return json.loads(r.read())
    except (OSError, ValueError):
        return None


@pytest.fixture()
def idle_graph(tmp_path, targets_bag):
    from tls_registration.launcher import GRAPH, Graph, graph_env

    bag = targets_bag  # 5 setups of the targets scene (conftest.py, shared with test_display_browser)
    domain = int(os.environ.get("ROS_DOMAIN_ID", "77")) % 100 + 1
    g = Graph(graph_env(domain), log_dir=tmp_path / "logs")
    out = tmp_path / "run"
    out.mkdir()
    for name in GRAPH:
        g.start(
            name,
            params_file=REPO / "config" / "small_interior.yaml",
            params={"output_dir": str(out)} if name == "block_adjuster" else {},
        )
    g.start("bag_player", params={"bag": str(bag), "rate": 8.0, "wait_for_subscribers": 1, "wait_timeout_s": 30.0})
    try:
        yield g, out, tmp_path
    finally:
        g.stop(timeout=10.0)


def test_display_started_late_shows_the_network_at_once(idle_graph):
    g, out, tmp = idle_graph
    done = wait_for(
        lambda: (
            lambda d: d if d and len(d["scans"]) == 5 and all(s["status"] != "pending" for s in d["scans"]) else None
        )(read_json(out / "poses.json")),
        120,
        "all 5 scans adjusted",
    )
    time.sleep(2.0)  # the graph is idle now: the adjuster adjusts only when something new arrives
    mtime = (out / "poses.json").stat().st_mtime
    port = free_port()
    g.start("field_display", params={"port": port})
    url = f"http://127.0.0.1:{port}"
    want = {s["id"]: s["status"] for s in done["scans"]}
    # the latched markers alone already colour the scans: wait for the latched status snapshot itself
    state = wait_for(
        lambda: (
            lambda st: st if st and st["adjustments"] >= 1 and {s["id"]: s["st"] for s in st["scans"]} == want else None
        )(_api(url + "/api/state")),
        20,
        f"the late display to show the adjuster's snapshot with the statuses {want}",
    )
    # no new adjustment happened meanwhile: what the page shows came from the latched topics
    assert (out / "poses.json").stat().st_mtime == mtime
    assert state["adjustments"] >= 1
    assert sum(1 for s in state["scans"] if s["st"] in ("registered", "flagged")) == sum(
        1 for s in done["scans"] if s["status"] in ("registered", "flagged")
    )
    # the stationing ellipses come with the scan poses (/tls/scan_poses, latched too, but a topic of its
    # own: it may arrive after the status snapshot): every scan but the datum gets one
    state = wait_for(
        lambda: (lambda st: st if st and sum(1 for s in st["scans"] if s.get("e")) >= len(want) - 1 else None)(
            _api(url + "/api/state")
        ),
        20,
        "the stationing ellipses of the latched poses",
    )
    assert (out / "poses.json").stat().st_mtime == mtime
    assert state["regs"], "registrations (edges) from the latched snapshot"
    m = wait_for(
        lambda: (lambda mp: mp if mp and mp.get("n", 0) > 100 else None)(_api(url + "/api/map")), 20, "the latched map"
    )
    assert m["n"] > 100
