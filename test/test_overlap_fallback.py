"""A registration whose overlap passes only by the surface area its voxels stand for (too few of the source's
voxels found a target plane) is the fallback of the registration stage: kept where nothing else connects
the scan, rejected as 'not needed' where a registration of the scan passes by voxel count (issue 23;
two_rooms' scan_0000 -> scan_0002, 9 % of the voxels, otherwise pushed a correct registration over the
snooping limit in the campaigns bench).  Against the truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from profile_scans import REPO

from tls_registration.core.ingest import ScanIngest
from tls_registration.core.registration import RegistrationStage
from tls_registration.core.transforms import boxplus, delta, inv
from tls_registration.io.params import load_params

SIG = np.r_[0.03, 0.03, 0.02, np.radians([0.02, 0.02, 0.1])]  # the priors' sigmas


@pytest.fixture(scope="module")
def two_rooms():
    """The first three setups of the campaigns bench's two_rooms (seed 7, 100,000 rays), ingested."""
    sim = pytest.importorskip("tls_registration.sim.campaign")
    from tls_registration.sim.scenes import load_scene

    scene = load_scene("two_rooms")
    camp = sim.simulate_campaign(replace(scene, setups=scene.setups[:3]), seed=7, points_per_scan=100_000)
    params = load_params(REPO / "config" / "small_interior.yaml")
    ing = ScanIngest(params)
    out = []
    for s in camp.scans:
        s.points = s.points.astype(np.float32).astype(np.float64)
        out.append(ing.process(s))
    return params, camp.truth, out


def _register(params, truth, scans, order):
    """The scans ``order`` through one registration stage, the first as the datum at its true pose, the
    others from priors drawn around the truth with ``SIG``; the last scan's outcome."""
    st = RegistrationStage(params, scans[0].voxel or 0.05)
    rng = np.random.default_rng(3)
    for n, i in enumerate(order):
        st.add_scan(i, scans[i].reduced, scans[i].noise)
        if n == 0:
            out = st.register(i, truth[i], np.diag([0.0, 0.0, 0.0, 1e-8, 1e-8, 0.0]))
        else:
            out = st.register(i, boxplus(truth[i], rng.normal(size=6) * SIG), np.diag(SIG**2))
    return out


def test_area_only_pair_is_the_fallback(two_rooms):
    params, truth, scans = two_rooms
    # with scan_0001 registered, scan_0002 has a pair that passes by voxel count: 0 -> 2 is not needed
    out = _register(params, truth, scans, [0, 1, 2])
    by = {p.a: p.result for p in out.pairs}
    assert by[1].accepted and by[1].overlap_fraction >= 0.1
    r = by[0]
    assert r.overlap_fraction < 0.1 <= r.area_overlap_fraction
    assert not r.accepted and r.reasons[0].startswith("not needed: its overlap passed only by area")
    # alone, the same pair connects the scan, near the truth and within its stated sigma
    out = _register(params, truth, scans, [0, 2])
    (p,) = out.pairs[:1]
    e = delta(p.result.T, inv(truth[0]) @ truth[2])
    print(p.result.summary(), e)
    assert p.result.accepted and p.result.overlap_fraction < 0.1
    assert np.linalg.norm(e[:3]) < 0.002 and np.max(np.abs(e) / p.result.sigmas) < 3.0
