"""Simulator geometry: ray caster against brute force, and the scanner model against its configuration."""

import math

import numpy as np
import pytest

from tls_registration.core.transforms import make_T
from tls_registration.sim.raycast import RayCaster
from tls_registration.sim.scanner import (
    LABEL_FLYING,
    LABEL_MIXED,
    LABEL_MOVING,
    LABEL_SURFACE,
    ScannerConfig,
    levelled_rotation,
    simulate_scan,
)
from tls_registration.sim.scenes import (
    Scene,
    SetupSpec,
    box,
    cylinder,
    disc,
    ground,
    load_scene,
    sphere,
    square,
)

CLEAN = dict(angular_noise_deg=0.0, mixed_pixel_prob=0.0, flying_point_rate=0.0, people_per_scan=0)


def _scene(prims, people=0, free=()):
    return Scene("test", list(prims), [SetupSpec(0.0, 0.0)], free_areas=list(free), people_per_scan=people)


def _brute(caster, o, D, max_range=np.inf):
    best = np.full(len(D), np.inf)
    for c in caster._c:
        t = c.intersect(o, D)
        np.minimum(best, t, out=best)
    best[best > max_range] = np.inf
    return best


@pytest.mark.parametrize("name", ["two_rooms", "courtyard", "targets"])
def test_raycast_culling_matches_brute_force(name):
    scene = load_scene(name)
    caster = RayCaster(scene.primitives, chunk=4096)
    rng = np.random.default_rng(1)
    D = rng.normal(size=(20000, 3))
    D /= np.linalg.norm(D, axis=1)[:, None]
    for st in scene.setups[:3]:
        o = st.position
        hits = caster.cast(o, D, 300.0)
        ref = _brute(caster, o, D, 300.0)
        np.testing.assert_array_equal(np.isfinite(hits.range), np.isfinite(ref))
        f = np.isfinite(ref)
        np.testing.assert_allclose(hits.range[f], ref[f], rtol=0, atol=1e-9)
        # normals are unit and face the origin
        assert np.allclose(np.linalg.norm(hits.normal[f], axis=1), 1.0)
        assert ((hits.normal[f] * D[f]).sum(1) <= 1e-9).all()
        # vectorised culling windows equal the per-primitive reference
        for _, i, w in caster.windows(o):
            assert np.allclose(w, caster._c[i].window(o))


def test_primitive_intersections_analytic():
    o = np.zeros(3)
    prims = [
        box((5, 0, 0), (1, 2, 2), yaw_deg=30.0),
        cylinder(0, 5, 0.5, -1, 1),
        sphere((0, -5, 0), 0.5),
        disc((-5, 0, 0), (1, 0, 0), 0.3),
        square((0, 0, 5), (0, 0, -1), 0.2),
        ground(-2.0),
    ]
    c = RayCaster(prims)
    D = np.array([[1, 0, 0], [0, 1, 0], [0, -1, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]], float)
    h = c.cast(o, D)
    half_diag = 0.5 / math.cos(math.radians(30))  # slab of a 30 deg rotated box (|x| < 0.5 / cos)
    np.testing.assert_allclose(h.range, [5 - half_diag, 4.5, 4.5, 5.0, 5.0, 2.0], atol=1e-9)
    np.testing.assert_array_equal(h.prim, [0, 1, 2, 3, 4, 5])
    np.testing.assert_allclose(h.normal[1], [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(h.normal[5], [0, 0, 1], atol=1e-9)


@pytest.mark.parametrize("dist", [5.0, 20.0, 60.0])
def test_range_noise_sigma_matches_config(dist):
    cfg = ScannerConfig(points_per_scan=150_000, **CLEAN)
    scene = _scene([box((dist + 0.5, 0, 0), (1.0, 200, 200))])
    scan = simulate_scan(scene, np.eye(4), cfg, np.random.default_rng(3))
    p = scan.points
    u = p / np.linalg.norm(p, axis=1)[:, None]
    near_normal = u[:, 0] > 0.97  # points near normal incidence on the plane x = dist
    r_true = dist / u[near_normal, 0]
    resid = np.linalg.norm(p[near_normal], axis=1) - r_true
    expected = cfg.range_noise_a_m + cfg.range_noise_b_ppm * 1e-6 * dist
    assert near_normal.sum() > 500
    assert abs(resid.mean()) < 0.2 * expected
    assert abs(resid.std() / expected - 1.0) < 0.10


def _edge_scene(wall_x=7.0):
    prims = [box((wall_x + 0.5, 0, 0), (1.0, 40, 40), refl=-8), box((4.0, 0.0, 0.0), (0.5, 1.5, 1.5), refl=-10)]
    return _scene(prims)


def test_mixed_pixels_rate_and_position():
    scene = _edge_scene()
    base = dict(
        points_per_scan=120_000,
        range_noise_a_m=0.0,
        range_noise_b_ppm=0.0,
        angular_noise_deg=0.0,
        flying_point_rate=0.0,
        people_per_scan=0,
    )
    runs = {
        p: simulate_scan(scene, np.eye(4), ScannerConfig(mixed_pixel_prob=p, **base), np.random.default_rng(5))
        for p in (0.0, 0.4, 1.0)
    }
    n_edge = int((runs[1.0].attributes["label"] == LABEL_MIXED).sum())
    n_mixed = int((runs[0.4].attributes["label"] == LABEL_MIXED).sum())
    assert (runs[0.0].attributes["label"] == LABEL_MIXED).sum() == 0
    assert n_edge > 200
    assert abs(n_mixed / n_edge - 0.4) < 3 * math.sqrt(0.4 * 0.6 / n_edge) + 0.01
    # every mixed pixel lies between the foreground box (~3.75 m) and the background wall (~7 m) along its
    # ray: strictly between the smallest and largest true range of its grid neighbourhood
    clean, mix = runs[0.0], runs[0.4]
    rows, cols = clean.grid_shape
    R = np.full((cols, rows), np.nan)
    R[clean.attributes["column"], clean.attributes["ring"]] = np.linalg.norm(clean.points, axis=1)
    m = mix.attributes["label"] == LABEL_MIXED
    r = np.linalg.norm(mix.points[m], axis=1)
    c, w = mix.attributes["column"][m].astype(int), mix.attributes["ring"][m].astype(int)
    nb = np.stack(
        [R[c, w], R[(c + 1) % cols, w], R[c - 1, w], R[c, np.minimum(w + 1, rows - 1)], R[c, np.maximum(w - 1, 0)]]
    )
    assert (r > np.nanmin(nb, 0) + 1e-6).all() and (r < np.nanmax(nb, 0) - 1e-6).all()
    assert ((r > 3.7) & (r < 7.7)).all()
    # pulse-shape deviation separates them from surface points
    dev = mix.attributes["deviation"]
    assert (dev[m] > 20).all() and (dev[mix.attributes["label"] == LABEL_SURFACE] <= 8).all()
    # echoes further apart than the multi-target separation do not mix
    far = simulate_scan(
        _edge_scene(12.0), np.eye(4), ScannerConfig(mixed_pixel_prob=1.0, **base), np.random.default_rng(5)
    )
    assert (far.attributes["label"] == LABEL_MIXED).sum() == 0


def test_flying_points_and_moving_objects():
    scene = _scene([ground(0.0), box((8, 0, 1.5), (0.3, 30, 3))], people=3, free=[(2, -5, 6, 5)])
    cfg = ScannerConfig(points_per_scan=100_000, flying_point_rate=2e-3)
    s1 = simulate_scan(scene, make_T(t=[0, 0, 1.5]), cfg, np.random.default_rng(1))
    s2 = simulate_scan(scene, make_T(t=[0, 0, 1.5]), cfg, np.random.default_rng(2))
    rows, cols = s1.grid_shape
    lab = s1.attributes["label"]
    n_fly = (lab == LABEL_FLYING).sum()
    assert abs(n_fly / (rows * cols) - 2e-3) < 0.5e-3
    assert (np.linalg.norm(s1.points[lab == LABEL_FLYING], axis=1) >= cfg.min_range_m).all()
    # people are labelled, stand in the free area and move between scans
    for s in (s1, s2):
        mv = s.points[s.attributes["label"] == LABEL_MOVING]
        assert len(mv) > 100
        assert (mv[:, 0] > 1.5).all() and (mv[:, 0] < 6.5).all() and (mv[:, 2] > -1.55).all()
    c1 = s1.points[s1.attributes["label"] == LABEL_MOVING].mean(0)
    c2 = s2.points[s2.attributes["label"] == LABEL_MOVING].mean(0)
    assert np.linalg.norm(c1 - c2) > 0.1


def test_scan_attributes_grid_and_determinism():
    scene = load_scene("two_rooms")
    cfg = ScannerConfig(points_per_scan=60_000)
    T = make_T(levelled_rotation(30.0, 0.03, 10.0), scene.setups[2].position)
    a = simulate_scan(scene, T, cfg, np.random.default_rng(42), index=3, stamp_ns=123)
    b = simulate_scan(scene, T, cfg, np.random.default_rng(42), index=3, stamp_ns=123)
    c = simulate_scan(scene, T, cfg, np.random.default_rng(43), index=3, stamp_ns=123)
    np.testing.assert_array_equal(a.points, b.points)
    for k in a.attributes:
        np.testing.assert_array_equal(a.attributes[k], b.attributes[k])
    assert not np.array_equal(a.points[:1000], c.points[:1000]) if len(a) == len(c) else True
    rows, cols = a.grid_shape
    assert rows * cols == pytest.approx(60_000, rel=0.02)
    at = a.attributes
    assert at["reflectance"].dtype == np.float32 and at["deviation"].dtype == np.float32
    assert at["label"].dtype == np.uint8 and at["ring"].dtype == np.uint16 and at["column"].dtype == np.uint32
    assert a.points.dtype == np.float64 and a.frame_id == "riegl_vz_socs" and a.stamp_ns == 123
    assert at["ring"].max() < rows and at["column"].max() < cols
    key = at["column"].astype(np.int64) * rows + at["ring"]
    assert len(np.unique(key)) == len(key) and (np.diff(key) > 0).all()
    # elevation window (tripod shadow below -45 deg) and range gate
    r = np.linalg.norm(a.points, axis=1)
    el = np.degrees(np.arcsin(a.points[:, 2] / r))
    assert el.min() > cfg.elev_min_deg - 0.01 and r.min() >= cfg.min_range_m - 0.01
    # reflectance: targets > 0 dB, walls in -5..-15 dB
    refl = at["reflectance"][at["label"] == LABEL_SURFACE]
    assert np.median(refl) < -3 and np.median(refl) > -20


def test_points_lie_on_scene_surfaces_in_scanner_frame():
    """Scanner-frame points mapped by the true pose (incl. a 4 deg unlevelled tilt) are on surfaces."""
    scene = load_scene("targets")
    cfg = ScannerConfig(points_per_scan=40_000, mixed_pixel_prob=0.0, flying_point_rate=0.0)
    T = make_T(levelled_rotation(123.0, 4.0, 250.0), scene.setups[0].position)
    s = simulate_scan(scene, T, cfg, np.random.default_rng(0))
    pw = s.points[::97] @ T[:3, :3].T + T[:3, 3]
    d = np.array(
        [
            min(pr.distance_to(p) if pr.kind != "plane" else abs(p[2] - pr.center[2]) for pr in scene.primitives)
            for p in pw
        ]
    )
    assert np.median(d) < 0.0015 and np.percentile(d, 99) < 0.006  # range noise ~1.6 mm


def test_levelled_rotation_tilt():
    R = levelled_rotation(75.0, 0.04, 200.0)
    tilt = math.degrees(math.acos(np.clip(R[2, 2], -1, 1)))
    assert tilt == pytest.approx(0.04, abs=1e-9)
    lean = R[:2, 2]
    assert math.degrees(math.atan2(lean[1], lean[0])) % 360 == pytest.approx(200.0, abs=1e-6)
    assert math.degrees(math.atan2(R[1, 0], R[0, 0])) == pytest.approx(75.0, abs=0.01)


def test_blend_label_changes_no_generated_value():
    """The truth of a blended echo (mixed pixel vs a blend lying on a surface of its footprint) is
    labelling only: with the test off (k = 0) points and every other attribute are bit-identical and
    only labels 4 go back to 1; the points labelled 4 lie within 3 sigma (+ the noise drawn) of a
    surface, those labelled 1 off every one by more (noise-free), and blends are a minority."""
    from tls_registration.sim.scanner import LABEL_BLEND

    scene = load_scene("courtyard")
    T = make_T(levelled_rotation(10.0, 0.02, 30.0), scene.setups[0].position)
    on = simulate_scan(scene, T, ScannerConfig(points_per_scan=120_000), np.random.default_rng(7))
    off = simulate_scan(
        scene, T, ScannerConfig(points_per_scan=120_000, mixed_truth_k_sigma=0.0), np.random.default_rng(7)
    )
    np.testing.assert_array_equal(on.points, off.points)
    for k in on.attributes:
        if k != "label":
            np.testing.assert_array_equal(on.attributes[k], off.attributes[k])
    la, lb = on.attributes["label"], off.attributes["label"]
    diff = la != lb
    assert (la[diff] == LABEL_BLEND).all() and (lb[diff] == LABEL_MIXED).all()
    n_blend, n_mixed = int((la == LABEL_BLEND).sum()), int((la == LABEL_MIXED).sum())
    assert 0 < n_blend < 0.2 * n_mixed
    # the blends are on a surface: distance to the nearest primitive within noise (+ angular noise)
    caster = RayCaster(scene.primitives)
    pw = on.points @ T[:3, :3].T + T[:3, 3]

    def nearest(p):
        return np.min([c.surface_distance(p) for c in caster._c], axis=0)

    d_blend = nearest(pw[la == LABEL_BLEND])
    d_mixed = nearest(pw[la == LABEL_MIXED])
    cfg = ScannerConfig()
    r = np.linalg.norm(on.points[la == LABEL_BLEND], axis=1)
    sig = cfg.range_noise_a_m + cfg.range_noise_b_ppm * 1e-6 * r
    assert np.median(d_blend / sig) < 3.0 and np.median(d_mixed) > 10 * np.median(d_blend)
