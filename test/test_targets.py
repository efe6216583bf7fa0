"""Retro-reflective target extraction (core/targets.py) against the simulator's ground truth."""

import numpy as np

from tls_registration.core.ingest import ScanIngest
from tls_registration.core.targets import KIND_FLAT, KIND_SPHERE, Target, extract_targets
from tls_registration.core.transforms import inv
from tls_registration.sim.campaign import make_setups
from tls_registration.sim.scanner import ScannerConfig, simulate_scan
from tls_registration.sim.scenes import Primitive, Scene, SetupSpec, load_scene


def _ingested(scene, setup_T, pps, seed=1, index=0):
    cfg = ScannerConfig(points_per_scan=pps)
    s = simulate_scan(scene, setup_T, cfg, np.random.default_rng([seed, index, 2]), index=index)
    s.attributes = {k: s.attributes[k] for k in ("reflectance", "deviation")}  # what a driver sends
    res = ScanIngest({}).process(s)
    assert res.ok
    return res


def test_targets_match_simulator_truth():
    """Targets scene, setup 0, 500k rays: every sphere and flat target in view is found, centres against
    the true centres (scene control points in the scanner frame) within a few mm, errors consistent with
    the stated covariance; nothing else is taken for a target."""
    scene = load_scene("targets")
    setup = make_setups(scene, 1, ScannerConfig(points_per_scan=500_000))[0]
    res = _ingested(scene, setup.T_world_scanner, 500_000)
    T_s_w = inv(setup.T_world_scanner)
    truth = np.array([c.xyz for c in scene.control_points]) @ T_s_w[:3, :3].T + T_s_w[:3, 3]
    names = [c.name for c in scene.control_points]
    err, maha, found = {}, [], set()
    for t in res.targets:
        d = np.linalg.norm(truth - t.centre, axis=1)
        k = int(d.argmin())
        assert d[k] < 0.03, f"false target at {t.centre} ({t.kind_name}, {t.n_points} points)"
        assert names[k][0] == ("S" if t.kind == KIND_SPHERE else "F")
        e = t.centre - truth[k]
        maha.append(float(np.sqrt(e @ np.linalg.solve(t.covariance, e))))
        err[names[k]] = (1000 * d[k], t.n_points, 1000 * t.sigma_m)
        found.add(names[k])
    print({k: tuple(round(x, 1) for x in v) for k, v in sorted(err.items())})
    spheres = [v[0] for k, v in err.items() if k[0] == "S"]
    flats = [v for k, v in err.items() if k[0] == "F"]
    assert len(spheres) == 6 and len(found) == len(res.targets)  # each target once
    assert len(flats) >= 6
    assert max(spheres) < 2.0  # mm
    assert all(e < 6.0 for e, n, _ in flats if n >= 20)  # well-sampled flat targets
    assert max(e for e, _, _ in flats) < 20.0  # sparse ones: sampling-limited
    assert max(maha) < 4.0 and np.median(maha) < 1.5  # the covariance is honest
    assert all(r["n_points"] < 5 for r in res.rejected_targets)  # only too-small clusters rejected


def test_things_that_are_not_targets_are_rejected_with_reasons():
    """Bright surfaces of the wrong size or shape are no targets; a scene without retro-reflectors gives
    none at all."""
    P = [
        Primitive("plane", (0, 0, 0), radius=50, reflectance_db=-12.0, name="floor"),
        Primitive("box", (5.1, 0.0, 1.5), (0.2, 10.0, 3.0), reflectance_db=-7.0, name="wall"),
        Primitive("disc", (4.999, 0.0, 1.5), normal=(-1, 0, 0), radius=0.05, reflectance_db=6.0, name="real"),
        Primitive("square", (4.999, 1.5, 1.5), normal=(-1, 0, 0), radius=0.3, reflectance_db=6.0, name="sign"),
        Primitive("sphere", (2.5, -2.0, 1.2), radius=0.2, reflectance_db=3.0, name="big_ball"),
        Primitive("cylinder", (2.5, 2.0, 0.8), radius=0.05, height=0.6, reflectance_db=4.0, name="bright_pipe"),
        Primitive("box", (3.0, -0.8, 0.3), (0.3, 0.3, 0.3), rpy_deg=(0, 0, 45), reflectance_db=5.0, name="crate"),
    ]
    scene = Scene("not_targets", P, [SetupSpec(0.0, 0.0, 0.0)])
    T = np.eye(4)
    T[2, 3] = 1.5
    res = _ingested(scene, T, 300_000)
    assert len(res.targets) == 1 and res.targets[0].kind == KIND_FLAT
    assert np.linalg.norm(res.targets[0].centre - [4.999, 0.0, 0.0]) < 0.006
    reasons = " | ".join(r["reason"] for r in res.rejected_targets if r["n_points"] >= 5)
    print(reasons)
    assert "wrong size" in reasons  # the 0.6 m sign
    assert "not a sphere target" in reasons  # the 0.4 m ball, the pipe
    assert len([r for r in res.rejected_targets if r["n_points"] >= 5]) >= 4
    # a scene without retro-reflectors
    scene = load_scene("small_interior")
    setup = make_setups(scene, 2, ScannerConfig(points_per_scan=150_000))[0]
    res = _ingested(scene, setup.T_world_scanner, 150_000)
    assert res.targets == [] and res.rejected_targets == []


def test_extract_targets_synthetic_sphere_cap_and_without_reflectance():
    rng = np.random.default_rng(5)
    c = np.array([4.0, 1.0, 0.5])
    u = -c / np.linalg.norm(c)  # visible cap faces the scanner
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    d = d[d @ u > 0.3]
    pts = c + 0.0725 * d + rng.normal(0, 0.001, (len(d), 3))
    tg, rej = extract_targets(pts, np.full(len(pts), 3.0))
    assert len(tg) == 1 and tg[0].kind == KIND_SPHERE and not rej
    assert np.linalg.norm(tg[0].centre - c) < 0.001
    assert extract_targets(pts, None) == ([], [])


def test_target_cloud_roundtrip():
    from tls_registration.io import messages as M
    from tls_registration.io import target_cloud

    C = np.array([[4e-6, 1e-7, 0], [1e-7, 3e-6, 2e-7], [0, 2e-7, 9e-6]])
    ts = [
        Target(np.array([1.25, -2.5, 0.125]), C, KIND_SPHERE, 40, 0.0725, 0.001),
        Target(np.array([3.0, 1.0, 2.0]), 2 * C, KIND_FLAT, 12, 0.05, 0.0008),
    ]
    msg = M.deserialize(M.serialize(target_cloud.to_msg(123, "scan_0003", ts), M.POINTCLOUD2), M.POINTCLOUD2)
    back = target_cloud.from_msg(msg)
    assert msg.header.frame_id == "scan_0003" and len(back) == 2
    for a, b in zip(ts, back):
        assert np.allclose(a.centre, b.centre) and np.allclose(a.covariance, b.covariance)
        assert (a.kind, a.n_points) == (b.kind, b.n_points)
    assert target_cloud.from_msg(target_cloud.to_msg(1, "scan_0000", [])) == []
