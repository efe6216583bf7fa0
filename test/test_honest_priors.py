"""Honest relative priors under realistic IMUs (issue 23): a 5 mg accelerometer bias, gaps, a rate change,
jitter and reordering, a disturbed compass - the stated covariance covers the error against the truth."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))

from prealignment_nees import make_setups, truth_project  # noqa: E402

from tls_registration.core.prealignment import Prealigner, PrealignmentConfig  # noqa: E402
from tls_registration.core.sensors import SiteReference  # noqa: E402
from tls_registration.core.transforms import delta, inv  # noqa: E402
from tls_registration.sim.sensor_profiles import MG, sensor_profile  # noqa: E402
from tls_registration.sim.sensors import simulate_sensors  # noqa: E402

DEG = np.pi / 180.0
SITE = SiteReference()
REG = np.diag(np.r_[[0.002] * 3, [0.005 * DEG] * 3] ** 2)


def relative_errors(setups, log, cfg=None, register=False, priors=None):
    """Per scan from the second: (error / stated sigma over the determined components, NEES/dof, prior)
    of the relative prior against the true relative pose."""
    pa = Prealigner(cfg or PrealignmentConfig(), SITE)
    pa.add_log(log)
    truth = truth_project(setups)
    out = []
    for i, s in enumerate(setups):
        pr = pa.prior_for_scan(i, s.t_start_ns, s.t_end_ns)
        if pr.T_relative is not None:
            C = pr.relative_cov
            sig = np.sqrt(np.diag(C))
            det = np.r_[sig[:3] < 5.0, sig[3:] < 10.0 * DEG]
            d = delta(inv(truth[pr.relative_to]) @ truth[i], pr.T_relative)
            nees = float(d[det] @ np.linalg.solve(C[np.ix_(det, det)], d[det])) / det.sum()
            out.append((np.abs(d[det]) / sig[det], nees, pr))
        if register:
            pa.set_registered_pose(i, truth[i], REG)
    if priors is not None:
        priors.extend(o[2] for o in out)
    return out


def _max_z(rows):
    return max(float(z.max()) for z, _, _ in rows)


def test_a_5_mg_accelerometer_bias_gives_relative_priors_whose_sigma_covers_their_error():
    """A 5 mg turn-on bias (the issue's bound), 12 s carries of 3-6 m, sensors alone and with the
    registered poses fed back: every relative prior within 5 sigma on every axis, NEES/dof about 1."""
    setups = make_setups(8, np.random.default_rng(11), carry_s=12.0, scan_s=30.0, step_m=(3.0, 6.0))
    prof = dict(sensor_profile("issue23"), accel_bias_m_s2=[0.7 * 5 * MG, -0.7 * 5 * MG, 0.14 * 5 * MG])
    log = simulate_sensors(setups, SITE, prof, np.random.default_rng(3))
    for register in (False, True):
        rows = relative_errors(setups, log, register=register)
        assert _max_z(rows) < 5.0, register
        assert 0.2 < np.mean([n for _, n, _ in rows]) < 2.5, register


def test_gaps_a_rate_change_jitter_and_reordering_give_no_over_confident_prior():
    """100 Hz carried / 10 Hz set up, three drop-outs of 0.2-3 s, 1 ms stamp jitter, 1 % of the samples
    delivered after their successor: no relative prior more than 5 sigma off; the reordered samples are
    put in order (none lost), and a drop-out during a carry says the motion is unknown."""
    setups = make_setups(8, np.random.default_rng(12), carry_s=12.0, scan_s=30.0, step_m=(3.0, 6.0))
    prof = dict(
        sensor_profile("issue23"), imu_gaps=3, imu_gap_s=(0.2, 3.0), imu_jitter_s=0.001, imu_reorder_fraction=0.01
    )
    log = simulate_sensors(setups, SITE, prof, np.random.default_rng(5))
    assert np.any(np.diff(log.imu_t) < 0)  # the stream really is out of order
    pa = Prealigner(PrealignmentConfig(), SITE)
    pa.add_log(log)
    assert len(pa.inputs.imu.arrays()[0]) == len(log.imu_t)
    priors = []
    for register in (False, True):
        rows = relative_errors(setups, log, register=register, priors=priors)
        assert _max_z(rows) < 5.0, register
    # a drop-out longer than imu_max_gap_s inside a carry: the motion is unknown, not integrated across
    gap_carries = [
        k
        for k in range(len(setups) - 1)
        if np.any(np.diff(log.imu_t[(log.imu_t > setups[k].t_end_ns) & (log.imu_t < setups[k + 1].t_start_ns)]) > 5e8)
    ]
    for k in gap_carries:
        assert any("motion unknown" in n or "no IMU" in n for n in priors[k].notes) or priors[k].carry_s == 0.0


def test_a_disturbed_compass_inflates_the_heading_instead_of_pulling_it():
    """Steel at setup 3 (a 5 uT horizontal field across the earth's: ~14 deg of heading, within the
    magnitude and dip gates).  With the gyro carrying the heading the compass is rejected and the heading
    stays the gyro's; after an IMU drop-out (heading lost) the compass is all there is: it is weighted as
    unverified, so the heading's sigma covers the ~14 deg instead of claiming the compass's 2 deg."""
    setups = make_setups(5, np.random.default_rng(13), carry_s=12.0, scan_s=30.0, step_m=(3.0, 6.0))
    B_h = np.array([np.sin(SITE.mag_declination_deg * DEG), np.cos(SITE.mag_declination_deg * DEG), 0.0])
    across = np.cross([0.0, 0.0, 1.0], B_h) * 5e-6
    setups[3].mag_disturbance_T = tuple(across)
    log = simulate_sensors(setups, SITE, dict(gnss=False), np.random.default_rng(8))
    truth = truth_project(setups)

    def prior3(log):
        pa = Prealigner(PrealignmentConfig(), SITE)
        pa.add_log(log)
        for i in range(4):
            pr = pa.prior_for_scan(i, setups[i].t_start_ns, setups[i].t_end_ns)
            if i < 3:
                pa.set_registered_pose(i, truth[i], REG)
        return pr, delta(truth[3], pr.T_project_scan)

    pr, d = prior3(log)
    assert any("compass rejected" in n for n in pr.notes), pr.notes
    assert abs(d[5]) < 0.2 * DEG and abs(d[5]) < 3 * pr.sigma[5]
    # the IMU drops out during the carry to setup 3: heading lost, the disturbed compass unverified
    mid = (setups[2].t_end_ns + setups[3].t_start_ns) // 2
    keep = np.abs(log.imu_t - mid) > 1.5e9
    log.imu_t, log.imu_gyro, log.imu_accel = log.imu_t[keep], log.imu_gyro[keep], log.imu_accel[keep]
    pr, d = prior3(log)
    assert any("unverified" in n for n in pr.notes), pr.notes
    assert abs(d[5]) > 5 * DEG  # the compass is wrong ...
    assert abs(d[5]) < 2.5 * pr.sigma[5] and pr.sigma[5] > 8 * DEG  # ... and its prior says it may be
