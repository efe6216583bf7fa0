"""Batch reprocessing (app/reprocess.py): a finished project's pairs as Dask tasks on a local cluster give
the same result files as the single-process run, and the poses agree with the truth."""

import json

import pytest

from tls_registration.app.offline import process_bag
from tls_registration.app.reprocess import ReprocessError, reprocess
from tls_registration.cli import main
from tls_registration.core.evaluation import evaluate
from tls_registration.io.results import read_poses
from tls_registration.sim.bag import read_truth, write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    d = tmp_path_factory.mktemp("reproc")
    # 30k points: at 20k the pair scan_0000 -> scan_0001 (12 % overlap) is so sparse that a start 0.2 mm
    # different turns its ICP to a yaw 2 deg off (flagged, stated 0.44 deg): a separate problem, not this test's
    camp = simulate_campaign("two_rooms", seed=7, points_per_scan=30_000).first(4)
    bag = d / "four.mcap"
    write_campaign_bag(camp, bag)
    s = process_bag(bag, d / "run", progress=False)
    assert s["registered"] == 4
    return d


def _pairs(path):
    return [(r["a"], r["b"], r["status"]) for r in json.loads(path.read_text())["registrations"]]


def test_two_dask_workers_equal_the_single_process_run(project):
    one = reprocess(project / "run", project / "w0", workers=0)
    two = reprocess(project / "run", project / "w2", workers=2)
    assert one.summary["workers"] == 0 and two.summary["workers"] == 2
    for f in ("poses.json", "registrations.json"):
        assert (project / "w0" / f).read_bytes() == (project / "w2" / f).read_bytes(), f
    # the candidate pairs are those of the previous run, each re-registered
    before = _pairs(project / "run" / "registrations.json")
    after = _pairs(project / "w2" / "registrations.json")
    assert sorted((a, b) for a, b, _ in before) == [(a, b) for a, b, _ in after]
    assert two.summary["accepted"] >= 3  # a spanning tree at least
    truth = read_truth(project / "four.mcap")
    _, summ = evaluate(read_poses(project / "w2" / "poses.json")["scans"], truth)
    assert summ["registered"] == 4
    assert summ["rms_translation_mm"] < 3.0 and summ["max_rotation_deg"] < 0.02
    # the pair times the scaling extrapolation is made from are recorded
    tasks = json.loads((project / "w2" / "reprocess.json").read_text())["tasks"]
    assert len(tasks["pair_cpu_s"]) == len(after) and all(v > 0 for v in tasks["pair_cpu_s"].values())


def test_pairs_recomputed_from_the_poses_by_overlap(project):
    r = reprocess(project / "run", project / "ov", workers=0, pairs="overlap")
    pairs = [(a, b) for a, b, _ in _pairs(project / "ov" / "registrations.json")]
    # each scan against earlier scans only, and every consecutive pair of the two rooms overlaps
    assert all(int(a[-4:]) < int(b[-4:]) for a, b in pairs)
    assert {("scan_0000", "scan_0001"), ("scan_0001", "scan_0002"), ("scan_0002", "scan_0003")} <= set(pairs)
    assert r.summary["registered"] == 4
    poses = read_poses(project / "ov" / "poses.json")
    _, summ = evaluate(poses["scans"], read_truth(project / "four.mcap"))
    assert summ["rms_translation_mm"] < 3.0
    assert poses["reprocessed"]["pairs"] == "overlap"


def test_bad_result_folder_is_one_line_exit_2(tmp_path, capsys):
    with pytest.raises(ReprocessError, match="no poses.json"):
        reprocess(tmp_path, tmp_path / "out")
    assert main(["reprocess", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no poses.json" in err[0]


def test_start_covariance_must_be_positive(project):
    with pytest.raises(ReprocessError, match="start sigmas"):
        reprocess(project / "run", project / "bad", start_sigma_m=0.0)
