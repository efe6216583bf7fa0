"""Scan noise (core/noise.py): the range noise and spacing measured from a scan's own data, its fallback,
and the ICP at a noise the old fixed 2 mm would have refused."""

from __future__ import annotations

import numpy as np
import pytest
from test_icp import errors, perturb, pose, room_scene, scan

from tls_registration.core import transforms as tf
from tls_registration.core.icp import ICPConfig, register_pair
from tls_registration.core.noise import (
    NoiseConfig,
    configured_note,
    estimate_noise,
    pair_noise,
    point_spacing,
)
from tls_registration.core.registration import RegistrationStage
from tls_registration.core.voxels import reduce

TA = pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2)
TB = pose(4.0, 2.8, 1.4, 75.0, -0.2, 0.4)


@pytest.mark.parametrize("noise_m", [0.0005, 0.002, 0.01, 0.02])
def test_noise_estimate_within_20_percent_of_the_truth(noise_m):
    pts = scan(room_scene("a"), TA, 80_000, noise_m=noise_m, ppm=0.0, seed=1)
    n = estimate_noise(reduce(pts, 0.05, viewpoint=np.zeros(3)))
    assert not n.fallback, n.reason
    assert n.sigma_m == pytest.approx(noise_m, rel=0.2), n.text()
    assert n.n_voxels >= NoiseConfig().min_voxels


def test_too_few_planar_voxels_fall_back_with_a_reason():
    rng = np.random.default_rng(0)
    # a small cloud of scattered points (vegetation-like): no planar voxel holds 20 points
    pts = rng.uniform(-0.5, 0.5, (3000, 3)) + np.array([5.0, 0.0, 0.0])
    n = estimate_noise(reduce(pts, 0.05, viewpoint=np.zeros(3)), NoiseConfig(default_m=0.003))
    assert n.fallback
    assert n.sigma_m == 0.003
    assert "too few planar voxels" in n.reason and "default 3.0 mm" in n.reason
    assert n.values()["noise_fallback"] == "true" and "noise_reason" in n.values()


def test_point_spacing_of_an_organised_and_an_unorganised_scan():
    # an organised 0.1 deg grid on a sphere of 10 m: 17.5 mm spacing
    az = np.radians(np.arange(0, 36, 0.1))
    el = np.radians(np.arange(-10, 10, 0.1))
    A, E = np.meshgrid(az, el)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    pts = 10.0 * d
    sp, step, how = point_spacing(pts, A.shape)
    assert how == "grid" and step[0] == pytest.approx(0.1, rel=0.05) and step[1] == pytest.approx(0.1, rel=0.05)
    assert sp == pytest.approx(10.0 * np.radians(0.1), rel=0.05)
    sp2, step2, how2 = point_spacing(pts)
    assert how2 == "nearest neighbour" and sp2 == pytest.approx(sp, rel=0.1)


def test_pair_noise_and_the_configured_note():
    assert pair_noise(0.002, 0.002) == pytest.approx(0.002)
    assert pair_noise(0.001, 0.007) == pytest.approx(0.005)
    assert pair_noise(0.0005, 0.0005) == pytest.approx(NoiseConfig().floor_m)  # the floor
    assert pair_noise(0.0005, 0.0005, floor_m=0.0) == pytest.approx(0.0005)
    assert configured_note(0.002, 0.010) is not None and "5 x" not in configured_note(0.002, 0.010)
    assert "0.2 x the measured 10.00 mm" in configured_note(0.002, 0.010)
    assert configured_note(0.002, 0.004) is None


def test_a_scan_with_five_times_the_old_default_noise_registers():
    sc = room_scene("a")
    A = scan(sc, TA, 100_000, noise_m=0.010, ppm=0.0, seed=1)
    B = scan(sc, TB, 100_000, noise_m=0.010, ppm=0.0, seed=2)
    T_true = tf.inv(TA) @ TB
    T0 = perturb(T_true, 0.05, 1.0)
    res = register_pair(A, B, T0, ICPConfig())  # noise_m None: measured
    et, er = errors(res.T, T_true)
    assert res.accepted, res.summary()
    assert et < 0.003 and er < 0.05, res.summary()
    # its stated sigma is no tenth of a millimetre: the error is within 5 sigma on every axis
    d = tf.delta(T_true, res.T)
    assert np.all(np.abs(d) <= 5.0 * res.sigmas + 1e-4), (d, res.sigmas)
    # the old fixed 2 mm refuses the same pair
    old = register_pair(A, B, T0, ICPConfig(noise_m=0.002))
    assert not old.accepted and "configured noise 2.0 mm" in " ".join(old.reasons)


def test_the_registration_stage_uses_each_scans_noise_and_notes_a_far_configured_value():
    sc = room_scene("a")
    A = reduce(scan(sc, TA, 60_000, noise_m=0.008, ppm=0.0, seed=1), 0.05, viewpoint=np.zeros(3))
    B = reduce(scan(sc, TB, 60_000, noise_m=0.002, ppm=0.0, seed=2), 0.05, viewpoint=np.zeros(3))
    st = RegistrationStage({})
    st.add_scan(0, A)
    st.add_scan(1, B)
    cfg, note = st.pair_config(st.config, 0, 1)
    truth = pair_noise(0.008, 0.002)
    assert note is None and cfg.noise_m == pytest.approx(truth, rel=0.2)
    st2 = RegistrationStage({"icp": {"noise_m": 0.0005}})
    st2.add_scan(0, A)
    st2.add_scan(1, B)
    cfg2, note2 = st2.pair_config(st2.config, 0, 1)
    assert cfg2.noise_m == 0.0005 and note2 is not None and "configured noise 0.50 mm" in note2


def test_the_ingest_status_record_carries_the_noise():
    from tls_registration.app import records
    from tls_registration.app.ingest import CloudIngest
    from tls_registration.core.scan import Scan

    pts = scan(room_scene("a"), TA, 60_000, noise_m=0.004, ppm=0.0, seed=1)
    ing = CloudIngest({})
    res = ing.process(Scan(index=0, stamp_ns=1, points=pts))
    rec = records.ingest_record(res, len(pts), 1)
    assert rec["values"]["noise_fallback"] == "false"
    assert float(rec["values"]["noise_mm"]) == pytest.approx(4.0, rel=0.2)
    assert float(rec["values"]["spacing_mm"]) > 0
    assert "; noise " in rec["message"] and "planar voxels" in rec["message"]


def _simulated_scan(a_m: float, b_ppm: float, rays: int = 300_000, c: float = 0.0, with_cos: bool = False):
    """One setup of the simulator's large_hall with a range-dependent profile (incidence term ``c``, no mixed
    or flying points): the points and the simulator's own per-point true range sigma (and incidence cosine)."""
    from dataclasses import replace

    from tls_registration.sim.campaign import make_setups
    from tls_registration.sim.raycast import RayCaster
    from tls_registration.sim.scanner import LABEL_SURFACE, ScannerConfig, simulate_scan, true_range_sigma
    from tls_registration.sim.scenes import load_scene

    scene = load_scene("large_hall")
    scene = replace(scene, setups=scene.setups[:1], people_per_scan=0)
    cfg = ScannerConfig(
        points_per_scan=rays,
        range_noise_a_m=a_m,
        range_noise_b_ppm=b_ppm,
        range_noise_incidence=c,
        mixed_pixel_prob=0.0,
        flying_point_rate=0.0,
    )
    st = make_setups(scene, 0, cfg)[0]
    caster = RayCaster(scene.primitives)
    s = simulate_scan(scene, st.T_world_scanner, cfg, np.random.default_rng(0), caster=caster)
    sig, cos = true_range_sigma(s, cfg, scene, st.T_world_scanner, caster)
    surf = s.attributes["label"] == LABEL_SURFACE
    if with_cos:
        return s.points, s.points[surf], sig[surf], cos[surf]
    return s.points, s.points[surf], sig[surf]


def test_the_range_model_a_plus_b_r_follows_a_simulated_profile_with_b_above_0():
    """1 mm + 500 ppm: 2.5 mm at 3 m, 15 mm at 28 m. The model measured from the scan's own voxels gives a
    and b within 20 % and the noise at every surface point within 20 % of the simulator's truth; a constant
    would be off by 2-5 x at the ends."""
    pts, surf, sig = _simulated_scan(0.001, 500.0)
    n = estimate_noise(reduce(pts, 0.1, viewpoint=np.zeros(3)))
    assert not n.fallback, n.reason
    assert n.b == pytest.approx(500e-6, rel=0.2), n.text()
    assert n.a_m == pytest.approx(0.001, rel=0.2), n.text()
    ratio = n.at_range(np.linalg.norm(surf, axis=1)) / sig
    assert np.mean(np.abs(ratio - 1.0) <= 0.2) >= 0.95, (n.text(), np.percentile(ratio, [5, 50, 95]))
    assert "ppm x range" in n.text()


def test_a_floor_on_a_voxel_face_does_not_halve_the_noise_estimate():
    """The simulated hall's floor lies exactly 1.5 m below the levelled scanner: on a face of the scanner-
    centred grid, each floor voxel holds half the noise distribution (spread 0.6 sigma). Merged with their face
    neighbours (core/noise.py face_merged) the voxels give the simulator's 2.5 mm within 10 %, at 0.1 m voxels
    (the floor's level) and 0.2 m; no range slope is found where there is none."""
    pts, _, sig = _simulated_scan(0.0025, 0.0)
    assert np.allclose(sig, 0.0025)
    for v in (0.1, 0.2):
        n = estimate_noise(reduce(pts, v, viewpoint=np.zeros(3)))
        assert n.sigma_m == pytest.approx(0.0025, rel=0.1), (v, n.text())
        assert n.b == 0.0, n.text()


def test_the_incidence_term_follows_a_simulated_profile_whose_noise_grows_at_grazing_incidence():
    """3 mm x (1 + 0.6 (1 / cos i - 1)) at 30,000 rays (the scanner-profile bench's budget), reduced at 0.2 m:
    a quarter of the hall's points (its far floor) lie beyond 70 deg of incidence, where the noise is up to
    3.9 x the facing walls' (median 4.7 mm, 90th percentile 11.6 mm). The model from the voxels facing the
    scanner alone (no incidence term) was 0.64 of the truth at the median point; with the incidence term
    fitted to the planar voxels down to 75 deg: c within 0.2 (0.61) and the noise at the median point within
    20 % (1.01); the same scan without an incidence term gives c = 0. (sigma_m, the median over the scan's
    voxels at their own incidence, is 0.86 of the truth's median either way: a far floor voxel's normal is
    rarely a plane's at 30,000 rays.)"""
    for c_true in (0.6, 0.0):
        pts, surf, sig, cos = _simulated_scan(0.003, 0.0, rays=30_000, c=c_true, with_cos=True)
        n = estimate_noise(reduce(pts, 0.2, viewpoint=np.zeros(3)))
        assert not n.fallback, n.reason
        assert n.c == pytest.approx(c_true, abs=0.2), n.text()
        ratio = n.at_range(np.linalg.norm(surf, axis=1), cos) / sig
        assert abs(np.median(ratio) - 1.0) <= 0.2, (c_true, n.text(), np.percentile(ratio, [5, 50, 95]))
        assert n.sigma_m == pytest.approx(float(np.median(sig)), rel=0.2), (c_true, n.text(), np.median(sig))
        if c_true == 0:
            assert n.c == 0.0 and "cos(incidence)" not in n.text()
        else:
            assert "cos(incidence)" in n.text() and float(n.values()["noise_c_incidence"]) == pytest.approx(
                n.c, abs=1e-3
            )
