"""The basin check (core/registration/basin_check.py) on the pair of the scanner-profile bench that was
confidently wrong (issues 18 and 23): random_1, two_rooms, scan_0001 -> scan_0002 from the start and its
covariance as the pipeline composed them.  The ICP's coarse stage walks 8.4 deg of yaw and 457 mm away
(even from the true pose) into a basin where every test passes, the pair was flagged "weakly
determined" with a yaw sigma of 0.43 deg: 19 sigma off.  The fine ICP alone from the same start ended at
the truth; with the check the pair kept the better fit and a covariance that covered the other pose.
Since the floor's planes no longer claim a heading (core/icp/correspondences.py ``informative_arms``,
test_icp_rotation_support.py) the coarse stage itself stays out of that basin: the pair ends at the truth
with or without the check, and the check does not fire (no weakly determined rotation); the check's
choice between two runs is tested on synthetic results (:func:`test_settle_on_synthetic_results`)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from profile_scans import profile_scans

from tls_registration.core import icp
from tls_registration.core.registration import RegistrationStage, basin_check
from tls_registration.core.transforms import boxplus, delta, inv

REPO = Path(__file__).resolve().parent.parent

#: delta(T_true, T_start) of the pair's start (the relative prior carried from scan_0001) and the start's
#: covariance (scan_0001's axes), as the bench's pipeline composed them (bench/scanner_profiles.py
#: --profiles 2 --scenes two_rooms courtyard --setups 4, at 149f9d6); the coarse stage's path is chaotic,
#: so both are kept to full precision
START = np.array(
    [
        0.3627412012162752,
        -0.5418929259367766,
        -0.19670539744700458,
        0.012525128678838,
        0.01604344283113119,
        0.05577690410315635,
    ]
)
COV = np.array(
    [
        6.2643782677124116e-02,
        -1.0812056605693528e-04,
        1.2787604381615150e-05,
        -3.9300906452294378e-07,
        6.7693998011566015e-06,
        3.3598617839265588e-05,
        -1.0812056605693528e-04,
        6.2584076860257798e-02,
        2.9476422864002786e-05,
        -7.0730889540858049e-06,
        1.8341790954935949e-07,
        -2.5560902325793313e-05,
        1.2787604381615150e-05,
        2.9476422864002786e-05,
        6.3244139339173736e-02,
        -1.5520092490377976e-04,
        6.4132144808191210e-05,
        1.1982949237825208e-07,
        -3.9300906452294378e-07,
        -7.0730889540858049e-06,
        -1.5520092490377976e-04,
        1.1407372868615232e-04,
        7.1991996658881081e-08,
        1.0137715537250583e-05,
        6.7693998011566015e-06,
        1.8341790954935949e-07,
        6.4132144808191210e-05,
        7.1991996658881081e-08,
        1.1429781069684113e-04,
        1.8388104398420685e-05,
        3.3598617839265588e-05,
        -2.5560902325793313e-05,
        1.1982949237825208e-07,
        1.0137715537250583e-05,
        1.8388104398420685e-05,
        4.8817377115218785e-03,
    ]
).reshape(6, 6)


@pytest.fixture(scope="module")
def bench_pair():
    """Scans 1 and 2 of two_rooms under scanner profile random_1 (seed 1, 30,000 rays), their points
    rounded to float32 as the campaign bag stores them, through the ingest of the small-interior params."""
    pytest.importorskip("tls_registration.sim.campaign")
    params, camp, out = profile_scans(1, "two_rooms", 3, 1, "small_interior.yaml", indices=(1, 2))
    return params, out, camp.truth[1], inv(camp.truth[1]) @ camp.truth[2]


def _register(bench_pair, check: bool):
    params, (ra, rb), T_a, T_ab = bench_pair
    p = dict(params)
    p["network"] = {**(params.get("network") or {}), "basin_check": check}
    st = RegistrationStage(p, voxel_size=0.05)
    st.add_scan(1, ra.reduced, ra.noise)
    st.add_scan(2, rb.reduced, rb.noise)
    st.set_pose(1, T_a)
    pair = st.register_given(1, 2, rb.reduced, st.refs[1].model, T_a, boxplus(T_ab, -START), COV)
    return pair.result, T_ab


def _z(res, T_true) -> tuple[np.ndarray, float, float]:
    """(error / stated sigma per axis, error mm, error deg)."""
    d = delta(T_true, res.T)
    return d / res.sigmas, float(np.linalg.norm(d[:3])) * 1e3, float(np.degrees(np.linalg.norm(d[3:])))


def test_coarse_stage_stays_out_of_the_wrong_basin(bench_pair):
    """Without the check: the pair (8.4 deg and 457 mm off at a stated 0.43 deg before) ends at the truth,
    every axis within 5 sigma, with no weakly determined rotation."""
    res, T_ab = _register(bench_pair, check=False)
    z, mm, deg = _z(res, T_ab)
    assert res.accepted, res.reasons
    assert mm < 5 and deg < 0.05, (mm, deg)
    assert np.max(np.abs(z)) <= 5, z
    assert not any(w["kind"] == "rotation" for w in res.weak_directions), res.weak_directions


def test_basin_check_changes_nothing_on_a_settled_pair(bench_pair):
    """With the check: the same result (the check runs only on a weakly determined rotation)."""
    res, T_ab = _register(bench_pair, check=True)
    ref, _ = _register(bench_pair, check=False)
    assert not any(r.startswith("start-dependent") for r in res.reasons)
    assert np.array_equal(res.T, ref.T) and np.array_equal(res.covariance, ref.covariance)
    z, mm, deg = _z(res, T_ab)
    assert mm < 5 and deg < 0.05 and np.max(np.abs(z)) <= 5, (mm, deg, z)


def _result(T, sig_t, sig_r, overlap, rms, weak_rotation=True):
    C = np.diag([sig_t**2] * 3 + [sig_r**2] * 3)
    weak = [{"kind": "rotation", "axis": [0.0, 0.0, 1.0], "sigma": sig_r}] if weak_rotation else []
    return icp.RegistrationResult(
        T, C, True, "flagged", ["weak"], overlap_fraction=overlap, rms_m=rms, weak_directions=weak
    )


def test_settle_on_synthetic_results():
    """Two accepted runs at distinct poses: the better fit on both counts is kept, its covariance covering
    the other (squared Mahalanobis distance < 1); a tie keeps the first; the same pose, or a rejected second
    run, changes nothing."""
    cfg = icp.ICPConfig()
    T0 = np.eye(4)
    T1 = boxplus(T0, np.r_[0.3, -0.2, 0.0, 0.0, 0.0, np.radians(6.0)])
    a, b = _result(T0, 0.005, 1e-3, 0.12, 3.4e-3), _result(T1, 0.004, 1e-3, 0.16, 3.1e-3)
    assert basin_check.needs_check(a, cfg) and not basin_check.needs_check(a, replace(cfg, coarse_factor=0.0))
    kept = basin_check.settle(a, b, cfg)
    assert kept is b and kept.status == "flagged" and kept.reasons[0].startswith("start-dependent pose")
    d = delta(T0, kept.T)
    assert d @ np.linalg.solve(kept.covariance, d) < 1.0
    a, b = _result(T0, 0.005, 1e-3, 0.16, 3.1e-3), _result(T1, 0.004, 1e-3, 0.16, 3.4e-3)
    kept = basin_check.settle(a, b, cfg)
    assert kept is a
    d = delta(T1, kept.T)
    assert d @ np.linalg.solve(kept.covariance, d) < 1.0
    a = _result(T0, 0.005, 1e-3, 0.12, 3.4e-3)
    same = _result(boxplus(T0, np.r_[1e-3, 0, 0, 0, 0, 0]), 0.005, 1e-3, 0.2, 3.0e-3)
    C0 = a.covariance.copy()
    assert basin_check.settle(a, same, cfg) is a and np.array_equal(a.covariance, C0) and a.reasons == ["weak"]
    rej = _result(T1, 0.004, 1e-3, 0.3, 3.0e-3)
    rej.accepted, rej.status = False, "rejected"
    assert basin_check.settle(a, rej, cfg) is a and np.array_equal(a.covariance, C0)
