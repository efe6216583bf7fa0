"""Block adjustment (core/adjustment/) against ground truth, an independent dense solver and the
geodetic identities (sum of partial redundancies = n - u)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tls_registration.core.adjustment import BlockAdjustment, _BlockFactor, joint_pose_covariance
from tls_registration.core.transforms import adjoint_delta, boxplus, delta, exp_so3, from_xyz_rpy, inv, rpy_of

C_REG = np.diag([0.001] * 3 + [math.radians(0.005)] * 3) ** 2  # 1 mm / 0.005 deg


# ---------------------------------------------------------------------------------------- simulation
def meas_from_true(T_true, e):
    """Measured pose such that T_true = boxplus(T_meas, e) (e = the registration error)."""
    T = np.eye(4)
    T[:3, :3] = exp_so3(-e[3:]) @ T_true[:3, :3]
    T[:3, 3] = T_true[:3, 3] - e[:3]
    return T


def noisy_reg(Ti, Tj, cov, rng):
    return meas_from_true(inv(Ti) @ Tj, rng.multivariate_normal(np.zeros(6), cov))


def random_cov(rng, st=0.001, sr_deg=0.005):
    """A full (correlated) registration covariance of the given order of magnitude."""
    s = np.array([st] * 3 + [math.radians(sr_deg)] * 3)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = rng.uniform(0.3, 2.0, 6)
    Cn = Q @ np.diag(lam) @ Q.T
    return Cn * np.outer(s, s)


def grid_network(nx, ny, rng, step=10.0, diag=True, cross=False):
    poses, k = {}, 0
    for a in range(nx):
        for b in range(ny):
            poses[k] = from_xyz_rpy(
                [a * step + rng.normal(0, 1), b * step + rng.normal(0, 1), rng.normal(0, 0.3)],
                [rng.normal(0, 0.02), rng.normal(0, 0.02), rng.uniform(-np.pi, np.pi)],
            )
            k += 1

    def idx(a, b):
        return a * ny + b

    edges = []
    for a in range(nx):
        for b in range(ny):
            if a + 1 < nx:
                edges.append((idx(a, b), idx(a + 1, b)))
            if b + 1 < ny:
                edges.append((idx(a, b), idx(a, b + 1)))
            if diag and a + 1 < nx and b + 1 < ny:
                edges.append((idx(a, b), idx(a + 1, b + 1)))
            if cross and a + 1 < nx and b + 1 < ny:
                edges.append((idx(a + 1, b), idx(a, b + 1)))
    return poses, edges


def loop_network(n, rng, radius=30.0):
    poses = {}
    for k in range(n):
        a = 2 * np.pi * k / n
        poses[k] = from_xyz_rpy(
            [radius * np.cos(a), radius * np.sin(a), rng.normal(0, 0.2)],
            [rng.normal(0, 0.01), rng.normal(0, 0.01), a + rng.normal(0, 0.3)],
        )
    edges = [(k, (k + 1) % n) for k in range(n)]
    return poses, edges


def chained(ba_regs, T0, order):
    """Poses by chaining the registrations (i, j, T) in order from T0 (no adjustment)."""
    P = {order[0][0]: T0}
    for i, j, T in order:
        P[j] = P[i] @ T
    return P


def pose_err(Ta, Tb):
    d = delta(Ta, Tb)
    return np.linalg.norm(d[:3]), np.degrees(np.linalg.norm(d[3:]))


# ---------------------------------------------------------------------------------------- Jacobians
def test_adjoint_delta_numerically():
    rng = np.random.default_rng(3)
    Tab = from_xyz_rpy(rng.normal(size=3) * 5, rng.normal(size=3))
    Tbc = from_xyz_rpy(rng.normal(size=3) * 5, rng.normal(size=3))
    J1, J2 = adjoint_delta(Tab, Tbc)
    h = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        n1 = (delta(boxplus(Tab, e) @ Tbc, Tab @ Tbc) - delta(boxplus(Tab, -e) @ Tbc, Tab @ Tbc)) / (2 * h)
        n2 = (delta(Tab @ boxplus(Tbc, e), Tab @ Tbc) - delta(Tab @ boxplus(Tbc, -e), Tab @ Tbc)) / (2 * h)
        assert np.allclose(n1, J1[:, k], atol=1e-6)
        assert np.allclose(n2, J2[:, k], atol=1e-6)


def test_observation_jacobians_numerically():
    """Analytic Jacobians of every observation type vs central differences of the residual."""
    rng = np.random.default_rng(4)
    ba = BlockAdjustment()
    T = {k: from_xyz_rpy(rng.normal(size=3) * 10, rng.normal(size=3) * 0.5) for k in range(3)}
    ba.add_registration(1, 2, from_xyz_rpy([1, 2, 3], [0.1, 0.05, 0.3]), C_REG)
    ba.add_inclination(1, 0.05, -0.03)
    ba.add_heading(1, 0.3, sigma_deg=2.0)
    ba.add_heading(2, -2.5, sigma_deg=2.0)
    ba.add_gnss(2, [1, 2, 3], np.eye(3) * 1e-4, antenna_scan=[0.1, 0.2, 0.5])
    ba.add_target_observation(2, "A", [3.0, 1.0, 0.5], np.eye(3) * 1e-6)
    ba.set_control_coordinates("A", [5, 5, 1], np.eye(3) * 1e-6)
    ba.poses = {k: v.copy() for k, v in T.items()}
    ba.targets = {"A": np.array([4.0, 6.0, 1.5])}
    bs, bt = {1: 0, 2: 1}, {"A": 2}
    groups = ba._linearise(list(ba.obs.values()), bs, bt)
    h = 1e-6
    for gi, g in enumerate(groups):
        for bidx, J in g.slots:
            for m in range(len(g.obs)):
                blk = bidx[m]
                for c in range(6 if blk < 2 else 3):
                    vals = []
                    for sgn in (1, -1):
                        e = np.zeros(6)
                        e[c] = sgn * h
                        ba.poses = {k: v.copy() for k, v in T.items()}
                        ba.targets = {"A": np.array([4.0, 6.0, 1.5])}
                        if blk < 2:
                            k = [1, 2][blk]
                            ba.poses[k] = boxplus(T[k], e)
                        else:
                            ba.targets["A"] = ba.targets["A"] + e[:3]
                        vals.append(ba._linearise(list(ba.obs.values()), bs, bt)[gi].v[m])
                    num = (vals[0] - vals[1]) / (2 * h)
                    assert np.allclose(num, J[m, :, c], atol=1e-6), (g.obs[m].kind, c, num, J[m, :, c])


# ---------------------------------------------------------------------------------------- selected inverse
def test_selected_inverse_matches_dense_inverse():
    rng = np.random.default_rng(5)
    P, E = grid_network(6, 5, rng)
    ba = BlockAdjustment()
    for i, j in E:
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), random_cov(rng))
    res = ba.solve({0: P[0]}, snooping=False)
    # dense reference of Q_xx through the assembled normal matrix
    active = ba._active()
    bs = {k: b for b, k in enumerate(k for k in ba.scans if k != 0)}
    A, rw = ba._assemble(ba._linearise(active, bs, {}), len(bs))
    N = (A.T @ A).toarray()
    Q = np.linalg.inv(N)
    for k, b in bs.items():
        assert np.allclose(res.pose_cov[k], Q[b * 6 : b * 6 + 6, b * 6 : b * 6 + 6], rtol=1e-6, atol=1e-14)
    # the joint covariance of all poses: every block of the dense inverse, off-diagonal ones included
    order = sorted(bs, key=bs.get)
    J = joint_pose_covariance(ba, [0] + order)
    assert np.all(J[:6, :] == 0) and np.all(J[:, :6] == 0)  # the fixed datum scan
    assert np.allclose(J[6:, 6:], Q, rtol=1e-6, atol=1e-14)
    with pytest.raises(ValueError):
        joint_pose_covariance(ba, ["no such scan"])
    f = _BlockFactor(A.T @ A)
    f.selected_inverse()
    for i, j in E:
        if i and j:
            assert np.allclose(
                f.block(bs[i], bs[j]), Q[bs[i] * 6 : bs[i] * 6 + 6, bs[j] * 6 : bs[j] * 6 + 6], rtol=1e-6, atol=1e-14
            )


# ---------------------------------------------------------------------------------------- dense reference solver
def _dense_reference(P0, regs, incl, gnss, tobs, ctrl, fixed_scan, T_fixed, iters=30):
    """Independent dense Gauss-Newton: body-frame (right) perturbation T <- T Exp(xi), numeric Jacobian."""
    scans = sorted(P0)
    free = [k for k in scans if k != fixed_scan]
    tg = sorted(ctrl)
    X = {c: np.array(ctrl[c][0], float) for c in tg}
    T = {k: P0[k].copy() for k in scans}
    T[fixed_scan] = T_fixed

    def rp(Tk):
        u = Tk[:3, :3].T @ np.array([0, 0, 1.0])
        return np.array([math.atan2(u[1], u[2]), math.asin(-u[0])])

    def residuals(T, X):
        out = []
        for i, j, Tm, C in regs:
            L = np.linalg.cholesky(C)
            out.append(np.linalg.solve(L, delta(inv(T[i]) @ T[j], Tm)))
        for k, r, p, C in incl:
            out.append(np.linalg.solve(np.linalg.cholesky(C), rp(T[k]) - [r, p]))
        for k, p, C in gnss:
            out.append(np.linalg.solve(np.linalg.cholesky(C), T[k][:3, 3] - p))
        for k, c, p, C in tobs:
            out.append(np.linalg.solve(np.linalg.cholesky(C), T[k][:3, :3].T @ (X[c] - T[k][:3, 3]) - p))
        for c in tg:
            out.append(np.linalg.solve(np.linalg.cholesky(ctrl[c][1]), X[c] - ctrl[c][0]))
        return np.concatenate(out)

    def update(T, X, x):
        T2 = dict(T)
        for n, k in enumerate(free):
            xi = x[6 * n : 6 * n + 6]
            D = np.eye(4)
            D[:3, :3] = exp_so3(xi[3:])
            D[:3, 3] = xi[:3]
            T2[k] = T[k] @ D
        X2 = {c: X[c] + x[6 * len(free) + 3 * m : 6 * len(free) + 3 * m + 3] for m, c in enumerate(tg)}
        return T2, X2

    u = 6 * len(free) + 3 * len(tg)
    for _ in range(iters):
        r0 = residuals(T, X)
        J = np.zeros((len(r0), u))
        h = 1e-7
        for c in range(u):
            e = np.zeros(u)
            e[c] = h
            J[:, c] = (residuals(*update(T, X, e)) - residuals(*update(T, X, -e))) / (2 * h)
        dx = np.linalg.lstsq(J, -r0, rcond=None)[0]
        T, X = update(T, X, dx)
        if np.max(np.abs(dx)) < 1e-12:
            break
    return T, X


def test_same_solution_as_dense_reference():
    rng = np.random.default_rng(6)
    P, E = grid_network(3, 3, rng)
    E = E + [(0, 8), (2, 6)]
    ba = BlockAdjustment()
    regs, incl, gnss, tobs, ctrl = [], [], [], [], {}
    for i, j in E:
        C = random_cov(rng, 0.003, 0.02)
        Tm = noisy_reg(P[i], P[j], C * 4, rng)  # noise larger than stated: non-trivial residuals
        regs.append((i, j, Tm, C))
        ba.add_registration(i, j, Tm, C)
    for k in (1, 4, 7):
        r, p, _ = rpy_of(P[k])
        r, p = r + rng.normal(0, 3e-4), p + rng.normal(0, 3e-4)
        C = np.diag([2e-4, 3e-4]) ** 2
        incl.append((k, r, p, C))
        ba.add_inclination(k, r, p, cov=C)
    for k in (5, 8):
        p = P[k][:3, 3] + rng.normal(0, 0.01, 3)
        C = np.diag([0.01, 0.01, 0.02]) ** 2
        gnss.append((k, p, C))
        ba.add_gnss(k, p, C)
    tgt = {"A": np.array([5.0, 5.0, 2.0]), "B": np.array([20.0, 3.0, 1.0])}
    for c, Xc in tgt.items():
        Xk = Xc + rng.normal(0, 0.002, 3)
        ctrl[c] = (Xk, np.eye(3) * 0.002**2)
        ba.set_control_coordinates(c, Xk, np.eye(3) * 0.002**2)
        for k in (2, 4, 6):
            p = inv(P[k])[:3, :3] @ Xc + inv(P[k])[:3, 3] + rng.normal(0, 0.002, 3)
            tobs.append((k, c, p, np.eye(3) * 0.002**2))
            ba.add_target_observation(k, c, p, np.eye(3) * 0.002**2)
    P0 = {k: boxplus(P[k], np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.01, 3)]) for k in P}
    P0[0] = P[0]
    res = ba.solve(dict(P0), snooping=False)
    Tref, Xref = _dense_reference(P0, regs, incl, gnss, tobs, ctrl, 0, P[0])
    for k in P:
        d = delta(res.poses[k], Tref[k])
        assert np.max(np.abs(d)) < 1e-6, (k, d)
    for c in tgt:
        assert np.max(np.abs(res.targets[c] - Xref[c])) < 1e-6
    assert res.redundancy["sum_r"] == pytest.approx(res.redundancy["n_minus_u"], abs=1e-6)


# ---------------------------------------------------------------------------------------- redundancy
@pytest.mark.parametrize("datum", ["first", "free", "control"])
def test_sum_of_partial_redundancies_is_n_minus_u(datum):
    rng = np.random.default_rng(7)
    P, E = grid_network(4, 4, rng)
    ba = BlockAdjustment()
    for i, j in E:
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), random_cov(rng))
    for k in (0, 5, 10):
        r, p, _ = rpy_of(P[k])
        ba.add_inclination(k, r, p, sigma_deg=0.01)
    if datum == "control":
        for k in (0, 3, 12, 15):
            ba.add_gnss(k, P[k][:3, 3] + rng.normal(0, 0.01, 3), np.eye(3) * 1e-4)
    ba.set_datum(datum)
    res = ba.solve({k: P[k] for k in P}, snooping=False)
    red = res.redundancy
    assert red["sum_r"] == pytest.approx(red["n_minus_u"], abs=1e-6)
    expected_u = {"first": 15 * 6, "free": 16 * 6 - 4, "control": 16 * 6}[datum]
    assert red["u"] == expected_u
    assert red["n"] == len(E) * 6 + 3 * 2 + (12 if datum == "control" else 0)
    assert all(0 <= o.r_mean <= 1 + 1e-9 for o in res.observations.values())
    # the joint pose covariance (with the datum's S-transformation for the free network) has the stated
    # pose covariances on its diagonal
    J = joint_pose_covariance(ba, sorted(P))
    for n, k in enumerate(sorted(P)):
        C = res.pose_cov.get(k, np.zeros((6, 6)))
        assert np.allclose(J[6 * n : 6 * n + 6, 6 * n : 6 * n + 6], C, rtol=1e-6, atol=1e-14 + 1e-6 * np.abs(C).max())


def test_open_chain_has_zero_redundancy_and_dead_end():
    rng = np.random.default_rng(8)
    P, _ = loop_network(8, rng)
    ba = BlockAdjustment()
    # loop 0..5 closed, then an open spur 5 -> 6 -> 7
    for i, j in [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 0), (5, 6), (6, 7)]:
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), C_REG, id=f"r{i}{j}")
    ba.add_scan(9)  # not connected at all
    res = ba.solve({0: P[0]}, snooping=False)
    for rid in ("r56", "r67"):
        o = res.observations[rid]
        assert np.allclose(o.r, 0, atol=1e-9)
        assert o.controlled == "uncontrolled"
    assert res.observations["r01"].r_mean > 0.1
    unc = {u["id"] for u in res.uncontrolled}
    assert unc == {"r56", "r67"}
    dead = {d["scan"] for d in res.dead_ends}
    assert 7 in dead and 6 in dead and 0 not in dead
    assert 9 in {u["scan"] for u in res.unconnected}
    assert res.redundancy["sum_r"] == pytest.approx(res.redundancy["n_minus_u"], abs=1e-9)
    # every reported measure states its method and threshold
    d = res.observations["r56"].as_dict()
    assert "method" in d["partial_redundancy"] and "threshold" in d["partial_redundancy"]
    assert {"value", "method", "lower", "upper", "passed"} <= set(res.global_test)


# ---------------------------------------------------------------------------------------- loop closure
def simulate_loop_with_gap(rng, n=20, gap=0.05):
    """20 setups in a loop; every chain registration carries its noise (1 mm / 0.005 deg) plus the same small
    systematic yaw error (a drifting heading, as from a slightly biased registration), scaled so that the
    chained poses miss the start by `gap` (5 cm) at closure; the closing registration (n-1 -> 0) is
    unbiased."""
    P, E = loop_network(n, rng)

    def biased(T, beta):
        T = T.copy()
        T[:3, :3] = exp_so3([0.0, 0.0, beta]) @ T[:3, :3]
        return T

    def sys_gap(beta):
        Pc = {0: P[0]}
        for i, j in E[:-1]:
            Pc[j] = Pc[i] @ biased(inv(P[i]) @ P[j], beta)
        return np.linalg.norm(Pc[n - 1][:3, 3] - P[n - 1][:3, 3])

    beta = 1e-4 * gap / sys_gap(1e-4)
    regs = []
    for i, j in E:
        T = noisy_reg(P[i], P[j], C_REG, rng)
        regs.append((i, j, biased(T, beta) if j != 0 else T))
    return P, regs


def loop_figures(seed=11):
    rng = np.random.default_rng(seed)
    P, regs = simulate_loop_with_gap(rng)
    chain = chained(None, P[0], [r for r in regs if r[1] != 0])
    ba = BlockAdjustment()
    for i, j, T in regs:
        ba.add_registration(i, j, T, C_REG, id=f"r{i}-{j}")
    res = ba.solve({k: chain[k] for k in chain}, snooping=False)
    close_chain = delta(inv(chain[19]) @ chain[0], regs[-1][2])
    close_adj = res.observations["r19-0"].v
    ec = np.array([pose_err(P[k], chain[k])[0] for k in P])
    ea = np.array([pose_err(P[k], res.poses[k])[0] for k in P])
    return dict(
        gap_chain_mm=1000 * np.linalg.norm(close_chain[:3]),
        gap_adjusted_mm=1000 * np.linalg.norm(close_adj[:3]),
        chain_err_max_mm=1000 * ec.max(),
        chain_err_mean_mm=1000 * ec.mean(),
        adj_err_max_mm=1000 * ea.max(),
        adj_err_mean_mm=1000 * ea.mean(),
        sigma_max_mm=max(res.stationing[k]["position_mm"]["value"] for k in P),
        errors_adj_mm={k: 1000 * e for k, e in zip(P, ea)},
        result=res,
    )


def test_loop_closure_closes_the_gap():
    f = loop_figures()
    assert 35 < f["gap_chain_mm"] < 70  # 50 mm systematic + accumulated noise
    # the misclosure is distributed over all registrations: the remaining gap at the closing registration
    # is within the noise of a registration (3-sigma of a 1 mm / axis registration in 3D = 5.2 mm)
    assert f["gap_adjusted_mm"] < 3 * math.sqrt(3) * 1.0
    assert f["adj_err_max_mm"] < f["chain_err_max_mm"] / 2.5
    assert f["adj_err_mean_mm"] < f["chain_err_mean_mm"] / 3
    # what is left is within the stated stationing accuracy (3 sigma) of every scan
    res = f["result"]
    for k in res.poses:
        assert f["errors_adj_mm"][k] < 3 * res.stationing[k]["position_mm"]["value"] + 1.0
    # the systematic part is not noise: the global test sees it
    assert res.global_test["passed"] is False


# ---------------------------------------------------------------------------------------- NEES
def test_nees_per_dof_is_honest():
    vals = []
    for seed in range(6):
        rng = np.random.default_rng(100 + seed)
        P, E = grid_network(5, 4, rng) if seed % 2 else loop_network(12, rng)
        if seed % 2 == 0:
            E = E + [(0, 6), (3, 9)]
        ba = BlockAdjustment()
        for i, j in E:
            C = random_cov(rng)
            ba.add_registration(i, j, noisy_reg(P[i], P[j], C, rng), C)
        for k in list(P)[::3]:
            C = np.diag([math.radians(0.01)] * 2) ** 2
            r, p, _ = rpy_of(P[k])
            r, p = rng.multivariate_normal([r, p], C)
            ba.add_inclination(k, r, p, cov=C)
        res = ba.solve({0: P[0]}, snooping=False)
        for k in P:
            if k == 0:
                continue
            d = delta(P[k], res.poses[k])
            vals.append(d @ np.linalg.solve(res.pose_cov[k], d) / 6)
    m = float(np.mean(vals))
    print("mean NEES per DOF", m)
    assert 0.5 <= m <= 2.0


def test_variance_components_say_which_group_is_stated_too_wide():
    """Registrations stated 2 x too wide in sigma (drawn with C / 4), inclinometers honest: the global
    variance factor is below 1 and the registrations' own component s0_k^2 = v^T P v / r_k shows it
    (~0.25), the inclinometers' stays ~1; the components' v^T P v add up to the global one and their
    redundancies to n - u."""
    rng = np.random.default_rng(31)
    P, E = grid_network(6, 5, rng, cross=True)
    ba = BlockAdjustment()
    for i, j in E:
        C = random_cov(rng)
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C / 4, rng), C)
    Ci = np.diag([math.radians(0.01)] * 2) ** 2
    for k in P:
        r, p, _ = rpy_of(P[k])
        ba.add_inclination(k, *rng.multivariate_normal([r, p], Ci), cov=Ci)
    res = ba.solve({0: P[0]}, snooping=False)
    vc = res.variance_components
    assert set(vc) == {"registration", "inclination"}
    assert 0.15 < vc["registration"]["value"] < 0.35, vc
    assert 0.6 < vc["inclination"]["value"] < 1.6, vc
    assert res.variance_factor["value"] < 0.5
    assert sum(c["redundancy"] for c in vc.values()) == pytest.approx(res.redundancy["n_minus_u"], rel=1e-9)
    assert sum(c["vtpv"] for c in vc.values()) == pytest.approx(res.global_test["value"], rel=1e-9)
    assert vc["registration"]["observations"] == len(E) and vc["inclination"]["components"] == 2 * len(P)


# ---------------------------------------------------------------------------------------- data snooping
def blunder_networks(n_networks=6, seed=200):
    """Grids with both diagonals (5x6 .. 6x6 scans, every scan has >= 3 registrations, so that a blunder is
    identifiable: at a scan with two registrations both have the same |w|); about 10 % of the registrations
    get a blunder of 0.1-1 m and 1-10 deg (random directions), at most one blunder per scan; initial poses
    are chained through the registrations (blunders included)."""
    out = []
    for s in range(n_networks):
        rng = np.random.default_rng(seed + s)
        P, E = grid_network(5 + s % 2, 6, rng, cross=True)
        ba = BlockAdjustment()
        used, bad = set(), set()
        order = rng.permutation(len(E))
        for n in order:
            i, j = E[n]
            if len(bad) < 0.11 * len(E) and i not in used and j not in used:
                bad.add(n)
                used.update((i, j))
        for n, (i, j) in enumerate(E):
            C = random_cov(rng)
            T = noisy_reg(P[i], P[j], C, rng)
            if n in bad:
                ax = rng.normal(size=3)
                dt = rng.normal(size=3)
                e = np.r_[
                    dt / np.linalg.norm(dt) * rng.uniform(0.1, 1.0),
                    ax / np.linalg.norm(ax) * math.radians(rng.uniform(1, 10)),
                ]
                T = boxplus(T, e)
            ba.add_registration(i, j, T, C, id=f"r{n}")
        out.append((ba, P, {f"r{n}" for n in bad}, len(E)))
    return out


def test_data_snooping_finds_blunders():
    found = n_bad = false = n_good = 0
    for ba, P, bad, nE in blunder_networks():
        res = ba.solve({0: P[0]}, snooping=True)
        rej = set(res.rejected)
        found += len(rej & bad)
        n_bad += len(bad)
        false += len(rej - bad)
        n_good += nE - len(bad)
        # evidence of every removal: w, threshold, residual
        for ev in res.snooping:
            assert abs(ev["w"]["value"]) > ev["w"]["threshold"] == pytest.approx(3.29, abs=0.01)
            assert "residual" in ev and "method" in ev["w"]
        # after cleaning the network fits its noise (the two-sided 5 % test itself fails 1 in 20 clean nets)
        assert 0.75 < res.variance_factor["value"] < 1.25, res.global_test
        for k in P:
            assert 1000 * pose_err(P[k], res.poses[k])[0] < 4 * res.stationing[k]["position_mm"]["value"] + 0.5
    print(f"blunders found {found}/{n_bad}, good registrations flagged {false}/{n_good}")
    assert n_bad >= 50
    assert found >= 0.95 * n_bad
    assert false <= 0.02 * n_good


# ---------------------------------------------------------------------------------------- GNSS / control
def test_control_datum_gnss_and_control_points():
    from tls_registration.core.quality import control_point_table, format_control_point_table, summary

    rng = np.random.default_rng(300)
    P, E = grid_network(4, 4, rng)
    ba = BlockAdjustment()
    ba.set_datum("control")
    for i, j in E:
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), C_REG)
    for k in (0, 3, 12, 15):
        C = np.diag([0.01, 0.01, 0.02]) ** 2
        ba.add_gnss(k, rng.multivariate_normal(P[k][:3, 3], C), C)
    targets = {f"CP{n}": np.array([rng.uniform(0, 30), rng.uniform(0, 30), rng.uniform(0, 3)]) for n in range(6)}
    for c, X in targets.items():
        Xk = X + rng.normal(0, 0.001, 3)
        for k in rng.choice(16, 3, replace=False):
            p = inv(P[k])[:3, :3] @ X + inv(P[k])[:3, 3] + rng.normal(0, 0.002, 3)
            ba.add_control_point(int(k), c, p, np.eye(3) * 0.002**2, Xk, np.eye(3) * 0.001**2)
    P0 = {k: boxplus(P[k], np.r_[rng.normal(0, 0.1, 3), rng.normal(0, 0.02, 3)]) for k in P}
    res = ba.solve(P0, snooping=True)
    assert res.redundancy["sum_r"] == pytest.approx(res.redundancy["n_minus_u"], abs=1e-6)
    assert not res.warnings
    for k in P:  # absolute poses without any fixed scan
        assert 1000 * pose_err(P[k], res.poses[k])[0] < 4 * res.stationing[k]["position_mm"]["value"]
        assert res.stationing[k]["position_mm"]["value"] < 5.0
    tab = control_point_table(res)
    assert tab["n"] == 18 and tab["rows"]["maximum"]["dist"] < 0.015
    print(format_control_point_table(tab))
    s = summary(res)
    assert s["global_test"]["method"] and s["control_points"]["method"]["std"]
    # a wrong control coordinate (5 cm) is found by data snooping and reported with its evidence
    ba.set_control_coordinates("CP2", targets["CP2"] + [0.05, 0, 0], np.eye(3) * 0.001**2)
    res2 = ba.solve(snooping=True)
    assert "cp:CP2" in res2.rejected
    ev = [e for e in res2.snooping if e["id"] == "cp:CP2"][0]
    assert abs(ev["w"]["value"]) > ev["w"]["threshold"]


def test_heading_observation_and_gnss_datum():
    """A 'control' datum held by GNSS + inclination + a heading observation: with one GNSS setup the
    heading sigma of the whole network is the heading observation's; a second GNSS setup 20 m away fixes
    the heading far better, and the poses (no scan fixed) stay within their stationing sigmas."""
    rng = np.random.default_rng(301)
    P, E = grid_network(3, 3, rng)
    yaw_sigma = math.radians(2.0)
    ba = BlockAdjustment()
    ba.set_datum("control")
    for i, j in E:
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), C_REG)
    for k in P:
        r, p_, _ = rpy_of(P[k])
        ba.add_inclination(k, r + rng.normal(0, 1e-4), p_ + rng.normal(0, 1e-4), sigma_deg=math.degrees(1e-4))
    Cg = np.diag([0.008, 0.008, 0.015]) ** 2
    ba.add_gnss(0, rng.multivariate_normal(P[0][:3, 3], Cg), Cg)
    hid = ba.add_heading(0, rpy_of(P[0])[2] + rng.normal(0, yaw_sigma), sigma_deg=2.0)
    res = ba.solve(snooping=False)
    assert not res.warnings and res.redundancy["datum_defect"] == 0
    assert res.pose_cov[0][5, 5] == pytest.approx(yaw_sigma**2, rel=0.05)
    assert res.redundancy["sum_r"] == pytest.approx(res.redundancy["n_minus_u"], abs=1e-6)
    for k in P:
        d = delta(P[k], res.poses[k])
        assert np.all(np.abs(d) <= 4 * np.sqrt(np.diag(res.pose_cov[k])) + 1e-9)
    ba.add_gnss(8, rng.multivariate_normal(P[8][:3, 3], Cg), Cg)
    res2 = ba.solve(snooping=False)
    assert math.sqrt(res2.pose_cov[0][5, 5]) < 0.1 * yaw_sigma
    ba.remove_observation(hid)  # two GNSS setups alone hold the heading: no defect left
    res3 = ba.solve(snooping=False)
    assert not res3.warnings and res3.redundancy["datum_defect"] == 0
    for k in P:
        d = delta(P[k], res3.poses[k])
        assert np.all(np.abs(d) <= 4 * np.sqrt(np.diag(res3.pose_cov[k])) + 1e-9)


def test_free_network_minimum_norm_and_incremental_warm_start():
    rng = np.random.default_rng(301)
    P, E = grid_network(3, 4, rng)
    ba = BlockAdjustment()
    ba.set_datum("free")
    P0 = {k: boxplus(P[k], np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.005, 3)]) for k in P}
    for n, (i, j) in enumerate(E):
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), C_REG)
        if n == len(E) // 2:
            r_half = ba.solve({k: P0[k] for k in P0}, snooping=False)
            assert r_half.converged
    res = ba.solve(snooping=False)  # warm start from the previous solution
    assert res.iterations <= 5
    assert res.redundancy["datum_defect"] == 6
    assert res.redundancy["sum_r"] == pytest.approx(res.redundancy["n_minus_u"], abs=1e-6)
    # the free-network covariance has the datum defect: trace minimal, sum of position covariances finite
    assert all(np.all(np.isfinite(C)) for C in res.pose_cov.values())


# ---------------------------------------------------------------------------------------- cluster mode
def test_cluster_mode_leaves_stress_at_borders():
    from tls_registration.core.adjustment import cluster_adjustment

    rng = np.random.default_rng(400)
    P, E = grid_network(6, 3, rng)
    ba = BlockAdjustment()
    for i, j in E:
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), C_REG, id=f"r{i}-{j}")
    for k in (0, 2, 15, 17):
        C = np.eye(3) * 0.003**2
        ba.add_gnss(k, P[k][:3, 3] + rng.normal(0, 0.003, 3), C)
    for k in P:
        r, p, _ = rpy_of(P[k])
        ba.add_inclination(k, r + rng.normal(0, 1.7e-4), p + rng.normal(0, 1.7e-4))
    ba.set_datum("control")
    clusters = {"A": list(range(9)), "B": list(range(9, 18))}
    res = cluster_adjustment(ba, clusters)
    assert res.mode == "cluster" and res.cluster["border_registrations"]
    st = res.cluster["stress"]
    cl = sum(e["translation_mm_cluster"] for e in st.values())
    fu = sum(e["translation_mm_full"] for e in st.values())
    assert cl > fu  # frozen inner geometry pushes the contradictions to the borders
    assert not res.warnings
    for k in P:
        assert pose_err(P[k], res.poses[k])[0] < 0.02


# ------------------------------------------------------------------------- rotations stay on SO(3)
def _ortho_err(T):
    R = np.asarray(T)[:3, :3]
    return float(np.abs(R.T @ R - np.eye(3)).max())


def test_chained_registrations_keep_the_poses_on_so3():
    """The pipeline's chain: each new scan's registration is seeded by inv(T_a) T_prior (inv uses R^T) and
    its pose is T_a T_ab, so a reference pose off SO(3) passes twice its error on to the next scan. Before
    the adjustment projected measurements and poses back, this grew x2 per scan (1e-13 at the 5th scan
    of interior_50, 15 % at the 45th, which then failed to register)."""
    from tls_registration.core.transforms import orthonormalize, rotation_angle_deg

    rng = np.random.default_rng(4)
    ba = BlockAdjustment()
    ba.add_scan(0, np.eye(4))
    ba.set_datum("first", scan=0)
    poses = {0: np.eye(4)}
    for b in range(1, 60):
        a = b - 1
        T_prior = boxplus(poses[a], np.r_[rng.normal(0, 2, 3), rng.normal(0, 0.5, 3)])
        T_ab = inv(poses[a]) @ T_prior  # what the ICP is seeded with and returns at best
        T_ab[:3, :3] *= 1.0 + 1e-9  # plus rounding of its own
        ba.add_registration(a, b, T_ab, C_REG)
        ba.add_scan(b, poses[a] @ T_ab)
        res = ba.solve(snooping=False)
        poses = res.poses
    assert max(_ortho_err(T) for T in poses.values()) < 1e-12
    assert max(_ortho_err(o.T) for o in ba.obs.values()) < 1e-12
    # the helper itself, and the angle of a matrix that drifted off SO(3) is not read as 0
    T = from_xyz_rpy([1, 2, 3], [0.1, -0.2, 0.3])
    S = T.copy()
    S[:3, :3] *= 1.01
    assert np.allclose(orthonormalize(S), T, atol=1e-12)
    assert np.allclose(orthonormalize(np.stack([S, S])), np.stack([T, T]), atol=1e-12)
    assert rotation_angle_deg(S[:3, :3] @ T[:3, :3].T) > 0.5
    assert rotation_angle_deg(exp_so3(np.radians([0, 0, 1e-4]))) == pytest.approx(1e-4, rel=1e-6)


def _conflict_net(blunder, bridge, n=4):
    """Scans 0..n-1 on a line; scan 3's roll is held by reg 2->3 and its inclination only (in series: the
    other scans' inclinations are precise). Not a bridge: reg 1->3 places scan 3 too but says nothing
    about its rotation (1 deg sigma). A 0.1 deg roll blunder in reg 2->3 or in scan 3's inclination."""
    P = {i: from_xyz_rpy([5.0 * i, 0, 0], [0.0, 0.0, 0.0]) for i in range(n)}
    ba = BlockAdjustment()
    ba.add_scan(0, P[0])
    ba.set_datum("levelled", scan=0)
    for i in range(4):
        r, p, _ = rpy_of(P[i])
        if blunder == "inclination" and i == 3:
            r += math.radians(0.1)
        ba.add_inclination(i, r, p, sigma_deg=0.005 if i == 3 else 0.0002, id=f"inclination scan_{i}")
    links = [(0, 1, C_REG), (1, 2, C_REG), (0, 2, C_REG), (2, 3, C_REG)]
    if not bridge:
        links.append((1, 3, np.diag([0.001] * 3 + [math.radians(1.0)] * 3) ** 2))
    for a, b, C in links:
        T = inv(P[a]) @ P[b]
        if blunder == "registration" and (a, b) == (2, 3):
            T = boxplus(T, np.r_[0, 0, 0, math.radians(0.1), 0, 0])
        ba.add_registration(a, b, T, C, id=f"reg {a}->{b}")
        ba.add_scan(b, P[a] @ T)
    return ba, P


def _add_scan_4(ba, P):
    """A new scan 4 registered to scans 3 and 2, with a precise inclination: redundancy at scan 3."""
    P4 = from_xyz_rpy([20.0, 0, 0], [0.0, 0.0, 0.0])
    ba.add_registration(3, 4, inv(P[3]) @ P4, C_REG, id="reg 3->4")
    ba.add_registration(2, 4, inv(P[2]) @ P4, C_REG, id="reg 2->4")
    ba.add_inclination(4, 0.0, 0.0, sigma_deg=0.0002, id="inclination scan_4")
    ba.add_scan(4, P4)


def test_snooping_cannot_separate_a_registration_from_an_inclination():
    """A roll blunder in reg 2->3 or in scan 3's inclination shows as the same |w| on both (two observations
    in series): data snooping cannot say which is wrong (before, the tie was decided by rounding). If the
    registration is the only one placing the scan (no redundancy in its translation), removing it would
    detach the scan and all registered through it: the inclination goes. Else the registration goes (it
    can be registered again; the sensor observation cannot be re-derived). Either choice is re-tested
    when a later observation comes in at the scan, which locates the blunder."""
    for bridge in (True, False):
        for blunder in ("registration", "inclination"):
            ba, P = _conflict_net(blunder, bridge=bridge)
            w = {o.id: float(np.nanmax(np.abs(o.w))) for o in ba.solve(snooping=False).observations.values()}
            assert w["reg 2->3"] > ba.critical_w
            assert abs(w["reg 2->3"] - w["inclination scan_3"]) < 0.01 * w["reg 2->3"]
            res = ba.solve(snooping=True)
            first = "inclination scan_3" if bridge else "reg 2->3"
            other = "reg 2->3" if bridge else "inclination scan_3"
            assert [e["id"] for e in res.snooping] == [first] and list(ba.rejected) == [first]
            ev = res.snooping[0]
            assert ev["identifiable"]["value"] is False and ev["identifiable"]["competitors"] == [other]
            if bridge:
                assert "only registration placing its scan" in ev["rule"]
            # scan 4 comes in: the removal is re-tested and the blunder located
            _add_scan_4(ba, P)
            res = ba.solve(snooping=True)
            gone = "reg 2->3" if blunder == "registration" else "inclination scan_3"
            assert list(ba.rejected) == [gone], (bridge, blunder, list(ba.rejected))
            assert ba.rejected[gone]["identifiable"]["value"] is True
            if gone != first:
                assert any(e["id"] == first and e["action"] == "restored" for e in res.snooping)


def _chain_with_tilted_link(roll_deg):
    """Scans 0..4 in a chain (every registration a cut edge), an inclination at every scan; reg 1->2
    carries ``roll_deg`` of roll the inclinations on both sides do not share."""
    P = {i: from_xyz_rpy([5.0 * i, 0, 0], [0.0, 0.0, 0.0]) for i in range(5)}
    ba = BlockAdjustment()
    ba.add_scan(0, P[0])
    ba.set_datum("levelled", scan=0)
    for i in range(5):
        ba.add_inclination(i, 0.0, 0.0, sigma_deg=0.003, id=f"inclination scan_{i}")
    for a in range(4):
        T = inv(P[a]) @ P[a + 1]
        if a == 1:
            T = boxplus(T, np.r_[0, 0, 0, math.radians(roll_deg), 0, 0])
        ba.add_registration(a, a + 1, T, C_REG, id=f"reg {a}->{a + 1}")
        ba.add_scan(a + 1, P[a] @ T)
    return ba


def test_snooping_keeps_a_cut_edge_whose_whole_observation_passes():
    """A registration that is the only link to the scans beyond it, with one component just over the
    critical value but the whole observation within its own test (T = v^T Qvv^+ v / s0^2): removing it
    would detach every scan beyond it for what is not locatable on it - it is kept and reported.  The
    same registration with a gross error (its group test fails) is removed."""
    w0 = max(
        float(np.nanmax(np.abs(o.w)))
        for o in _chain_with_tilted_link(0.01).solve(snooping=False).observations.values()
        if o.id == "reg 1->2"
    )
    ba = _chain_with_tilted_link(0.01 * 3.5 / w0)
    pre = ba.solve(snooping=False)
    o = pre.observations["reg 1->2"]
    assert 3.4 < float(np.nanmax(np.abs(o.w))) < 3.6 and np.nanmax(np.abs(o.w)) > ba.critical_w
    assert max(float(np.nanmax(np.abs(x.w))) for x in pre.observations.values() if x.id != "reg 1->2") < 3.5
    assert o.group_test["value"] <= o.group_test["threshold"]
    res = ba.solve(snooping=True)
    assert not ba.rejected and set(res.poses) == set(range(5))
    kept = [e for e in res.snooping if e.get("action") == "kept"]
    assert [e["id"] for e in kept] == ["reg 1->2"]
    assert (
        "translation redundancy 0" in kept[0]["rule"]
        and kept[0]["group_test"]["value"] <= kept[0]["group_test"]["threshold"]
    )
    # a gross tilt in the same link fails its group test: removed as a blunder
    ba = _chain_with_tilted_link(0.5)
    res = ba.solve(snooping=True)
    assert "reg 1->2" in ba.rejected
