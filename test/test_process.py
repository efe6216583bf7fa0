"""The offline command: deterministic, manual priors, clear errors for wrong parameters."""

import json

import numpy as np
import pytest

from tls_registration.app.offline import process_bag
from tls_registration.core.config import ConfigError
from tls_registration.sim.bag import read_truth, write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("proc")
    camp = simulate_campaign("two_rooms", seed=7, points_per_scan=80_000).first(5)
    bag = d / "five.mcap"
    write_campaign_bag(camp, bag)
    return bag


def test_process_twice_gives_byte_identical_poses(small_bag, tmp_path):
    s1 = process_bag(small_bag, tmp_path / "a", progress=False)
    process_bag(small_bag, tmp_path / "b", progress=False)
    assert s1["scans"] == 5 and s1["registered"] == 5
    assert (tmp_path / "a" / "poses.json").read_bytes() == (tmp_path / "b" / "poses.json").read_bytes()
    assert (tmp_path / "a" / "registrations.json").read_bytes() == (tmp_path / "b" / "registrations.json").read_bytes()
    d = json.loads((tmp_path / "a" / "poses.json").read_text())
    assert d["frame"] == "project"
    s = d["scans"][3]
    assert set(s) >= {"id", "index", "stamp_ns", "status", "reason", "T_project_scan", "covariance"}
    assert np.array(s["T_project_scan"]).shape == (4, 4) and np.array(s["covariance"]).shape == (6, 6)


def test_manual_priors_override_the_sensors(small_bag, tmp_path):
    """A manual prior for scan 2 that is 0.3 m / 3 deg off still registers (ICP converges from it),
    and the published prior is the manual one."""
    from tls_registration.core.transforms import boxplus, delta
    from tls_registration.io import messages as M
    from tls_registration.io.bags import BagReader

    truth = read_truth(small_bag)
    T_manual = boxplus(truth[2], np.r_[0.3, 0.0, 0.0, 0.0, 0.0, np.radians(3.0)])
    pri = tmp_path / "priors.json"
    pri.write_text(
        json.dumps(
            {
                "scans": [
                    {
                        "index": 2,
                        "T_project_scan": T_manual.tolist(),
                        "sigma_xyz_m": [0.5, 0.5, 0.5],
                        "sigma_rpy_deg": [0.05, 0.05, 5.0],
                    }
                ]
            }
        )
    )
    s = process_bag(small_bag, tmp_path / "m", priors_file=pri, progress=False)
    assert s["registered"] == 5
    priors = {
        M.read_odometry(m.decode())[2]: M.read_odometry(m.decode())[3]
        for m in BagReader(tmp_path / "m" / "session.mcap", ["/tls/prealignment"])
    }
    d = delta(priors["scan_0002"], T_manual)
    assert np.linalg.norm(d[:3]) < 0.02 and np.degrees(np.linalg.norm(d[3:])) < 0.1


def test_wrong_parameters_are_clear_errors(small_bag, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    filters: {no_such_filter: 1.0}\n")
    with pytest.raises(ConfigError, match="no_such_filter"):
        process_bag(small_bag, tmp_path / "x", params_file=bad, progress=False)
    bad.write_text("/**:\n  ros__parameters:\n    scene_preset: moon_base\n")
    with pytest.raises(ConfigError, match="moon_base"):
        process_bag(small_bag, tmp_path / "x", params_file=bad, progress=False)


def test_offline_command_reassembles_chunked_scans(small_bag, tmp_path):
    """Scan 2 arrives as 3 chunks (out of order), scan 3 with one chunk missing: scan 2 is registered,
    scan 3 fails with 'incomplete', and every later scan still gets its id and registers."""
    from tls_registration.core.chunks import split_cloud
    from tls_registration.io import messages as M
    from tls_registration.io.bags import BagReader, BagWriter

    def make(msg):
        def mk(frame, h, w, row, data):
            return M.T[M.POINTCLOUD2](
                header=M.header(M.stamp_ns(msg.header), frame),
                height=h,
                width=w,
                fields=msg.fields,
                is_bigendian=False,
                point_step=msg.point_step,
                row_step=row,
                data=np.asarray(data, np.uint8),
                is_dense=True,
            )

        return mk

    bag = tmp_path / "chunked.mcap"
    k = 0
    with BagWriter(bag) as w:
        for m in BagReader(small_bag):
            if m.topic == "/scanner/points":
                if k in (2, 3):
                    msg = m.decode()
                    parts = split_cloud(msg, 3, make(msg))
                    parts = [parts[2], parts[0], parts[1]] if k == 2 else parts[:2]
                    for j, p in enumerate(parts):
                        w.write_msg(m.topic, M.POINTCLOUD2, p, m.log_time_ns + j)
                    k += 1
                    continue
                k += 1
            w.write(m.topic, m.msgtype, m.data, m.log_time_ns)
    s = process_bag(bag, tmp_path / "c", progress=False)
    d = json.loads((tmp_path / "c" / "poses.json").read_text())["scans"]
    assert s["scans"] == 5 and [x["status"] for x in d].count("failed") == 1
    failed = [x for x in d if x["status"] == "failed"][0]
    assert "incomplete: 2 of 3 chunks" in failed["reason"], failed
    assert sum(x["status"] in ("registered", "flagged") for x in d) == 4
