"""``scene_preset: auto`` (core/voxels/choice.py): the project voxel from the first scan's extent, measured
sampling and noise; a named preset kept; a bad name refused with the choices."""

from __future__ import annotations

import numpy as np
import pytest
from test_icp import pose, room_scene, scan

from tls_registration.app import records
from tls_registration.app.session import Session
from tls_registration.core.config import ConfigError
from tls_registration.core.ingest import ScanIngest
from tls_registration.core.scan import Scan
from tls_registration.core.settings import Settings
from tls_registration.core.voxels import choose_voxel
from tls_registration.io import reduced

TA = pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2)
TB = pose(3.6, 2.9, 1.4, 60.0, -0.2, 0.4)


def _ingest(params: dict, n_rays: int, noise_m: float, T=TA, seed: int = 1, ingest: ScanIngest | None = None):
    ing = ingest or ScanIngest(params)
    pts = scan(room_scene("a"), T, n_rays, noise_m=noise_m, ppm=0.0, seed=seed)
    return ing, ing.process(Scan(index=seed, stamp_ns=seed, points=pts, frame_id="scanner")), pts


def _share_in_voxels_of_8(pts: np.ndarray, v: float) -> float:
    """The ground truth of the points rule: the share of the scan's points that lie in a voxel of edge v
    holding 8 points or more."""
    _, inv, counts = np.unique(np.floor(pts / v).astype(np.int64), axis=0, return_inverse=True, return_counts=True)
    return float(np.mean(counts[inv.ravel()] >= 8))


def test_a_sparse_scan_gets_a_coarser_voxel_with_its_reason():
    # 30,000 rays over the sphere: 1.2 deg steps, about 6 cm between points at 3 m: the 5 cm Table 2 voxel
    # of a small room holds one point or two
    ing, res, pts = _ingest({}, 30_000, 0.002)
    assert res.ok, res.scan.reason
    v = res.reduced.voxel_size
    assert v > 0.05 and v == ing.voxel_size == ing.voxel_choice.voxel_m
    # the rule's promise against the points: at the chosen voxel at least half the points lie in voxels of 8 or
    # more; at half of it fewer than half
    assert _share_in_voxels_of_8(pts, v / 2) < 0.5 <= _share_in_voxels_of_8(pts, v)
    note = res.voxel_note
    assert note.startswith(f"voxel {v:.2f} m: Table 2 'small interior' (0.05 m) from extent")
    assert "for 8 points" in note and "the project voxel, from this scan" in note
    vals = records.ingest_values(res)
    assert vals["voxel_m"] == f"{v:.3f}" and vals["voxel_reason"] == note
    # a later scan is reduced at the project voxel
    _, res2, _ = _ingest({}, 30_000, 0.002, T=TB, seed=2, ingest=ing)
    assert res2.reduced.voxel_size == v and "the project's, from scan_0001" in res2.voxel_note


def test_a_dense_scan_keeps_the_fine_voxel():
    ing, res, pts = _ingest({}, 700_000, 0.001)
    assert res.ok and res.reduced.voxel_size == 0.05
    assert _share_in_voxels_of_8(pts, 0.05) >= 0.5
    assert res.voxel.need_m < 0.05 and "(the project voxel, from this scan)" in res.voxel_note


def test_a_named_preset_is_kept_and_a_bad_name_refused_with_the_choices():
    _, res, _ = _ingest({"scene_preset": "small_interior"}, 30_000, 0.002)
    assert res.reduced.voxel_size == 0.05 and res.voxel is None
    assert res.voxel_note == "voxel 0.05 m: scene_preset small_interior as configured"
    for bad in ("huge_hall", "Auto"):
        with pytest.raises(ConfigError, match="auto, small_interior, large_interior, urban_outdoor, outer_urban"):
            Settings.from_params({"scene_preset": bad})
        with pytest.raises(ConfigError, match="scene_preset"):
            ScanIngest({"scene_preset": bad})
    with pytest.raises(ConfigError, match="scene_preset = 0.2: must be a string"):
        Settings.from_params({"scene_preset": 0.2})


def test_the_rule_of_points_and_noise():
    # the brief's example: 7 cm spacing needs sqrt(8) x 7 cm = 0.198 m: 0.2 m from the 0.1 m large-interior row
    c = choose_voxel("large_interior", 42.0, 0.07, 12.0, 0.002)
    assert c.voxel_m == 0.2 and c.need_points_m == pytest.approx(0.198, abs=1e-3) and not c.capped
    assert c.text().startswith(
        "voxel 0.20 m: Table 2 'large interior' (0.10 m) from extent 42 m; spacing 7.0 cm at median range 12.0 m "
        "needs >= 0.20 m for 8 points; noise 2.0 mm (measured) needs >= 0.03 m to be a plane"
    )
    # noise: 20 mm needs sqrt(12 / 0.04) x 20 mm = 0.346 m to be a plane -> 5 cm doubled three times
    c = choose_voxel("small_interior", 5.0, 0.005, 3.0, 0.02)
    assert c.voxel_m == 0.4 and c.need_noise_m == pytest.approx(0.346, abs=1e-3)
    # dense and quiet: the Table 2 voxel; never coarser than max_voxel_m (said so); no spacing: the noise rule
    assert choose_voxel("urban_outdoor", 50.0, 0.005, 20.0, 0.001).voxel_m == 0.25
    c = choose_voxel("small_interior", 5.0, 0.5, 3.0, 0.002, max_voxel_m=1.0)
    assert c.voxel_m == 0.8 and c.capped and "capped: the data want 1.41 m" in c.text()
    c = choose_voxel("small_interior", 5.0, float("nan"), float("nan"), 0.002, noise_measured=False)
    assert c.voxel_m == 0.05 and "spacing unknown" in c.text() and "default (not measured)" in c.text()


def test_the_session_follows_the_project_voxel_and_registers_the_sparse_pair():
    manual = [
        {"index": 0, "stamp_ns": None, "T": TA, "sigma_xyz_m": [0.01] * 3, "sigma_rpy_deg": [0.1, 0.1, 0.1]},
        {
            "index": 1,
            "stamp_ns": None,
            "T": pose(3.65, 2.86, 1.42, 61.0, -0.2, 0.4),
            "sigma_xyz_m": [0.1] * 3,
            "sigma_rpy_deg": [0.5, 0.5, 2.0],
        },
    ]
    s = Session({}, priors=manual)
    for i, T in enumerate((TA, TB)):
        pts = scan(room_scene("a"), T, 30_000, noise_m=0.002, ppm=0.0, seed=i + 1)
        s.on_scan(Scan(index=s.new_index(), stamp_ns=(i + 1) * 10**9, points=pts, frame_id="scanner"))
    v = s.ingest.voxel_size
    assert v > 0.05 and s.voxel_size == v and s.registration.config.voxel_size == v
    # the ICP lengths scale with the voxel; the map voxel follows it
    assert s.registration.config.max_correspondence_distance == pytest.approx(0.2 * v / 0.05)
    assert s.map_voxel == pytest.approx(2 * v)
    poses = s.poses_json()
    assert poses["voxel"]["voxel_m"] == v and poses["voxel"]["from_scan"] == "scan_0000"
    assert poses["voxel"]["reason"].startswith(f"voxel {v:.2f} m")
    b = {x["index"]: x for x in poses["scans"]}[1]
    assert b["status"] in ("registered", "flagged") and "the project's, from scan_0000" in b["voxel_reason"]
    err = np.linalg.inv(np.asarray(b["T_project_scan"])) @ TB
    assert np.linalg.norm(err[:3, 3]) < 0.01, err


def test_the_reduced_message_carries_the_voxel_and_a_dumped_auto_config_still_follows_it():
    _, res, _ = _ingest({}, 30_000, 0.002)
    msg = reduced.to_msg(1, "scan_0001", res.reduced)
    back = reduced.from_msg(msg, 0.05)
    assert back.voxel_size == res.reduced.voxel_size != 0.05
    assert np.array_equal(back.keys, res.reduced.keys)
    dumped = Settings.from_params({}).to_params()
    assert dumped["scene_preset"] == "auto" and dumped["voxel_size"] is None
    assert dumped["icp"]["voxel_size"] is None and dumped["icp"]["max_correspondence_distance"] is None
    assert dumped["network"]["overlap_voxel_m"] is None and dumped["map_voxel_size"] is None
    named = Settings.from_params({"scene_preset": "large_interior"}).to_params()
    assert named["voxel_size"] == 0.1 and named["icp"]["voxel_size"] == 0.1


def test_a_restarted_ingest_takes_the_project_voxel_from_the_records_or_the_recording(tmp_path):
    """A scan_ingest node restarted into a running graph reduces every later scan at the voxel the project's
    first scan decided, read from the other stages' records or the recording (its own latched records died
    with it), not at the voxel its next scan alone would decide."""
    from tls_registration.app.sensor_history import recorded_project_voxel
    from tls_registration.io import messages as M
    from tls_registration.io.bags import BagWriter
    from tls_registration.nodes.rejoin import GraphRecord

    ing, res1, _ = _ingest({}, 30_000, 0.002)  # scan_0001 decides: sparse, a coarse voxel
    v = res1.reduced.voxel_size
    assert v > 0.05
    _, res2, _ = _ingest({}, 30_000, 0.002, T=TB, seed=2, ingest=ing)
    recs = [records.ingest_record(r, 30_000, k * 10**9) for k, r in ((1, res1), (2, res2))]
    assert records.project_voxel_of(1, recs[0]["values"]) == (v, 1)
    assert records.project_voxel_of(2, recs[1]["values"]) == (v, 1)  # "the project's, from scan_0001"
    g = GraphRecord()
    g.status([recs[1]])
    assert g.voxel == (v, 1)
    bag = tmp_path / "session.mcap"
    with BagWriter(bag) as w:
        for k, rec in enumerate(recs, 1):
            w.write_msg("/tls/network/status", M.DIAGNOSTIC_ARRAY, M.diagnostic_array(k * 10**9, [rec]), k * 10**9)
    assert recorded_project_voxel(bag, "/tls/network/status") == (v, 1)
    assert recorded_project_voxel(tmp_path / "none.mcap", "/tls/network/status") is None
    # the restarted ingest's next scan is dense: alone it would decide the fine voxel
    fresh = ScanIngest({})
    fresh.adopt_voxel(v, 1)
    _, res3, _ = _ingest({}, 700_000, 0.001, T=TB, seed=3, ingest=fresh)
    assert res3.reduced.voxel_size == v and res3.voxel_note.startswith(
        f"voxel {v:.2f} m: the project's, from scan_0001"
    )
    # a configured preset is never replaced
    named = ScanIngest({"scene_preset": "small_interior"})
    named.adopt_voxel(v, 1)
    assert named.voxel_size == 0.05
