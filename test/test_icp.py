"""Tests of core/icp/ on small ray-cast scenes (boxes), built here so they run without the simulator.

The scene helpers (``room_scene``, ``corridor_scene``, ``scan``) are also used by bench/bench_icp.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from tls_registration.core import parallel
from tls_registration.core import transforms as tf
from tls_registration.core.icp import ICPConfig, ReferenceModel, register, register_pair

# ------------------------------------------------------------------------------------------------
# scenes: a room is an inner box (the ray leaves it through a wall) plus solid axis-aligned boxes


def room_scene(kind: str = "a"):
    """(room_min, room_max, boxes) in world coordinates (m)."""
    if kind == "a":
        room = (np.array([0.0, 0.0, 0.0]), np.array([6.0, 5.0, 3.0]))
        boxes = [
            ((0.5, 0.4, 0.0), (1.7, 1.2, 0.9)),  # table
            ((4.6, 0.0, 0.0), (6.0, 0.6, 2.1)),  # cupboard on a wall
            ((2.6, 3.9, 0.0), (3.4, 5.0, 1.2)),  # sideboard
            ((4.2, 3.0, 0.0), (4.7, 3.5, 0.5)),  # box on the floor
            ((0.0, 2.2, 1.0), (0.3, 3.3, 2.6)),
        ]  # recess / shelf
    elif kind == "b":  # a different room: other size, other furniture
        room = (np.array([0.0, 0.0, 0.0]), np.array([4.2, 7.5, 2.7]))
        boxes = [
            ((1.0, 5.5, 0.0), (3.2, 6.5, 0.8)),
            ((0.0, 0.0, 0.0), (0.5, 2.5, 1.9)),
            ((3.3, 3.0, 0.0), (4.2, 3.6, 2.7)),
        ]
    else:
        raise ValueError(kind)
    return room[0], room[1], [(np.array(a, float), np.array(b, float)) for a, b in boxes]


def corridor_scene(length: float = 30.0, niches: bool = False):
    """A 2 m x 2.5 m corridor along x; with ``niches``, door recesses every 5 m (repetitive)."""
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([length, 2.0, 2.5])
    boxes = []
    if niches:
        # pilasters every 5 m on both walls: a repetitive pattern
        for x in np.arange(2.5, length - 1.0, 5.0):
            boxes.append((np.array([x, 0.0, 0.0]), np.array([x + 0.4, 0.25, 2.5])))
            boxes.append((np.array([x + 1.0, 1.75, 0.0]), np.array([x + 1.4, 2.0, 2.5])))
    return lo, hi, boxes


def _spherical_dirs(n_az: int, n_el: int, el_min_deg: float = -60.0, el_max_deg: float = 90.0, rng=None):
    az = (np.arange(n_az) + 0.5) / n_az * 2 * np.pi
    el = np.radians(el_min_deg + (np.arange(n_el) + 0.5) / n_el * (el_max_deg - el_min_deg))
    A, E = np.meshgrid(az, el, indexing="ij")
    A, E = A.ravel(), E.ravel()
    ce = np.cos(E)
    return np.stack([ce * np.cos(A), ce * np.sin(A), np.sin(E)], axis=1)


def scan(
    scene, T_world_scan: np.ndarray, n_points: int = 60_000, noise_m: float = 0.0015, ppm: float = 15.0, seed: int = 0
) -> np.ndarray:
    """Ray-cast ``scene`` from the pose ``T_world_scan``; points in the scan frame, with range noise
    ``noise_m + ppm * range`` (1 sigma)."""
    lo, hi, boxes = scene
    rng = np.random.default_rng(seed)
    n_el = int(np.sqrt(n_points / 2.4))
    n_az = int(n_points / n_el)
    d_s = _spherical_dirs(n_az, n_el)
    R, o = T_world_scan[:3, :3], T_world_scan[:3, 3]
    d = d_s @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        # exit of the room box
        t_hi = np.where(d > 0, (hi - o) * inv, np.where(d < 0, (lo - o) * inv, np.inf))
        t = t_hi.min(axis=1)
        for bl, bh in boxes:
            t1 = (bl - o) * inv
            t2 = (bh - o) * inv
            tn = np.nanmax(np.minimum(t1, t2), axis=1)
            tx = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (tx >= tn) & (tn > 1e-6)
            t = np.where(hit & (tn < t), tn, t)
    good = np.isfinite(t) & (t > 0.3)
    t = t[good]
    t = t + rng.normal(size=len(t)) * (noise_m + ppm * 1e-6 * t)
    return d_s[good] * t[:, None]


def pose(x, y, z, yaw_deg, roll_deg=0.0, pitch_deg=0.0):
    return tf.from_xyz_rpy([x, y, z], np.radians([roll_deg, pitch_deg, yaw_deg]))


def errors(T_est, T_true):
    d = tf.delta(T_true, T_est)
    return float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))


@pytest.fixture(scope="module")
def room_pair():
    sc = room_scene("a")
    Ta = pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2)
    Tb = pose(4.0, 2.8, 1.4, 75.0, -0.2, 0.4)
    A = scan(sc, Ta, 120_000, seed=1)
    B = scan(sc, Tb, 120_000, seed=2)
    T_true = tf.inv(Ta) @ Tb
    return A, B, T_true


def perturb(T, dt_m, drot_deg, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=3)
    a = rng.normal(size=3)
    d = np.r_[u / np.linalg.norm(u) * dt_m, a / np.linalg.norm(a) * np.radians(drot_deg)]
    return tf.boxplus(T, d)


# ------------------------------------------------------------------------------------------------


def test_room_good_start_accuracy(room_pair):
    A, B, T_true = room_pair
    cfg = ICPConfig()
    ref = ReferenceModel.build(A, config=cfg)
    res = register(B, ref, perturb(T_true, 0.05, 1.0), cfg)
    et, er = errors(res.T, T_true)
    print(res.summary(), f"err {et * 1e3:.3f} mm {er:.5f} deg")
    assert res.accepted and res.status == "accepted", res.reasons
    assert et <= 0.001 and er <= 0.005


@pytest.mark.parametrize("workers", [2, 1])
@pytest.mark.parametrize("origin", [(0.0, 0.0, 0.0), (0.3, -0.2, 0.1), None])
def test_register_pair_same_as_build_and_register(room_pair, workers, origin, monkeypatch):
    """register_pair (A's model and B's reduction side by side on the two threads) is
    ReferenceModel.build(A) + register(B), bit for bit: pose, covariance, status and the free-space
    fraction (A's image made on the other thread)."""
    A, B, T_true = room_pair
    monkeypatch.setattr(parallel, "WORKERS", workers)
    cfg = ICPConfig()
    T0 = perturb(T_true, 0.2, 2.0, seed=4)
    ref = ReferenceModel.build(A, sensor_origin=origin, config=cfg)
    seq = register(B, ref, T0, cfg)
    par = register_pair(A, B, T0, cfg, sensor_origin=origin)
    assert np.array_equal(par.T, seq.T)
    assert np.array_equal(par.covariance, seq.covariance)
    assert par.status == seq.status and par.reasons == seq.reasons
    assert par.iterations == seq.iterations
    assert (np.isnan(par.freespace_fraction) and np.isnan(seq.freespace_fraction)) == (origin is None)
    if origin is not None:
        assert par.freespace_fraction == seq.freespace_fraction
    et, er = errors(par.T, T_true)
    assert par.accepted and et <= 0.001 and er <= 0.005


@pytest.mark.parametrize("case", ["coarse_subset", "perturb", "prior", "no_coarse", "few_target_planes", "no_source"])
def test_register_pair_same_as_build_and_register_paths(room_pair, case):
    """register_pair's two threads hand over A's coarse level and B's coarse samples and run the coarse
    stage before A's fine planes exist: still ReferenceModel.build(A) + register(B) bit for bit on the
    other paths - coarse samples that need a random subset (drawn after the fine samples'), the
    perturbation re-runs (drawing from the same generator next), a prior, no coarse stage, a target too
    small to register (the coarse stage's result is dropped) and a source without samples."""
    A, B, T_true = room_pair
    cfg = ICPConfig()
    prior_cov = None
    if case == "coarse_subset":
        cfg = ICPConfig(max_samples=300)
    elif case == "perturb":
        cfg = ICPConfig(max_samples=2000, perturb_check=True)
    elif case == "prior":
        prior_cov = np.diag([0.1**2] * 3 + [np.radians(1.0) ** 2] * 3)
    elif case == "no_coarse":
        cfg = ICPConfig(coarse_factor=0)
    elif case == "few_target_planes":
        A = A[:40]
    elif case == "no_source":
        B = B[:30]
    T0 = perturb(T_true, 0.2, 2.0, seed=4)
    if case == "no_coarse":
        T0 = perturb(T_true, 0.02, 0.2, seed=4)
    seq = register(B, ReferenceModel.build(A, config=cfg), T0, cfg, prior_cov=prior_cov)
    par = register_pair(A, B, T0, cfg, prior_cov=prior_cov)
    assert np.array_equal(par.T, seq.T)
    assert np.array_equal(par.covariance, seq.covariance)
    assert par.status == seq.status and par.reasons == seq.reasons
    assert par.iterations == seq.iterations and par.n_samples == seq.n_samples
    assert par.perturb_jumps == seq.perturb_jumps and par.prior_chi2 == seq.prior_chi2
    if case in ("few_target_planes", "no_source"):
        assert par.status == "rejected" and "too few planar voxels" in par.reasons[0]
    else:
        assert par.accepted, par.reasons
        if case == "perturb":
            assert len(par.perturb_jumps) == cfg.perturb_runs


def test_room_large_start_converges(room_pair):
    """Starts 0.5 m and 5 deg off: the coarse stage (20 cm planes, 1.5 m reach) brings it in."""
    A, B, T_true = room_pair
    cfg = ICPConfig()
    ref = ReferenceModel.build(A, config=cfg)
    for seed in range(3):
        res = register(B, ref, perturb(T_true, 0.5, 5.0, seed=seed), cfg)
        et, er = errors(res.T, T_true)
        print(res.summary(), f"err {et * 1e3:.3f} mm {er:.5f} deg")
        assert res.accepted, res.reasons
        assert et <= 0.001 and er <= 0.005


def test_room_accuracy_and_covariance_over_noise_draws():
    """1.5 mm + 15 ppm range noise, several noise draws: error <= 1 mm / 0.005 deg each, and the
    inflated covariance is not over-confident (the textbook one is)."""
    sc = room_scene("a")
    Ta = pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2)
    Tb = pose(4.0, 2.8, 1.4, 75.0, -0.2, 0.4)
    T_true = tf.inv(Ta) @ Tb
    cfg = ICPConfig(covariance_model="inflation")
    chi, chi_tb = [], []
    for s in range(4):
        A = scan(sc, Ta, 80_000, seed=100 + s)
        B = scan(sc, Tb, 80_000, seed=200 + s)
        res = register(B, ReferenceModel.build(A, config=cfg), perturb(T_true, 0.1, 2.0, seed=s), cfg)
        et, er = errors(res.T, T_true)
        assert res.status == "accepted", res.reasons
        assert et <= 0.001 and er <= 0.005
        d = tf.delta(T_true, res.T)
        chi.append(d @ np.linalg.solve(res.covariance, d))
        chi_tb.append(d @ np.linalg.solve(res.covariance_textbook, d))
        assert res.inflation > 3.0
        assert np.all(np.isfinite(res.covariance)) and np.allclose(res.covariance, res.covariance.T)
    print("mean chi2 inflated", np.mean(chi), "textbook", np.mean(chi_tb))
    assert np.mean(chi) < 12.6  # expectation 6 for a realistic covariance; 12.6 = chi2(6) 95 %


def test_surface_bias_covariance_over_noise_draws():
    """The ``surface_bias`` covariance model (textbook + the voxel-face truncation term): same solution
    as the default model, a covariance wider than the textbook one but narrower than the n/n_eff
    inflation, and on this room (not used to derive the model) a mean chi-square near its
    expectation 6 - neither over-confident (< 12.6, chi2(6) 95 %) nor far too wide (> 2)."""
    sc = room_scene("a")
    Ta = pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2)
    Tb = pose(4.0, 2.8, 1.4, 75.0, -0.2, 0.4)
    T_true = tf.inv(Ta) @ Tb
    cfg = ICPConfig(covariance_model="surface_bias")
    chi = []
    for s in range(4):
        A = scan(sc, Ta, 80_000, seed=100 + s)
        B = scan(sc, Tb, 80_000, seed=200 + s)
        ref = ReferenceModel.build(A, config=cfg)
        T0 = perturb(T_true, 0.1, 2.0, seed=s)
        res = register(B, ref, T0, cfg)
        res0 = register(B, ref, T0, ICPConfig(covariance_model="inflation"))
        assert res.status == "accepted", res.reasons
        assert np.array_equal(res.T, res0.T)  # the model changes no solution
        assert np.allclose(res.covariance_textbook, res0.covariance_textbook)
        d = tf.delta(T_true, res.T)
        chi.append(d @ np.linalg.solve(res.covariance, d))
        tr = np.trace(res.covariance[:3, :3])
        assert np.trace(res.covariance_textbook[:3, :3]) < tr < np.trace(res0.covariance[:3, :3])
        assert np.all(np.linalg.eigvalsh(res.covariance) > 0)
    print("mean chi2 surface_bias", np.mean(chi))
    assert 2.0 < np.mean(chi) < 12.6


def test_incidence_bias_factor():
    """The surface-bias offset of a correspondence scales with the normal part of each scanner's range
    noise, ``(noise |cos|)^(3/2)``, both scans adding: a wall faced squarely by both gives sqrt(2), a floor
    seen at grazing incidence far less."""
    from tls_registration.core.icp import incidence_bias_factor

    q = np.array([[5.0, 0.0, 0.0], [5.0, 0.0, -1.5]])
    nt = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    f = incidence_bias_factor(q, nt, np.array([1.0, 0.0, 0.0]))
    c_t, c_s = 1.5 / np.hypot(5.0, 1.5), 1.5 / np.hypot(4.0, 1.5)
    assert f[0] == pytest.approx(np.sqrt(2.0))
    assert f[1] == pytest.approx(np.sqrt(c_t**3 + c_s**3))
    assert f[1] < 0.4


def test_surface_bias_strips_wall_height():
    """A wall's voxel-face offset is the same along its height (its level in the grid changes only
    across it): the strip patches keep one offset per strip, the cube cells split it into height / L
    independent ones, so the strips' variance along the wall normal is about height / L times larger
    (here 3 m / 0.5 m; the cubes also cut the wall at 20 deg to the grid into more pieces along it),
    and a levelled floor around the scanner is one patch."""
    from tls_registration.core.icp import surface_bias_covariance

    cfg = ICPConfig(noise_m=0.002)  # the model needs a noise: the old default
    b = np.radians(20.0)
    n = np.array([np.cos(b), np.sin(b), 0.0])
    t = np.array([-np.sin(b), np.cos(b), 0.0])
    s, z = np.meshgrid(np.arange(-2.0, 2.0, 0.05), np.arange(0.0, 3.0, 0.05))
    q = 3.0 * n + s.reshape(-1, 1) * t + z.reshape(-1, 1) * np.array([0.0, 0.0, 1.0])
    nt = np.tile(n, (len(q), 1))
    J = np.c_[nt, np.cross(q - q.mean(axis=0), nt)]  # the pose at the wall's centre
    w = np.ones(len(q))
    H = J.T @ J
    Hinv = np.linalg.pinv(H, rcond=1e-10)
    Cs = surface_bias_covariance(q, nt, J, w, Hinv, cfg, patches="strips")
    Cc = surface_bias_covariance(q, nt, J, w, Hinv, cfg, patches="cells")
    vs, vc = n @ Cs[:3, :3] @ n, n @ Cc[:3, :3] @ n
    print("wall: variance along the normal strips / cells", vs / vc)
    assert 4.0 < vs / vc < 10.0
    # a levelled floor around the scanner is one patch: one common offset, sigma_b^2 H^-1 a a^T H^-1
    from tls_registration.core.icp import surface_bias_sigma

    qf = np.c_[s.reshape(-1), z.reshape(-1) - 1.5, np.full(s.size, -1.5)]
    nf = np.tile([0.0, 0.0, 1.0], (len(qf), 1))
    Jf = np.c_[nf, np.cross(qf, nf)]
    Hf = np.linalg.pinv(Jf.T @ Jf, rcond=1e-10)
    Cfs = surface_bias_covariance(qf, nf, Jf, w, Hf, cfg, patches="strips")
    a = Hf @ Jf.sum(axis=0)
    sb = surface_bias_sigma(cfg.noise_m, cfg.voxel_size)
    assert np.allclose(Cfs, sb * sb * np.outer(a, a), rtol=1e-9, atol=1e-18)
    with pytest.raises(ValueError):
        surface_bias_covariance(q, nt, J, w, Hinv, cfg, patches="cubes")
    # the voxels' own thickness along the normal: thinner than the noise changes nothing, thicker (a rough or
    # grazing surface, a coarse sparse voxel) scales the offset as t^(3/2) for each of the two centroids
    thin = (np.full(len(qf), 0.001), np.full(len(qf), 0.001))
    assert np.allclose(surface_bias_covariance(qf, nf, Jf, w, Hf, cfg, "strips", spreads=thin), Cfs)
    thick = (np.full(len(qf), 0.008), np.full(len(qf), 0.008))  # 4 x the noise, two centroids: 2 x 4^3
    Ct = surface_bias_covariance(qf, nf, Jf, w, Hf, cfg, "strips", spreads=thick)
    assert np.allclose(Ct, Cfs * 2 * 4.0**3, rtol=1e-9, atol=1e-18)


def test_two_different_rooms_rejected():
    ra, rb = room_scene("a"), room_scene("b")
    Ta = pose(2.0, 2.0, 1.5, 10.0)
    Tb = pose(2.0, 3.0, 1.4, 40.0)
    A = scan(ra, Ta, 80_000, seed=1)
    B = scan(rb, Tb, 80_000, seed=2)
    cfg = ICPConfig()
    res = register(B, ReferenceModel.build(A, config=cfg), tf.inv(Ta) @ Tb, cfg)
    print(res.summary())
    assert not res.accepted and res.status == "rejected"
    assert any("free-space" in r or "overlap" in r or "RMS" in r for r in res.reasons)


def test_corridor_weak_axis_reported():
    co = corridor_scene(30.0)
    Ta = pose(12.0, 1.0, 1.4, 5.0)
    Tb = pose(17.0, 0.9, 1.5, -8.0)
    A = scan(co, Ta, 120_000, seed=1)
    B = scan(co, Tb, 120_000, seed=2)
    T_true = tf.inv(Ta) @ Tb
    cfg = ICPConfig()
    res = register(B, ReferenceModel.build(A, config=cfg), perturb(T_true, 0.05, 1.0), cfg)
    print(res.summary())
    et, er = errors(res.T, T_true)
    assert res.accepted and res.status == "flagged"
    assert et < 0.005 and er < 0.02
    axis_A = tf.rot_of(tf.inv(Ta)) @ np.array([1.0, 0, 0])  # corridor axis in scan A's frame
    wt = [w for w in res.weak_directions if w["kind"] == "translation"]
    assert wt and abs(np.dot(wt[0]["axis"], axis_A)) > 0.95
    assert "translation along" in wt[0]["text"] and "weakly determined" in wt[0]["text"]
    assert res.weak_directions[0] is wt[0]  # the weakest one


def test_weak_direction_not_narrower_than_the_inflated_covariance():
    """surface_bias (the default) states a weakly determined direction at least as wide as the
    correlation-inflated textbook covariance (the inflation model's): the surface-bias term, an average
    over the many patches facing a direction, does not hold where few do (large_hall 0->1: 82 mdeg of
    yaw off at 24 mdeg stated).  The corridor axis: equal to the inflation model's variance there, on
    the same correspondences; other directions keep the narrower surface-bias sigmas."""
    co = corridor_scene(30.0)
    Ta = pose(12.0, 1.0, 1.4, 5.0)
    Tb = pose(17.0, 0.9, 1.5, -8.0)
    A = scan(co, Ta, 120_000, seed=1)
    B = scan(co, Tb, 120_000, seed=2)
    T0 = perturb(tf.inv(Ta) @ Tb, 0.05, 1.0)
    cfg = ICPConfig()
    assert cfg.covariance_model == "surface_bias"
    ref = ReferenceModel.build(A, config=cfg)
    res = register(B, ref, T0, cfg)
    res_i = register(B, ref, T0, ICPConfig(covariance_model="inflation"))
    assert np.array_equal(res.T, res_i.T)
    wt = [w for w in res.weak_directions if w["kind"] == "translation"]
    assert wt
    e = np.r_[wt[0]["axis"], 0, 0, 0]
    s2, s2_i = e @ res.covariance @ e, e @ res_i.covariance @ e
    assert s2 == pytest.approx(s2_i, rel=1e-6)
    assert np.sqrt(s2) == pytest.approx(wt[0]["sigma"], rel=1e-6)  # the reported sigma is the stated one
    assert np.trace(res.covariance[3:, 3:]) < np.trace(res_i.covariance[3:, 3:])


def test_raise_along_sets_the_variance_along_a_direction_only():
    from tls_registration.core.icp import raise_along as _raise_along

    rng = np.random.default_rng(3)
    M = rng.normal(size=(6, 6))
    C = M @ M.T + 0.1 * np.eye(6)
    C_floor = 4.0 * C
    ax = rng.normal(size=3)
    ax /= np.linalg.norm(ax)
    e = np.r_[0, 0, 0, ax]
    C2 = _raise_along(C, C_floor, [{"kind": "rotation", "axis": ax.tolist()}])
    assert e @ C2 @ e == pytest.approx(e @ C_floor @ e, rel=1e-9)
    assert np.all(np.linalg.eigvalsh(C2) > 0)
    f = rng.normal(size=6)
    f -= (f @ C @ e) / (e @ C @ C @ e) * (C @ e)  # f^T C e = 0: uncorrelated with e's functional
    assert f @ C2 @ f == pytest.approx(f @ C @ f, rel=1e-9)
    # never lowered
    assert np.array_equal(_raise_along(C, 0.5 * C, [{"kind": "rotation", "axis": ax.tolist()}]), 0.5 * (C + C.T))


def test_repetitive_corridor_wrong_start_rejected():
    """Pilasters every 5 m; the start is one period (5 m) off along the axis."""
    co = corridor_scene(30.0, niches=True)
    Ta = pose(12.0, 1.0, 1.4, 5.0)
    Tb = pose(17.0, 0.9, 1.5, -8.0)
    A = scan(co, Ta, 120_000, seed=1)
    B = scan(co, Tb, 120_000, seed=2)
    T_wrong = tf.inv(Ta) @ tf.make_T(np.eye(3), [5.0, 0, 0]) @ Tb
    cfg = ICPConfig()
    prior = np.diag([0.2**2] * 3 + [np.radians(2) ** 2] * 3)
    res = register(B, ReferenceModel.build(A, config=cfg), T_wrong, cfg, prior_cov=prior)
    print(res.summary())
    assert res.status in ("rejected", "flagged") and res.reasons
    assert not res.accepted


def test_prior_disagreement_rejected_or_flagged(room_pair):
    A, B, T_true = room_pair
    T0 = perturb(T_true, 0.3, 3.0, seed=5)
    tight = np.diag([0.01**2] * 3 + [np.radians(0.1) ** 2] * 3)  # prior claims 1 cm / 0.1 deg
    cfg = ICPConfig()  # default: the prior is trusted
    res = register(B, ReferenceModel.build(A, config=cfg), T0, cfg, prior_cov=tight)
    assert res.status == "rejected" and not res.accepted
    assert any("disagrees with the prior" in r for r in res.reasons)
    cfg = ICPConfig(prior_reject=False)
    res = register(B, ReferenceModel.build(A, config=cfg), T0, cfg, prior_cov=tight)
    assert res.status == "flagged" and res.accepted
    assert any("disagrees with the prior" in r for r in res.reasons)
    assert res.prior_chi2 > cfg.prior_chi2
    loose = np.diag([0.5**2] * 3 + [np.radians(5) ** 2] * 3)
    res2 = register(B, ReferenceModel.build(A, config=cfg), T0, cfg, prior_cov=loose)
    assert res2.status == "accepted", res2.reasons


def test_perturbation_check_stable_on_good_pair(room_pair):
    A, B, T_true = room_pair
    cfg = ICPConfig(perturb_check=True)
    res = register(B, ReferenceModel.build(A, config=cfg), perturb(T_true, 0.05, 1.0), cfg)
    assert res.status == "accepted", res.reasons
    assert len(res.perturb_jumps) == cfg.perturb_runs
    assert all(j["chi2"] < cfg.prior_chi2 for j in res.perturb_jumps)


def test_flat_floor_undetermined_directions():
    """Only a floor: x, y and yaw are not determined and are reported as such."""
    rng = np.random.default_rng(3)
    P = np.c_[rng.uniform(-6, 6, 60000), rng.uniform(-6, 6, 60000), rng.normal(-1.5, 0.0015, 60000)]
    Q = P.copy()
    Q[:, 2] = rng.normal(-1.5, 0.0015, 60000)
    cfg = ICPConfig(min_overlap=0.05)
    ref = ReferenceModel.build(P, config=cfg, sensor_origin=None)
    res = register(Q, ref, tf.from_xyz_rpy([0.02, 0.01, 0.01], [0.002, 0.0, 0.01]), cfg)
    kinds = {(w["kind"]) for w in res.weak_directions}
    print(res.summary())
    assert res.status == "flagged"
    assert kinds == {"translation", "rotation"} and len(res.weak_directions) == 3
    rot = [w for w in res.weak_directions if w["kind"] == "rotation"][0]
    assert abs(rot["axis"][2]) > 0.99  # yaw
    assert abs(tf.delta(res.T, np.eye(4))[2]) < 0.001  # z recovered


def test_config_presets_and_from_dict():
    c = ICPConfig.from_dict({"preset": "urban_outdoor", "noise_m": 0.004})
    assert c.voxel_size == 0.25 and c.noise_m == 0.004 and c.max_correspondence_distance == pytest.approx(1.0)
    with pytest.raises(ValueError):
        ICPConfig.from_dict({"voxel_sise": 0.1})


def test_simulator_pairs_if_available():
    """The team simulator's two_rooms campaign (when it is there): consecutive pairs with real overlap
    register to <= 1 mm / 0.005 deg from 0.1 m / 1 deg starts (those with >= 50 % overlap; the others
    within their covariance)."""
    sim = pytest.importorskip("tls_registration.sim.campaign")
    c = sim.simulate_campaign("two_rooms", seed=0, points_per_scan=100_000)
    cfg = ICPConfig()
    n_ok = 0
    for i in range(1, len(c.scans)):
        T_true = tf.inv(c.truth[i - 1]) @ c.truth[i]
        res = register(
            c.scans[i].points,
            ReferenceModel.build(c.scans[i - 1].points, config=cfg),
            perturb(T_true, 0.1, 1.0, seed=i),
            cfg,
        )
        et, er = errors(res.T, T_true)
        print(i, res.summary()[:120], f"err {et * 1e3:.3f} mm {er:.5f} deg")
        if res.accepted:
            n_ok += 1
            d = tf.delta(T_true, res.T)
            assert d @ np.linalg.solve(res.covariance, d) < 22.5  # within its own covariance
            if res.overlap_fraction >= 0.5:  # the room-like pairs
                assert et <= 0.001 and er <= 0.005
    assert n_ok >= len(c.scans) - 3


def test_jacobian_is_that_of_boxplus():
    """The normal equations' Jacobian is the derivative of the point-to-plane residuals under the
    perturbation the solver applies and the covariance is stated in (``transforms.boxplus``: R <- Exp(dphi) R,
    t <- t + dt, a turn about the source origin), also for a pose 7 m from the target origin: with
    ``q x n`` (a turn about the target origin) the rotation columns were off by ``t x n`` and every
    stated covariance put the rotation's uncertainty into the wrong translation (corridor_s1 0->1)."""
    from tls_registration.core import icp

    rng = np.random.default_rng(3)
    n = 200
    p = rng.uniform(-5, 5, (n, 3))
    nt = rng.normal(size=(n, 3))
    nt /= np.linalg.norm(nt, axis=1)[:, None]
    c = rng.uniform(-5, 5, (n, 3))
    T = tf.make_T(tf.exp_so3(np.radians([0.3, -0.2, 53.0])), np.array([7.0, 0.4, -0.1]))

    def resid(T_):
        return np.einsum("ij,ij->i", nt, p @ T_[:3, :3].T + T_[:3, 3] - c)

    q = p @ T[:3, :3].T + T[:3, 3]
    r = resid(T)
    ones = np.ones(n, bool)
    corr = icp.Correspondences(ones, q, r, np.ones(n), nt, 1.0, r, np.arange(n), np.ones(n), T[:3, 3].copy())
    _, _, J = icp.normal_equations(corr, clean=False)
    eps = 1e-6
    Jfd = np.stack([(resid(tf.boxplus(T, eps * np.eye(6)[k])) - r) / eps for k in range(6)], axis=1)
    assert np.abs(J - Jfd).max() < 1e-4
