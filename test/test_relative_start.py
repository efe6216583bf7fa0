"""The covariance of an ICP start inv(T_a) T_b from the new scan's prior and the reference's pose
(core/registration.relative_start_cov), against a Monte Carlo of the two errors."""

import numpy as np

from tls_registration.core.registration import relative_start_cov
from tls_registration.core.transforms import delta, inv


def _pose(yaw_deg, t):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


def test_a_carried_prior_keeps_its_own_covariance():
    """A prior carried from the reference already holds the reference's uncertainty (B >= A): unchanged."""
    T_ab = _pose(20.0, [8.0, 3.0, 0.1])
    A = np.diag([1e-6] * 3 + [1e-8] * 3)
    B = np.diag([4e-4] * 3 + [1e-6] * 3)
    assert np.allclose(relative_start_cov(B, A, T_ab), B, rtol=0, atol=1e-15)
    assert np.allclose(relative_start_cov(B, None, T_ab), B)


def test_a_reference_with_unknown_heading_makes_the_start_as_uncertain_as_it():
    """Reference heading sigma 30 deg (a first scan without compass), new prior 0.16 deg / 8 mm: the
    start's yaw and the translation across the 9 m lever arm are as uncertain as the reference makes
    them (the sampled start errors are within the covariance: NEES per dof ~ 1; with the prior alone, tens)."""
    rng = np.random.default_rng(0)
    T_ab = _pose(0.0, [9.0, 0.0, 0.0])
    A = np.diag([0.008**2] * 3 + [np.radians(0.01) ** 2] * 2 + [np.radians(30.0) ** 2])
    B = np.diag([0.008**2] * 3 + [np.radians(0.01) ** 2] * 2 + [np.radians(0.16) ** 2])
    C = relative_start_cov(B, A, T_ab)
    assert np.sqrt(C[5, 5]) >= np.radians(30.0) * 0.99
    assert np.sqrt(C[1, 1]) >= 9.0 * np.radians(30.0) * 0.99  # the lever arm across
    assert np.all(np.diag(C) >= np.diag(B) - 1e-18)
    # Monte Carlo, small-angle regime: the reference's heading error (1 deg) and the prior's own
    # error, independent (the rest of the reference's error is in the carried prior already)
    A_mc = np.diag([1e-14] * 5 + [np.radians(1.0) ** 2])
    C_mc = relative_start_cov(B, A_mc, T_ab)
    La, Lb = np.linalg.cholesky(A_mc), np.linalg.cholesky(B)
    T_a, T_b = np.eye(4), T_ab
    nees = []
    for _ in range(2000):
        ea, eb = La @ rng.normal(size=6), Lb @ rng.normal(size=6)
        Ta_err, Tb_err = _perturb(T_a, ea), _perturb(T_b, eb)
        d = delta(T_ab, inv(Ta_err) @ Tb_err)
        nees.append(d @ np.linalg.solve(C_mc, d))
    assert 0.8 < np.mean(nees) / 6 < 1.2, np.mean(nees) / 6  # honest; the prior alone: far over-confident
    nees_b = (
        np.mean(
            [
                d @ np.linalg.solve(B, d)
                for d in [delta(T_ab, inv(_perturb(T_a, La @ rng.normal(size=6))) @ T_b) for _ in range(200)]
            ]
        )
        / 6
    )
    assert nees_b > 20, nees_b


def _perturb(T, e):
    """Error e = (dt, dtheta) in project axes, rotation about the scan's own position."""
    out = T.copy()
    th = np.linalg.norm(e[3:])
    if th > 0:
        k = e[3:] / th
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
        out[:3, :3] = R @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + e[:3]
    return out


# ---------------------------------------------------------------- the start from the relative prior
def _random_cov(rng, s_t, s_r):
    A = rng.normal(size=(6, 6)) * np.r_[[s_t] * 3, [s_r] * 3][:, None]
    return A @ A.T / 6 + np.diag([s_t**2 * 0.1] * 3 + [s_r**2 * 0.1] * 3)


def test_composed_start_covariance_matches_a_monte_carlo():
    """Start T_a_b = T_a_p T_p_b: the network's relative error of (a, p) (lever arm of 12 m to b) and
    the carry's error relative to p, independent: NEES per dof ~ 1 over the sampled start errors."""
    from tls_registration.core.registration import composed_start_cov

    rng = np.random.default_rng(4)
    T_ap, T_pb = _pose(35.0, [10.0, -4.0, 0.3]), _pose(-60.0, [7.0, 9.0, -0.2])
    C_ap = _random_cov(rng, 0.004, np.radians(0.01))
    C_pb = _random_cov(rng, 0.03, np.radians(0.05))
    C = composed_start_cov(C_ap, T_ap, C_pb, T_pb)
    L1, L2 = np.linalg.cholesky(C_ap), np.linalg.cholesky(C_pb)
    d = [
        delta(_perturb(T_ap, L1 @ rng.normal(size=6)) @ _perturb(T_pb, L2 @ rng.normal(size=6)), T_ap @ T_pb)
        for _ in range(3000)
    ]
    nees = np.mean([x @ np.linalg.solve(C, x) for x in d]) / 6
    assert 0.9 < nees < 1.1, nees
    # without the network's part (a = p) only the carry's, rotated into a's axes
    assert np.allclose(composed_start_cov(None, np.eye(4), C_pb, T_pb), C_pb)


def test_network_relative_covariances_match_re_solved_adjustments():
    """core.adjustment.relative_covariances (p's columns of Q_xx from the factor) against the spread of
    T_a^-1 T_p over 120 adjustments of a 12-scan network (two loops) with resampled observations."""
    from tls_registration.core.adjustment import BlockAdjustment, relative_covariances

    rng = np.random.default_rng(2)
    n = 12
    truth = [_pose(17.0 * i, [3.0 * i, 2.0 * np.sin(i), 0.1 * i]) for i in range(n)]
    C_reg = np.diag([1e-4] * 3 + [1e-6] * 3)
    edges = [(i, i + 1) for i in range(n - 1)] + [(0, n - 1), (3, 8)]
    L = np.linalg.cholesky(C_reg)

    def network(noise):
        ba = BlockAdjustment()
        for i in range(n):
            ba.add_scan(i, truth[i])
        ba.set_datum("levelled", scan=0)
        for a, b in edges:
            T = inv(truth[a]) @ truth[b]
            ba.add_registration(a, b, _perturb(T, L @ rng.normal(size=6)) if noise else T, C_reg, id=f"r{a}_{b}")
        for i in range(n):
            s = np.radians(0.01)
            ba.add_inclination(
                i, rng.normal() * s if noise else 0.0, rng.normal() * s if noise else 0.0, sigma_deg=0.01
            )
        ba.solve(snooping=False)
        return ba

    ba = network(False)
    p = n - 1
    rc = relative_covariances(ba, p)
    assert set(rc) == set(range(n)) and np.abs(rc[p]).max() < 1e-15
    sub = relative_covariances(ba, p, [0, 5])
    assert set(sub) == {0, 5} and np.allclose(sub[5], rc[5])
    errs = {a: [] for a in (0, 5, 9)}
    for _ in range(120):
        b2 = network(True)
        for a in errs:
            errs[a].append(delta(inv(truth[a]) @ truth[p], inv(b2.poses[a]) @ b2.poses[p]))
    for a, e in errs.items():
        nees = np.mean([x @ np.linalg.solve(rc[a], x) for x in e]) / 6
        assert 0.8 < nees < 1.2, (a, nees)
    # far along the chain (a = 5, 6 registrations from p one way, 5 the other) more uncertain than a neighbour
    assert np.trace(rc[5][:3, :3]) > 2 * np.trace(rc[0][:3, :3])


def test_the_prealignment_relative_prior_is_honest_and_tighter_than_the_absolute():
    """The prior relative to its predecessor (Prior.T_relative, relative_cov) against the true relative
    pose, the predecessors registered 150 mm off with that covariance (a long chain's stationing): the
    relative prior is honest (NEES per dof ~ 1) and its position sigma a fraction of the absolute one."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from prealignment_nees import SENSOR_CONFIGS, campaign_kind, make_setups, truth_project

    from tls_registration.core.prealignment import Prealigner
    from tls_registration.core.sensors import SiteReference
    from tls_registration.sim.sensors import simulate_sensors

    site = SiteReference()
    name = "IMU + compass + baro"
    C_reg = np.diag([0.15**2] * 3 + [np.radians(0.05) ** 2] * 3)
    L = np.linalg.cholesky(C_reg)
    nees, s_rel, s_abs = [], [], []
    for c in range(2):
        rng = np.random.default_rng([11, c])
        setups = make_setups(15, rng, loop=c == 1, **campaign_kind(name))
        pa = Prealigner(None, site)
        pa.add_log(simulate_sensors(setups, site, SENSOR_CONFIGS[name], np.random.default_rng(50 + c)))
        truth = truth_project(setups)
        for i, s in enumerate(setups):
            pr = pa.prior_for_scan(i, s.t_start_ns, s.t_end_ns)
            if i == 0:
                assert pr.relative_to is None
            else:
                assert pr.relative_to == i - 1
                d = delta(inv(truth[i - 1]) @ truth[i], pr.T_relative)
                det = np.diag(pr.relative_cov) < 1e5
                nees.append(d[det] @ np.linalg.solve(pr.relative_cov[np.ix_(det, det)], d[det]) / det.sum())
                s_rel.append(np.sqrt(pr.relative_cov[0, 0] + pr.relative_cov[1, 1]))
                s_abs.append(np.sqrt(pr.covariance[0, 0] + pr.covariance[1, 1]))
            pa.set_registered_pose(
                i, _perturb(truth[i], L @ rng.normal(size=6)) if i else truth[i], C_reg if i else np.eye(6) * 1e-12
            )
    assert 0.6 < np.mean(nees) < 1.4, np.mean(nees)
    assert np.median(s_rel) < 0.6 * np.median(s_abs), (np.median(s_rel), np.median(s_abs))
