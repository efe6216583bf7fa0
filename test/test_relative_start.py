"""The covariance of an ICP start inv(T_a) T_b from the new scan's prior and the reference's pose
(core/registration.relative_start_cov), against a Monte Carlo of the two errors."""
import numpy as np

from tls_registration.core.registration import relative_start_cov
from tls_registration.core.transforms import boxplus, delta, inv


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
    A = np.diag([0.008 ** 2] * 3 + [np.radians(0.01) ** 2] * 2 + [np.radians(30.0) ** 2])
    B = np.diag([0.008 ** 2] * 3 + [np.radians(0.01) ** 2] * 2 + [np.radians(0.16) ** 2])
    C = relative_start_cov(B, A, T_ab)
    assert np.sqrt(C[5, 5]) >= np.radians(30.0) * 0.99
    assert np.sqrt(C[1, 1]) >= 9.0 * np.radians(30.0) * 0.99        # the lever arm across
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
    assert 0.8 < np.mean(nees) / 6 < 1.2, np.mean(nees) / 6      # honest; the prior alone: far over-confident
    nees_b = np.mean([d @ np.linalg.solve(B, d) for d in [delta(T_ab, inv(_perturb(T_a, La @ rng.normal(size=6)))
                                                              @ T_b) for _ in range(200)]]) / 6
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
