"""Every scan ends with a status and a reason: also one whose only registrations the block adjustment
removes as blunders (interior_50 left two such scans 'pending' with no reason)."""

import math

import numpy as np

from tls_registration.core.network import Network
from tls_registration.core.transforms import from_xyz_rpy, inv, rpy_of

D = math.radians


def test_scan_whose_registrations_are_all_removed_is_placed_by_its_prior_with_the_reason():
    P = {i: from_xyz_rpy([4.0 * i, 0.3 * i, 0], [D(0.5 * (-1) ** i), D(0.3), D(20 * i)]) for i in range(3)}
    net = Network({"adjustment": {}})
    C_prior = np.diag([1e-6] * 3 + [D(0.003) ** 2] * 3)
    for i in P:
        net.add_scan(i, 10**9 * i, P[i], C_prior)
    net.set_datum(0, P[0])
    C = np.diag([1e-6] * 3 + [D(0.002) ** 2] * 3)
    for a, b in [(0, 1), (1, 2)]:
        T = inv(P[a]) @ P[b]
        if b == 2:  # 0.2 deg of pitch wrong: two inclinometer readings of scan 2 contradict it
            T = T @ from_xyz_rpy([0, 0, 0], [0, D(0.2), 0])
        net.add_registration(a, b, T, C, {"values": {"icp_status": "accepted", "stamp_ns": b}}, T_b_initial=P[b])
    for i in P:
        net.add_inclination(i, P[i], C_prior)
        r, p, _ = rpy_of(P[i])
        net.ba.add_inclination(i, r, p, sigma_deg=0.003, id=f"inclination (second reading) scan_{i:04d}")
    st = net.adjust()
    by = {s.index: s for s in st.scans}
    reg = {r.name: r for r in st.registrations}
    assert reg["registration scan_0001->scan_0002"].status == "removed"
    # one broken link loses no scan: placed by its prior (flagged), the prior's covariance stated
    assert by[2].status == "flagged" and by[2].placed_by == "prior" and np.allclose(by[2].T, P[2])
    assert np.allclose(by[2].covariance, C_prior)
    assert by[2].reason.startswith("placed by prior: ")
    assert "removed as a blunder by data snooping (registration scan_0001->scan_0002)" in by[2].reason
    # without a usable prior (no position) it fails with the reason
    net.scans[2].prior_cov = np.diag([1e6] * 3 + [D(0.003) ** 2] * 3)
    st2 = net.adjust()
    s2 = {s.index: s for s in st2.scans}[2]
    assert s2.status == "failed" and s2.T is None and "no usable prior" in s2.reason
    net.scans[2].prior_cov = C_prior
    st = net.adjust()
    assert by[1].status in ("registered", "flagged") and by[0].status == "registered"
    # a scan the ICP stage has not reached yet (no registration at all) stays pending
    net.add_scan(3, 4 * 10**9, P[2], C_prior)
    st = net.adjust()
    assert {s.index: s.status for s in st.scans}[3] == "pending"


def test_component_not_connected_to_the_datum_is_placed_by_prior_and_joins_later():
    """One broken link loses no scans (issue 23): the link 1->2 fails, 3 registers to 2 - the component
    {2, 3} is not connected to the datum. Both stay placed (flagged 'placed by prior'): 2 at its prior,
    3 where its registration puts it from there, each with the prior's covariance of 2 carried over
    (never smaller than that prior). When scan 4 registers to 3 and to 1, the component joins and is
    registered at the truth."""
    rng = np.random.default_rng(1)
    P = {i: from_xyz_rpy([4.0 * i, 0.5 * (-1) ** i, 0], [0.0, 0.0, D(25 * i)]) for i in range(5)}
    C_prior = np.diag([0.1**2] * 3 + [D(0.01) ** 2] * 2 + [D(1.0) ** 2])
    prior = {i: from_xyz_rpy(P[i][:3, 3] + rng.normal(0, 0.05, 3), [0.0, 0.0, D(25 * i + 0.5)]) for i in P}
    C = np.diag([0.3e-3**2] * 3 + [D(0.002) ** 2] * 3)
    net = Network({"adjustment": {}})

    def link(a, b, status="accepted", **values):
        rec = {"values": {"icp_status": status, "stamp_ns": b, **values}}
        T_b = net.scans[a].T @ inv(P[a]) @ P[b] if net.scans[a].T is not None else prior[b]
        net.add_registration(a, b, inv(P[a]) @ P[b], C, rec, T_b_initial=T_b)

    for i in range(4):
        net.add_scan(i, 10**9 * i, prior[i], C_prior)
        if i == 0:
            net.set_datum(0, P[0])
        elif i == 2:
            link(1, 2, "rejected", prior_chi2="120")  # the ICP found 2's prior off: chi-square 120
            net.unregistered(2, 2, "no registration accepted: residual RMS too high")
            net.scans[2].T = prior[2]
        else:
            link(i - 1, i)
        net.add_inclination(i, prior[i], C_prior)
        st = net.adjust()
    by = {s.index: s for s in st.scans}
    for i in (2, 3):
        s = by[i]
        assert s.status == "flagged" and s.placed_by == "prior", (i, s.status, s.reason)
        assert s.reason.startswith("placed by prior: not connected to the datum")
        assert np.all(np.linalg.eigvalsh(s.covariance[:3, :3] - C_prior[:3, :3]) > -1e-12)
        # honest: the error of the placement (from 2's prior) lies within its stated covariance
        e = s.T[:3, 3] - P[i][:3, 3]
        assert float(e @ np.linalg.solve(s.covariance[:3, :3], e)) < 30.0
    assert np.allclose(by[2].T, prior[2], atol=1e-6)
    # the prior its registration contradicted is not trusted with its own sigma: scaled by 120 / 6
    assert np.allclose(by[2].covariance[:3, :3], 20.0 * C_prior[:3, :3], rtol=1e-2, atol=1e-9)
    assert "prior's covariance scaled by 20.0" in by[2].reason
    assert by[0].status == "registered" and by[1].placed_by == ""
    # scan 4 connects the component to the network
    net.add_scan(4, 4 * 10**9, prior[4], C_prior)
    link(3, 4)
    link(1, 4)
    net.add_inclination(4, prior[4], C_prior)
    by = {s.index: s for s in net.adjust().scans}
    for i in (2, 3, 4):
        assert by[i].status in ("registered", "flagged") and by[i].placed_by == "", (i, by[i].reason)
        assert "placed by prior" not in by[i].reason
        assert np.linalg.norm(by[i].T[:3, 3] - P[i][:3, 3]) < 0.002
