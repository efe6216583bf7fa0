"""The prealignment filter's project heading ``psi`` (the ENU -> project rotation, through which every GNSS
fix reaches the project frame) is never stated more certain than it is (issue 23).

The case is the campaign where it was: campaign_profiles profile 31 (the courtyard, RTK GNSS, the compass
disturbed at 10 % of the setups, four IMU gaps, gyro bias 0.04 deg/s).  Its scans 5-9 were placed by their
priors 0.5-1 m off with stated sigmas of 17-34 mm, all turned by the same 1.1 deg about the first scan: psi
was that far off at a stated 0.02-0.05 deg.  Two defects of the filter made it so: a GNSS fix after a carry
of unknown motion was linearised at the previous setup's position (the fix's heading lever arm lost, the
position then "known" without psi), and a failed arrival test scaled the scanner's yaw up while keeping its
correlation with psi (a false combination ``psi + yaw / sqrt(k)`` known).  psi is determined only where the
scanner's heading relative to the first scan is carried to a fix whose baseline to the first scan is long.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tls_registration.core.prealignment import Prealigner, PrealignmentConfig  # noqa: E402
from tls_registration.core.transforms import from_xyz_rpy, inv, make_T, rpy_of  # noqa: E402
from tls_registration.sim.campaign import _site, make_setups  # noqa: E402
from tls_registration.sim.scenes import load_scene  # noqa: E402
from tls_registration.sim.sensor_profiles import random_profile  # noqa: E402
from tls_registration.sim.sensors import simulate_sensors  # noqa: E402

DEG = np.pi / 180.0
REG = np.diag(np.r_[[0.002] * 3, [0.005 * DEG] * 3] ** 2)


def _profile_31():
    """The setups and sensor log of campaign_profiles profile 31 (as bench/campaign_profiles.py simulates it:
    seed 100 + 31, the campaign's sensor stream seed)."""
    return _courtyard(31, 131, [131, 424242])


def _courtyard(k: int, seed: int, log_seed):
    """The courtyard's setups (``seed``) and the sensor log of random profile ``k``."""
    scene = load_scene("courtyard")
    setups = make_setups(scene, seed)
    site = _site(scene)
    log = simulate_sensors(setups, site, random_profile(k), np.random.default_rng(log_seed))
    return setups, site, log


def _psi_rows(setups, site, log, register_first_only: bool | None):
    """Per setup: (psi error, its stated sigma) in rad against the true ENU -> project heading (the first
    setup's yaw: the project frame is the levelled first scan), and the prior."""
    pa = Prealigner(PrealignmentConfig(), site)
    pa.add_log(log)
    T0 = setups[0].T_world_scanner
    psi_true = float(rpy_of(T0)[2])
    T_wp = make_T(from_xyz_rpy([0, 0, 0], [0, 0, psi_true])[:3, :3], T0[:3, 3])
    rows = []
    for i, s in enumerate(setups):
        pr = pa.prior_for_scan(i, s.t_start_ns, s.t_end_ns)
        assert pr.psi is not None and pr.psi_sigma is not None
        e = (pr.psi - psi_true + np.pi) % (2 * np.pi) - np.pi
        rows.append((e, pr.psi_sigma, pr))
        if register_first_only is not None and (i == 0 or not register_first_only):
            # the campaign registered only its datum scan; False feeds every true pose back, None none
            pa.set_registered_pose(i, inv(T_wp) @ s.T_world_scanner, REG)
    return rows


def test_psi_error_is_covered_by_its_sigma_on_the_profile_that_placed_scans_confidently_wrong():
    setups, site, log = _profile_31()
    for register_first_only in (True, False):
        rows = _psi_rows(setups, site, log, register_first_only)
        z = [abs(e) / s for e, s, _ in rows]
        assert max(z) < 3.0, [(round(e / DEG, 3), round(s / DEG, 3)) for e, s, _ in rows]
        if not register_first_only:
            # with the registered poses fed back the heading relative to the first scan is carried, and
            # the RTK baselines (tens of metres at ~1 cm) do determine psi: honest, and not useless
            assert rows[-1][1] < 0.2 * DEG


def test_zero_velocity_after_a_carry_with_a_velocity_error_does_not_pin_psi_down():
    """Random profile 268 on the courtyard (RTK, a 10 Hz IMU carried, accelerometer bias 4.9 mg: the carries
    end 0.03-0.16 m/s off): the zero velocity at each arrival read that velocity error as a turn of the
    project frame (its covariance's heading gauge was the carry's, at the wrong velocity), psi went 5 deg
    off at a stated 0.65 deg (8 sigma) from the sensors alone (nothing fed back)."""
    setups, site, log = _courtyard(268, 368, [268, 2024])
    rows = _psi_rows(setups, site, log, register_first_only=None)
    z = [abs(e) / s for e, s, _ in rows]
    assert max(z) < 3.0, [(round(e / DEG, 3), round(s / DEG, 3)) for e, s, _ in rows]


def test_a_position_from_gnss_after_an_unknown_carry_keeps_the_heading_lever_arm():
    """A fix after a carry without IMU data (profile 31 has gaps): the position in the project frame is the fix
    rotated by psi, so its sigma is at least psi's times the lever arm about the project origin (the first
    scan), not the fix's 8 mm; its error against the truth is covered by it."""
    setups, site, log = _profile_31()
    rows = _psi_rows(setups, site, log, register_first_only=True)
    T0 = setups[0].T_world_scanner
    psi_true = float(rpy_of(T0)[2])
    T_wp = make_T(from_xyz_rpy([0, 0, 0], [0, 0, psi_true])[:3, :3], T0[:3, 3])
    gap = [
        (i, pr)
        for i, (_, _, pr) in enumerate(rows)
        if i > 0 and any("motion unknown" in n or "no IMU data" in n for n in pr.notes)
    ]
    assert gap, "the case must have a carry of unknown motion"
    for i, pr in gap:
        t = (inv(T_wp) @ setups[i].T_world_scanner)[:3, 3]
        lever = float(np.linalg.norm(t[:2]))
        sig_h = float(np.sqrt(pr.covariance[0, 0] + pr.covariance[1, 1]))
        assert sig_h > 0.5 * lever * pr.psi_sigma, (i, sig_h, lever, pr.psi_sigma / DEG)
        err_h = float(np.linalg.norm(pr.T_project_scan[:2, 3] - t[:2]))
        assert err_h < 3.0 * sig_h + 0.01, (i, err_h, sig_h)


def test_a_rejected_gnss_fix_inflates_the_carry_it_disagreed_with():
    """Random profile 268 with only the first scan registered (the courtyard's other registrations failed): at
    setup 2 the carry is 1.45 m off and its RTK fix is rejected (1.17 m off, NIS 22). Kept at its own sigma,
    the carry then made the next accepted fix read its error as a turn of psi: 5.8 deg off at a stated 0.8,
    8 sigma, every later prior 3 m off at 0.4 m. The rejection now inflates the carry: that prior covers its
    error, psi stays within 5 sigma (4.3 at worst; what remains is the carries' accelerometer bias beyond its
    sigma, open), and from the sensors alone psi within 1.5 sigma and every prior after the rejection within
    its covariance (3-dof NEES < 11.3, the 99 % point)."""
    setups, site, log = _courtyard(268, 368, [268, 2024])
    T0 = setups[0].T_world_scanner
    psi_true = float(rpy_of(T0)[2])
    T_wp = make_T(from_xyz_rpy([0, 0, 0], [0, 0, psi_true])[:3, :3], T0[:3, 3])

    def nees(i, pr):
        d = pr.T_project_scan[:3, 3] - (inv(T_wp) @ setups[i].T_world_scanner)[:3, 3]
        return float(d @ np.linalg.solve(pr.covariance[:3, :3], d))

    for register_first_only, psi_bound in ((True, 5.0), (None, 1.5)):
        rows = _psi_rows(setups, site, log, register_first_only=register_first_only)
        rejected = [i for i, (_, _, pr) in enumerate(rows) if any("GNSS rejected" in n for n in pr.notes)]
        assert rejected, "the case must have a rejected fix"
        for i in rejected:
            assert any("carry's covariance inflated" in n for n in rows[i][2].notes)
            assert nees(i, rows[i][2]) < 11.3, (i, nees(i, rows[i][2]))
        z = [abs(e) / s for e, s, _ in rows]
        assert max(z) < psi_bound, [(round(e / DEG, 2), round(s / DEG, 2)) for e, s, _ in rows]
        if register_first_only is None:
            assert all(nees(i, rows[i][2]) < 11.3 for i in range(rejected[0], len(rows))), [
                round(nees(i, pr), 1) for i, (_, _, pr) in enumerate(rows)
            ]
