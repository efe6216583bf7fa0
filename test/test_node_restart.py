"""Live fault (issue 22): SIGKILL of a node mid-replay -> the launcher restarts it and says so, the
restarted node rebuilds its state from the graph's latched topics, and the run completes with every scan
final, no scan lost, and the same poses as an undisturbed run within 0.1 mm and 0.001 deg. The undisturbed
run is `process` on the same bag (conftest.py ``demo_cut``): an undisturbed live replay equals it
(test_live_determinism.py), so one offline run serves every fault case."""

import json
import os

import numpy as np
import pytest
from supervision import Run, domain, pose_differences, poses_of, transport_losses, wait_for

from tls_registration.core.evaluation import relative_errors
from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader

pytestmark = [pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning"), pytest.mark.slow]
N_SCANS = 5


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


def _compare(out, undisturbed) -> tuple[bool, str]:
    """Whether the run in ``out`` has the statuses and poses of the undisturbed run (0.1 mm, 0.001 deg),
    and what differs."""
    live = poses_of(out)
    if {k: s for k, (s, _) in live.items()} != {k: s for k, (s, _) in undisturbed.items()}:
        return False, f"statuses {[(k, s) for k, (s, _) in live.items()]}"
    diff = pose_differences(live, undisturbed)
    if len(diff) != sum(T is not None for _, T in undisturbed.values()):
        return False, f"placed scans {sorted(diff)}"
    worst = (max(d[0] for d in diff.values()), max(d[1] for d in diff.values()))
    return worst[0] <= 0.1 and worst[1] <= 0.001, f"max {worst[0]:.4f} mm, {worst[1]:.5f} deg: {diff}"


@pytest.mark.parametrize("node", NODES)
def test_sigkill_of_a_node_mid_replay(demo_cut, tmp_path, node):
    bag, undisturbed = demo_cut
    assert len(undisturbed) == N_SCANS
    # a second run only when the first one's prealignment lost sensor samples in transport (its priors
    # say "IMU gap"): the graph then did not receive the bag's data (a machine starved far beyond the
    # sensor queues), and the comparison says nothing about the code; a second loss fails, with the notes
    for attempt in (1, 2):
        out = tmp_path / f"out{attempt}"
        same, why = _killed_run(bag, out, node, undisturbed)
        if same or not transport_losses(out):
            break
    assert same, (why, transport_losses(out))


def _killed_run(bag, out, node, undisturbed) -> tuple[bool, str]:
    """One replay with ``node`` killed mid-run: the launcher's and the outputs' checks, then
    :func:`_compare` with the undisturbed run."""
    # the prealignment restarted takes the sensor samples it missed from the graph's recording
    run = Run(bag, out, domain(20 + len(node)), rate=10.0, record=node == "prealignment")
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
    return _compare(out, undisturbed)
