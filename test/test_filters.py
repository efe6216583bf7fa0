"""Ingest filters on a synthetic ray-cast box room (bench/filter_quality.py builds it)."""
import importlib.util
import pathlib

import numpy as np
import pytest

from tls_registration.core import transforms as tf
from tls_registration.core.filters import FILTER_NAMES, FilterConfig, apply_filters, filter_masks
from tls_registration.core.scan import Scan, ScanStatus

_spec = importlib.util.spec_from_file_location(
    "filter_quality", pathlib.Path(__file__).resolve().parents[1] / "bench" / "filter_quality.py")
fq = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fq)


@pytest.fixture(scope="module")
def campaign():
    return fq.synthetic_campaign(seed=3, step_deg=0.4)


def _pr(mask, label, cls):
    tp = int((mask & np.isin(label, cls)).sum())
    return tp / max(int(mask.sum()), 1), tp / max(int(np.isin(label, cls).sum()), 1)


def test_report_has_every_filter_and_order(campaign):
    scans, truth = campaign
    s = scans[0]
    out = apply_filters(s, FilterConfig(), [(tf.inv(truth[0]) @ truth[1], scans[1].points)])
    assert set(FILTER_NAMES) <= set(out.filter_report)
    assert len(out) == len(s) - sum(out.filter_report[k] for k in FILTER_NAMES)
    assert out.status == ScanStatus.PENDING and out.grid_shape == s.grid_shape
    assert all(len(v) == len(out) for v in out.attributes.values())


def test_geometric_filters_precision_recall(campaign):
    scans, truth = campaign
    acc, _ = fq.evaluate(scans, truth, FilterConfig())
    for name in ("mixed_pixels", "flying_points", "moving_objects"):
        tp, rem, reach = acc[name]
        assert tp / rem >= 0.85 and tp / reach >= 0.85, (name, tp, rem, reach)


def test_deviation_removes_mixed_pixels():
    rng = np.random.default_rng(0)
    s, _ = fq.synthetic_scan(0, [4.0, 3.0, 1.5], 0.0, [], rng, step_deg=0.5, with_deviation=True)
    masks, _ = filter_masks(s, FilterConfig(mixed_pixels=False, flying_points=False))
    p, r = _pr(masks["deviation"], s.attributes["label"], [fq.MIXED])
    assert p == 1.0 and r == 1.0


def test_reflectance_keeps_dark_and_retroreflective():
    p = np.array([[5.0, 0, 0], [6.0, 0, 0], [7.0, 0, 0], [8.0, 0, 0]])
    refl = np.array([-22.0, -40.0, 3.0, np.nan], dtype=np.float32)
    out = apply_filters(Scan(0, 0, p, attributes={"reflectance": refl}),
                        FilterConfig(mixed_pixels=False, flying_points=False))
    assert out.filter_report["reflectance"] == 1
    assert sorted(out.attributes["reflectance"][:3].tolist())[:2] == [-22.0, 3.0]
    out = apply_filters(Scan(0, 0, p, attributes={"reflectance": refl}),
                        FilterConfig(reflectance_max_db=0.0, mixed_pixels=False, flying_points=False))
    assert out.filter_report["reflectance"] == 2


def test_range_gate_robot_carriage_and_invalid():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(1000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.concatenate([rng.uniform(0.2, 1.7, 300), rng.uniform(2.5, 30, 700)])
    p = d * r[:, None]
    p[:5] = np.nan
    p[5:8] = 0.0
    p[8] = [np.inf, 0, 0]
    cfg = FilterConfig(min_range_m=1.8, max_range_m=25.0, mixed_pixels=False, flying_points=False)
    out = apply_filters(Scan(0, 0, p), cfg)
    rr = np.linalg.norm(out.points, axis=1)
    assert out.filter_report["invalid"] == 9
    assert rr.min() >= 1.8 and rr.max() <= 25.0
    assert out.filter_report["range_gate"] == 300 - 9 + int((r[300:] > 25).sum())


def test_each_filter_can_be_disabled(campaign):
    scans, truth = campaign
    off = {k: False for k in FILTER_NAMES}
    out = apply_filters(scans[0], FilterConfig(**off), [(np.eye(4), scans[1].points)])
    assert len(out) == len(scans[0]) and sum(out.filter_report[k] for k in FILTER_NAMES) == 0


def test_unorganised_scan_is_regridded(campaign):
    scans, _ = campaign
    s = scans[0]
    perm = np.random.default_rng(1).permutation(len(s))
    un = Scan(0, 0, s.points[perm], attributes={"label": s.attributes["label"][perm]})
    masks, _ = filter_masks(un, FilterConfig(moving_objects=False))
    lab = un.attributes["label"]
    p, r = _pr(masks["mixed_pixels"], lab, [fq.MIXED])
    assert p > 0.7 and r > 0.6, (p, r)
    p, r = _pr(masks["flying_points"], lab, [fq.FLYING])
    assert p > 0.8 and r > 0.8, (p, r)


def test_misregistered_neighbour_is_ignored(campaign):
    scans, truth = campaign
    bad = tf.from_xyz_rpy([3.0, -2.0, 0.0], [0, 0, 1.2]) @ tf.inv(truth[0]) @ truth[1]
    masks, extra = filter_masks(scans[0], FilterConfig(moving_max_fraction=0.02), [(bad, scans[1].points)])
    assert extra["moving_neighbours_ignored"] == 1 and masks["moving_objects"].sum() == 0


def test_empty_and_all_removed_fail_with_reason():
    out = apply_filters(Scan(0, 0, np.zeros((0, 3))), FilterConfig())
    assert out.status == ScanStatus.FAILED and "empty" in out.reason
    out = apply_filters(Scan(0, 0, np.array([[0.1, 0, 0], [np.nan, 0, 0]])), FilterConfig())
    assert out.status == ScanStatus.FAILED and "range_gate 1" in out.reason and "invalid 1" in out.reason
    out = apply_filters(Scan(0, 0, np.ones((1, 3))), FilterConfig(), [(np.eye(4), np.zeros((0, 3)))])
    assert len(out) == 1


def test_from_dict_rejects_unknown():
    assert FilterConfig.from_dict({"min_range_m": 1.8}).min_range_m == 1.8
    with pytest.raises(ValueError, match="bogus"):
        FilterConfig.from_dict({"bogus": 1})


def test_cheap_filters_are_fast():
    import time
    n = 4_000_000
    rng = np.random.default_rng(0)
    p = rng.normal(size=(n, 3)) * 10
    s = Scan(0, 0, p, attributes={"reflectance": rng.uniform(-30, 3, n).astype(np.float32),
                                  "deviation": rng.uniform(0, 12, n).astype(np.float32)})
    t = time.perf_counter()
    apply_filters(s, FilterConfig(mixed_pixels=False, flying_points=False))
    assert time.perf_counter() - t < 3.0    # ~0.5 s per 4 M points on 2 cores
