"""Bad input through `tls-registration process` (issue 22): no traceback, no hang, no good scan lost,
the bad item named. The corpus is built by test/bad_input_corpus.py (one simulated campaign shared by
every case); this test runs a stratified subset (every group, the issue's own cases), the whole corpus
with TLS_FULL_CORPUS=1 (or `python test/bad_input_corpus.py --write-doc`, which writes docs/BAD_INPUT.md).
Plus the fast unit checks of the pieces: the overlap budget, the priors file, sensor samples, stamps."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bad_input_corpus as corpus  # noqa: E402

from tls_registration.app.priors import PriorsError, load_priors  # noqa: E402
from tls_registration.core import overlap  # noqa: E402
from tls_registration.core.sample_checks import check_gnss, check_imu, check_mag, check_pressure  # noqa: E402
from tls_registration.core.stamps import StampCheck  # noqa: E402
from tls_registration.core.voxels import pack_keys  # noqa: E402

SUBSET = (
    "bag/empty",
    "bag/text",
    "bag/directory",
    "bag/no_scans",
    "bag/truncated_90",
    "scan/field_x_INT16@middle",  # the issue's hang
    "scan/wild_stamp@middle",  # the issue's 3 later good scans lost
    "scan/cdr_garbage@end",  # the issue's malformed last scan missing from poses.json
    "scan/width_huge@middle",
    "sensor/imu_nan_gyro",
    "sensor/gnss_lat_100",
    "sensor/pressure_nan",
    "manual/quat_zero",
    "priors/top_list",
    "priors/missing_T",
    "priors/T_nonortho",
    "priors/unknown_scan",
    "params/max_points_neg",
    "params/voxel_0",
)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    cases = corpus.all_cases()
    if not os.environ.get("TLS_FULL_CORPUS"):
        by_name = {c.name: c for c in cases}
        cases = [by_name[n] for n in SUBSET]
    outs = corpus.run_cases(cases, tmp_path_factory.mktemp("corpus"), log=lambda s: None, jobs=2)
    return {o.case.name: o for o in outs}


def test_the_corpus_has_at_least_100_cases_in_every_group():
    cases = corpus.all_cases()
    assert len(cases) >= 100
    assert {c.group for c in cases} == {"bag", "scan", "sensor", "manual", "priors", "params"}
    assert len({c.name for c in cases}) == len(cases)


@pytest.mark.parametrize("name", SUBSET)
def test_bad_input_case(outcomes, name):
    """Per case: no traceback, no hang (< 60 s CPU), the documented exit code, every good scan placed within
    0.1 mm of the run without the bad item, the bad item named (corpus.judge)."""
    if os.environ.get("TLS_FULL_CORPUS"):
        bad = {n: o.problems for n, o in outcomes.items() if o.problems}
        assert not bad, bad
    o = outcomes[name]
    # no hang: it ended, within 60 s of CPU time (the wall time follows whatever else loads the machine)
    assert o.rc is not None and o.cpu_s < corpus.CASE_TIMEOUT_S
    assert "Traceback" not in o.stderr
    assert not o.problems, (o.problems, o.stderr[-2000:])


def test_the_issue_cases_say_what_happened(outcomes):
    """The hang (x declared INT16) fails at decoding, with its reason; the wild stamp is named as one; the
    rejected samples are counted."""
    assert "coordinates must be FLOAT32 or FLOAT64" in outcomes["scan/field_x_INT16@middle"].note
    assert "stamp outlier" in outcomes["scan/wild_stamp@middle"].note
    w = outcomes["sensor/imu_nan_gyro"].poses["input_warnings"]
    assert any(x.startswith("1 sample of /scanner/imu rejected: non-finite angular_velocity") for x in w), w
    assert "orthonormal" in outcomes["priors/T_nonortho"].stderr
    assert "max_points = -1" in outcomes["params/max_points_neg"].stderr


# ---------------------------------------------------------------- the pieces, fast
def test_dilate_keys_is_the_chebyshev_ball_and_has_a_budget():
    rng = np.random.default_rng(0)
    idx = rng.integers(-40, 40, (2000, 3))
    r = np.arange(-2, 3)
    off = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    brute = np.unique(np.concatenate([pack_keys(idx + o) for o in off]))
    assert np.array_equal(overlap.dilate_keys(pack_keys(idx), 2), brute)
    spread = pack_keys(rng.integers(-500_000, 500_000, (100_000, 3)))  # a scan spread over 500 km
    with pytest.raises(overlap.OverlapBudgetError, match="over budget"):
        overlap.dilate_keys(spread, 3, max_keys=1_000_000)


def _priors(tmp_path, content):
    p = tmp_path / "p.json"
    p.write_text(json.dumps(content))
    return p


@pytest.mark.parametrize(
    "content, match",
    [
        ([], "top level"),
        ({"scans": [{"index": 1}]}, "scans\\[0\\]: missing T_project_scan"),
        ({"scans": [{"index": 1, "T_project_scan": (np.eye(4) * 1.001).tolist()}]}, "not orthonormal"),
        ({"scans": [{"index": 2, "T_project_scan": np.eye(4).tolist(), "sigma_rpy_deg": [1, 1]}]}, "sigma_rpy_deg"),
        ({"scans": [{"index": True, "T_project_scan": np.eye(4).tolist()}]}, "index must be an integer"),
    ],
)
def test_bad_priors_files_are_refused_naming_the_entry(tmp_path, content, match):
    with pytest.raises(PriorsError, match=match):
        load_priors(_priors(tmp_path, content))


def test_a_good_priors_file_loads(tmp_path):
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    (p,) = load_priors(_priors(tmp_path, {"scans": [{"index": 1, "T_project_scan": T.tolist()}]}))
    assert p["index"] == 1 and np.array_equal(p["T"], T) and p["sigma_xyz_m"] == [0.1, 0.1, 0.1]


def test_sensor_sample_checks():
    assert check_imu([0.01, 0, 0], [0, 0, 9.81]) is None
    assert "non-finite angular_velocity" in check_imu([np.nan, 0, 0], [0, 0, 9.81])
    assert "out of range" in check_imu([0, 0, 0], [0, 0, 1e4])
    assert check_mag([2e-5, 0, 4e-5]) is None and "out of range" in check_mag([1.0, 0, 0])
    assert check_gnss([47.0, 8.0, 500.0], np.eye(3)) is None
    assert "latitude 91" in check_gnss([91.0, 8.0, 500.0], np.eye(3))
    assert check_pressure(95_000.0, 1.0) is None and "out of range" in check_pressure(-5.0, 0.0)


def test_stamp_check_flags_only_the_outlier():
    sc = StampCheck()
    for k in range(50):  # sensor stamps 2 s behind the arrival clock
        sc.add_sample(k * 10**8, k * 10**8 + 2 * 10**9)
    t = 5 * 10**9
    assert sc.check_scan(t - 30 * 10**9, t) is None  # a scan started 30 s before it arrived
    assert "stamp outlier" in sc.check_scan((2**31 - 1) * 10**9, t)
    assert "stamp outlier" in sc.check_scan(t + 120 * 10**9, t)


@pytest.mark.parametrize(
    "body, match",
    [
        ("scene_preset: auto\n", "not a ROS 2 params file: top-level key 'scene_preset' is no node section"),
        ("/**:\n  ros__parameters:\n    voxel_sise: 0.1\n", "unknown setting voxel_sise (did you mean voxel_size?)"),
        ("/**:\n  ros__parameters:\n    scene_preset: auto\nscan_ingest: 3\n", "top-level key 'scan_ingest'"),
    ],
)
def test_run_refuses_a_bad_params_file_in_one_line_before_any_node_starts(tmp_path, body, match):
    """`run` checks the params file as every node of the graph reads it: one line, exit 2, no node started
    (before, a plain YAML file stopped every node with an rcl traceback in its log, and the run waited out
    its timeout; `process` ignored its keys without a word)."""
    import subprocess

    p = tmp_path / "params.yaml"
    p.write_text(body)
    out = tmp_path / "out"
    cmds = [["run", "--bag", str(tmp_path / "none.mcap")]]
    if "scene_preset" in match:  # process reads the file the same way (io/params.py load_params)
        cmds.append(["process", str(tmp_path / "none.mcap")])
    for cmd in cmds:
        r = subprocess.run(
            [sys.executable, "-m", "tls_registration.cli", *cmd, "--out", str(out), "--params", str(p)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2, (cmd, r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and match in lines[0], lines
        assert not (out / "logs").exists()  # no node was started
