"""The incremental merged map (core/merged_map.py) against a rebuild from scratch."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tls_registration.core.merged_map import MergedMap
from tls_registration.core.transforms import apply, boxplus, from_xyz_rpy
from tls_registration.core.voxels import reduce

V = 0.1


def _state(poses: dict, failed=()):
    return SimpleNamespace(
        scans=[
            SimpleNamespace(index=i, T=T, status="failed" if i in failed else "registered")
            for i, T in sorted(poses.items())
        ]
    )


def _scans(n, rng):
    pts = {i: rng.uniform(-8, 8, (3000, 3)) * [1, 1, 0.2] for i in range(n)}
    poses = {i: from_xyz_rpy([3.0 * i, 0.5 * i, 0.0], [0.0, 0.0, 0.4 * i]) for i in range(n)}
    return pts, poses


def _same(a: MergedMap, b: MergedMap):
    assert np.array_equal(a.keys, b.keys)
    assert np.array_equal(a.counts, b.counts)
    assert np.allclose(a.centroids, b.centroids, atol=1e-9)


def test_incremental_map_equals_a_rebuilt_one():
    rng = np.random.default_rng(1)
    pts, poses = _scans(12, rng)
    m = MergedMap(V, move_fraction=0.1)
    shown = {}
    for i in range(12):
        shown[i] = poses[i]
        if i == 6:  # the adjustment moves scans 2..5 well beyond a tenth of a voxel
            for k in range(2, 6):
                shown[k] = boxplus(shown[k], np.r_[0.05, -0.03, 0.02, 0.0, 0.0, 0.004])
        failed = {3} if i >= 8 else set()  # scan 3 loses its registrations: it leaves the map
        st = _state(shown, failed)
        m.update(st, pts)
        # the new scan is in the map in the very update that registered it
        assert m.scans == sorted(k for k in shown if k not in failed)
        _same(m, MergedMap.rebuilt(st, pts, V))
        if i == 6:
            assert m.last_update == {"added": 1, "removed": 0, "replaced": 4}
    # the rebuild is the old merged map: every registered scan's points re-reduced at the map voxel
    st = _state(shown, {3})
    ref = reduce(np.concatenate([apply(shown[k], pts[k]) for k in sorted(shown) if k != 3]), V)
    assert np.array_equal(m.counts, ref.counts)
    assert np.allclose(m.centroids, ref.centroids, atol=1e-9)


def test_small_moves_leave_points_placed_within_the_tolerance():
    rng = np.random.default_rng(2)
    pts, poses = _scans(5, rng)
    m = MergedMap(V, move_fraction=0.1)
    m.update(_state(poses), pts)
    # a creep of 0.3 mm per adjustment: nothing re-placed until the sum passes 10 mm at some point
    shown = dict(poses)
    replaced_at = None
    for step in range(1, 60):
        shown = {k: boxplus(T, np.r_[3e-4, 0, 0, 0, 0, 0]) for k, T in shown.items()}
        m.update(_state(shown), pts)
        for k in shown:
            d = np.linalg.norm(apply(shown[k], pts[k]) - apply(m.placed_pose(k), pts[k]), axis=1).max()
            assert d <= 0.1 * V + 1e-12
        if m.last_update["replaced"] and replaced_at is None:
            replaced_at = step
    assert replaced_at == 34  # 34 x 0.3 mm = 10.2 mm > 10 mm
    _same(m, MergedMap.rebuilt(_state({k: m.placed_pose(k) for k in shown}), pts, V))


def test_without_kept_contributions_the_map_is_the_same_bit_for_bit():
    """keep_contributions=False (offline, the per-scan file cache): a scan's contribution recomputed from its
    points to take it out gives exactly the map that keeps them."""
    rng = np.random.default_rng(3)
    pts, poses = _scans(10, rng)
    kept, lean = MergedMap(V, 0.1), MergedMap(V, 0.1, keep_contributions=False)
    shown = {}
    for i in range(10):
        shown[i] = poses[i]
        if i in (4, 7):  # the adjustment moves the earlier scans beyond the tolerance
            shown = {k: boxplus(T, np.r_[0.04, -0.02, 0.01, 0.0, 0.0, 0.003]) for k, T in shown.items()}
        st = _state(shown, {2} if i >= 6 else set())
        kept.update(st, pts)
        lean.update(st, pts)
        assert np.array_equal(kept.keys, lean.keys) and np.array_equal(kept.counts, lean.counts)
        assert np.array_equal(kept.sums, lean.sums)
        if i in (4, 7):
            assert lean.last_update["replaced"] == len(lean.scans) - 1  # every earlier scan out and in again
    assert kept.scans == lean.scans and 2 not in lean.scans
    _same(lean, MergedMap.rebuilt(_state({k: lean.placed_pose(k) for k in lean.scans}), pts, V))
