"""The height of a long traverse stated honestly (issue 21): the inclinations of one campaign share part of
their errors - a tilt common to all setups, which the block adjustment cannot average down with their number.
Measured on the 550-setup cut of the simulated long_building_1000 campaign (docs/BENCHMARKS.md): the priors'
inclination errors, about the project axes, had a mean of (-0.013, +0.012) mrad (7 standard errors of the
mean off zero; RMS 0.045 mrad per setup); taken as independent, the block's tilt was stated to 0.002 mrad
and the far end's height 5 sigma off.  core/adjustment/observations.py ``CommonTiltPrior`` holds that common
tilt as an unknown within its prior (``adjustment.common_tilt_sigma_mrad``).

The chain here is built in core terms with that error model: a corridor of setups 8 m apart, pairwise
registrations (truth plus their stated noise) to the two previous setups, each setup's inclination = its
true tilt + a tilt common to all + its own white error."""

from __future__ import annotations

import numpy as np

from tls_registration.core.network import Network
from tls_registration.core.transforms import delta, exp_so3, from_xyz_rpy, inv, make_T

N = 60
STEP_M = 8.0
INCL_SIGMA = 4.5e-5  # rad, per setup (the priors' own error and stated sigma on the campaign)
REG_SIGMA = np.r_[2e-4, 2e-4, 1e-4, 4e-5, 4e-5, 4e-5]  # m, rad: the campaign's median pair sigmas
# rad: the tilt common to all inclinations, about the project axes: as measured on the campaign, and 3 sigma
# of the default prior (0.01 mrad); about y it tilts the corridor's steps along x (a height error of -c_y x)
MEASURED = np.array([-1.3e-5, 1.2e-5])
THREE_SIGMA = np.array([1.0e-5, 3.0e-5])
DEG = np.pi / 180.0


def _chain(common_tilt: bool, common: np.ndarray, seed: int = 3):
    """(errors, covariances) of the adjusted poses of the chain (truth on the datum: scan 0's position and
    heading), and the network."""
    rng = np.random.default_rng(seed)
    truth = []
    heading = 0.0
    for i in range(N):
        heading += rng.normal(0.0, 0.05)
        xy = np.array([STEP_M * i, 2.0 * np.sin(0.1 * i)])
        yaw = rng.uniform(-np.pi, np.pi) if i else 0.0  # the first setup's heading: the corridor along x
        rpy = [rng.normal(0.0, 0.2 * DEG), rng.normal(0.0, 0.2 * DEG), yaw]
        truth.append(from_xyz_rpy([xy[0], xy[1], 0.01 * i], rpy))
    T0 = truth[0]
    level0 = make_T(exp_so3([0.0, 0.0, np.arctan2(T0[1, 0], T0[0, 0])]), T0[:3, 3])
    truth = [inv(level0) @ T for T in truth]  # project frame: the levelled first setup
    net = Network({"adjustment": {"common_tilt": common_tilt}})
    C_incl = np.diag([0.0] * 3 + [INCL_SIGMA**2] * 2 + [1.0])
    for i, Tt in enumerate(truth):
        # the inclination: the true tilt turned by the common tilt and the setup's own error
        e = np.r_[common + rng.normal(0.0, INCL_SIGMA, 2), 0.0]
        T_incl = make_T(exp_so3(e) @ Tt[:3, :3], Tt[:3, 3])
        net.add_scan(i, i, T_incl, C_incl)
        if i == 0:
            net.add_inclination(0, T_incl, C_incl, measured=True)
            net.set_datum(0, make_T(T_incl[:3, :3], np.zeros(3)))
            continue
        for a in range(max(0, i - 2), i):
            Tab = inv(truth[a]) @ Tt
            n = rng.normal(0.0, REG_SIGMA)
            T = make_T(exp_so3(n[3:]) @ Tab[:3, :3], Tab[:3, 3] + n[:3])
            net.add_registration(a, i, T, np.diag(REG_SIGMA**2), {"values": {"status": "accepted"}}, T_b_initial=Tt)
        net.add_inclination(i, T_incl, C_incl, measured=True)
    state = net.adjust()
    errs, covs = [], []
    for s in state.scans[1:]:
        errs.append(delta(truth[s.index], s.T))
        covs.append(s.covariance)
    return np.array(errs), np.array(covs), net


def _confidently_wrong(e, C) -> bool:
    """The benches' rule: > 5 sigma of the stated covariance on a component and > 5 mm / 0.05 deg."""
    z = np.abs(e) / np.sqrt(np.diag(C))
    return bool(z.max() > 5.0 and (np.linalg.norm(e[:3]) > 0.005 or np.linalg.norm(e[3:]) > 0.05 * DEG))


def _height_z(e, C) -> np.ndarray:
    return e[:, 2] / np.sqrt(C[:, 2, 2])


def test_the_height_of_a_long_chain_covers_its_error_with_the_common_tilt():
    """The common tilt as measured on the campaign, modelled (the default): every height within 3 sigma of the
    truth, the heights' NEES/dof of the far half near 1, no pose confidently wrong, although the far end is
    off by the common tilt times the distance (~6 mm at 470 m); the common tilt held by its prior."""
    e, C, net = _chain(True, MEASURED)
    z = _height_z(e, C)
    assert np.max(np.abs(z)) < 3.0, z
    assert 0.2 < np.mean(z[N // 2 :] ** 2) < 3.0, np.mean(z[N // 2 :] ** 2)
    assert not any(_confidently_wrong(a, b) for a, b in zip(e, C))
    assert abs(e[-1, 2]) > 0.004  # the chain is long enough for the common tilt to matter
    ct = net.last.common_tilt["levelling"]
    assert np.allclose(ct["sigma_mrad"], 0.01, rtol=1e-3)  # held by its prior: the data cannot see it
    # taken as independent (adjustment.common_tilt false, the code before): the far half 2-3 sigma off
    e0, C0, _ = _chain(False, MEASURED)
    assert np.mean(_height_z(e0, C0)[N // 2 :] ** 2) > 2.0 * np.mean(z[N // 2 :] ** 2)


def test_a_common_tilt_of_three_sigma_is_not_confidently_wrong():
    """A common tilt of 3 sigma of its prior: with it modelled the far heights are ~3 sigma off, none
    confidently wrong; taken as independent (the block's tilt stated to INCL_SIGMA / sqrt(2 N)) the far
    heights are more than 5 sigma and 5 mm off - confidently wrong, as on the 550-setup campaign."""
    e, C, _ = _chain(True, THREE_SIGMA)
    assert np.max(np.abs(_height_z(e, C))) < 3.5
    assert not any(_confidently_wrong(a, b) for a, b in zip(e, C))
    e0, C0, _ = _chain(False, THREE_SIGMA)
    assert np.max(np.abs(_height_z(e0, C0))) > 5.0
    assert sum(_confidently_wrong(a, b) for a, b in zip(e0, C0)) >= 3


def test_the_common_tilt_moves_no_pose():
    """The common tilt is held by its prior only (the data see the block's tilt and it alike): the adjusted
    poses are those of the independent inclinations, only their covariance grows (the estimates of a
    campaign - its RMS against the truth - do not change)."""
    e1, C1, _ = _chain(True, MEASURED)
    e0, C0, _ = _chain(False, MEASURED)
    assert np.max(np.abs(e1 - e0)) < 1e-7
    assert np.all(C1[:, 2, 2] >= C0[:, 2, 2] - 1e-15)
    assert C1[-1, 2, 2] > 2.0 * C0[-1, 2, 2]
