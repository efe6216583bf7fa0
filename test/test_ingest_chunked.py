"""The chunked, float32-capable ingest (issue #7) decides exactly as the one-pass float64 code did:
checked on simulator scans (ground-truth labels) with chunks much smaller than the scan, so every
pass crosses chunk boundaries and runs on two threads."""

import numpy as np
import pytest

from tls_registration.app.ingest import CloudIngest as ScanIngest
from tls_registration.core import parallel
from tls_registration.core import transforms as tf
from tls_registration.core.filters import FILTER_NAMES, FilterConfig, filter_codes, filter_masks
from tls_registration.core.filters.point_cells import angles as _angles
from tls_registration.core.filters.point_cells import angles32 as _angles32
from tls_registration.core.scan import Scan
from tls_registration.core.voxels import reduce
from tls_registration.io import messages as M
from tls_registration.io import pointcloud2


@pytest.fixture(scope="module")
def sim():
    from tls_registration.sim.campaign import simulate_campaign

    camp = simulate_campaign("two_rooms", seed=0, points_per_scan=60_000)
    return list(camp.scans)[:2], [np.asarray(T) for T in camp.truth][:2]


def _unorganised(s, dtype=np.float64):
    return Scan(
        s.index,
        s.stamp_ns,
        np.asarray(s.points, dtype=dtype),
        attributes={k: v for k, v in s.attributes.items() if k not in ("ring", "column")},
    )


def _codes(scan, cfg, nbs, chunk):
    old = parallel.CHUNK
    parallel.CHUNK = chunk
    try:
        return filter_codes(scan, cfg, nbs)
    finally:
        parallel.CHUNK = old


@pytest.mark.parametrize("organised", [True, False])
def test_chunks_and_threads_change_no_decision(sim, organised):
    scans, truth = sim
    s = scans[0] if organised else _unorganised(scans[0])
    nbs = [(tf.inv(truth[0]) @ truth[1], scans[1].points)]
    one, ex1 = _codes(s, FilterConfig(), nbs, 1 << 30)
    many, ex2 = _codes(s, FilterConfig(), nbs, 4099)
    assert np.array_equal(one, many) and ex1 == ex2
    # the simulator's artefacts are found (not a vacuous comparison)
    label = np.asarray(s.attributes["label"])
    assert (one == 1 + FILTER_NAMES.index("mixed_pixels")).sum() > 0 or (
        one == 1 + FILTER_NAMES.index("deviation")
    ).sum() > 0
    assert ((one > 0) & (label > 0)).sum() > 0.5 * (label > 0).sum()


def test_float32_points_decide_as_their_float64_values(sim):
    scans, truth = sim
    s32 = _unorganised(scans[0], np.float32)
    s64 = _unorganised(Scan(0, 0, np.asarray(s32.points, np.float64), attributes=scans[0].attributes))
    m32, _ = filter_masks(s32, FilterConfig())
    m64, _ = filter_masks(s64, FilterConfig())
    for k in FILTER_NAMES:
        assert np.array_equal(m32[k], m64[k]), k


def test_float32_angles_within_the_recheck_margin():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(400_000, 3)) * rng.uniform(0.01, 3000, (400_000, 1))
    az, el, weird = _angles32(p)
    az6, el6 = _angles(p)
    assert not weird.any()
    assert np.abs(az - az6).max() < 1e-4 and np.abs(el - el6).max() < 1e-4  # margin is 5e-4 deg


def test_reduce_keep_mask_chunks_float32_equal_subset(sim):
    scans, _ = sim
    p = np.asarray(scans[0].points, np.float32)
    keep = np.random.default_rng(0).random(len(p)) < 0.7
    ref = reduce(np.asarray(p[keep], np.float64), 0.05, np.zeros(3))
    old = parallel.CHUNK
    parallel.CHUNK = 5003
    try:
        got = reduce(p, 0.05, np.zeros(3), keep=keep)
    finally:
        parallel.CHUNK = old
    for a in ("keys", "centroids", "counts", "covariances", "eigenvalues", "normals", "planarity"):
        assert np.array_equal(getattr(ref, a), getattr(got, a)), a


def test_reduce_sorted_fallback_for_a_sparse_bounding_box():
    rng = np.random.default_rng(2)
    p = np.concatenate([rng.normal(size=(3000, 3)), rng.normal(size=(3000, 3)) + 9000.0])  # 2 far clusters
    vc = reduce(p, 0.05)
    keys, inv = np.unique(np.floor(p / 0.05).astype(np.int64) @ np.array([1 << 42, 1 << 21, 1]), return_inverse=True)
    assert len(vc) == len(keys) and vc.counts.sum() == len(p)
    assert np.allclose(vc.centroids[:, 0], np.bincount(inv, p[:, 0]) / np.bincount(inv))


def test_topic_decode_is_a_view_and_ingest_matches_float64(sim):
    scans, _ = sim
    s = scans[0]
    pts = np.asarray(s.points, np.float32)
    attrs = {"reflectance": np.asarray(s.attributes.get("reflectance", np.zeros(len(pts))), np.float32)}
    msg = M.deserialize(M.serialize(M.pointcloud(1, "scanner", pts, attrs), M.POINTCLOUD2), M.POINTCLOUD2)
    view, a, _ = pointcloud2.decode(msg, views=True)
    assert view.dtype == np.float32 and not view.flags.owndata and not view.flags.writeable
    assert np.array_equal(view, pts) and np.shares_memory(view, np.asarray(msg.data))
    ing = ScanIngest({"voxel_size": 0.05})
    res, n = ing.process_cloud(0, msg)
    ref = ScanIngest({"voxel_size": 0.05, "keep_points": True}).process(
        Scan(0, 1, pts.astype(np.float64), attributes=attrs)
    )
    assert res.ok and n == len(pts) and res.kept == len(ref.scan) == int(res.keep.sum())
    assert res.scan.filter_report == ref.scan.filter_report
    assert len(res.scan) == 0 and len(ref.scan.points) == res.kept  # points only on request
    assert np.array_equal(res.reduced.keys, ref.reduced.keys)
    assert np.array_equal(res.reduced.covariances, ref.reduced.covariances)


@pytest.mark.parametrize(
    "frame,h,w,extra", [("riegl_vz_socs", 1, 1001, True), ("", 3, 7, False), ("x" * 5, 2, 2, True)]
)
def test_pointcloud2_deserialize_is_a_view_equal_to_rosbags(frame, h, w, extra):
    rng = np.random.default_rng(h * w)
    pts = rng.normal(size=(h * w, 3)).astype(np.float32)
    attrs = {"reflectance": rng.normal(size=h * w).astype(np.float32)} if extra else {}
    msg = M.pointcloud(123_456_789_012, frame, pts, attrs)
    msg.height, msg.width, msg.row_step = h, w, msg.point_step * w
    raw = M.serialize(msg, M.POINTCLOUD2)
    a = M.deserialize(raw, M.POINTCLOUD2)
    b = M.TYPESTORE.deserialize_cdr(raw, M.POINTCLOUD2)
    assert a.header == b.header and a.fields == b.fields
    for f in ("height", "width", "is_bigendian", "point_step", "row_step", "is_dense"):
        assert getattr(a, f) == getattr(b, f), f
    assert np.array_equal(a.data, b.data) and np.shares_memory(a.data, np.frombuffer(raw, np.uint8))
    assert M._pointcloud2_view(raw[:60]) is None  # truncated: left to rosbags (which raises)


def test_padded_image_is_used_in_place_and_decides_as_a_copy():
    from tls_registration.core.filters.flying_points import spike_image as _spike_image
    from tls_registration.core.filters.mixed_pixels import mixed_image as _mixed_image
    from tls_registration.core.filters.range_image import padded as _padded
    from tls_registration.core.filters.range_image import padded_image as _padded_image

    rng = np.random.default_rng(3)
    R = (10.0 + rng.normal(0, 0.002, (60, 80))).astype(np.float32)
    R[:, 40:47] = 6.0  # a pillar: range jumps along rows
    R[:, 39] = rng.uniform(6.5, 9.5, 60)  # mixed pixels at its edge (a constant column would be a grazing strip)
    R[rng.random(R.shape) < 0.01] = 4.0  # spikes
    R[rng.random(R.shape) < 0.01] = np.nan  # no return
    img = _padded_image(R.shape)
    img[...] = R
    flat, width = _padded(img)
    assert np.shares_memory(flat, img) and width == R.shape[1] + 8 and not flat.flags.writeable
    cfg = FilterConfig()
    mixed, spikes = _mixed_image(img, cfg), _spike_image(img, cfg)
    assert mixed.any() and spikes.any()
    assert np.array_equal(mixed, _mixed_image(R.copy(), cfg)) and np.array_equal(spikes, _spike_image(R.copy(), cfg))
    img.base[0, 0] = 1.0  # border no longer NaN: copied, not trusted
    assert not np.shares_memory(_padded(img)[0], img)


def test_run_ordered_merges_in_chunk_order_on_two_threads():
    spans = parallel.spans(10_000, 97)
    seen = []
    parallel.run_ordered(lambda a, b: np.arange(a, b), lambda k, r: seen.append((k, int(r[0]))), spans, workers=2)
    assert seen == [(k, a) for k, (a, _) in enumerate(spans)]
