"""Every scan ends with a status and a reason: also one whose only registrations the block adjustment
removes as blunders (interior_50 left two such scans 'pending' with no reason)."""

import math

import numpy as np

from tls_registration.core.network import Network
from tls_registration.core.transforms import from_xyz_rpy, inv, rpy_of

D = math.radians


def test_scan_whose_registrations_are_all_removed_fails_with_the_reason():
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
    assert by[2].status == "failed" and by[2].T is None
    assert "removed as a blunder by data snooping (registration scan_0001->scan_0002)" in by[2].reason
    assert by[1].status in ("registered", "flagged") and by[0].status == "registered"
    # a scan the ICP stage has not reached yet (no registration at all) stays pending
    net.add_scan(3, 4 * 10**9, P[2], C_prior)
    st = net.adjust()
    assert {s.index: s.status for s in st.scans}[3] == "pending"
