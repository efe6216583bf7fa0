"""The axial search of RegistrationStage._from_prior (core/axial.py) on a simulated corridor pair: the
ICP from a prior 0.5 m off along the corridor's axis stays there (flagged: the axis is weakly
determined), though at the true pose the far end wall fixes it; the 1-D search within the prior
finds the end wall's offset and the fine ICP from there is right.  With a second, equal peak in
the profile the search must not pick one."""

from __future__ import annotations

import numpy as np
import pytest

from tls_registration.core.registration import RegistrationStage
from tls_registration.core.transforms import delta, inv
from tls_registration.core.voxels import reduce


@pytest.fixture(scope="module")
def corridor_pair():
    """Setups 1 and 2 of the corridor scene (x = 9 m and 16 m, yaw 53 / 106 deg; the west end wall
    9-16 m away fixes the axis at the truth), as in bench/icp_robustness.py (seed 0, 120 000 points)."""
    pytest.importorskip("tls_registration.sim.campaign")
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    sc = load_scene("corridor")
    sc.setups = [sc.setups[1], sc.setups[2]]
    return simulate_campaign(sc, seed=0, points_per_scan=120_000)


PRIOR_COV = np.diag([0.25**2] * 3 + [np.radians(0.02) ** 2] * 2 + [np.radians(2.5) ** 2])


def _register(camp, points_b, shift_m, **net):
    """Scan 0 registered at its true pose, scan 1 from a prior ``shift_m`` off along the corridor axis."""
    st = RegistrationStage({"icp": {"preset": "small_interior"}, "network": net}, voxel_size=0.05)
    st.add_scan(0, reduce(camp.scans[0].points, 0.05, viewpoint=np.zeros(3)))
    st.register(0, camp.truth[0], PRIOR_COV)
    axis = camp.T_world_project[:3, :3].T @ np.r_[1.0, 0.0, 0.0]  # the corridor axis (world x), project axes
    T_prior = camp.truth[1].copy()
    T_prior[:3, 3] += shift_m * axis
    st.add_scan(1, reduce(points_b, 0.05, viewpoint=np.zeros(3)))
    out = st.register(1, T_prior, PRIOR_COV)
    return out, inv(camp.truth[0]) @ camp.truth[1]


def _err(T_true, T):
    d = delta(T_true, T)
    return float(np.linalg.norm(d[:3])) * 1e3, float(np.degrees(np.linalg.norm(d[3:])))


def test_corridor_pair_found_along_the_axis(corridor_pair):
    out, T_true = _register(corridor_pair, corridor_pair.scans[1].points, 0.5)
    assert out.accepted
    p = out.accepted[0]
    et, er = _err(T_true, p.result.T)
    print(p.result.summary())
    assert et <= 5.0 and er <= 0.05, (et, er)
    assert p.result.reasons[0].startswith("from the axial search: along"), p.result.reasons
    assert "votes" in p.result.reasons[0] and "ratio" in p.result.reasons[0]
    # without the search the result stays where the prior put it along the axis (flagged there)
    out0, _ = _register(corridor_pair, corridor_pair.scans[1].points, 0.5, axial_search=False)
    et0 = min((_err(T_true, q.result.T)[0] for q in out0.accepted), default=float("inf"))
    assert et0 > 100.0, et0


def test_two_comparable_peaks_not_picked(corridor_pair):
    """Scan 1 with its west end wall seen twice, the copy 0.35 m behind it (two equal walls across the
    axis, within the prior's 3-sigma interval): the profile has two equal peaks and the search does
    not choose - the pair stays flagged (weak axis) or rejected, and its reasons say why."""
    camp = corridor_pair
    P = camp.scans[1].points
    T_wb = camp.T_world_project @ camp.truth[1]
    xw = P @ T_wb[:3, :3].T + T_wb[:3, 3]
    wall = xw[:, 0] < 0.05  # the west end wall's inner face is at world x = 0
    assert wall.sum() > 100
    ghost = xw[wall] - np.r_[0.35, 0.0, 0.0]
    P2 = np.vstack([P, (ghost - T_wb[:3, 3]) @ T_wb[:3, :3]])
    out, T_true = _register(camp, P2, 0.5)
    pairs = out.pairs
    assert pairs
    for p in pairs:
        assert p.result.status in ("flagged", "rejected"), p.result.summary()
    assert any("comparable peaks" in r and "not picked" in r for p in pairs for r in p.result.reasons), [
        p.result.reasons for p in pairs
    ]
    assert not any(r.startswith("from the axial search") for p in pairs for r in p.result.reasons)
    # a flag means "placed, with a covariance that covers its possible error": along the axis the kept
    # result's sigma reaches the farther peak, so its error is within 3 sigma whichever wall is right
    for p in pairs:
        if p.result.accepted:
            d = delta(T_true, p.result.T)
            assert np.max(np.abs(d) / p.result.sigmas) < 3.0, (d, p.result.sigmas, p.result.reasons)
    assert any(
        r.startswith("covariance along") for p in pairs for r in p.result.reasons if p.result.accepted
    ) or not any(p.result.accepted for p in pairs)


def test_prior_far_off_along_the_axis_not_moved_to_the_truth_or_elsewhere(corridor_pair):
    """A prior 3 m off along the axis (a deliberately wrong case of bench/icp_robustness.py): the end
    wall's offset lies outside the prior's 3-sigma interval, so the search finds no peak and the
    result is not accepted unflagged."""
    out, T_true = _register(corridor_pair, corridor_pair.scans[1].points, 3.0)
    for p in out.pairs:
        et, er = _err(T_true, p.result.T)
        assert p.result.status != "accepted" or (et <= 5.0 and er <= 0.05), p.result.summary()
        assert not any(r.startswith("from the axial search") for r in p.result.reasons)


def test_a_non_finite_covariance_is_undetermined_not_a_linalg_error():
    # a degenerate ICP result (NaN covariance) met the axial search's eigen-decomposition at 0.4 m voxels
    # (scanner profile random_3, two_rooms): "LinAlgError: Eigenvalues did not converge" ended the scan
    from tls_registration.core.registration.checks import largest_translation_sigma

    C = np.diag([1e-6, 4e-6, 1e-6, 1e-8, 1e-8, 1e-8])
    s, v = largest_translation_sigma(C)
    assert s == pytest.approx(2e-3) and np.allclose(v, [0, 1, 0])
    C[1, 1] = np.nan
    s, v = largest_translation_sigma(C)
    assert s == np.inf and np.allclose(v, [0, 1, 0])


@pytest.fixture(scope="module")
def courtyard_pair():
    """Setups 0 and 1 of the courtyard scene at 50,000 rays (issue 23's profile-1 link 0->1, seed 101)."""
    pytest.importorskip("tls_registration.sim.campaign")
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    sc = load_scene("courtyard")
    sc.setups = sc.setups[:2]
    return simulate_campaign(sc, seed=101, points_per_scan=50_000)


@pytest.mark.parametrize(
    "dy, why",
    [
        (0.05, "the axial search along it resolves offsets no finer than its vote half-width 25 mm"),
        (-0.10, "the axial search picks its peak no finer than its vote half-width 25 mm"),
    ],
)
def test_courtyard_weak_direction_covers_the_icp_bias(courtyard_pair, dy, why):
    """Issue 23's profile-1 courtyard link 0->1 (50,000 rays, 0.25 m voxels): along y only a few sparse
    facing planes fix the pair, and the ICP stops ~40 mm off the truth there, with a data sigma of 6 mm
    (6.5 sigma: confidently wrong).  Whether the axial search finds the result at its peak (prior +50 mm)
    or moves it to a peak it verifies (prior -100 mm), the result stays weakly determined along y and the
    search resolves offsets no finer than its vote half-width (25 mm): the stated sigma along y is
    floored there and covers the error; the well-determined directions keep their sigmas."""
    camp = courtyard_pair
    v = 0.25
    cov = np.diag([0.031**2] * 3 + [np.radians(0.02) ** 2] * 2 + [np.radians(0.3) ** 2])
    st = RegistrationStage({"icp": {"preset": "urban_outdoor"}}, voxel_size=v)
    st.add_scan(0, reduce(camp.scans[0].points, v, viewpoint=np.zeros(3)))
    st.register(0, camp.truth[0], cov)
    st.add_scan(1, reduce(camp.scans[1].points, v, viewpoint=np.zeros(3)))
    T_prior = camp.truth[1].copy()
    T_prior[:3, 3] += np.r_[0.0, dy, 0.0]
    out = st.register(1, T_prior, cov)
    assert out.accepted
    r = out.accepted[0].result
    d = delta(inv(camp.truth[0]) @ camp.truth[1], r.T)
    z = np.abs(d) / r.sigmas
    assert abs(d[1]) > 0.02, d  # the bias the floor must cover (if the ICP gets better, tighten the test)
    assert z.max() < 3.0, (z, r.reasons)
    assert r.sigmas[1] > 0.024 and r.sigmas[0] < 0.005 and r.sigmas[2] < 0.005, r.sigmas
    assert any(why in w for w in r.reasons), r.reasons
