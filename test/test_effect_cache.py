"""The effects of the flagged registrations (core/network/statuses.py ``_effect``, issue 21): kept while
nothing near them changes, so that a growing campaign does not recompute every one after every scan, and
the same figures a fresh computation gives."""

from __future__ import annotations

import numpy as np
from test_adjustment import noisy_reg, random_cov

from tls_registration.core.adjustment.reliability import removal_effect
from tls_registration.core.network import Network
from tls_registration.core.transforms import from_xyz_rpy


def _corridor(n, rng):
    return {k: from_xyz_rpy([3.0 * k, rng.normal(0, 0.3), 0.0], [0.0, 0.0, rng.uniform(-3, 3)]) for k in range(n)}


def _add(net, P, k, rng, flagged=()):
    net.add_scan(k, k * 10**9, P[k], np.diag([0.05**2] * 3 + [1e-4] * 3))
    if k == 0:
        net.set_datum(0, P[0])
        return
    for a in range(max(0, k - 2), k):
        C = random_cov(rng)
        status = "flagged" if (a, k) in flagged else "accepted"
        rec = {"values": {"icp_status": status, "reason": "weak direction" if status == "flagged" else ""}}
        net.add_registration(a, k, noisy_reg(P[a], P[k], C, rng), C, rec, T_b_initial=P[k])


def test_an_effect_is_kept_while_its_registration_is_left_alone_and_matches_a_fresh_one():
    rng = np.random.default_rng(3)
    P = _corridor(40, rng)
    net = Network({"adjustment": {"snooping": False}})
    calls = []
    real = net._effect.__func__

    def counting(self, reg):
        before = dict(self._effects).get(reg.name)
        out = real(self, reg)
        calls.append((reg.name, before is None or self._effects[reg.name] is not before))
        return out

    net._effect = counting.__get__(net)
    for k in range(40):
        _add(net, P, k, rng, flagged={(3, 4)})
        st = net.adjust()
        reg = next((r for r in st.registrations if (r.a, r.b) == (3, 4)), None)
        if reg is None:
            continue
        assert reg.status == "flagged" and reg.effect is not None
        fresh = removal_effect(net.ba, reg.name)
        # on its own scans the kept effect is the current network's to a hundredth of a millimetre; the
        # largest (at the far end of this open traverse, growing with it) that of a network <= 10 % smaller
        for i in (3, 4):
            assert abs(reg.effect.position_mm[i] - fresh.position_mm[i]) < 0.01
        assert abs(reg.effect.worst[1] - fresh.worst[1]) <= 0.15 * fresh.worst[1] + 0.01
    mine = [again for name, again in calls if name == "registration scan_0003->scan_0004"]
    # computed when it appeared, while the scans near it still moved and at every tenth of growth: not 36 times
    assert 1 <= sum(mine) < 0.5 * len(mine)
