"""The effect of removing one observation on the adjusted poses (core/adjustment/reliability.py): the
one-step formula against an exact re-adjustment without (or with) the observation."""

from __future__ import annotations

import math

import numpy as np
from test_adjustment import C_REG, grid_network, meas_from_true, noisy_reg

from tls_registration.core.adjustment import BlockAdjustment
from tls_registration.core.adjustment.reliability import removal_effect
from tls_registration.core.transforms import inv


def _network(blunder_mm: float = 0.0, seed: int = 3):
    rng = np.random.default_rng(seed)
    P, edges = grid_network(3, 3, rng)
    ba = BlockAdjustment()
    for i, j in edges:
        T = noisy_reg(P[i], P[j], C_REG, rng)
        if (i, j) == (4, 5) and blunder_mm:
            T = meas_from_true(inv(P[i]) @ P[j], np.r_[blunder_mm / 1000.0, 0, 0, 0, 0, 0])
        ba.add_registration(i, j, T, C_REG, id=f"r{i}{j}")
    return ba, P


def _positions(ba) -> dict:
    return {k: T[:3, 3].copy() for k, T in ba.poses.items()}


def test_removal_effect_matches_a_readjustment_without_the_observation():
    ba, P = _network(blunder_mm=6.0)
    ba.solve({0: P[0]}, snooping=False)
    before = _positions(ba)
    eff = removal_effect(ba, "r45")
    assert eff is not None and eff.determined and not eff.put_back
    ba.disable_observation("r45")
    ba.solve(snooping=False)
    after = _positions(ba)
    moved = {k: 1000 * np.linalg.norm(after[k] - before[k]) for k in before}
    worst = max(moved, key=moved.get)
    assert moved[worst] > 1.0  # a 6 mm blunder moves its scans by millimetres
    assert eff.worst[0] == worst
    for k in moved:
        assert math.isclose(eff.position_mm[k], moved[k], rel_tol=0.02, abs_tol=0.01), (k, eff.position_mm[k], moved[k])


def test_put_back_effect_matches_a_readjustment_with_the_observation():
    ba, P = _network(blunder_mm=6.0)
    ba.disable_observation("r45")
    ba.solve({0: P[0]}, snooping=False)
    before = _positions(ba)
    eff = removal_effect(ba, "r45")
    assert eff is not None and eff.put_back
    ba.enable_observation("r45")
    ba.solve(snooping=False)
    moved = {k: 1000 * np.linalg.norm(_positions(ba)[k] - before[k]) for k in before}
    for k in moved:
        assert math.isclose(eff.position_mm[k], moved[k], rel_tol=0.02, abs_tol=0.01), (k, eff.position_mm[k], moved[k])
    vals = eff.as_values()
    assert float(vals["effect_mm"]) == max(moved.values()) or math.isclose(
        float(vals["effect_mm"]), max(moved.values()), rel_tol=0.02
    )


def test_an_observation_nothing_else_checks_is_undetermined_when_removed():
    rng = np.random.default_rng(5)
    P, _ = grid_network(2, 2, rng)
    ba = BlockAdjustment()
    for i, j in [(0, 1), (1, 3), (3, 2), (2, 0), (3, 4)]:
        if j == 4:
            P[4] = P[3] @ P[1]
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), C_REG, id=f"r{i}{j}")
    ba.solve({0: P[0]}, snooping=False)
    spur = removal_effect(ba, "r34")
    assert spur is not None and not spur.determined
    assert removal_effect(ba, "r01").determined


def test_a_registration_the_crew_excludes_leaves_the_adjustment():
    from tls_registration.core.network import Network
    from tls_registration.core.transforms import from_xyz_rpy

    P = {i: from_xyz_rpy([4.0 * (i % 2), 4.0 * (i // 2), 0], [0, 0, 0.3 * i]) for i in range(4)}
    net = Network({"adjustment": {"snooping": False}})
    C_prior = np.diag([1e-6] * 3 + [1e-8] * 3)
    for i in P:
        net.add_scan(i, 10**9 * i, P[i], C_prior)
    net.set_datum(0, P[0])
    bad = (1, 3)
    for a, b in [(0, 1), (1, 3), (3, 2), (2, 0), (0, 3)]:
        T = inv(P[a]) @ P[b]
        if (a, b) == bad:  # 5 cm off: what a person walking through the overlap does
            T = T @ from_xyz_rpy([0.05, 0, 0], [0, 0, 0])
        net.add_registration(a, b, T, C_REG, {"values": {"icp_status": "accepted", "stamp_ns": b}}, T_b_initial=P[b])
    before = {s.index: s.T[:3, 3].copy() for s in net.adjust().scans}
    assert max(np.linalg.norm(before[k] - P[k][:3, 3]) for k in P) > 0.005
    assert net.exclude_registration("registration scan_0001->scan_0003", "excluded by the crew on the field display")
    st = net.adjust()
    reg = {r.name: r for r in st.registrations}["registration scan_0001->scan_0003"]
    assert reg.status == "rejected" and "crew" in reg.reason
    assert all(np.linalg.norm(s.T[:3, 3] - P[s.index][:3, 3]) < 1e-4 for s in st.scans)
    # one excluded before it arrives is out when it does
    assert not net.exclude_registration("registration scan_0002->scan_0001")
    r = net.add_registration(2, 1, inv(P[2]) @ P[1], C_REG, {"values": {"icp_status": "accepted", "stamp_ns": 9}})
    assert r.status == "rejected" and "registration scan_0002->scan_0001" not in net.ba.obs
