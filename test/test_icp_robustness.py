"""A small version of bench/icp_robustness.py (issue 5 must-shows): five setups of two_rooms (doorway
A-B, room B, the steel-shelf setup, the exit doorway) at 60k points per scan, one start per pair and
variant 0.5 m / 5 deg off, through RegistrationStage; and a few deliberately wrong cases.  It includes
the pair that exposed the candidate-fraction fix (doorway A-B -> exit doorway: no registration was
attempted) and the restarts, and the wrong-room case of the reverse free-space test."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))


@pytest.fixture(scope="module")
def bench():
    pytest.importorskip("tls_registration.sim.campaign")
    import icp_robustness as R

    return R


@pytest.fixture(scope="module")
def camp(bench):
    # two_rooms setups 3 (room A), 4 (doorway A-B), 5, 6 (room B), 7 (exit doorway)
    return bench.simulate("two_rooms", 0, 60_000, "small_interior", setups=[3, 4, 5, 6, 7])


def test_starts_half_a_metre_and_five_degrees_off(bench, camp):
    rows = bench.good_pairs(camp, 1, np.random.default_rng(0))
    print(bench.table_good(rows))
    assert len({(r["a"], r["b"]) for r in rows}) >= 5
    assert any((r["a"], r["b"]) == (1, 4) for r in rows)  # doorway A-B -> exit doorway
    bad = [r for r in rows if r["kind"] != "correct"]
    assert not [r for r in bad if r["kind"] == "wrong_unflagged"], bad
    # at 60k points the doorway A-B -> exit doorway pair (x hardly determined: only door jambs face it)
    # may be rejected from a start 0.5 m off along x, or flagged with an error within its stated sigma
    # along that direction; it must never be accepted wrong
    assert all(r["kind"] in ("rejected", "flagged_honest") and (r["a"], r["b"]) == (1, 4) for r in bad), bad


def test_wrong_cases_rejected_or_flagged(bench, camp):
    from tls_registration.core.transforms import inv, make_T

    shift = camp.T_world_project[:3, :3].T @ np.r_[6.5, 0.3, 0.0]  # room A -> room B
    T_wrong_room = camp.truth[0].copy()
    T_wrong_room[:3, 3] += shift
    cases = [
        dict(
            name="wrong room",
            what="room-A scan started in room B",
            expected="rejected or at the truth",
            ca=camp,
            a=2,
            T_a=camp.truth[2],
            vb=camp.voxels[0],
            T_prior=T_wrong_room,
            T_true_ab=inv(camp.truth[2]) @ camp.truth[0],
            cov=bench.prior_cov("h+yaw"),
        ),
        dict(
            name="mirror",
            what="room-B scan against itself mirrored",
            expected="rejected",
            ca=camp,
            a=3,
            T_a=camp.truth[3],
            vb=bench._mirror(camp.voxels[3]),
            T_prior=camp.truth[3],
            T_true_ab=None,
            cov=bench.prior_cov("h+yaw"),
        ),
        dict(
            name="disjoint",
            what="room-A scan placed on the exit doorway scan",
            expected="rejected",
            ca=camp,
            a=4,
            T_a=camp.truth[4],
            vb=camp.voxels[0],
            T_prior=camp.truth[4] @ make_T(None, np.r_[0.3, 0.2, 0.0]),
            T_true_ab=inv(camp.truth[4]) @ camp.truth[0],
            cov=bench.prior_cov("h+yaw"),
        ),
    ]
    rows = bench.run_wrong(cases)
    print(bench.table_wrong(rows))
    assert all(r["ok"] for r in rows), rows
