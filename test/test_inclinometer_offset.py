"""The inclinometer's constant tilt offset (issue 23): a common offset of the instrument's inclinometer is
estimated by the block adjustment (two unknowns with their sigma), not snooped away as blunders of the
inclinations or of the registrations around them."""

import math

import numpy as np
import pytest

from tls_registration.core import transforms as tf
from tls_registration.core.network import Network
from tls_registration.sim.scenes import load_scene

D = math.radians
OFFSET = np.array([3e-4, -3e-4 * 0.6])  # rad: 0.3 mrad about x, 0.18 mrad about y (0.35 mrad of tilt)


def _truth(scene: str) -> list[np.ndarray]:
    """The setups of a simulator campaign as project poses (levelled by their tilt)."""
    out = []
    for s in load_scene(scene).setups:
        t, az = D(s.tilt_deg), D(s.tilt_azimuth_deg)
        out.append(tf.from_xyz_rpy(s.position, [t * math.cos(az), t * math.sin(az), D(s.yaw_deg)]))
    return out


def _campaign(truth, offset_on: bool, seed: int = 4):
    """The network of a campaign: registrations of each setup to its two predecessors (ICP-like noise,
    0.2 mm / 0.002 deg), every prior's roll and pitch read by an inclinometer with ``OFFSET`` and
    0.005 deg of noise."""
    rng = np.random.default_rng(seed)
    net = Network({"adjustment": {"inclinometer_offset": offset_on}})
    s_incl = D(0.005)
    C_reg = np.diag([0.2e-3**2] * 3 + [D(0.002) ** 2] * 3)
    for k, T in enumerate(truth):
        r, p, y = tf.rpy_of(T)
        T_prior = tf.from_xyz_rpy(
            T[:3, 3], [r + OFFSET[0] + rng.normal(0, s_incl), p + OFFSET[1] + rng.normal(0, s_incl), y]
        )
        C_prior = np.diag([0.05**2] * 3 + [s_incl**2] * 2 + [D(2.0) ** 2])
        net.add_scan(k, 10**9 * k, T_prior, C_prior)
        if k == 0:
            net.add_inclination(0, T_prior, C_prior)
            net.set_datum(0, T_prior)
            continue
        for a in sorted({k - 1, max(k - 2, 0)}):
            T_ab = tf.boxplus(tf.inv(truth[a]) @ T, rng.multivariate_normal(np.zeros(6), C_reg))
            rec = {"values": {"icp_status": "accepted", "stamp_ns": k}}
            net.add_registration(a, k, T_ab, C_reg, rec, T_b_initial=T_prior)
        net.add_inclination(k, T_prior, C_prior)
        st = net.adjust()  # after every scan, as the session does
    return net, st


@pytest.mark.parametrize("scene", ["large_hall", "two_rooms", "corridor", "courtyard"])
def test_offset_recovered_and_no_registration_snooped(scene):
    truth = _truth(scene)
    net, st = _campaign(truth, True)
    off = net.last.inclinometer_offsets["instrument"]
    est, sig = 1e-3 * np.array(off["value_mrad"]), 1e-3 * np.array(off["sigma_mrad"])
    assert np.all(np.abs(est - OFFSET) < 2 * sig), (est, sig)
    assert np.all(sig < 1.5e-4), sig  # the setups' headings separate it from the block's tilt
    assert not net.ba.rejected, net.ba.rejected
    assert all(r.status != "removed" for r in st.registrations)
    assert "inclinometer offset o_x" in st.global_test["text"]
    rec = st.adjustment["inclinometer_offset"]["instrument"]
    assert rec["value_mrad"] == off["value_mrad"] and rec["test"]["significant"]
    # the poses' tilt is the truth's, not the offset's
    for s in st.scans:
        assert np.linalg.norm(tf.delta(s.T, truth[s.index])[3:5]) < 4 * 1e-3 * math.sqrt(
            off["sigma_mrad"][0] ** 2 + 0.01
        )


def test_without_the_offset_unknown_the_inclinations_are_snooped():
    """The same campaign with the offset not estimated (``adjustment.inclinometer_offset: false``): data
    snooping removes one inclination after the other (|w| 4-6) although every reading is right but for
    the common offset - what the unknown prevents."""
    truth = _truth("large_hall")
    net, _ = _campaign(truth, False)
    assert not net.last.inclinometer_offsets
    gone = [k for k, ev in net.ba.rejected.items() if ev["kind"] == "inclination"]
    assert len(gone) >= 3, list(net.ba.rejected)
    net2, _ = _campaign(truth, True)
    assert not net2.ba.rejected


def test_an_offset_that_is_not_there_is_not_estimated():
    """Without an offset in the readings the additional parameters are not significant: held at zero
    (reported with their test), the adjustment as without them."""
    global OFFSET
    saved, OFFSET = OFFSET, np.zeros(2)
    try:
        net, st = _campaign(_truth("large_hall"), True)
    finally:
        OFFSET = saved
    assert not net.last.inclinometer_offsets
    test = st.adjustment["inclinometer_offset"]["test"]
    assert not test["significant"] and test["value"] < test["threshold"]
    assert not net.ba.rejected
