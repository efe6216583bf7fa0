"""A scan placed by its prior states a covariance that covers its error against the project frame (issue 23,
"one broken link loses no scans ... the prior's covariance propagated").

Manual priors are absolute: each one's error is against the plan's frame, independent of the others. A
first-scan project frame is where the datum scan's own prior put it, so a scan placed by its prior is off the
project frame by its own prior's error AND the datum prior's (its heading error over the lever arm). Before,
only the first was stated: the scanner-profile bench's large hall placed two scans 1.9 / 2.3 m off at a stated
433 / 626 mm (10 sigma). A prior the filter carried in the project frame is there already: unchanged."""

import math

import numpy as np

from tls_registration.app.priors import prior_from_values, prior_values
from tls_registration.core.network import Network
from tls_registration.core.prealignment import Prealigner
from tls_registration.core.transforms import delta, from_xyz_rpy, rpy_of

D = math.radians
SIG = np.r_[[0.25] * 3, [D(0.5)] * 2, D(4.0)]  # the bench's manual priors: 0.25 m, 0.5 deg tilt, 4 deg heading
C_PRIOR = np.diag(SIG**2)
C_REG = np.diag([0.5e-3**2] * 3 + [D(0.003) ** 2] * 3)


def _perturbed(T, e):
    """The pose ``T`` with the error ``e`` (x y z rx ry rz, parent frame): delta(T, result) = -e."""
    out = from_xyz_rpy([0, 0, 0], [0, 0, 0])
    out[:3, 3] = T[:3, 3] + e[:3]
    th = np.linalg.norm(e[3:])
    k = e[3:] / th if th > 0 else np.zeros(3)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K
    out[:3, :3] = R @ T[:3, :3]
    return out


def _campaign(rng, absolute=True):
    """Datum 0 at its own manual prior; 0->1 rejected, 1->2 accepted: the component {1, 2} is not connected
    to the datum and held at scan 1's prior (1 placed by its own prior, 2 through its registration). Returns
    the errors / sigmas of scans 1 and 2 against the truth moved onto the datum (position and heading, as
    bench/scanner_profiles.py) and the states."""
    P = {0: from_xyz_rpy([0, 0, 0], [0, 0, D(10)]), 1: from_xyz_rpy([15, 8, 0.3], [0, 0, D(70)])}
    P[2] = from_xyz_rpy([22, 14, 0.1], [0, 0, D(120)])
    prior = {i: _perturbed(P[i], rng.standard_normal(6) * SIG) for i in P}
    net = Network({"adjustment": {}})
    for i in P:
        net.add_scan(i, 10**9 * i, prior[i], C_PRIOR, absolute=absolute)
        net.add_inclination(i, prior[i], C_PRIOR)
    net.set_datum(0, prior[0])
    T01 = np.linalg.inv(P[0]) @ P[1]
    net.add_registration(0, 1, T01, C_REG, {"values": {"icp_status": "rejected", "stamp_ns": 1}})
    net.unregistered(1, 10**9, "no registration accepted: overlap too small")
    T12 = np.linalg.inv(P[1]) @ P[2]
    net.add_registration(1, 2, T12, C_REG, {"values": {"icp_status": "accepted", "stamp_ns": 2}}, prior[1] @ T12)
    st = {s.index: s for s in net.adjust().scans}
    Td, Tt = st[0].T, P[0]
    A = from_xyz_rpy([0, 0, 0], [0, 0, rpy_of(Td)[2] - rpy_of(Tt)[2]])
    A[:3, 3] = Td[:3, 3] - A[:3, :3] @ Tt[:3, 3]
    out = {}
    for i in (1, 2):
        d = delta(A @ P[i], st[i].T)
        out[i] = (d, st[i].covariance)
    return out, st


def _nees(d, C):
    return float(d @ np.linalg.solve(C, d)) / 6.0


def test_absolute_prior_placed_by_prior_covers_its_error_against_the_project_frame():
    rng = np.random.default_rng(23)
    nees, z = {1: [], 2: []}, []
    for _ in range(40):
        out, st = _campaign(rng)
        for i, (d, C) in out.items():
            assert st[i].status == "flagged" and st[i].placed_by == "prior", (i, st[i].reason)
            nees[i].append(_nees(d, C))
            z.append(float(np.max(np.abs(d) / np.sqrt(np.diag(C)))))
    # honest: NEES/dof near 1 (chi-square(6)/6 over 40 campaigns: mean within [0.6, 1.5] by far), no 5 sigma
    for i in (1, 2):
        assert 0.6 < np.mean(nees[i]) < 1.5, (i, np.mean(nees[i]))
    assert max(z) < 4.5, max(z)
    assert "scan_0000's prior error added" in st[1].reason
    assert "scan_0000's prior error added" in st[2].reason
    # scan 1 (at its own prior): its prior's covariance plus the datum prior's position and heading (not its
    # tilt: the frame is levelled by the inclinometers) over the lever arm r, K P0 K^T, K = [[I, -[r]x], [0, I]]
    r = st[1].T[:3, 3] - st[0].T[:3, 3]
    K = np.eye(6)
    K[:3, 3:] = -np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    P0 = np.diag(np.r_[SIG[:3] ** 2, 0, 0, SIG[5] ** 2])
    pk = np.ix_([0, 1, 2, 5], [0, 1, 2, 5])  # (the tilt also holds the component's inclinations: left out)
    assert np.allclose(st[1].covariance[pk], (C_PRIOR + K @ P0 @ K.T)[pk], rtol=1e-9, atol=1e-12)


def test_prior_carried_in_the_project_frame_is_unchanged():
    """The covariance only the datum prior's error adds is what was missing: stated without it (as before,
    and as it stays for a prior the filter carried in the project frame) the same errors are over 5 sigma
    and the NEES/dof is several times 1."""
    rng = np.random.default_rng(23)
    nees, z = [], []
    for _ in range(40):
        out, st = _campaign(rng, absolute=False)
        d, C = out[1]
        pk = np.ix_([0, 1, 2, 5], [0, 1, 2, 5])
        assert np.allclose(C[pk], C_PRIOR[pk], rtol=1e-9, atol=1e-12)  # its own prior's, nothing added
        assert "prior error added" not in st[1].reason
        nees.append(_nees(d, C))
        z.append(float(np.max(np.abs(d) / np.sqrt(np.diag(C)))))
    assert np.mean(nees) > 3.0 and max(z) > 5.0, (np.mean(nees), max(z))


def test_manual_priors_are_absolute_sensor_priors_are_not():
    """Prior.absolute: set where the crew's manual prior overrides the sensors, kept by a prior the sensors
    carry from it until a registered pose is fed back (then the project frame again), and carried through
    the prealignment's status values to the block adjuster (app/priors.py)."""
    pa = Prealigner()
    p0 = pa.prior_for_scan(0, 10**9, 2 * 10**9)
    assert not p0.absolute  # the first scan defines the project frame
    pa.set_registered_pose(0, p0.T_project_scan, np.zeros((6, 6)))
    pa.set_manual_prior(1, from_xyz_rpy([5, 0, 0], [0, 0, D(30)]), 0.25, [0.5, 0.5, 4.0])
    p1 = pa.prior_for_scan(1, 10 * 10**9, 11 * 10**9)
    assert p1.absolute and "manual" in p1.sources
    # scan 1 not registered (placed by its prior): scan 2's prior is carried from the manual one
    assert pa.prior_for_scan(2, 20 * 10**9, 21 * 10**9).absolute
    pa.set_registered_pose(1, p1.T_project_scan, np.diag([1e-6] * 3 + [1e-8] * 3))
    assert not pa.prior_for_scan(2, 20 * 10**9, 21 * 10**9).absolute  # from the registered pose
    assert prior_values(p1)["prior_absolute"] == "true" and "prior_absolute" not in prior_values(p0)
    assert prior_from_values(p1.T_project_scan, p1.covariance, prior_values(p1)).absolute
    assert not prior_from_values(p0.T_project_scan, p0.covariance, prior_values(p0)).absolute
