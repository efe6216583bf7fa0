"""Simulated campaigns: ground truth consistency, frames, timeline, flags, scene library."""

import csv
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tls_registration.core.transforms import apply, inv, rpy_of
from tls_registration.sim.campaign import T0_NS, make_setups, simulate_campaign
from tls_registration.sim.scanner import LABEL_SURFACE, ScannerConfig
from tls_registration.sim.scenes import BUILDERS, Scene, load_scene


@pytest.fixture(scope="module")
def camp():
    return simulate_campaign("two_rooms", seed=4, points_per_scan=150_000)


def _surface(scan, T):
    return apply(T, scan.points[scan.attributes["label"] == LABEL_SURFACE])


def _plane_residuals(pa, pb):
    """For points pb: nearest local plane of pa (PCA of 10 neighbours); returns pb, centres, normals."""
    tree = cKDTree(pa)
    dist, _ = tree.query(pb)
    pb = pb[dist < 0.02]  # shared surfaces only
    _, nn = tree.query(pb, k=10)
    nbh = pa[nn]
    cen = nbh.mean(1)
    cov = np.einsum("nki,nkj->nij", nbh - cen[:, None], nbh - cen[:, None])
    w, v = np.linalg.eigh(cov)
    planar = w[:, 0] < 0.05 * w[:, 1]
    return pb[planar], cen[planar], v[planar, :, 0]


@pytest.mark.parametrize("a,b", [(2, 3), (3, 4), (4, 5), (6, 7)])
def test_truth_makes_overlapping_scans_agree_to_noise(camp, a, b):
    """Points of scan b, mapped by the truth into the project frame, lie on scan a's surfaces: the
    point-to-plane distances are at the noise level, and the rigid correction that a point-to-plane
    least-squares step would apply is below 2.5 mm / 0.01 deg (single step, nearest-neighbour bias)."""
    pa = _surface(camp.scans[a], camp.truth[a])
    pb = _surface(camp.scans[b], camp.truth[b])[::10]
    p, c, n = _plane_residuals(pa, pb)
    r = ((p - c) * n).sum(1)
    assert len(r) > 2000
    assert np.median(np.abs(r)) < 0.002  # sigma ~1.6 mm per point
    # one Gauss-Newton step of point-to-plane ICP: n.(p + dphi x p + dt - c) = 0
    ctr = p.mean(0)
    A = np.hstack([n, np.cross(p - ctr, n)])
    x, *_ = np.linalg.lstsq(A, -r, rcond=None)
    assert np.linalg.norm(x[:3]) < 0.0025  # a 1 cm error shows as ~7 mm per axis
    assert np.degrees(np.linalg.norm(x[3:])) < 0.01


def test_project_frame_is_first_setup_levelled(camp):
    T0 = camp.truth[0]
    assert np.allclose(T0[:3, 3], 0.0, atol=1e-12)
    assert abs(rpy_of(T0)[2]) < 1e-9
    assert np.allclose(camp.T_world_project[:3, 2], [0, 0, 1])
    assert np.allclose(camp.T_world_project[:3, 3], camp.setups[0].T_world_scanner[:3, 3])
    for T, st in zip(camp.truth, camp.setups):
        np.testing.assert_allclose(camp.T_world_project @ T, st.T_world_scanner, atol=1e-12)


def test_tilts_within_bounds(camp):
    cfg = ScannerConfig()
    for T in camp.truth:
        tilt = math.degrees(math.acos(np.clip(T[2, 2], -1, 1)))
        assert cfg.residual_tilt_deg[0] - 1e-9 <= tilt <= cfg.residual_tilt_deg[1] + 1e-9
    st = make_setups(load_scene("targets"), seed=1)
    tilts = [math.degrees(math.acos(np.clip(s.T_world_scanner[2, 2], -1, 1))) for s in st]
    assert tilts[-1] == pytest.approx(3.0, abs=1e-9)  # the unlevelled setup
    assert max(tilts[:-1]) <= 0.05 + 1e-9


def test_timeline_and_stamps(camp):
    prev_end = None
    assert camp.setups[0].t_start_ns == T0_NS + 3_000_000_000
    for sc, st in zip(camp.scans, camp.setups):
        assert sc.stamp_ns == st.t_start_ns
        assert st.t_end_ns - st.t_start_ns == 20_000_000_000
        if prev_end is not None:
            gap = (st.t_start_ns - prev_end) / 1e9
            assert 13.0 <= gap <= 23.0 + 1e-6  # carry 10-20 s + settle 3 s (all walks < 15 m)
        prev_end = st.t_end_ns


def test_setup_flags_from_scene(camp):
    sky = [s.sky_open for s in camp.setups]
    assert sky == [True] + [False] * 7 + [True, True]
    assert all(s.rtk == s.sky_open for s in camp.setups)
    dist = [np.linalg.norm(s.mag_disturbance_T) for s in camp.setups]
    assert dist[6] > 1e-6  # 0.9 m from the steel shelf
    assert dist[2] == 0.0 and dist[0] == 0.0


def test_determinism():
    a = simulate_campaign("corridor", seed=9, points_per_scan=20_000)
    b = simulate_campaign("corridor", seed=9, points_per_scan=20_000)
    c = simulate_campaign("corridor", seed=10, points_per_scan=20_000)
    for sa, sb in zip(a.scans, b.scans):
        np.testing.assert_array_equal(sa.points, sb.points)
        np.testing.assert_array_equal(sa.attributes["reflectance"], sb.attributes["reflectance"])
    for ta, tb in zip(a.truth, b.truth):
        np.testing.assert_array_equal(ta, tb)
    assert [s.t_start_ns for s in a.setups] == [s.t_start_ns for s in b.setups]
    assert not np.allclose(a.truth[1], c.truth[1], atol=0, rtol=0)
    np.testing.assert_array_equal(a.sensors.imu_accel, b.sensors.imu_accel)


def test_control_points_csv(tmp_path):
    c = simulate_campaign("targets", seed=2, points_per_scan=10_000)
    assert len(c.control_points) == 14
    path = c.write_control_points_csv(tmp_path / "cp.csv")
    rows = list(csv.DictReader(path.open()))
    assert [r["name"] for r in rows] == [cp["name"] for cp in c.control_points]
    T_pw = inv(c.T_world_project)
    for r, cp, sc in zip(rows, c.control_points, c.scene.control_points):
        xyz = np.array([float(r["x"]), float(r["y"]), float(r["z"])])
        np.testing.assert_allclose(cp["xyz_project"], apply(T_pw, np.array([sc.xyz]))[0], atol=1e-12)
        assert np.abs(xyz - cp["xyz_project"]).max() < 5 * cp["sigma_m"] + 1e-4
        assert float(r["sigma"]) == pytest.approx(cp["sigma_m"])
    # retro-reflective targets return > 0 dB
    refl = np.concatenate([s.attributes["reflectance"] for s in c.scans])
    assert (refl > 0).sum() > 20


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_scene_library_valid(name):
    # the generators of long campaigns at a size the checks below (every setup against every solid) take
    # in seconds; their full size has its own tests (test_long_building.py)
    kw = {"n_setups": 50} if name in ("scaled_interior", "long_building") else {}
    scene = load_scene(name, **kw)
    assert len(scene.setups) >= 5
    solids = [p for p in scene.primitives if p.kind != "plane"]
    for s in scene.setups:  # scanner head and tripod foot are in free space
        for z in (s.floor_z + s.height, s.floor_z + 0.3):
            p = np.array([s.x, s.y, z])
            assert min(pr.distance_to(p) for pr in solids) > 0.05, (name, s)
    steps = [math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(scene.setups, scene.setups[1:])]
    assert max(steps) < 12.0
    # YAML round trip
    back = Scene.from_yaml(scene.to_yaml())
    assert len(back.primitives) == len(scene.primitives) and back.setups == scene.setups
    for p, q in zip(scene.primitives, back.primitives):
        assert p.kind == q.kind and np.allclose(p.center, q.center, atol=1e-6) and np.allclose(p.size, q.size)


def test_scaled_and_loop_campaigns():
    assert len(load_scene("scaled_interior", n_setups=200).setups) == 200
    big = Scene.from_yaml("generator: scaled_interior\nparams: {n_setups: 50}\n")
    assert len(big.setups) == 50
    loop = load_scene("loop_block")
    s0, s1 = loop.setups[0], loop.setups[-1]
    assert math.hypot(s1.x - s0.x, s1.y - s0.y) < 1.5 and len(loop.setups) > 20
    two = load_scene("two_rooms")
    assert sum("doorway" in s.note for s in two.setups) >= 3 and len(two.setups) >= 9
    assert not load_scene("small_interior", violate_dead_end=True).flags["anchor_return"]


@pytest.mark.parametrize(
    "name",
    [
        "two_rooms",
        "small_interior",
        "large_hall",
        "corridor",
        "courtyard",
        "courtyard_georef",
        "sparse_outdoor",
        "targets",
        "loop_block",
    ],
)
def test_yaml_files_match_builders(name):
    from tls_registration.sim.scenes import SCENE_DIR

    built, stored = load_scene(name), Scene.from_yaml(SCENE_DIR / f"{name}.yaml")
    assert stored.to_dict() == Scene.from_yaml(built.to_yaml()).to_dict()
