"""A prealignment node restarted into a running graph takes the sensor samples it missed from the graph's
recording (app/sensor_history.py): its filter then holds every sample once, as one that never died."""

import numpy as np

from tls_registration.app.sensor_feed import SensorFeed
from tls_registration.app.sensor_history import feed_history, history_gap, read_history, recordings, replay_history
from tls_registration.core import prealignment
from tls_registration.io import messages as M
from tls_registration.io.bags import BagWriter

G = [0.0, 0.0, 9.80665]


def _imu(k: int):
    return M.imu(10**9 + k * 10**7, "imu", [0.0, 0.0, 1e-4 * k], G)


def _feed() -> SensorFeed:
    return SensorFeed(prealignment.Prealigner())


def test_recorded_then_held_samples_each_once_in_order(tmp_path):
    rec = tmp_path / "session.mcap"
    with BagWriter(rec) as w:  # the recording: samples 0..599 (and a scan topic it must skip)
        for k in range(600):
            w.write_msg("/scanner/imu", M.IMU, _imu(k), 10**9 + k * 10**7)
    with BagWriter(tmp_path / "session.1.mcap") as w:  # a restarted recorder's continuation: 600..699
        for k in range(600, 700):
            w.write_msg("/scanner/imu", M.IMU, _imu(k), 10**9 + k * 10**7)
    assert [f.name for f in recordings(rec)] == ["session.mcap", "session.1.mcap"]
    held = [("imu", _imu(k)) for k in range(550, 800)]  # what the node received since it subscribed
    fed = _feed()
    n_rec, n_held, err, newest = replay_history(fed, rec, {"/scanner/imu": "imu"}, held)
    assert (n_rec, n_held, err) == (700, 100, None) and newest == {"imu": M.stamp_ns(_imu(799).header)}
    ref = _feed()
    for k in range(800):
        ref.feed("imu", _imu(k))
    assert fed.stillness.t == ref.stillness.t and len(fed.stillness.t) == 800
    t_fed, _ = fed.prealigner.inputs.imu.window(0, 10**10)
    t_ref, _ = ref.prealigner.inputs.imu.window(0, 10**10)
    assert np.array_equal(t_fed, t_ref) and len(t_fed) == 800


def test_no_recording_feeds_the_held_samples(tmp_path):
    fed = _feed()
    n_rec, n_held, err, _ = replay_history(fed, tmp_path / "none.mcap", {"/scanner/imu": "imu"}, [("imu", _imu(0))])
    assert (n_rec, n_held, err) == (0, 1, None) and len(fed.stillness.t) == 1


def test_a_recording_behind_the_samples_received_is_a_gap_until_written(tmp_path):
    rec = tmp_path / "session.mcap"
    topics = {"/scanner/imu": "imu"}
    held = [("imu", _imu(k)) for k in range(500, 520)]  # received live from sample 500 on
    closed = 10**9 + 520 * 10**7
    with BagWriter(rec) as w:  # the recorder has written up to sample 449 only: 450..499 not yet in
        for k in range(450):
            w.write_msg("/scanner/imu", M.IMU, _imu(k), 10**9 + k * 10**7)
    gap = history_gap(read_history(rec, topics), held, closed)
    assert "before the first sample received: imu 0.51 s" in gap
    with BagWriter(rec) as w:  # the next flush: the recording reaches the held samples
        for k in range(515):
            w.write_msg("/scanner/imu", M.IMU, _imu(k), 10**9 + k * 10**7)
    h = read_history(rec, topics)
    assert history_gap(h, held, closed) == ""
    fed = _feed()
    n_rec, n_held, newest = feed_history(fed, h, held)
    assert (n_rec, n_held) == (515, 5) and len(fed.stillness.t) == 520
    # a stream the node received nothing of since: the recorder's clock must reach the window's closing
    assert "received 6.6 s before" in history_gap(h, held, closed + 5 * 10**9 + 150 * 10**7)
    assert history_gap(h, [], closed + 60 * 10**9) == ""  # nothing received: nothing was sent meanwhile
    # nothing received while the recorder receives the sensors: the node's subscriptions have not matched
    # yet (a loaded machine), and what is published until they do would be in no recording read now: a gap
    assert "subscriptions not matched" in history_gap(h, [], closed)
