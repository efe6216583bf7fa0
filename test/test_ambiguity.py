"""No confidently wrong pose (issue 23): a plain rectangular hall repeats under a 180-degree turn, so the
global search's twin fits as well as the truth - it must be rejected as ambiguous, never kept with a
sub-millimetre sigma; a global-search result beyond a usable prior's gate is kept only when independent
neighbours confirm it (then with the event "prior inconsistent by ...")."""

import numpy as np
import pytest
from test_icp import errors, pose, scan

from tls_registration.core import global_search as gs
from tls_registration.core import icp
from tls_registration.core import transforms as tf
from tls_registration.core.registration import RegistrationStage
from tls_registration.core.voxels import reduce

HALL = (np.array([0.0, 0.0, 0.0]), np.array([12.0, 7.0, 3.5]), [])  # no distinguishing feature


def _confidently_wrong(res, T_true) -> bool:
    """Error beyond 5 sigma of the stated covariance and beyond 5 mm / 0.05 deg (CONTEXT: the worst case)."""
    d = tf.delta(T_true, res.T)
    dt, dr = errors(res.T, T_true)
    z = np.abs(d) / np.maximum(res.sigmas, 1e-12)
    return bool(res.accepted and np.max(z) > 5 and (dt > 0.005 or dr > 0.05))


@pytest.fixture(scope="module")
def hall_pair():
    Ta, Tb = pose(3.0, 2.5, 1.5, 20.0), pose(8.0, 4.2, 1.4, 130.0)
    A, B = scan(HALL, Ta, 40_000, seed=1), scan(HALL, Tb, 40_000, seed=2)
    cfg = icp.ICPConfig()
    return (
        cfg,
        reduce(A, cfg.voxel_size, viewpoint=np.zeros(3)),
        reduce(B, cfg.voxel_size, viewpoint=np.zeros(3)),
        Ta,
        Tb,
    )


def test_symmetric_hall_global_search_is_ambiguous(hall_pair):
    """Without a prior the best hypothesis is the 180-degree twin (4.2 m off); the true pose, hypothesis 2,
    fits as well: the result is rejected as ambiguous, not accepted with its 0.1 mm sigma."""
    cfg, va, vb, Ta, Tb = hall_pair
    ref = icp.ReferenceModel.from_voxels(va, config=cfg)
    T_true = tf.inv(Ta) @ Tb
    res = gs.global_then_icp(vb, ref, cfg)
    assert not _confidently_wrong(res, T_true), res.reasons
    assert not res.accepted and any(r.startswith("ambiguous:") and "180.0 deg apart" in r for r in res.reasons)


def test_symmetric_hall_stage_from_prior_and_without(hall_pair):
    """The stage in the same hall: from an honest prior (0.25 m / 4 deg) the ICP finds the true pose; from
    an undetermined prior (only the global search) the scan is not registered but placed by its prior -
    in neither case a 180-degree-turned pose with a small sigma."""
    cfg, va, vb, Ta, Tb = hall_pair
    rng = np.random.default_rng(5)
    good = np.diag([0.25**2] * 3 + [np.radians(0.05) ** 2] * 2 + [np.radians(4.0) ** 2])
    undetermined = np.diag([1e6, 1e6, 1.0, np.radians(0.05) ** 2, np.radians(0.05) ** 2, 1e3])
    for cov, want in ((good, True), (undetermined, False)):
        st = RegistrationStage({}, voxel_size=cfg.voxel_size)
        st.add_scan(0, va)
        st.register(0, Ta, np.eye(6) * 1e-8)
        st.add_scan(1, vb)
        T_prior = tf.boxplus(Tb, np.r_[rng.normal(0, 0.15, 3) * [1, 1, 0.1], 0, 0, np.radians(2.0)])
        out = st.register(1, T_prior, cov)
        for p in out.pairs:
            assert not _confidently_wrong(p.result, tf.inv(Ta) @ Tb), p.result.reasons
        assert bool(out.accepted) is want, [p.result.reasons for p in out.pairs]
        if want:
            assert errors(st.poses[1], Tb)[0] < 0.005
        else:
            assert 1 in st.islands and np.allclose(st.poses[1], T_prior)
            assert "ambiguous" in out.reason


def test_global_twin_against_prior_confirmed_by_two_neighbours(monkeypatch):
    """The prior is evidence, not a veto: when the global searches against two independent registered
    neighbours place the scan at the same pose 2 m from a prior of 26 mm, both are kept (flagged) with
    "prior inconsistent by ..."; when they place it at different poses, both are rejected."""
    rng = np.random.default_rng(2)
    pts = rng.uniform(-3, 3, (5000, 3))
    T0, T1 = np.eye(4), tf.from_xyz_rpy([4.0, 0.0, 0.0], [0.0, 0.0, np.radians(30.0)])
    T_new = tf.from_xyz_rpy([2.0, 2.0, 0.0], [0.0, 0.0, np.radians(60.0)])
    monkeypatch.setattr(
        icp,
        "register_voxels",
        lambda *a, **k: icp.RegistrationResult(np.eye(4), np.eye(6), False, "rejected", ["residual RMS too high"]),
    )
    cov = np.diag([0.015**2] * 3 + [np.radians(0.02) ** 2] * 2 + [np.radians(0.5) ** 2])
    T_prior = tf.boxplus(T_new, np.r_[2.0, 0.3, 0.0, 0.0, 0.0, 0.0])
    stage = {}
    for shift, want in ((0.0, "flagged"), (0.8, "rejected")):

        def fake(source, model, *a, shift=shift, **k):
            first = model is stage["st"].refs[0].model
            T_ref = T0 if first else T1
            T_b = T_new if first else tf.boxplus(T_new, np.r_[shift, 0, 0, 0, 0, 0])
            return icp.RegistrationResult(
                tf.inv(T_ref) @ T_b, np.eye(6) * 1e-8, True, "accepted", ["from the global search (no usable prior)"]
            )

        monkeypatch.setattr(gs, "global_then_icp", fake)
        st = stage["st"] = RegistrationStage({}, voxel_size=0.05)
        for k, T in ((0, T0), (1, T1)):
            st.add_scan(k, reduce(pts, 0.05))
            st.set_pose(k, T)
        st.add_scan(2, reduce(pts, 0.05))
        out = st.register(2, T_prior, cov)
        glob = [p for p in out.pairs if p.start == "global"]
        assert len(glob) == 2 and all(p.result.status == want for p in glob), [
            (p.result.status, p.result.reasons) for p in glob
        ]
        if want == "flagged":
            assert all(any(r.startswith("prior inconsistent by 2.02 m") for r in p.result.reasons) for p in glob)
            assert errors(st.poses[2], T_new)[0] < 1e-6 and 2 not in st.islands
        else:
            assert 2 in st.islands and all("not confirmed" in p.result.reasons[-1] for p in glob)


def test_icp_against_a_wrong_confident_prior_kept_when_two_neighbours_agree():
    """The prior is evidence, not a veto: a prior 0.25 m off with a stated 10 mm (a carry that lied) makes
    the prior's test reject the right ICP result against both registered scans; re-run without the prior
    both place the scan at the same well-determined pose, so it is kept (flagged, 'prior inconsistent by
    ...') at the truth.  With one registered neighbour only, it is rejected and the reason says that only
    the prior speaks against it."""
    from test_icp import room_scene

    sc = room_scene("a")
    P = [pose(2.0, 2.0, 1.5, 10.0), pose(4.0, 2.8, 1.4, 75.0), pose(3.0, 1.5, 1.5, 140.0)]
    V = [reduce(scan(sc, T, 40_000, seed=k + 1), 0.05, viewpoint=np.zeros(3)) for k, T in enumerate(P)]
    cov = np.diag([0.01**2] * 3 + [np.radians(0.2) ** 2] * 3)
    T_prior = tf.boxplus(P[2], np.r_[0.2, -0.15, 0.0, 0.0, 0.0, np.radians(1.0)])
    for refs, want in (((0, 1), True), ((0,), False)):
        st = RegistrationStage({"network": {"global_search": False, "prior_restarts": 0}}, voxel_size=0.05)
        for k in refs:
            st.add_scan(k, V[k])
            st.set_pose(k, P[k])
        st.add_scan(2, V[2])
        out = st.register(2, T_prior, cov)
        for p in out.pairs:
            assert not _confidently_wrong(p.result, tf.inv(P[p.a]) @ P[2]), p.result.reasons
        assert bool(out.accepted) is want, [p.result.reasons for p in out.pairs]
        if want:
            assert all(p.result.status == "flagged" for p in out.accepted)
            assert all(p.result.reasons[0].startswith("prior inconsistent by 25") for p in out.accepted)
            assert errors(st.poses[2], P[2])[0] < 0.002
        else:
            assert "only the prior speaks against it" in out.pairs[0].result.reasons[-1]


def test_icp_from_a_prior_in_its_tail_is_kept_when_runs_without_the_prior_agree():
    """A prior 5.5 sigma off on one axis (0.11 m at a stated 20 mm: the tail an honest filter reaches once
    in a long campaign) fails the prior's chi-square test (about 30 > 22.5) with the one registered
    neighbour there is.  The ICP without the prior reaches the same pose from the prior and from starts
    either side of it, so the registration is kept (flagged, 'prior inconsistent by ...') at the truth;
    a prior far beyond the bound (0.25 m at 10 mm) still rejects it."""
    from test_icp import room_scene

    sc = room_scene("a")
    P = [pose(2.0, 2.0, 1.5, 10.0), pose(3.0, 1.5, 1.5, 140.0)]
    V = [reduce(scan(sc, T, 40_000, seed=k + 1), 0.05, viewpoint=np.zeros(3)) for k, T in enumerate(P)]
    cases = (
        (np.diag([0.02**2] * 3 + [np.radians(0.2) ** 2] * 3), np.r_[0.11, 0.0, 0.0, 0.0, 0.0, 0.0], True),
        (np.diag([0.01**2] * 3 + [np.radians(0.2) ** 2] * 3), np.r_[0.2, -0.15, 0.0, 0.0, 0.0, 0.0], False),
    )
    for cov, off, want in cases:
        st = RegistrationStage({"network": {"global_search": False}}, voxel_size=0.05)
        st.add_scan(0, V[0])
        st.set_pose(0, P[0])
        st.add_scan(1, V[1])
        out = st.register(1, tf.boxplus(P[1], off), cov)
        for p in out.pairs:
            assert not _confidently_wrong(p.result, tf.inv(P[p.a]) @ P[1]), p.result.reasons
        assert bool(out.accepted) is want, [p.result.reasons for p in out.pairs]
        if want:
            res = out.accepted[0].result
            assert res.status == "flagged" and res.reasons[0].startswith("prior inconsistent by 11"), res.reasons
            assert errors(st.poses[1], P[1])[0] < 0.002


@pytest.fixture(scope="module")
def far_hall_pair():
    """Issue 23's profile-2 symmetric hall (30 x 20 x 5 m, nothing in it), setups 0 and 2: 20 m apart at
    50,000 rays.  The true pose overlaps by 5 % (the far field is sparse), its 180-degree twin by 16 %, and
    a 90-degree hypothesis matches floor, ceiling and the near walls by 86 %."""
    Ta, Tb = pose(5.0, 3.0, 1.5, 3.2), pose(25.0, 3.0, 1.5, -3.7)
    hall = (np.zeros(3), np.array([30.0, 20.0, 5.0]), [])
    A, B = scan(hall, Ta, 50_000, seed=1), scan(hall, Tb, 50_000, seed=2)
    cfg = icp.ICPConfig.preset("large_interior")
    va = reduce(A, cfg.voxel_size, viewpoint=np.zeros(3))
    vb = reduce(B, cfg.voxel_size, viewpoint=np.zeros(3))
    return cfg, va, vb, tf.inv(Ta) @ Tb


def test_free_space_by_area_rejects_the_far_walls_hypothesis(far_hall_pair):
    """The 90-degree hypothesis: the far walls that contradict it are too sparse to reach 5 % of the
    voxels, but weighted by the area their returns stand for they are well above it."""
    from tls_registration.core.surface_area import area_freespace_fraction, area_samples

    cfg, va, vb, T_true = far_hall_pair
    ref = icp.ReferenceModel.from_voxels(va, config=cfg)
    S = area_samples(vb, cfg.min_source_points, cfg.max_source_planarity)
    turned = []
    for h in gs.global_hypotheses(vb, ref, gs.GlobalSearchConfig()):
        r = icp.register_voxels(vb, ref, h.T, cfg)
        if r.accepted and abs(errors(r.T, T_true)[1] - 90.0) < 1.0:
            turned.append(r)
    assert turned, "no 90-degree hypothesis accepted by the ICP"
    for r in turned:
        fs = area_freespace_fraction(S, r.T, ref.min_range_image, ref.sensor_origin, cfg.freespace_margin_m)
        assert r.freespace_fraction <= cfg.max_freespace_fraction < fs, (r.freespace_fraction, fs)
    # at the true pose the area-weighted test is clean
    fs0 = area_freespace_fraction(S, T_true, ref.min_range_image, ref.sensor_origin, cfg.freespace_margin_m)
    assert fs0 < 0.01, fs0


def test_far_setups_in_a_symmetric_hall_end_ambiguous(far_hall_pair):
    """Without a prior the search's best surviving hypothesis is the 180-degree twin (24 m off); the truth
    is none of its hypotheses.  The symmetry test turns the result about the centre of the target's walls,
    finds the twin (the truth) fitting without a conflict, and rejects the result as ambiguous."""
    cfg, va, vb, T_true = far_hall_pair
    ref = icp.ReferenceModel.from_voxels(va, config=cfg)
    res = gs.global_then_icp(vb, ref, cfg, target_voxels=va)
    assert not _confidently_wrong(res, T_true), res.reasons
    assert not res.accepted and any(r.startswith("ambiguous: its twin under a 180-degree turn") for r in res.reasons)


def test_a_lone_search_result_is_rejected_when_another_neighbour_saw_twins():
    """scene_repeats: the global searches of one scan without a usable prior, taken together - one found
    the scene ambiguous, so the accepted result against another neighbour is rejected too; two accepted
    results at different poses reject each other; two at the same pose stand."""
    from tls_registration.core.registration.checks import scene_repeats
    from tls_registration.core.registration.records import PairwiseRegistration

    cfg = icp.ICPConfig()
    poses = {0: np.eye(4), 1: tf.from_xyz_rpy([5.0, 0.0, 0.0], [0.0, 0.0, 0.0])}
    T_new = tf.from_xyz_rpy([2.0, 1.0, 0.0], [0.0, 0.0, 0.3])

    def pair(a, T_b, accepted=True, reasons=()):
        res = icp.RegistrationResult(
            tf.inv(poses[a]) @ T_b, np.eye(6) * 1e-8, accepted, "accepted" if accepted else "rejected", list(reasons)
        )
        return PairwiseRegistration(a, 2, res, "global")

    amb = pair(0, T_new, False, ["ambiguous: yaw hypothesis 2 fits as well"])
    lone = pair(1, T_new)
    assert scene_repeats([amb, lone], poses, cfg) and not lone.result.accepted
    assert lone.result.reasons[-1].startswith("ambiguous: the search against scan_0000 found the scene ambiguous")
    p, q = pair(0, T_new), pair(1, tf.boxplus(T_new, np.r_[3.0, 0, 0, 0, 0, np.pi]))
    assert scene_repeats([p, q], poses, cfg) and not p.result.accepted and not q.result.accepted
    p, q = pair(0, T_new), pair(1, T_new)
    assert not scene_repeats([p, q], poses, cfg) and p.result.accepted and q.result.accepted
