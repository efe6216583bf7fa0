"""io/recover.py on files cut at every kind of place (no DDS): what was flushed before the cut comes back
in a file the seeking readers open; a file that is no MCAP is refused with one line."""

import subprocess
import sys

import pytest
from mcap.reader import make_reader

from tls_registration.io import messages as M
from tls_registration.io.bags import BagWriter
from tls_registration.io.qos import latched, qos_metadata
from tls_registration.io.recover import recover

N = 400


def _bag(path):
    """N IMU messages in flushed chunks of 40, and one latched channel with its QoS metadata."""
    w = BagWriter(path, chunk_size=1 << 20)
    w.channel("/tls/poses", M.POSE_ARRAY, [latched()])
    w.write_msg("/tls/poses", M.POSE_ARRAY, M.pose_array(0, "project", []), 0)
    for i in range(N):
        w.write_msg("/scanner/imu", M.IMU, M.imu(i * 10**7, "imu", [0, 0, 0], [0, 0, 9.81]), i * 10**7)
        if i % 40 == 39:
            w.flush()
            if i == 199:
                half = path.stat().st_size  # what a SIGKILL after 200 messages leaves
    w._fh.flush()
    cut = path.read_bytes()  # no summary, no footer: the state of a killed recorder
    w.close()
    return half, cut


@pytest.mark.parametrize("where", ["at_a_chunk_end", "inside_a_chunk", "complete"])
def test_recover_keeps_every_flushed_message(tmp_path, where):
    src = tmp_path / "session.mcap"
    half, unfinished = _bag(src)
    if where == "at_a_chunk_end":
        src.write_bytes(src.read_bytes()[:half])
        want = 200
    elif where == "inside_a_chunk":
        src.write_bytes(unfinished[: half + 500])  # the next chunk cut short
        want = 200
    else:
        want = N
    rep = recover(src, tmp_path / "out.mcap")
    assert rep.per_topic["/scanner/imu"] == want and rep.per_topic["/tls/poses"] == 1
    assert rep.complete == (where == "complete")
    with open(tmp_path / "out.mcap", "rb") as fh:
        r = make_reader(fh)
        assert r.get_summary().chunk_indexes
        msgs = list(r.iter_messages())
        chans = {c.topic: c for c in r.get_summary().channels.values()}
    assert len(msgs) == want + 1
    assert chans["/tls/poses"].metadata["offered_qos_profiles"] == qos_metadata([latched()])
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "out.mcap"]) as ar:
        assert sum(1 for _ in ar.messages()) == want + 1


def test_recover_refuses_what_is_not_an_mcap(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a bag")
    with pytest.raises(ValueError, match="not an MCAP file"):
        recover(bad)
    r = subprocess.run(
        [sys.executable, "-m", "tls_registration.cli", "recover", str(bad)], capture_output=True, text=True
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not an MCAP file" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "tls_registration.cli", "recover", str(tmp_path / "missing.mcap")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "no such file" in r.stderr
