"""Global fallback of the ICP (core/global_search.py): a levelled yaw x translation search that needs
no start, verified by the fine ICP; and its use in the registration stage when the prior is wrong."""

import json

import numpy as np
import pytest

from tls_registration.core import global_search as gs
from tls_registration.core import icp
from tls_registration.core.transforms import boxplus, delta, from_xyz_rpy, inv
from tls_registration.core.voxels import reduce
from tls_registration.sim.campaign import simulate_campaign


@pytest.fixture(scope="module")
def camp():
    return simulate_campaign("two_rooms", seed=7, points_per_scan=100_000)


@pytest.fixture(scope="module")
def vox(camp):
    return {i: reduce(camp.scans[i].points, 0.05, viewpoint=np.zeros(3)) for i in (0, 2, 3, 6)}


def _err(T_true, T):
    d = delta(T_true, T)
    return float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))


def test_pair_from_no_prior(camp, vox):
    """Scans 2 and 3 (both in room A) from the identity: the search finds the yaw and the translation,
    the ICP from the hypothesis is sub-millimetre."""
    cfg = icp.ICPConfig()
    model = icp.ReferenceModel.from_voxels(vox[2], config=cfg)
    T_true = inv(camp.truth[2]) @ camp.truth[3]
    cands = gs.global_register(vox[3], model, gs.GlobalSearchConfig())
    assert cands and all(T.shape == (4, 4) for T in cands)
    assert min(_err(T_true, T)[0] for T in cands[:4]) < 0.3  # a good start among the best four
    res = gs.global_then_icp(vox[3], model, cfg)
    assert res.accepted, res.reasons
    assert "from the global search (no usable prior): yaw hypothesis" in res.reasons[0]
    dt, dr = _err(T_true, res.T)
    assert dt < 1e-3 and dr < 0.01, (dt, dr)  # its time: bench/bench_global.py (docs/BENCHMARKS.md), not here


def test_pair_with_a_rotated_and_shifted_source_frame(camp):
    """The source expressed in a frame turned 120 deg and shifted 3 m: found all the same."""
    cfg = icp.ICPConfig()
    model = icp.ReferenceModel.from_voxels(reduce(camp.scans[2].points, 0.05, viewpoint=np.zeros(3)), config=cfg)
    T_off = from_xyz_rpy([3.0, -1.0, 0.2], [0.0, 0.0, np.radians(120.0)])  # new source <- old source
    pts = camp.scans[3].points @ T_off[:3, :3].T + T_off[:3, 3]
    src = reduce(pts, 0.05, viewpoint=T_off[:3, 3])
    T_true = inv(camp.truth[2]) @ camp.truth[3] @ inv(T_off)
    res = gs.global_then_icp(src, model, cfg)
    assert res.accepted, res.reasons
    dt, dr = _err(T_true, res.T)
    assert dt < 1e-3 and dr < 0.01, (dt, dr)


def test_no_overlap_is_rejected(camp, vox):
    """Scan 0 (outside, at the entrance) and scan 6 (room B) share no surface: every hypothesis is
    rejected by the ICP's tests, with reasons."""
    cfg = icp.ICPConfig()
    model = icp.ReferenceModel.from_voxels(vox[0], config=cfg)
    res = gs.global_then_icp(vox[6], model, cfg)
    assert not res.accepted
    assert res.status == "rejected" and len(res.reasons) >= 2
    assert "global search" in res.reasons[0]


def test_pipeline_wrong_manual_prior_registers_through_the_global_search(tmp_path):
    """A manual prior for scan 3 that claims 5 cm but is 3 m off: the ICP from it is rejected, the
    global search registers the scan anyway (sub-millimetre after the adjustment)."""
    from tls_registration.app.offline import process_bag
    from tls_registration.sim.bag import read_truth, write_campaign_bag

    c = simulate_campaign("two_rooms", seed=7, points_per_scan=80_000)
    c.scans, c.setups, c.truth = c.scans[:5], c.setups[:5], c.truth[:5]
    bag = tmp_path / "five.mcap"
    write_campaign_bag(c, bag)
    truth = read_truth(bag)
    T_wrong = boxplus(truth[3], np.r_[3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    pri = tmp_path / "priors.json"
    pri.write_text(
        json.dumps(
            {
                "scans": [
                    {
                        "index": 3,
                        "T_project_scan": T_wrong.tolist(),
                        "sigma_xyz_m": [0.05, 0.05, 0.05],
                        "sigma_rpy_deg": [0.05, 0.05, 0.5],
                    }
                ]
            }
        )
    )
    s = process_bag(bag, tmp_path / "out", priors_file=pri, progress=False)
    assert s["registered"] == 5
    poses = {e["index"]: e for e in json.loads((tmp_path / "out" / "poses.json").read_text())["scans"]}
    dt, dr = _err(truth[3], np.array(poses[3]["T_project_scan"]))
    assert dt < 2e-3 and dr < 0.02, (dt, dr)
    regs = json.loads((tmp_path / "out" / "registrations.json").read_text())["registrations"]
    into3 = [r for r in regs if r["b"] == "scan_0003" and r["status"] != "rejected"]
    assert any("from the global search" in r["icp"]["reason"] for r in into3), [r["icp"] for r in into3]


def test_stage_undetermined_prior_and_switch(camp, vox):
    """RegistrationStage: a prior that does not determine x, y, yaw (huge variance) goes straight to
    the global search and is registered; with ``network.global_search: false`` nothing comes from
    the global search (the stage behaves as before)."""
    from tls_registration.core.registration import RegistrationStage

    huge = np.diag([1e6, 1e6, 1.0, 1e-6, 1e-6, 1e3])
    T_true = camp.truth[3]
    for on in (True, False):
        st = RegistrationStage({"network": {"global_search": on}}, voxel_size=0.05)
        st.add_scan(2, vox[2])
        st.register(2, camp.truth[2], np.eye(6) * 1e-6)
        st.add_scan(3, vox[3])
        out = st.register(3, np.eye(4), huge)
        if on:
            assert out.accepted and out.T_project_scan is not None
            assert "from the global search" in out.accepted[0].result.reasons[0]
            dt, dr = _err(T_true, out.T_project_scan)
            assert dt < 1e-3 and dr < 0.01, (dt, dr)
        else:
            assert not any("global search" in " ".join(p.result.reasons) for p in out.pairs)


def test_search_within_the_prior_window(camp, vox):
    """With a prior (core/registration/ runs this when the ICP from a determined prior is rejected)
    the search keeps to the prior's 3-sigma region: every hypothesis lies within its yaw and plan
    window, the ICP from them (with the prior's test) registers a start 0.5 m / 5 deg off; a prior
    whose window misses the truth gives no accepted result (the prior test rejects what the ICP finds)."""
    cfg = icp.ICPConfig()
    model = icp.ReferenceModel.from_voxels(vox[2], config=cfg)
    T_true = inv(camp.truth[2]) @ camp.truth[3]
    T_prior = boxplus(T_true, np.r_[0.4, -0.3, 0.0, 0.0, 0.0, np.radians(5.0)])
    cov = np.diag([0.25**2] * 3 + [np.radians(0.02) ** 2] * 2 + [np.radians(2.5) ** 2])
    gcfg = gs.GlobalSearchConfig()
    yaw_half, radius = 3 * 2.5 + 0.5 * gcfg.yaw_step_deg, 3 * 0.25
    hyps = gs.global_hypotheses(vox[3], model, gcfg, window=(T_prior, yaw_half, radius))
    assert hyps
    for h in hyps:
        d = delta(T_prior, h.T)
        assert np.degrees(abs(d[5])) <= yaw_half + gcfg.yaw_step_deg, np.degrees(d[5])
        assert np.all(np.abs(h.T[:2, 3] - T_prior[:2, 3]) <= radius + 2 * gcfg.cell_m + 1e-9), (
            h.T[:2, 3] - T_prior[:2, 3]
        )
    res = gs.global_then_icp(vox[3], model, cfg, prior=(T_prior, cov))
    assert res.accepted, res.reasons
    assert "from the global search (the prior's confidence region)" in res.reasons[0]
    dt, dr = _err(T_true, res.T)
    assert dt < 1e-3 and dr < 0.01, (dt, dr)
    T_far = boxplus(T_true, np.r_[2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    res = gs.global_then_icp(vox[3], model, cfg, prior=(T_far, np.diag([0.1**2] * 3 + [np.radians(0.5) ** 2] * 3)))
    assert not res.accepted
