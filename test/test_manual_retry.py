"""The crew's hand on the network (issue 20): a scan that failed because its prior was unusable is
dragged to a rough place (a /tls/manual_prealignment after its scan) and registered again from it, in
the offline command exactly as on the graph (app/session.py Session.retry); the registrations of the
earlier attempt are replaced, not added to."""

import json

import numpy as np
import pytest

from tls_registration.app.offline import process_bag
from tls_registration.core.transforms import boxplus, delta
from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader, BagWriter
from tls_registration.sim.bag import read_truth, write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign


@pytest.fixture(scope="module")
def bag_with_a_wrong_prior(tmp_path_factory):
    """Five setups of two_rooms with manual priors (a priors file: 8 cm / 1.5 deg off, stated 25 cm / 3
    deg), but scan 2's is 12 m off with a 5 cm / 0.5 deg sigma: it cannot be registered from it."""
    d = tmp_path_factory.mktemp("retry")
    camp = simulate_campaign("two_rooms", seed=7, points_per_scan=40_000).first(5)
    bag = d / "five.mcap"
    write_campaign_bag(camp, bag)
    truth = read_truth(bag)
    rng = np.random.default_rng(3)
    entries = []
    for k, T in sorted(truth.items()):
        off = np.r_[rng.normal(0, 0.08, 3), rng.normal(0, np.radians(0.3), 2), rng.normal(0, np.radians(1.5))]
        sx, sr = [0.25] * 3, [0.5, 0.5, 3.0]
        if k == 2:  # a wrong prior stated as precise
            off, sx, sr = np.r_[12.0, -3.0, 0.0, 0.0, 0.0, np.radians(40.0)], [0.05] * 3, [0.05, 0.05, 0.5]
        entries.append({"index": k, "T_project_scan": boxplus(T, off).tolist(), "sigma_xyz_m": sx, "sigma_rpy_deg": sr})
    pri = d / "priors.json"
    pri.write_text(json.dumps({"scans": entries}))
    # at the Table 2 voxel of the room (5 cm): scene_preset auto picks 0.4 m for these 40k-ray scans, and
    # there the global search registers scan 2 even from that prior (within 0.5 mm): no failed scan to drag
    (d / "params.yaml").write_text("/**:\n  ros__parameters:\n    scene_preset: small_interior\n")
    return d, bag, pri, truth


def _with_manual(bag, out, index, T, sigma_xy, sigma_yaw_deg, after_scan):
    """``bag`` with a /tls/manual_prealignment for scan ``index`` just after scan ``after_scan``'s message."""
    msgs = list(BagReader(bag))
    points = [m for m in msgs if m.topic == "/scanner/points"]
    t = points[after_scan].log_time_ns + 1_000_000
    C = np.diag(
        [sigma_xy**2, sigma_xy**2, 0.05**2, np.radians(0.2) ** 2, np.radians(0.2) ** 2, np.radians(sigma_yaw_deg) ** 2]
    )
    msg = M.pose_with_covariance_stamped(t, f"scan_{index:04d}", T, C)
    with BagWriter(out) as w:
        done = False
        for m in msgs:
            if not done and m.log_time_ns > t:
                w.write_msg("/tls/manual_prealignment", M.POSE_WITH_COV_STAMPED, msg, t)
                done = True
            w.write(m.topic, m.msgtype, m.data, m.log_time_ns)
    return out


def _scans(out):
    return {s["index"]: s for s in json.loads((out / "poses.json").read_text())["scans"]}


def test_a_failed_scan_dragged_by_the_crew_is_registered_again(bag_with_a_wrong_prior, tmp_path):
    d, bag, pri, truth = bag_with_a_wrong_prior
    process_bag(bag, tmp_path / "before", priors_file=pri, params_file=d / "params.yaml", progress=False)
    s0 = _scans(tmp_path / "before")
    assert s0[2]["status"] == "failed" or s0[2]["placed_by"] == "prior", s0[2]  # not registered
    assert "disagrees with the prior" in s0[2]["reason"]

    # the crew drags scan 2 to about where it is (0.4 m and 6 deg off) with a gesture's sigma, after scan 3
    rough = boxplus(truth[2], np.r_[0.3, -0.25, 0.0, 0.0, 0.0, np.radians(6.0)])
    dragged = _with_manual(bag, d / "dragged.mcap", 2, rough, 0.5, 10.0, after_scan=3)
    after = process_bag(dragged, tmp_path / "after", priors_file=pri, params_file=d / "params.yaml", progress=False)
    assert after["scans"] == 5
    s1 = _scans(tmp_path / "after")
    assert s1[2]["status"] in ("registered", "flagged") and s1[2]["placed_by"] == "adjustment", s1[2]
    # the project frame is the datum scan's (manual) prior: poses compared relative to scan 0
    T0 = np.array(s1[0]["T_project_scan"])
    err = delta(np.linalg.inv(truth[0]) @ truth[2], np.linalg.inv(T0) @ np.array(s1[2]["T_project_scan"]))
    sig = np.sqrt(np.diag(np.array(s1[2]["covariance"])))
    assert np.linalg.norm(err[:3]) < 0.002 and np.degrees(np.linalg.norm(err[3:])) < 0.02, err
    assert np.all(np.abs(err[:3]) < 5 * sig[:3] + 2e-4), (err, sig)  # within its stated covariance

    # the other scans lose nothing: each as close to the truth as without the drag, or closer (scan 2's
    # links tie them better)
    def rel_err(poses, k):
        T0 = np.array(poses[0]["T_project_scan"])
        e = delta(np.linalg.inv(truth[0]) @ truth[k], np.linalg.inv(T0) @ np.array(poses[k]["T_project_scan"]))
        return np.linalg.norm(e[:3])

    for k in (1, 3, 4):
        assert rel_err(s1, k) <= rel_err(s0, k) + 2e-4, (k, rel_err(s0, k), rel_err(s1, k))

    # the session records the new prior (manual) and the ICP records of the second attempt
    recs = [
        r
        for m in BagReader(tmp_path / "after" / "session.mcap", ["/tls/network/status"])
        for r in M.read_diagnostics(m.decode())
    ]
    again = [r for r in recs if r["name"].endswith("->scan_0002") and r["values"].get("attempt") == "2"]
    assert again and any(r["values"].get("icp_status") == "accepted" for r in again), [r["values"] for r in again]
    regs = json.loads((tmp_path / "after" / "registrations.json").read_text())["registrations"]
    into2 = [r for r in regs if r["b"] == "scan_0002"]
    assert into2 and all(str(r["icp"].get("attempt")) == "2" for r in into2), into2  # the first attempt's replaced
    assert len({r["name"] for r in regs}) == len(regs)  # one registration per name


def test_a_drag_of_the_datum_or_an_unknown_scan_is_a_clear_rejection(bag_with_a_wrong_prior, tmp_path):
    d, bag, pri, truth = bag_with_a_wrong_prior
    dragged = _with_manual(bag, d / "datum.mcap", 0, truth[0], 0.5, 10.0, after_scan=2)
    s = process_bag(dragged, tmp_path / "datum", priors_file=pri, params_file=d / "params.yaml", progress=False)
    assert s["scans"] == 5  # the run goes on; scan 2 still placed by its prior
    poses = json.loads((tmp_path / "datum" / "poses.json").read_text())
    text = json.dumps(poses)
    assert "datum" in text and "manual_prealignment" in text, text[-2000:]
