"""The local adjustment between full ones (core/adjustment/local_adjustment.py, ``adjustment.full_every_growth``)
against the full adjustment: a serpentine of corridors (rows of setups, doors between the rows: loops),
registrations and inclinations drawn from their stated covariances about the truth, grown scan by scan."""

import copy
import math

import numpy as np
import pytest

from tls_registration.core.adjustment import local_adjustment  # the module (its tolerances)
from tls_registration.core.network import Network
from tls_registration.core.transforms import boxplus, delta, from_xyz_rpy, rpy_of

DEG = math.pi / 180.0
SD = np.array([1e-3, 1e-3, 1e-3, 0.005 * DEG, 0.005 * DEG, 0.01 * DEG])


def corridors(n, row=20, door_every=7, seed=3):
    """Truth, priors and registrations (into scan i: from i-1, i-2, and through a door from the row before)."""
    rng = np.random.default_rng(seed)
    truth = {}
    for i in range(n):
        r, c = divmod(i, row)
        x = 2.0 * (c if r % 2 == 0 else row - 1 - c)
        truth[i] = from_xyz_rpy([x, 8.0 * r, rng.normal(0, 0.02)], [*rng.normal(0, 0.003, 2), rng.uniform(-3, 3)])
    regs = {}
    for i in range(1, n):
        r, c = divmod(i, row)
        into = [i - 1] + ([i - 2] if i > 1 else [])
        if r > 0 and c % door_every == 3:
            into.append((r - 1) * row + (row - 1 - c))
        regs[i] = [(a, boxplus(np.linalg.inv(truth[a]) @ truth[i], -rng.normal(0, SD))) for a in into]
    priors = {}
    for i in range(n):
        ro, pi, ya = rpy_of(truth[i])
        T = from_xyz_rpy(
            truth[i][:3, 3] + rng.normal(0, 0.05, 3), [*(np.array([ro, pi]) + rng.normal(0, 4.7e-5, 2)), ya]
        )
        priors[i] = (T, np.diag([0.05**2] * 3 + [4.7e-5**2] * 2 + [DEG**2]))
    return truth, priors, regs


def grow(n, growth, each=None, observed=None, **kw):
    """The network grown scan by scan as app/session.py does; ``each(i, net, state)`` after each adjustment;
    ``observed(i, a, T_ab)``: the registration a -> i as entered (default: the simulated one)."""
    truth, priors, regs = corridors(n, **kw)
    net = Network({"adjustment": {"full_every_growth": growth}})
    for i in range(n):
        T, C = priors[i]
        net.add_scan(i, i, T, C)
        if i == 0:
            net.add_inclination(0, T, C, measured=True)
            net.set_datum(0, truth[0])
        else:
            for a, Tab in regs[i]:
                if observed is not None:
                    Tab = observed(i, a, Tab)
                net.add_registration(
                    a, i, Tab, np.diag(SD**2), {"values": {"status": "accepted"}}, net.ba.poses[a] @ Tab
                )
            net.add_inclination(i, T, C, measured=True)
        st = net.adjust()
        if each is not None:
            each(i, net, st)
    return truth, net, st


def test_local_equals_full_for_the_new_scans_and_loops_go_full():
    """Every local adjustment's new scans: pose, covariance and status as the full adjustment of the same
    network gives them (first order: to micrometres and 1e-4 of the covariance); a scan that closes a loop
    through a door far from the row's turn gets a full adjustment (one near the turn closes a loop of
    a few scans, most of them in the local adjustment); between full ones the cost is the new scans' only."""
    checked, doors, modes = [], [], []

    def each(i, net, st):
        modes.append(st.adjustment["mode"])
        if i % 20 in (10, 17) and i > 20:  # a door far from the row's turn: a loop of 20 and more scans
            doors.append((i, st.adjustment["mode"], st.adjustment.get("full_because", "")))
        if st.adjustment["mode"] != "local":
            return
        new = [int(k) for k in st.adjustment["local"]["new_scans"]]
        # a copy of the network now (without the factors, which do not copy), adjusted in full
        memo = {id(x): None for x in (net.ba.marginals, net.snapshot, net.local_ba)}
        ref = copy.deepcopy(net, memo).adjust(full=True)
        by = {s.index: s for s in ref.scans}
        for s in st.scans:
            if s.index in new:
                f = by[s.index]
                assert np.max(np.abs(delta(f.T, s.T))) < 5e-6
                assert np.max(np.abs(s.covariance - f.covariance)) < 1e-4 * np.max(np.abs(f.covariance))
                assert s.status == f.status
                checked.append(s.index)
        # the whole network's global test from the full one's v^T P v plus the local one's
        assert st.adjustment["global_test"]["dof"] == ref.adjustment["global_test"]["dof"]
        assert st.adjustment["global_test"]["value"] == pytest.approx(ref.adjustment["global_test"]["value"], rel=1e-3)

    truth, net, st = grow(60, 0.1, each)
    assert modes.count("local") >= 20 and len(set(checked)) >= 20
    assert doors and all(m == "full" for _, m, _ in doors), doors


def test_the_end_of_a_run_equals_the_full_adjustment_after_every_scan():
    """Grown with local adjustments, then the full one at the end (Session.settle): the same poses,
    covariances and statuses as a network adjusted in full after every scan; none confidently wrong."""
    truth, a, sa = grow(50, 0.0)
    _, b, _ = grow(50, 0.2)
    sb = b.adjust(full=True)
    assert b.settled and sa.adjustment["mode"] == sb.adjustment["mode"] == "full"
    wrong = 0
    for x, y in zip(sa.scans, sb.scans):
        assert np.max(np.abs(delta(x.T, y.T))) < 1e-9
        assert np.allclose(x.covariance, y.covariance, atol=1e-12)
        assert (x.status, x.reason) == (y.status, y.reason)
        if x.index:
            e = delta(truth[x.index], y.T)
            z = np.abs(e) / np.sqrt(np.diag(y.covariance))
            wrong += bool(np.max(z) > 5 and (np.linalg.norm(e[:3]) > 5e-3 or np.linalg.norm(e[3:]) > 0.05 * DEG))
    assert wrong == 0
    assert [r.status for r in sa.registrations] == [r.status for r in sb.registrations]


def test_a_blunder_goes_to_the_full_adjustment_and_is_removed():
    """A registration 5 cm off into a scan between full adjustments: the local adjustment does not take it,
    the full one's data snooping removes it."""
    seen = {}

    def blunder(i, a, Tab):
        if (i, a) != (45, 43):
            return Tab
        Tab = Tab.copy()
        Tab[:3, 3] += [0.05, 0.0, 0.0]
        return Tab

    _, _, st = grow(60, 0.5, each=lambda i, net, st: seen.__setitem__(i, st.adjustment), observed=blunder)
    assert seen[44]["mode"] == "local"
    assert seen[45]["mode"] == "full"
    assert "|w|" in seen[45]["full_because"] or "disagree" in seen[45]["full_because"], seen[45]["full_because"]
    r = next(r for r in st.registrations if (r.a, r.b) == (43, 45))
    assert r.status == "removed"


def test_process_with_local_adjustments_ends_with_the_full_adjustment(tmp_path, monkeypatch):
    """`process` (app/offline.py, the code the block_adjuster node runs too) with local adjustments between
    full ones (full_every_growth 1: up to as many scans as the network has): its poses.json has the full
    adjustment's figures - the same scans, statuses, poses and covariances as a run adjusting in full after
    every scan, to the ICP's own repeatability (the ICP starts from the local adjustment's relative
    covariances there)."""
    import json

    from tls_registration.app.offline import process_bag
    from tls_registration.sim.bag import write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign

    modes = []
    adjust = Network.adjust

    def recorded(self, full=False):
        st = adjust(self, full)
        modes.append((full, st.adjustment.get("mode")))
        return st

    monkeypatch.setattr(Network, "adjust", recorded)
    # two rooms' six scans all see each other: each new one shrinks its references' sigmas by more than
    # the loop rule's tenth, and every adjustment would be full; without that rule some are local
    monkeypatch.setattr(local_adjustment, "SHRINK_TOL", 1.0)
    bag = tmp_path / "six.mcap"
    write_campaign_bag(simulate_campaign("two_rooms", seed=7, points_per_scan=40_000).first(6), bag)
    out = {}
    for g in (0.0, 1.0):
        p = tmp_path / f"params_{g}.yaml"
        p.write_text(f"/**:\n  ros__parameters:\n    adjustment:\n      full_every_growth: {g}\n")
        process_bag(bag, tmp_path / str(g), params_file=p, progress=False)
        out[g] = json.loads((tmp_path / str(g) / "poses.json").read_text())
        assert any(m == "local" for _, m in modes) == (g > 0), modes
        # the run ends with a full adjustment: the last scan's, or the one Session.settle adds after a local
        assert modes[-1][1] == "full" and (modes[-1][0] or len(modes) == 6), modes
        modes.clear()
        timing = json.loads((tmp_path / str(g) / "timing.json").read_text())
        assert len(timing["scans"]) == 6
    a, b = out[0.0]["scans"], out[1.0]["scans"]
    assert [s["status"] for s in a] == [s["status"] for s in b] and len(a) == 6
    assert sum(s["status"] in ("registered", "flagged") for s in b) == 6
    for x, y in zip(a, b):
        assert np.max(np.abs(np.array(x["T_project_scan"]) - np.array(y["T_project_scan"]))) < 2e-4
        Cx, Cy = np.array(x["covariance"]), np.array(y["covariance"])
        assert np.max(np.abs(Cx - Cy)) <= 0.05 * np.max(np.abs(Cx)) + 1e-12
