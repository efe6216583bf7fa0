"""The simulator's 2 m corridor at 50,000 rays per scan (issue 23: corridors from the sensors alone, 14 of
126 scans registered).  Two setups 7 m apart share a long stretch of wall, but the source's near field
- most of its voxels - is seen by the other scanner from afar and sparsely: 5 % of the source's voxels
found a target plane at the true pose, and every consecutive pair was rejected "overlap too small".  By
the surface area those voxels stand for the overlap is 11-17 %.  Along the corridor's axis the data
determine little: the ICP's stated sigma there must cover where it stopped; and from a good prior the
coarse stage can turn the scan away, where the fine ICP alone ends at the truth.  Against ground truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from profile_scans import REPO

from tls_registration.core import icp
from tls_registration.core.ingest import ScanIngest
from tls_registration.core.registration import RegistrationStage
from tls_registration.core.transforms import boxplus, delta, inv, rotate_cov
from tls_registration.io.params import load_params
from tls_registration.sim.campaign import make_setups, project_frame
from tls_registration.sim.raycast import RayCaster
from tls_registration.sim.scanner import ScannerConfig, simulate_scan
from tls_registration.sim.scenes import load_scene

PPS = 50_000


def _scans(seed: int, indices: tuple[int, ...]):
    """(params, truth T_project_scan of every setup, {i: ingest result}) of the corridor campaign ``seed``
    (bench/campaign_profiles.py's profile seed - 100) at 50,000 rays: only the scans ``indices`` are cast,
    each with the generator the campaign simulator gives it (the same clouds)."""
    scene = load_scene("corridor")
    cfg = ScannerConfig()
    cfg.points_per_scan = PPS
    setups = make_setups(scene, seed, cfg)
    T_pw = inv(project_frame(setups[0].T_world_scanner))
    truth = [T_pw @ s.T_world_scanner for s in setups]
    params = load_params(REPO / "config" / "small_interior.yaml")
    ing, caster, out = ScanIngest(params), RayCaster(scene.primitives), {}
    for i in indices:
        st = setups[i]
        s = simulate_scan(scene, st.T_world_scanner, cfg, np.random.default_rng([seed, i, 2]), index=i, caster=caster)
        s.points = s.points.astype(np.float32).astype(np.float64)  # as the campaign bag stores them
        out[i] = ing.process(s)
    return params, truth, out


@pytest.fixture(scope="module")
def slide():
    """Profile 0's corridor (seed 100), scans 2 and 3: the ICP from the truth slides 50 mm along the axis."""
    return _scans(100, (2, 3))


def _stage(params, truth, scans, a, b, T_rel, C_rel):
    """Scan ``a`` registered as the datum at its true pose, then scan ``b`` from the prior relative to a."""
    st = RegistrationStage(params, scans[a].voxel or 0.05)
    st.add_scan(a, scans[a].reduced, scans[a].noise)
    st.register(a, truth[a], np.diag([0.0, 0.0, 0.0, 1e-8, 1e-8, 0.0]))
    st.add_scan(b, scans[b].reduced, scans[b].noise)
    T_prior = truth[a] @ T_rel
    return st.register(b, T_prior, rotate_cov(C_rel, truth[a][:3, :3]), relative=(a, T_rel, C_rel))


def test_overlap_counted_by_area(slide):
    """At the true pose 5 % of the source's voxels but more than 10 % of the surface they stand for find a
    target plane: the pair is not rejected for overlap (it was: 'overlap too small: 5 %')."""
    params, truth, scans = slide
    from tls_registration.core.registration.config import icp_config

    cfg = replace(icp_config(params.get("icp"), scans[2].voxel or 0.05), coarse_max_distance=0.2)
    model = icp.ReferenceModel.from_voxels(scans[2].reduced, config=cfg)
    T_true = inv(truth[2]) @ truth[3]
    res = icp.register_voxels(scans[3].reduced, model, T_true, cfg)
    print(res.summary(), res.area_overlap_fraction)
    assert res.overlap_fraction < cfg.min_overlap  # by voxel: short, as before
    assert res.area_overlap_fraction >= cfg.min_overlap
    assert not any(r.startswith("overlap too small") for r in res.reasons)


def test_undetermined_axis_covered(slide):
    """From a prior at the truth (60 mm stated along the plan axes) the ICP stops 50 mm off along the
    corridor axis and states 4 mm there; no plane facing the axis supports any offset (the axial search
    has no votes), so the registration's covariance along it is the start's: accepted, and the truth
    within 3 sigma on every axis."""
    params, truth, scans = slide
    sig = np.r_[0.06, 0.06, 0.03, np.radians([0.02, 0.02, 0.1])]
    T_true = inv(truth[2]) @ truth[3]
    out = _stage(params, truth, scans, 2, 3, T_true, np.diag(sig**2))
    (p,) = [p for p in out.pairs if p.a == 2 and p.start == "relative"]
    e = delta(p.result.T, T_true)
    z = np.abs(e) / p.result.sigmas
    print(p.result.summary(), e, z)
    assert p.result.accepted
    assert z.max() < 3.0
    axis = inv(truth[2])[:3, :3] @ np.array([1.0, 0.0, 0.0])  # the corridor axis in scan 2's frame
    assert np.sqrt(axis @ p.result.covariance[:3, :3] @ axis) > 0.03  # not the ICP's 4 mm


def test_fine_alone_when_the_coarse_stage_walks_off():
    """Profile 6's corridor (seed 106), scan 4 against scan 3 from a prior 1-2 cm and 0.08 deg from the
    truth, stated 0.24 / 0.11 m and 0.21 deg: the coarse stage turns the scan by 13.5 deg (rejected:
    free-space conflict, the prior's chi-square 957); the fine ICP alone from the prior is accepted
    within 0.05 deg of the truth, along the corridor axis (which nothing determines) with the prior's
    sigma: the truth within 3 sigma on every axis."""
    params, truth, scans = _scans(106, (3, 4))
    T_true = inv(truth[3]) @ truth[4]
    T_rel = boxplus(T_true, np.r_[-0.006, -0.009, 0.016, 0.0, 0.0, np.radians(0.08)])
    C_rel = np.diag(np.r_[0.238, 0.114, 0.04, np.radians([0.03, 0.03, 0.21])] ** 2)
    out = _stage(params, truth, scans, 3, 4, T_rel, C_rel)
    (p,) = [p for p in out.pairs if p.a == 3 and p.start == "relative"]
    e = delta(p.result.T, T_true)
    print(p.result.summary(), e)
    assert p.result.accepted
    assert np.degrees(np.linalg.norm(e[3:])) < 0.05
    assert np.max(np.abs(e) / p.result.sigmas) < 3.0
