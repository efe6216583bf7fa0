"""RegistrationStage with priors 0.5 m / 5 deg off (issue 5 must-shows; bench/icp_robustness.py is the
full measurement).  Each test here guards a fix found by that benchmark."""
from __future__ import annotations

import numpy as np

from tls_registration.core import transforms as tf
from tls_registration.core.overlap import candidate_neighbours, dilation_cells, scan_keys


def test_candidate_fraction_not_diluted_by_the_prior_dilation():
    """A 0.25 m / 2.5 deg prior dilates the new scan's 0.5 m keys by 2-3 cells (up to 343 x as many
    keys); the shared fraction must be that of the scan's own voxels within reach of the neighbour,
    not of the dilated set - before the fix a scan lying entirely in its neighbour's voxels scored
    ~2 % and was dropped below the 5 % minimum (no registration attempted)."""
    rng = np.random.default_rng(0)
    # a 6 x 5 x 3 m room shell seen from its centre (surface points only)
    n = 30000
    face = rng.integers(0, 6, n)
    p = np.c_[rng.uniform(-3, 3, n), rng.uniform(-2.5, 2.5, n), rng.uniform(0, 3, n)]
    p[face == 0, 0] = -3
    p[face == 1, 0] = 3
    p[face == 2, 1] = -2.5
    p[face == 3, 1] = 2.5
    p[face == 4, 2] = 0
    p[face == 5, 2] = 3
    reg = {0: scan_keys(p, np.eye(4), 0.5, presample=0)}
    cov = np.diag([0.25 ** 2] * 3 + [np.radians(2.5) ** 2] * 3)
    T = tf.boxplus(np.eye(4), np.r_[0.5, 0.0, 0.0, 0.0, 0.0, np.radians(5)])
    k0 = scan_keys(p, T, 0.5, presample=0)
    nd = dilation_cells(p, cov, 0.5)
    assert nd >= 2
    kd = scan_keys(p, T, 0.5, prior_cov=cov, presample=0)
    diluted = candidate_neighbours(kd, reg)[0][2]
    fixed = candidate_neighbours(kd, reg, base_keys=k0, dilation=nd)[0][2]
    assert diluted < 0.2             # what the stage used to compare with min_shared_fraction
    assert fixed > 0.95, fixed       # every voxel of the scan is within the prior's reach
    # without dilation the fraction is unchanged
    assert candidate_neighbours(k0, reg, base_keys=k0, dilation=0)[0][2] == candidate_neighbours(k0, reg)[0][2]
