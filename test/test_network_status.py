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
        if b == 2:   # 0.2 deg of pitch wrong: two inclinometer readings of scan 2 contradict it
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


def test_levellings_share_the_common_inclinometer_offset_reported_in_the_status():
    """Setups with their own levelling (Prior.levelling): one common offset for all, its estimate and sigma
    in the network state, the status record and the prior_values round trip of the graph; a levelling
    without its common sigma is not taken (its sigma alone would be overconfident): the prior's is."""
    from tls_registration.core.pipeline import prior_from_values, prior_values
    from tls_registration.core.prealignment import Prior
    from tls_registration.io import messages as M
    from tls_registration.io.outputs import status_array
    rng = np.random.default_rng(3)
    P = {i: from_xyz_rpy([4.0 * i, 0.5 * i * i, 0], [D(0.02), D(-0.01), D(70 * i)]) for i in range(5)}
    c = np.array([D(0.008), D(-0.006)])          # the same tilt offset in every levelling
    net = Network({"adjustment": {}})
    C_prior = np.diag([1e-6] * 3 + [D(0.006) ** 2] * 3)
    for i in P:
        net.add_scan(i, 10**9 * i, P[i], C_prior)
    net.set_datum(0, P[0])
    C = np.diag([1e-8] * 3 + [D(0.001) ** 2] * 3)
    for a, b in [(0, 1), (1, 2), (2, 3), (3, 4), (0, 2), (1, 3), (2, 4)]:
        net.add_registration(a, b, inv(P[a]) @ P[b], C, {"values": {"icp_status": "accepted", "stamp_ns": b}},
                             T_b_initial=P[b])
    for i in P:
        r, p, _ = rpy_of(P[i])
        lv = {"roll": r + c[0] + rng.normal(0, 2e-5), "pitch": p + c[1] + rng.normal(0, 2e-5),
              "cov": np.eye(2) * 2e-5 ** 2, "common_sigma_rad": 1e-3 / 9.81}
        pr = prior_from_values(P[i], C_prior, prior_values(Prior(i, 0, P[i], C_prior, levelling=lv,
                                                                 roll_pitch_measured=True)))
        assert pr.levelling["roll"] == lv["roll"] and np.allclose(pr.levelling["cov"], lv["cov"])
        net.add_inclination(i, P[i], C_prior, measured=True, levelling=pr.levelling)
    st = net.adjust()
    o = st.inclinometer_offset
    assert o and o["n_inclinations"] == 5 and o["passed"]
    assert np.all(np.abs(np.array(o["value_rad"]) - c) < 3 * np.array(o["sigma_rad"]))
    assert "common inclinometer offset" in o["text"] and st.adjustment["inclinometer_offset"] is o
    recs = {r["name"]: r for r in M.read_diagnostics(status_array(st, 0))}
    assert recs["network inclinometer offset"]["values"]["n_inclinations"] == "5"
    red = st.adjustment["redundancy"]
    assert abs(red["sum_r"] - red["n_minus_u"]) < 1e-6
    # without the common sigma: the prior's roll and pitch (independent), no offset
    net2 = Network({"adjustment": {}})
    net2.add_scan(0, 0, P[0], C_prior)
    net2.set_datum(0, P[0])
    net2.add_inclination(0, P[0], C_prior, levelling={"roll": 0.0, "pitch": 0.0, "cov": np.eye(2) * 1e-10,
                                                      "common_sigma_rad": float("nan")})
    o2 = net2.ba.obs["inclination scan_0000"]
    assert o2.instrument is None and np.allclose(o2.cov, np.eye(2) * C_prior[3, 3])
