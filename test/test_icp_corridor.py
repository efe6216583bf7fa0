"""ICP on the simulator's 60 m corridor (issue 5, item A): along the weak axis the result is either
right within its stated sigma or held at the prior with the prior's sigma - never a few-centimetre
slide with a millimetre sigma - and the weak direction is always reported."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tls_registration.core import icp
from tls_registration.core.transforms import delta, inv
from tls_registration.core.voxels import reduce


@pytest.fixture(scope="module")
def corridor():
    sim = pytest.importorskip("tls_registration.sim.campaign")
    return sim.simulate_campaign("corridor", seed=3, points_per_scan=200_000)


def _pair(camp, a, b):
    cfg = icp.ICPConfig.preset("small_interior")
    A, B = camp.scans[a].points, camp.scans[b].points
    T_true = inv(camp.truth[a]) @ camp.truth[b]
    axis = inv(camp.truth[a])[:3, :3] @ np.array([1.0, 0.0, 0.0])  # corridor axis in A's frame
    ref = icp.ReferenceModel.from_voxels(reduce(A, 0.05, viewpoint=np.zeros(3)), config=cfg)
    return cfg, ref, reduce(B, 0.05, viewpoint=np.zeros(3)), T_true, axis


@pytest.mark.parametrize("pair", [(2, 3), (5, 6)])
@pytest.mark.parametrize("offset", [0.0, 0.06, -0.06, 0.12])
def test_weak_axis_solved_within_sigma(corridor, pair, offset):
    cfg, ref, vb, T_true, axis = _pair(corridor, *pair)
    T0 = T_true.copy()
    T0[:3, 3] += offset * axis
    res = icp.register_voxels(vb, ref, T0, replace(cfg, coarse_max_distance=0.2))
    e = delta(res.T, T_true)
    s_ax = float(np.sqrt(axis @ res.covariance[:3, :3] @ axis))
    print(pair, offset, res.summary())
    assert res.accepted
    assert abs(e[:3] @ axis) < max(3.0 * s_ax, 0.001), (e[:3] @ axis, s_ax)
    wt = [w for w in res.weak_directions if w["kind"] == "translation"]
    assert wt and abs(np.dot(wt[0]["axis"], axis)) > 0.95


@pytest.mark.xfail(
    reason="open: without end walls >= min_support_solve odd planes (clutter, cut edges) still "
    "'support' the axis; the result slides ~3 cm with a ~5 mm sigma",
    strict=False,
)
def test_undetermined_axis_keeps_the_prior(corridor):
    """Only a stretch of the corridor far from both end walls: the axis is not determined by the
    data, so the result keeps the prior there and its sigma is the prior's."""
    cfg, _, _, T_true, axis = _pair(corridor, 3, 4)
    A, B = corridor.scans[3].points, corridor.scans[4].points
    TA, TB = corridor.truth[3], corridor.truth[4]

    def cut(P, T):  # keep points within 6 m of the middle between the two setups (project x)
        x = (P @ T[:3, :3].T + T[:3, 3])[:, 0]
        mid = 0.5 * (TA[0, 3] + TB[0, 3])
        return P[np.abs(x - mid) < 6.0]

    ref = icp.ReferenceModel.from_voxels(reduce(cut(A, TA), 0.05, viewpoint=np.zeros(3)), config=cfg)
    vb = reduce(cut(B, TB), 0.05, viewpoint=np.zeros(3))
    T0 = T_true.copy()
    T0[:3, 3] += 0.05 * axis
    prior = np.diag([0.1**2] * 3 + [np.radians(0.5) ** 2] * 3)
    res = icp.register_voxels(vb, ref, T0, replace(cfg, coarse_max_distance=0.3), prior_cov=prior)
    print(res.summary())
    e = delta(res.T, T0)
    s_ax = float(np.sqrt(axis @ res.covariance[:3, :3] @ axis))
    assert abs(e[:3] @ axis) < 0.01  # stayed at the prior along the axis
    assert s_ax > 0.05  # and says so: the prior's 10 cm, not millimetres
    assert any("prior is kept" in r for r in res.reasons)
