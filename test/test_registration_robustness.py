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
    cov = np.diag([0.25**2] * 3 + [np.radians(2.5) ** 2] * 3)
    T = tf.boxplus(np.eye(4), np.r_[0.5, 0.0, 0.0, 0.0, 0.0, np.radians(5)])
    k0 = scan_keys(p, T, 0.5, presample=0)
    nd = dilation_cells(p, cov, 0.5)
    assert nd >= 2
    kd = scan_keys(p, T, 0.5, prior_cov=cov, presample=0)
    diluted = candidate_neighbours(kd, reg)[0][2]
    fixed = candidate_neighbours(kd, reg, base_keys=k0, dilation=nd)[0][2]
    assert diluted < 0.2  # what the stage used to compare with min_shared_fraction
    assert fixed > 0.95, fixed  # every voxel of the scan is within the prior's reach
    # without dilation the fraction is unchanged
    assert candidate_neighbours(k0, reg, base_keys=k0, dilation=0)[0][2] == candidate_neighbours(k0, reg)[0][2]


def test_restart_from_offset_starts_when_the_prior_run_is_rejected(monkeypatch):
    """The ICP from a prior 0.5 m off along a weakly determined axis (two doorways in line) converged
    where the start put it and was rejected (free space); the stage now restarts from the rejected
    result shifted along its weak direction, keeps the prior's chi-square test (``T_prior``) but not
    the prior in the solution, and accepts only when two restarts agree; with
    ``network.prior_restarts: 0`` it behaves as before."""
    from tls_registration.core import icp
    from tls_registration.core.registration import RegistrationStage
    from tls_registration.core.voxels import reduce

    calls = []

    def fake(fine, model, T_init, cfg, prior_cov=None, T_prior=None):
        calls.append((np.array(T_init), None if T_prior is None else np.array(T_prior), cfg))
        ok = T_prior is not None and T_init[0, 3] < 0.3  # only starts near the truth (x = 0) converge
        if not ok:  # stuck where it started, x weakly determined
            return icp.RegistrationResult(
                np.array(T_init),
                np.eye(6) * 1e-6,
                False,
                "rejected",
                ["free-space conflict: 10%"],
                weak_directions=[{"axis": [1.0, 0.0, 0.0], "kind": "translation"}],
            )
        return icp.RegistrationResult(np.eye(4), np.eye(6) * 1e-6, True, "accepted", [])

    monkeypatch.setattr(RegistrationStage, "_reverse_check", staticmethod(lambda fine, model, res, cfg, img: res))

    monkeypatch.setattr(icp, "register_voxels", fake)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-3, 3, (5000, 3))
    for restarts, expect in ((6, True), (0, False)):
        calls.clear()
        # (no axial search: source and target are the same points, so its profile finds the truth at once
        # and its fine ICP calls would come before the restarts this test is about; test_axial_search.py)
        st = RegistrationStage(
            {"network": {"global_search": False, "prior_restarts": restarts, "axial_search": False}}, voxel_size=0.05
        )
        st.add_scan(0, reduce(pts, 0.05))
        st.register(0, np.eye(4), np.eye(6) * 1e-6)
        st.add_scan(1, reduce(pts, 0.05))
        T_prior = tf.make_T(np.eye(3), [0.5, 0.0, 0.0])
        cov = np.diag([0.25**2, 0.2**2, 0.05**2] + [np.radians(0.02) ** 2] * 2 + [np.radians(2.5) ** 2])
        out = st.register(1, T_prior, cov)
        assert bool(out.accepted) is expect
        assert calls[0][1] is None  # first run: the prior itself
        if expect:
            assert all(np.allclose(tp, T_prior) for _, tp, _ in calls[1:])  # restarts keep the prior test
            assert not any(c.prior_in_solution for _, _, c in calls[1:])  # but not in the solution
            # from the rejected result +-0.25 m, +-0.5 m along its weak direction: 0.25 and 0.0 converge
            # and agree -> accepted after the 4th restart
            assert [round(float(T[0, 3]), 2) for T, _, _ in calls[1:]] == [0.75, 0.25, 1.0, 0.0]
            assert "from restarts 2 and 4" in out.accepted[0].result.reasons[0]
        else:
            assert len(calls) == 1


def test_icp_prior_mean_separate_from_start():
    """register_voxels(T_prior=...): started 0.3 m off, the prior test is against the prior's mean (here
    the truth), not against the start."""
    from test_icp import perturb, pose, room_scene, scan

    from tls_registration.core import icp
    from tls_registration.core.voxels import reduce

    sc = room_scene("a")
    Ta, Tb = pose(2.0, 2.0, 1.5, 10.0), pose(4.0, 2.8, 1.4, 75.0)
    A, B = scan(sc, Ta, 40_000, seed=1), scan(sc, Tb, 40_000, seed=2)
    T_true = tf.inv(Ta) @ Tb
    cfg = icp.ICPConfig()
    ref = icp.ReferenceModel.build(A, config=cfg)
    vb = reduce(B, cfg.voxel_size, viewpoint=np.zeros(3))
    cov = np.diag([0.01**2] * 3 + [np.radians(0.2) ** 2] * 3)
    T0 = perturb(T_true, 0.3, 2.0)
    r_start = icp.register_voxels(vb, ref, T0, cfg, prior_cov=cov)
    r_prior = icp.register_voxels(vb, ref, T0, cfg, prior_cov=cov, T_prior=T_true)
    assert not r_start.accepted and any("disagrees with the prior" in r for r in r_start.reasons)
    assert r_prior.accepted and r_prior.prior_chi2 < 22.0
    assert np.linalg.norm(tf.delta(T_true, r_prior.T)[:3]) < 0.002


def test_global_result_far_from_a_determined_prior_is_rejected(monkeypatch):
    """The ICP from a determined prior was rejected, the global fallback accepted a pose 23 m / 180 deg
    from it (courtyard: symmetric facades): against a usable prior one such result is rejected (beyond
    the prior's gate, no independent neighbour confirms it) and the scan is placed by its prior; with an
    undetermined prior there is nothing to compare with."""
    from tls_registration.core import global_search, icp
    from tls_registration.core.registration import RegistrationStage
    from tls_registration.core.voxels import reduce

    far = tf.make_T(tf.exp_so3(np.r_[0.0, 0.0, np.pi]), [23.0, 0.0, 0.0])
    monkeypatch.setattr(
        icp,
        "register_voxels",
        lambda *a, **k: icp.RegistrationResult(np.eye(4), np.eye(6), False, "rejected", ["residual RMS too high"]),
    )
    monkeypatch.setattr(
        global_search,
        "global_then_icp",
        lambda *a, **k: icp.RegistrationResult(
            far.copy(), np.eye(6) * 1e-8, True, "accepted", ["from the global search (no usable prior)"]
        ),
    )
    rng = np.random.default_rng(2)
    pts = rng.uniform(-3, 3, (5000, 3))
    cov = np.diag([0.25**2] * 3 + [np.radians(0.02) ** 2] * 2 + [np.radians(2.5) ** 2])
    for prior_cov, status in ((cov, "rejected"), (np.diag([1e6, 1e6, 1.0, 1e-6, 1e-6, 1e3]), "accepted")):
        st = RegistrationStage({}, voxel_size=0.05)
        st.add_scan(0, reduce(pts, 0.05))
        st.register(0, np.eye(4), np.eye(6) * 1e-6)
        st.add_scan(1, reduce(pts, 0.05))
        out = st.register(1, np.eye(4), prior_cov)
        res = out.pairs[-1].result
        assert out.pairs[-1].start == "global" and res.status == status, res.reasons
        if status == "rejected":
            assert not out.accepted and 1 in st.islands and np.allclose(st.poses[1], np.eye(4))
            assert any("disagrees with the prior" in r and "23.00 m and 180.0 deg" in r for r in res.reasons)
            assert "not confirmed by an independent neighbour" in res.reasons[-1]


def test_rms_limit_covers_the_plane_thickness_of_large_voxels():
    """At 0.25 m voxels (urban_outdoor) a voxel passes as a plane up to v sqrt(max_planarity / 6) = 20 mm
    thick; two scans' centroids of the same facade voxel differ by ~10-17 mm at the TRUE pose (courtyard
    pairs 10-20 m apart were all rejected on RMS > 9 mm).  At 5 cm voxels the noise limit (6 mm) rules."""
    from test_icp import pose, room_scene, scan

    from tls_registration.core import icp

    sc = room_scene("a")
    Ta, Tb = pose(2.0, 2.0, 1.5, 10.0), pose(4.0, 2.8, 1.4, 75.0)
    A, B = scan(sc, Ta, 40_000, seed=1), scan(sc, Tb, 40_000, seed=2)
    T_true = tf.inv(Ta) @ Tb
    for preset, v in (("urban_outdoor", 0.25), ("small_interior", 0.05)):
        lim = v * np.sqrt(0.04 / 6)
        # a noise of 1e-5 m: the noise limit is negligible, the thickness limit decides
        cfg = icp.ICPConfig.preset(preset, noise_m=1e-5, max_rms_factor=3.0)
        res = icp.register(B, icp.ReferenceModel.build(A, config=cfg), T_true, cfg)
        txt = [r for r in res.reasons if r.startswith("residual RMS")]
        assert bool(txt) == (res.rms_m > lim), (res.rms_m, res.reasons)
        cfg = icp.ICPConfig.preset(preset, noise_m=1e-5, max_planarity=1e-6, max_source_planarity=1e-6)
        lim_rej = max(3e-5, v * np.sqrt(1e-6 / 6))
        res = icp.register(B, icp.ReferenceModel.build(A, config=cfg), T_true, cfg)
        if res.n_correspondences >= cfg.min_correspondences and res.rms_m > lim_rej:
            txt = [r for r in res.reasons if r.startswith("residual RMS")]
            assert txt and f"limit {lim_rej * 1e3:.1f} mm" in txt[0], res.reasons
    cfg = icp.ICPConfig.preset("urban_outdoor")
    res = icp.register(B, icp.ReferenceModel.build(A, config=cfg), T_true, cfg)
    assert not any(r.startswith("residual RMS") for r in res.reasons), res.reasons


def test_a_diverged_prior_is_reported_not_raised():
    """A prior hundreds of km away (a diverged prealignment) or not finite: the scan is reported with the
    reason (the voxel keys of the overlap search would overflow), the stage stays usable."""
    from tls_registration.core.registration import RegistrationStage
    from tls_registration.core.voxels import reduce

    rng = np.random.default_rng(4)
    pts = rng.uniform(-3, 3, (5000, 3))
    st = RegistrationStage({}, voxel_size=0.05)
    st.add_scan(0, reduce(pts, 0.05))
    st.register(0, np.eye(4), np.eye(6) * 1e-6)
    for k, t in ((1, [6.0e5, 0.0, 0.0]), (2, [np.nan, 0.0, 0.0])):
        st.add_scan(k, reduce(pts, 0.05))
        out = st.register(k, tf.make_T(np.eye(3), t), np.eye(6) * 1e-2)
        assert not out.accepted and "prior unusable" in out.reason, out.reason
    st.add_scan(3, reduce(pts, 0.05))
    assert st.register(3, np.eye(4), np.diag([0.01] * 3 + [1e-4] * 3)).accepted


def test_session_records_a_registration_error_as_a_failed_scan(monkeypatch):
    """Whatever the registration raises, the offline Session ends the scan failed with the error and goes
    on (as the ICP node does), instead of taking the whole run down."""
    from test_icp import pose, room_scene, scan

    from tls_registration.app.session import Session
    from tls_registration.core.scan import Scan

    s = Session({})
    # a room (random points in a cube have no planes: they fail at ingest, before any registration)
    pts = scan(room_scene("a"), pose(2.0, 2.0, 1.5, 10.0, 0.0, 0.0), 20_000, seed=5).astype(np.float32)
    s.on_scan(Scan(0, 10**9, pts))

    def boom(*a, **k):
        raise ValueError("synthetic failure")

    monkeypatch.setattr(s.registration, "register", boom)
    s.on_scan(Scan(1, 2 * 10**9, pts))
    s1 = s.network.scans[1]
    assert s1.status == "failed" and "registration error: ValueError: synthetic failure" in s1.reason
    monkeypatch.undo()
    s.on_scan(Scan(2, 3 * 10**9, pts))  # the session goes on
    assert 2 in s.network.scans


def test_restarts_that_do_not_determine_their_translation_do_not_confirm_each_other(monkeypatch):
    """Two restarts whose results state the weak axis undetermined (sigma 300 m) would agree within
    3 sigma wherever they stopped (interior_200: 0.5 m off, 458 mm RMS): they are not taken."""
    from tls_registration.core import icp
    from tls_registration.core.registration import RegistrationStage
    from tls_registration.core.voxels import reduce

    def fake(fine, model, T_init, cfg, prior_cov=None, T_prior=None):
        weak = [{"axis": [1.0, 0.0, 0.0], "kind": "translation"}]
        if T_prior is None:  # the run from the prior: rejected, stuck where it started
            return icp.RegistrationResult(
                np.array(T_init),
                np.eye(6) * 1e-6,
                False,
                "rejected",
                ["free-space conflict: 10%"],
                weak_directions=weak,
            )
        C = np.eye(6) * 1e-6
        C[0, 0] = 300.0**2  # every restart: accepted where it started, x undetermined
        return icp.RegistrationResult(np.array(T_init), C, True, "flagged", ["x not determined"], weak_directions=weak)

    monkeypatch.setattr(RegistrationStage, "_reverse_check", staticmethod(lambda fine, model, res, cfg, img: res))
    monkeypatch.setattr(icp, "register_voxels", fake)
    pts = np.random.default_rng(1).uniform(-3, 3, (5000, 3))
    st = RegistrationStage(
        {"network": {"global_search": False, "prior_restarts": 6, "axial_search": False}}, voxel_size=0.05
    )
    st.add_scan(0, reduce(pts, 0.05))
    st.register(0, np.eye(4), np.eye(6) * 1e-6)
    st.add_scan(1, reduce(pts, 0.05))
    cov = np.diag([0.25**2, 0.2**2, 0.05**2] + [np.radians(0.02) ** 2] * 2 + [np.radians(2.5) ** 2])
    out = st.register(1, tf.make_T(np.eye(3), [0.5, 0.0, 0.0]), cov)
    assert not out.accepted
    assert not any("from restarts" in r for p in out.pairs for r in p.result.reasons)
