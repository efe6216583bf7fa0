"""nodes/rejoin.py RejoinWindow: a restarted node's window for the graph's latched history stays open until
what arrived is consistent (every scan with an adjusted pose has its cloud), at most 10 x its wait."""

import time

from tls_registration.nodes.rejoin import RejoinWindow


def _open_for(w: RejoinWindow, limit_s: float) -> float:
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s and not w.closing():
        time.sleep(0.005)
    return time.monotonic() - t0


def test_the_window_waits_for_the_history_to_be_complete():
    have = {"poses": {1, 2, 3}, "clouds": {1}}
    w = RejoinWindow(0.1, quiet_s=0.01, complete=lambda: have["poses"] <= have["clouds"])
    assert _open_for(w, 0.4) >= 0.4 and not w.closed  # 4 x the wait: the clouds of 2 and 3 not in
    have["clouds"] |= {2, 3}
    assert _open_for(w, 2.0) < 0.4 and w.closed  # at once, not at the cap (10 x the wait, 0.6 s on)


def test_an_incomplete_history_closes_the_window_after_ten_waits():
    w = RejoinWindow(0.05, quiet_s=0.01, complete=lambda: False)
    dt = _open_for(w, 5.0)
    assert w.closed and 0.45 <= dt < 3.0, dt


def test_without_a_completeness_test_the_window_closes_after_its_wait():
    w = RejoinWindow(0.05, quiet_s=0.01)
    dt = _open_for(w, 5.0)
    assert w.closed and dt < 0.45, dt  # before the cap of an incomplete history
