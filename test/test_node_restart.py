"""Live fault (issue 22): SIGKILL of a node mid-replay -> the launcher restarts it and says so, the
restarted node rebuilds its state from the graph's latched topics, and the run completes with every scan
final, no scan lost, and the registered scans on the ground truth as in an undisturbed run (test_graph_e2e:
RMS <= 5 mm, 0.02 deg). Poses are not compared with another graph run at 0.1 mm: two undisturbed graph
runs already differ by up to a few mm (the prealignment's still window depends on message timing;
docs/ARCHITECTURE.md "Supervision"); test_rejoin.py checks the rebuilt state deterministically."""

import json
import os

import numpy as np
import pytest
from supervision import Run, cut_demo, domain, wait_for

from tls_registration.core.evaluation import relative_errors
from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader

pytestmark = [pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning"), pytest.mark.slow]
N_SCANS = 5


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return cut_demo(tmp_path_factory.mktemp("restart") / "cut.mcap", N_SCANS)


def _done(out) -> int:
    try:
        return sum(s["status"] != "pending" for s in json.loads((out / "poses.json").read_text())["scans"])
    except (OSError, ValueError, KeyError):
        return 0


def _ingested(out) -> int:
    try:
        return len(json.loads((out / "poses.json").read_text())["scans"])
    except (OSError, ValueError, KeyError):
        return 0


#: every node in turn with TLS_FULL_FAULTS=1 (issue 22's Must-show; about 35 s each); by default the two that
#: keep the most state (the ICP's references, the filter's carry), so that the suite stays short
NODES = (
    ["icp_registration", "block_adjuster", "prealignment", "scan_ingest"]
    if os.environ.get("TLS_FULL_FAULTS") == "1"
    else ["icp_registration", "prealignment"]
)


@pytest.mark.parametrize("node", NODES)
def test_sigkill_of_a_node_mid_replay(bag, tmp_path, node):
    out = tmp_path / "out"
    run = Run(bag, out, domain(20 + len(node)), rate=10.0)
    try:
        # mid-run: two scans final, the rest still to come (the front nodes: as soon as a scan is in)
        wait_for(lambda: _done(out) >= 2, 400, "two scans done")
        pid = run.kill_node(node)
        rc = run.wait(600)
    finally:
        run.stop()
    assert rc == 0, run.text[-3000:]
    assert f"{node} died (killed by SIGKILL)" in run.text and f"{node} restarted (restart 1 of 3" in run.text
    assert run.pids()[node] != pid
    scans = json.loads((out / "poses.json").read_text())["scans"]
    assert [s["id"] for s in scans] == [f"scan_{i:04d}" for i in range(N_SCANS)], scans  # none lost
    assert all(s["status"] != "pending" and s["reason"] for s in scans)
    truth = {
        M.read_odometry(m.decode())[0]: M.read_odometry(m.decode())[3]
        for m in BagReader(bag, ["/ground_truth/scan_poses"])
    }
    placed = [s for s in scans if s["status"] in ("registered", "flagged") and "placed by prior" not in s["reason"]]
    est = {s["stamp_ns"]: np.array(s["T_project_scan"]) for s in placed}
    assert len(est) >= 3, scans
    errs = relative_errors(est, truth)
    t = np.array([e[0] for e in errs.values()])
    r = np.array([e[1] for e in errs.values()])
    assert np.sqrt(np.mean(t**2)) <= 0.005 and np.sqrt(np.mean(r**2)) <= 0.02, (t, r)
