"""Scanner profiles of the simulator (issue 18): stated noise, patterns, reproducibility, the default unchanged."""

import hashlib
import json
from dataclasses import asdict, replace

import numpy as np
import pytest

from tls_registration import cli
from tls_registration.sim.campaign import simulate_campaign
from tls_registration.sim.scanner import LABEL_SURFACE, ScannerConfig, range_sigma, simulate_scan, true_range_sigma
from tls_registration.sim.scanner_profiles import (
    BEAMS,
    PROFILES,
    RANDOM_RANGES,
    get_profile,
    profile_names,
    random_profile,
)
from tls_registration.sim.scenes import Scene, SetupSpec, box, load_scene

QUIET = dict(mixed_pixel_prob=0.0, flying_point_rate=0.0, people_per_scan=0)


def _wall(d: float) -> Scene:
    """A wall facing the scanner: the plane x = d (a 1 m thick box), 200 m x 200 m."""
    return Scene("wall", [box((d + 0.5, 0.0, 0.0), (1.0, 200.0, 200.0))], [SetupSpec(0.0, 0.0)], people_per_scan=0)


@pytest.mark.parametrize("d", [5.0, 25.0])
@pytest.mark.parametrize("name", [n for n in PROFILES])
def test_profile_spread_across_a_plane_matches_its_stated_noise(name, d):
    """The spread across a plane of each named profile's points is what its noise model states.

    Points within 10 deg of the wall's normal: their offset from the plane x = d is the range error projected
    on the normal, expected 1 sigma = range_sigma(r, cos) * cos (the incidence term included).  Tolerance:
    the standardised offsets' std within 10 % of 1 - with n >= 600 points the std's standard error is
    1/sqrt(2n) <= 2.9 %, so 10 % is 3.5 standard errors; the profile's angular noise adds r sin(10 deg) x 0.01 deg
    at most (0.4 mm at 25 m against >= 12 mm for the 0.01 deg profiles, < 1 % of the variance for the others),
    and a noise model off by 20 % (the issue's bar for an estimate) fails it."""
    prof = get_profile(name)
    cfg = replace(prof.scanner, **QUIET)
    if cfg.pattern != "multibeam":
        cfg.points_per_scan = 150_000  # the profile's own step (down to 0.036 deg) would be ~40 M rays
    scan = simulate_scan(_wall(d), np.eye(4), cfg, np.random.default_rng(7))
    p = scan.points
    r = np.linalg.norm(p, axis=1)
    cos = p[:, 0] / r
    near = (cos > np.cos(np.radians(10.0))) & (scan.attributes["label"] == LABEL_SURFACE)
    assert near.sum() >= 600, near.sum()
    expected = range_sigma(cfg, r[near], cos[near]) * cos[near]
    z = (p[near, 0] - d) / expected
    assert abs(np.std(z) - 1.0) < 0.10, (name, d, np.std(z))
    assert abs(np.mean(z)) < 0.15  # no bias in the model (4 x the mean's standard error 1/sqrt(n))
    # the truth helper the bench uses recomputes the same per-point sigma (no generator draw)
    sig, cos_t = true_range_sigma(scan, cfg, _wall(d), np.eye(4))
    np.testing.assert_allclose(cos_t[near], np.abs(cos[near]), atol=2e-3)
    np.testing.assert_allclose(sig[near], range_sigma(cfg, r[near], cos[near]), rtol=0.01)


def test_incidence_dependence_widens_the_range_noise():
    """c = 1: 1/cos law; at 60 deg incidence the range noise is twice that at normal incidence."""
    cfg = ScannerConfig(range_noise_a_m=0.002, range_noise_b_ppm=0.0, range_noise_incidence=1.0)
    np.testing.assert_allclose(range_sigma(cfg, 10.0, np.cos(np.radians(60.0))), 0.004)
    np.testing.assert_allclose(range_sigma(cfg, 10.0, 1.0), 0.002)
    assert range_sigma(cfg, 10.0, 1e-6) == pytest.approx(0.002 / np.cos(np.radians(80.0)))  # capped


@pytest.mark.parametrize("n", [16, 32, 64])
def test_multibeam_gives_its_rings_at_their_elevations(n):
    scene = load_scene("two_rooms")
    cfg = replace(ScannerConfig(), pattern="multibeam", beam_elevations_deg=BEAMS[n], angular_step_deg=0.4)
    T = np.eye(4)
    T[:3, 3] = scene.setups[2].position
    scan = simulate_scan(scene, T, cfg, np.random.default_rng(1))
    rows, cols = scan.grid_shape
    assert (rows, cols) == (n, 900)
    ring = scan.attributes["ring"]
    assert len(np.unique(ring)) == n  # every beam sees the room
    el = np.degrees(np.arcsin(scan.points[:, 2] / np.linalg.norm(scan.points, axis=1)))
    beams = np.sort(BEAMS[n])
    surf = scan.attributes["label"] == LABEL_SURFACE
    # each point on its beam's cone (angular noise 0.0005 deg, range noise along the ray)
    assert np.abs(el[surf] - beams[ring[surf]]).max() < 0.01


def test_half_sphere_sees_the_front_only():
    scene = load_scene("two_rooms")
    prof = get_profile("robot_sick_half_sphere")
    cfg = replace(prof.scanner, points_per_scan=40_000)
    T = np.eye(4)
    T[:3, 3] = scene.setups[2].position
    scan = simulate_scan(scene, T, cfg, np.random.default_rng(1))
    az = np.degrees(np.arctan2(scan.points[:, 1], scan.points[:, 0]))
    surf = scan.attributes["label"] == LABEL_SURFACE
    assert np.abs(az[surf]).max() < 90.5 and az[surf].min() < -85 and az[surf].max() > 85
    rows, cols = scan.grid_shape
    assert rows * cols == pytest.approx(40_000, rel=0.02)


def test_random_profile_reproducible_and_within_the_ranges():
    assert random_profile(5).to_dict() == random_profile(5).to_dict() == get_profile("random", 5).to_dict()
    assert random_profile(5).to_dict() != random_profile(6).to_dict()
    lo, hi = RANDOM_RANGES["noise_at_10m_mm"]
    s_lo, s_hi = RANDOM_RANGES["angular_step_deg"]
    pats = set()
    for k in range(200):
        p = random_profile(k)
        assert lo <= 1000 * p.noise_at_reference_m <= hi
        assert s_lo <= p.scanner.angular_step_deg <= s_hi
        pats.add((p.scanner.pattern, len(p.scanner.beam_elevations_deg or ())))
    assert pats >= {("sphere", 0), ("half_sphere", 0), ("multibeam", 16), ("multibeam", 32), ("multibeam", 64)}
    with pytest.raises(ValueError, match="one of default"):
        get_profile("no_such_scanner")


def test_cli_random_profile_is_reproducible(tmp_path, capsys):
    scene = load_scene("two_rooms")
    scene_file = tmp_path / "two_setups.yaml"
    replace(scene, setups=scene.setups[:2]).to_yaml(scene_file)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for out in (a, b):
        args = ["simulate", "--scene", str(scene_file), "--out", str(out), "--seed", "3", "--profile", "random"]
        assert cli.main([*args, "--points-per-scan", "3000"]) == 0
    assert a.read_bytes() == b.read_bytes()
    prof = json.loads(a.with_suffix(".scanner_profile.json").read_text())
    want = json.loads(json.dumps(random_profile(3).to_dict()))
    want["scanner"]["points_per_scan"] = 3000  # the file states the grid simulated
    assert prof == want
    assert prof["noise_model"]["sigma_at_reference_m"] == pytest.approx(random_profile(3).noise_at_reference_m)
    assert "scanner profile random_3" in capsys.readouterr().out


def test_cli_lists_the_profiles():
    assert list(cli.PROFILE_NAMES) == profile_names()


def test_default_profile_gives_the_same_points_as_before():
    """The default ScannerConfig (every existing campaign, the baseline bags) is unchanged: the points and
    attributes of three scans hash as they did before the profiles came (commit 5598e55)."""
    assert asdict(PROFILES["default"].scanner) == asdict(ScannerConfig())
    c = simulate_campaign("two_rooms", seed=3, points_per_scan=5000)
    h = hashlib.sha256()
    for s in c.scans[:3]:
        h.update(np.ascontiguousarray(s.points).tobytes())
        for k in sorted(s.attributes):
            h.update(np.ascontiguousarray(s.attributes[k]).tobytes())
    assert h.hexdigest() == "4f654d64530e278d9d3b40052b0fe87a8613cae7bf14dc21e8b882e120a0cd91"
