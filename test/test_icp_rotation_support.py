"""The rotation counterpart of the informative normals (core/icp/correspondences.py ``informative_arms``):
a floor's planes carry no heading, whatever their number.

The pair of the scanner-profile bench (issue 18) that failed in 9 of 10 profiles: the large hall's
scan_0000 (outdoors at the gate) -> scan_0001 (in the gate) at 30,000 rays (random_0: 1.3 deg steps,
7 mm noise) at the 0.4 m voxel ``scene_preset: auto`` takes. The scans share the floor, and a few
walls seen through the 4 m gate; nothing across the gate faces scan_0000 but the jambs' 0.3 m reveals
(a line of points, no plane). At the 0.4 m voxel 773 of the 779 matches are floor, and the strips at the
rim of scan_0000's blind cone under its tripod have normals tilted 5-7 deg by the noise: they claimed a
heading (0.4-0.7 deg sigma) and pulled it, so that the ICP *from the true pose* walked 31 deg of yaw
(rejected), 4 deg without the coarse stage (5 sigma: confidently wrong), 8 deg at 0.2 m (21 sigma,
accepted as flagged). Now their heading rows are dropped, the heading and both horizontal translations
are the prior's, with the prior's sigma: an honest flag."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tls_registration.core import icp
from tls_registration.core.icp.correspondences import informative_arms
from tls_registration.core.transforms import boxplus, delta, inv

#: the start's covariance: the two scans' priors (0.25 m, 0.5 deg tilt, 4 deg heading each) combined
P = np.diag([2 * 0.25**2] * 3 + [2 * np.radians(0.5) ** 2] * 2 + [2 * np.radians(4.0) ** 2])


@pytest.fixture(scope="module")
def gate_pair():
    pytest.importorskip("tls_registration.sim.campaign")
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scanner_profiles import random_profile
    from tls_registration.sim.scenes import load_scene

    scanner = replace(random_profile(0).scanner, points_per_scan=30_000)
    scene = load_scene("large_hall")
    camp = simulate_campaign(replace(scene, setups=scene.setups[:2]), seed=0, scanner=scanner)
    a, b = (s.points.astype(np.float32).astype(np.float64) for s in camp.scans[:2])
    return a, b, inv(camp.truth[0]) @ camp.truth[1]


def _z(res, T_true):
    d = delta(T_true, res.T)
    return d / res.sigmas, 1e3 * float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))


@pytest.mark.parametrize("start", ["truth", "prior"])
def test_gate_pair_is_an_honest_flag(gate_pair, start):
    a, b, T_ab = gate_pair
    d0 = np.zeros(6) if start == "truth" else np.r_[0.2, -0.15, 0.1, 0.004, -0.006, np.radians(3.5)]
    res = icp.register_pair(a, b, boxplus(T_ab, d0), icp.ICPConfig.at_voxel(0.4), prior_cov=P)
    z, mm, deg = _z(res, T_ab)
    assert res.status == "flagged", res.reasons
    # not confidently wrong: every axis within 3 sigma of the truth
    assert np.max(np.abs(z)) < 3, z
    # the heading stays where the start put it (from the truth: within 0.1 deg, was 31 deg away) ...
    assert abs(np.degrees(delta(boxplus(T_ab, d0), res.T)[5])) < 0.1, res.T
    # ... and is stated as the prior's: the data do not determine it, nor the two horizontal translations
    assert np.degrees(res.sigmas[5]) > 0.9 * np.degrees(np.sqrt(P[5, 5])), np.degrees(res.sigmas[5])
    assert np.all(res.sigmas[:2] > 0.3), res.sigmas
    assert any(r.startswith("rotation about (-0.00, -0.00, 1.00) weakly determined") for r in res.reasons)
    assert any(r.startswith("rotation about (") and "the prior is kept there" in r for r in res.reasons), res.reasons
    # the floor fixes height, roll and pitch
    assert res.sigmas[2] < 1e-3 and np.all(np.degrees(res.sigmas[3:5]) < 0.01), res.sigmas
    if start == "truth":
        assert mm < 5 and deg < 0.05, (mm, deg)


def _floor_and_walls(n_walls: int, seed: int = 0):
    """Rotation rows ``(R p) x n`` of 800 floor planes (normals tilted by 0.05 rad of noise, arms up to
    5 m) and ``n_walls`` wall planes 8 m away (normals horizontal, 0.05 rad off the radial: arms of 0.4 m), with
    weights 1."""
    rng = np.random.default_rng(seed)
    q = np.c_[rng.uniform(-5, 5, (800, 2)), np.full(800, -1.5)]
    nt = np.c_[rng.normal(0, 0.05, (800, 2)), np.ones(800)]
    ang = rng.uniform(0, 2 * np.pi, n_walls)
    qw = np.c_[8 * np.cos(ang), 8 * np.sin(ang), rng.uniform(-1, 2, n_walls)]
    nw = np.c_[-np.cos(ang + 0.05), -np.sin(ang + 0.05), np.zeros(n_walls)]
    q, nt = np.r_[q, qw], np.r_[nt, nw]
    nt /= np.linalg.norm(nt, axis=1)[:, None]
    return np.cross(q, nt), nt, np.ones(len(q)), np.ones(len(q), bool)


def test_floor_alone_gives_no_heading():
    J, nt, w, inl = _floor_and_walls(5)
    Jc, taken = informative_arms(J, nt, w, inl, min_support=10)
    # fewer than 10 planes see the heading: taken out entirely (the prior's there, with a prior)
    assert len(taken) == 1 and abs(taken[0][5]) > 0.999 and np.allclose(taken[0][:3], 0)
    u = taken[0][3:]
    assert np.allclose(Jc @ u, 0, atol=1e-9)
    # roll and pitch (the floor's) kept: the rows change only along u
    assert np.allclose(Jc + np.outer(J @ u, u), J, atol=1e-12)


def test_floor_heading_dropped_where_walls_see_it():
    """30 walls see the heading, but most of the raw information about the vertical is the floor's noise:
    the floor's heading rows are dropped, the walls' kept."""
    J, nt, w, inl = _floor_and_walls(30)
    assert np.sum(J[:800, 2] ** 2) > 2 * np.sum(J[800:, 2] ** 2)
    Jc, taken = informative_arms(J, nt, w, inl, min_support=10)
    assert taken == []
    assert np.sum(Jc[:800, 2] ** 2) < 0.02 * np.sum(J[:800, 2] ** 2)
    assert np.array_equal(Jc[800:], J[800:])


def test_walls_enough_nothing_changes():
    J, nt, w, inl = _floor_and_walls(400)
    Jc, taken = informative_arms(J, nt, w, inl, min_support=10)
    assert taken == [] and np.array_equal(Jc, J)
