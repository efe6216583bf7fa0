"""The restarts' agreement keeps what either run's axial search left open (core/registration/axial_search.py
``cover_both``), on the pair of the scanner-profile bench that was confidently wrong: random_7, courtyard,
scan_0000 -> scan_0001 from the start and covariance the pipeline composed.  The ICP from the prior is
rejected; restarts 2 and 6 converge to one pose 269 mm off the truth along the weakly determined y.  The
axial search on restart 2's result finds a distinct peak at the truth that the fine ICP can neither
confirm nor rule out and widens that result to 270 mm; restart 6's (the same pose, not searched again)
said 22 mm, and it was the one returned: 12 sigma off; then the returned result covered both.  Since the
floor's planes no longer claim a heading (core/icp/correspondences.py ``informative_arms``) the restarts
take other paths: the pair is now rejected (the ICP from the prior does not converge; 112 mm off along y
at a stated 37 mm, 3 sigma); ``cover_both`` is tested on synthetic results below."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from profile_scans import profile_scans

from tls_registration.core import icp
from tls_registration.core.registration import RegistrationStage
from tls_registration.core.registration.axial_search import cover_both
from tls_registration.core.transforms import boxplus, delta, inv

REPO = Path(__file__).resolve().parent.parent

#: delta(T_true, T_start) and the start's covariance (scan_0000's axes) as the bench's pipeline composed
#: them (bench/scanner_profiles.py --first-profile 2 --profiles 6 --scenes two_rooms courtyard --setups 4,
#: at 42c36bd); the restarts' paths are chaotic, so both are kept to full precision
START = np.array(
    [
        0.10795089349194573,
        -0.01662558757692523,
        -0.5492919351875372,
        0.00118838153185806,
        0.00082240747809383,
        -0.02220290234530695,
    ]
)
COV = np.array(
    [
        6.2520357258060599e-02,
        6.7494738551301348e-07,
        -8.2960487911449455e-06,
        -1.2523466772819301e-06,
        3.9353541331382715e-05,
        1.2864275760792358e-07,
        6.7494738551301348e-07,
        6.2523054416506629e-02,
        -4.1970893652843442e-04,
        -4.1900938707660711e-05,
        -2.7076107218877252e-08,
        -6.8869519664279047e-08,
        -8.2960487911449455e-06,
        -4.1970893652843442e-04,
        7.0141644678460319e-02,
        7.6280755811737719e-04,
        8.2166599062465743e-06,
        1.2794227845068804e-06,
        -1.2523466772819301e-06,
        -4.1900938707660711e-05,
        7.6280755811737719e-04,
        1.5232143175804649e-04,
        2.5741600956217808e-08,
        -7.7502484027514884e-06,
        3.9353541331382715e-05,
        -2.7076107218877252e-08,
        8.2166599062465743e-06,
        2.5741600956217808e-08,
        1.5236079581280033e-04,
        -1.5681962235377767e-05,
        1.2864275760792358e-07,
        -6.8869519664279047e-08,
        1.2794227845068804e-06,
        -7.7502484027514884e-06,
        -1.5681962235377767e-05,
        4.8738139098031853e-03,
    ]
).reshape(6, 6)


def test_pair_of_the_distinct_peak_is_not_confidently_wrong():
    pytest.importorskip("tls_registration.sim.campaign")
    params, camp, red = profile_scans(7, "courtyard", 2, 7, "urban_outdoor.yaml")
    T_ab = inv(camp.truth[0]) @ camp.truth[1]
    st = RegistrationStage(params, voxel_size=0.25)
    st.add_scan(0, red[0].reduced, red[0].noise)
    st.add_scan(1, red[1].reduced, red[1].noise)
    st.set_pose(0, camp.truth[0])
    res = st.register_given(0, 1, red[1].reduced, st.refs[0].model, camp.truth[0], boxplus(T_ab, -START), COV).result
    d = delta(T_ab, res.T)
    # not confidently wrong (accepted or not): its stated covariance covers its error on every axis
    assert np.max(np.abs(d / res.sigmas)) <= 5, (res.status, d / res.sigmas)


def _res(C):
    return icp.RegistrationResult(np.eye(4), np.asarray(C, float), True, "flagged", [])


def test_cover_both_is_at_least_as_wide_as_either():
    rng = np.random.default_rng(3)
    for _ in range(20):
        A, B = rng.normal(size=(6, 6)), rng.normal(size=(6, 6))
        Ca, Cb = A @ A.T * 1e-4, B @ B.T * 1e-4
        a, b = _res(Ca), _res(Cb)
        b.reasons = ["covariance along [0, 1, 0] widened from 24 to 270 mm: a distinct peak", "other"]
        cover_both(a, b)
        for C in (Ca, Cb):
            assert np.linalg.eigvalsh(a.covariance - C).min() >= -1e-12
        assert a.reasons == [
            "covariance along [0, 1, 0] widened from 24 to 270 mm: a distinct peak (kept from the run it agrees with)"
        ]
    # already wider: unchanged
    a, b = _res(np.eye(6) * 2.0), _res(np.eye(6))
    cover_both(a, b)
    assert np.array_equal(a.covariance, np.eye(6) * 2.0) and a.reasons == []
