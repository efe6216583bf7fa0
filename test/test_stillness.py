"""The still window of a scan (core/sensors.py StillnessTracker): an isolated noise spike does not end it,
a lift does."""

import numpy as np

from tls_registration.core.sensors import StillnessTracker

G = 9.80665


def _stream(rate_hz: float, still_s: float, spikes_s: list[float], lift_s: float = 3.0, seed: int = 0):
    """IMU samples: standing still (gyro noise 0.05 deg/s, accel noise 0.005 m/s^2) for ``still_s``,
    single-sample spikes of 0.3 deg/s at ``spikes_s``, then a lift (5 deg/s, 0.5 m/s^2) for ``lift_s``."""
    rng = np.random.default_rng(seed)
    n = int((still_s + lift_s) * rate_hz)
    t = np.arange(n) / rate_hz
    gyro = rng.normal(0.0, np.radians(0.05), (n, 3))
    acc = np.tile([0.0, 0.0, G], (n, 1)) + rng.normal(0.0, 0.005, (n, 3))
    for s in spikes_s:
        gyro[int(round(s * rate_hz))] = [np.radians(0.3), 0.0, 0.0]
    lift = t >= still_s
    gyro[lift] += [0.0, 0.0, np.radians(5.0)]
    acc[lift] += [0.5, 0.0, 0.0]
    return (t * 1e9).astype(np.int64), gyro, acc


def _tracker(t, gyro, acc) -> StillnessTracker:
    tr = StillnessTracker()
    for ti, g, a in zip(t, gyro, acc, strict=True):
        tr.add(int(ti), g, a)
    return tr


def test_spikes_do_not_end_the_still_window():
    for rate in (10.0, 100.0, 400.0):
        t, g, a = _stream(rate, 20.0, spikes_s=[0.8, 1.3, 6.3, 11.0])
        end_s = _tracker(t, g, a).still_end(0) / 1e9
        # the lift starts at 20 s; the window ends the margin (1 s) before it, within one sample
        assert abs(end_s - 19.0) <= 1.5 / rate, (rate, end_s)


def test_lift_ends_it_and_newest_sample_before_the_lift():
    t, g, a = _stream(100.0, 20.0, spikes_s=[5.0])
    tr = _tracker(t[:1500], g[:1500], a[:1500])  # the scanner still standing, stream up to 15 s
    assert abs(tr.still_end(0) / 1e9 - t[1499] / 1e9) < 1e-9
    tr = _tracker(t, g, a)
    assert abs(tr.still_end(0) / 1e9 - 19.0) <= 0.015


def test_the_window_is_a_function_of_the_data_not_of_when_it_is_asked():
    """Fed sample by sample (as a node receives them), the window is undetermined until the lift's
    persistence span is in, and then it is the window of the whole stream: what a node computes does not
    depend on how far the IMU had come when the scan message arrived."""
    t, g, a = _stream(100.0, 20.0, spikes_s=[5.0, 12.0])
    final = _tracker(t, g, a).still_end(0)
    tr = StillnessTracker()
    first = None
    for k, (ti, gi, ai) in enumerate(zip(t, g, a, strict=True)):
        tr.add(int(ti), gi, ai)
        end = tr.window_end(0)
        if first is None and end is not None:
            first = (k, end)
        if k % 50 == 0 or end is not None:
            assert end is None or end == final  # never a different value, never taken back
    k, end = first
    assert end == final and abs(end / 1e9 - 19.0) <= 0.015
    assert 20.5 <= t[k] / 1e9 <= 20.6  # determined 0.5 s (persist_s) into the lift, not later
    # before the lift the newest sample is all there is (the end of the data, a wait given up)
    tr = _tracker(t[:1500], g[:1500], a[:1500])
    assert tr.window_end(0) is None and tr.still_end(0) == t[1499]


def test_a_scanner_not_moved_before_the_next_scan_ends_the_window_at_its_start():
    """Two scans from one setup: the first window ends at the last sample before the second scan's start
    once the IMU has reached it, without waiting for the lift after the second."""
    t, g, a = _stream(100.0, 40.0, spikes_s=[])
    nxt = int(20e9)
    tr = _tracker(t[:1999], g[:1999], a[:1999])  # up to 19.98 s
    assert tr.window_end(0, nxt) is None
    tr.add(int(t[1999]), g[1999], a[1999])
    tr.add(int(t[2000]), g[2000], a[2000])  # 20.00 s: the next scan's start reached
    assert tr.window_end(0, nxt) == t[1999]
    full = _tracker(t, g, a)
    assert full.window_end(0, nxt) == t[1999] and abs(full.window_end(int(20e9)) / 1e9 - 39.0) <= 0.015
