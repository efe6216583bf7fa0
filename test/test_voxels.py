import numpy as np
import pytest

from tls_registration.core.voxels import (
    PRESETS,
    VoxelSizes,
    auto_voxel_size,
    pack_keys,
    preset_voxel_size,
    reduce,
    unpack_keys,
    voxel_keys,
)


def test_presets_table2():
    assert VoxelSizes.small_interior == 0.05 and VoxelSizes.large_interior == 0.10
    assert VoxelSizes.urban_outdoor == 0.25 and VoxelSizes.outer_urban == 0.50
    assert preset_voxel_size("urban_outdoor") == 0.25 and set(PRESETS) >= {"small_interior", "outer_urban"}
    with pytest.raises(ValueError):
        preset_voxel_size("moon")


def test_auto_voxel_size():
    rng = np.random.default_rng(0)
    for r, v in ((3.0, 0.05), (15.0, 0.10), (60.0, 0.25), (300.0, 0.50)):
        a = rng.uniform(0, 2 * np.pi, 5000)
        d = r * rng.uniform(0.5, 1.0, 5000)
        p = np.stack([d * np.cos(a), d * np.sin(a), rng.uniform(-1, 2, 5000)], axis=1)
        assert auto_voxel_size(p) == v


def test_keys_roundtrip_negative():
    idx = np.array([[-5, 0, 7], [1000, -1000, 3], [-(2**20), 2**20 - 1, 0]])
    assert np.array_equal(unpack_keys(pack_keys(idx)), idx)
    k = voxel_keys(np.array([[0.01, 0.01, 0.01], [0.02, 0.03, 0.04], [-0.01, 0.0, 0.0]]), 0.05)
    assert len(k) == 2


def test_reduce_centroid_count_normal():
    rng = np.random.default_rng(1)
    n = 20000
    p = np.c_[rng.uniform(0, 1, n), rng.uniform(0, 1, n), np.zeros(n)]
    p[:, 2] = 100.0 + 0.2 * p[:, 0] + rng.normal(0, 0.001, n)  # tilted plane, far from origin
    vc = reduce(p, 0.1, viewpoint=np.array([0.5, 0.5, 200.0]))
    assert vc.counts.sum() == n
    # centroids equal the mean of each voxel's points
    k = pack_keys(np.floor(p / 0.1).astype(np.int64))
    i = np.searchsorted(vc.keys, k[0])
    assert np.allclose(vc.centroids[i], p[k == k[0]].mean(axis=0), atol=1e-9)
    good = vc.counts >= 10
    n_true = np.array([-0.2, 0.0, 1.0]) / np.hypot(0.2, 1.0)
    assert np.all(vc.normals[good] @ n_true > 0)  # oriented to the viewpoint
    assert np.mean(vc.normals[good] @ n_true > 0.99) > 0.95  # and correct (slivers cut by a voxel face aside)
    assert np.median(vc.planarity[good]) < 0.01
    # an isotropic blob is not planar
    blob = reduce(rng.normal(0.5, 0.01, (500, 3)), 10.0)
    assert blob.planarity[0] > 0.2


def test_reduce_1M_against_a_direct_computation():
    """1 M points over many chunks (the chunked, two-thread sums): every voxel's count and centroid
    equal a direct group-by on the packed keys (speed is a benchmark: bench/bench_ingest.py)."""
    rng = np.random.default_rng(2)
    p = rng.uniform(-10, 10, (1_000_000, 3))
    p[:, 2] = 0.3 * p[:, 0] + rng.normal(0, 0.002, len(p))
    vc = reduce(p, 0.05)
    k = pack_keys(np.floor(p / 0.05).astype(np.int64))
    keys, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    assert np.array_equal(vc.keys, keys) and np.array_equal(vc.counts, cnt)
    sums = np.stack([np.bincount(inv, weights=p[:, j], minlength=len(keys)) for j in range(3)], axis=1)
    assert np.allclose(vc.centroids, sums / cnt[:, None], rtol=0, atol=1e-9)


def test_reduce_and_coarsen_in_two_halves_equal_the_pass_by_pass_path():
    """reduce (and coarsen) split into two halves on the two threads give the same numbers, bit for bit,
    as the pass-by-pass path (parallel.serial()), also for float32 points and a keep mask; a NaN point
    still raises."""
    from tls_registration.core import parallel

    rng = np.random.default_rng(3)
    p = rng.uniform(-4, 4, (200_000, 3))
    p[:, 2] = np.where(p[:, 0] > 1, 0.2 * p[:, 1], 0.01 * rng.normal(size=len(p)))
    keep = rng.random(len(p)) < 0.6
    fields = ("keys", "centroids", "counts", "covariances", "eigenvalues", "normals", "planarity")
    for pts, k in ((p, None), (p.astype(np.float32), None), (p + [500.0, -30.0, 2.0], keep)):
        a = reduce(pts, 0.05, viewpoint=np.zeros(3), keep=k)
        with parallel.serial():
            b = reduce(pts, 0.05, viewpoint=np.zeros(3), keep=k)
        assert all(np.array_equal(getattr(a, f), getattr(b, f)) for f in fields)
        for f in (2, 3):
            ca = a.coarsen(f)
            with parallel.serial():
                cb = b.coarsen(f)
            assert len(ca) < len(a)
            assert all(np.array_equal(getattr(ca, x), getattr(cb, x)) for x in fields)
            assert all(np.array_equal(u, w) for u, w in zip(ca.cell_columns(), cb.cell_columns()))
    q = p.copy()
    q[777, 0] = np.nan
    with pytest.raises(ValueError):
        reduce(q, 0.05)


def test_parent_rows_are_the_rows_of_the_parent_cells():
    """VoxelCloud.parent_rows(f): every voxel's row in coarsen(f) as the merge found it - the row of the
    key of cell floor(i / f) there - for powers of two (merged level by level), other factors and a
    merge in two halves on the two threads (the upper half's rows offset by the lower's parents)."""
    from tls_registration.core import parallel

    rng = np.random.default_rng(5)
    p = rng.uniform(-6, 6, (120_000, 3))
    for threads in (True, False):
        vc = reduce(p, 0.05, viewpoint=np.zeros(3))
        for f in (1, 2, 3, 4, 6, 8):
            if threads:
                rows = vc.parent_rows(f)
            else:
                with parallel.serial():
                    rows = vc.parent_rows(f)
            vp = vc.coarsen(f)
            want = np.searchsorted(vp.keys, pack_keys(np.floor_divide(unpack_keys(vc.keys), f)))
            assert np.array_equal(rows, want)
            assert np.array_equal(vp.keys[rows], pack_keys(np.floor_divide(unpack_keys(vc.keys), f)))
        vc.drop_coarser()
        assert "_up" not in vc.__dict__
    assert len(reduce(p[:0], 0.05).parent_rows(4)) == 0


# ---- core/overlap.py -------------------------------------------------------------------------


def test_candidate_neighbours_ranking_and_dilation():
    from tls_registration.core import transforms as tf
    from tls_registration.core.overlap import candidate_neighbours, dilate_keys, scan_keys

    rng = np.random.default_rng(4)

    def cloud(cx):  # a 4 m x 4 m x 3 m box of points around (cx, 0)
        return np.c_[rng.uniform(cx - 2, cx + 2, 20000), rng.uniform(-2, 2, 20000), rng.uniform(0, 3, 20000)]

    reg = {
        0: scan_keys(cloud(0.0), np.eye(4)),
        1: scan_keys(cloud(3.0), np.eye(4)),
        2: scan_keys(cloud(30.0), np.eye(4)),
    }
    new_pts = cloud(0.0)  # in its own frame; it stands at x = 1.0
    T = tf.make_T(np.eye(3), [1.0, 0, 0])
    ranked = candidate_neighbours(scan_keys(new_pts, T), reg, k=5)
    assert [r[0] for r in ranked] == [0, 1] and 0 < ranked[1][2] < ranked[0][2] <= 1.0
    # a prior with a 1 m position sigma dilates the key set; the far scan 2 stays out
    T_bad = tf.make_T(np.eye(3), [4.5, 0, 0])
    k_tight = scan_keys(new_pts, T_bad)
    k_wide = scan_keys(new_pts, T_bad, prior_cov=np.diag([1.0] * 3 + [1e-6] * 3))
    assert len(k_wide) > len(k_tight)
    assert {r[0] for r in candidate_neighbours(k_wide, reg)} == {0, 1}
    assert len(dilate_keys(np.array(k_tight[:1]), 1)) == 27
    # a set works as input too
    assert candidate_neighbours(set(reg[0].tolist()), reg, k=1)[0][0] == 0


def test_voxel_eig_skips_voxels_of_fewer_than_three_points_and_the_rebuild_matches():
    """Voxels of 1 or 2 points get (0, 0, trace) and a placeholder normal without an eigen-solve; the
    others exactly _sym3_eig_min's values; the reduced-scan message rebuilds the same cloud."""
    from tls_registration.core.voxels import reduce, voxel_eig
    from tls_registration.core.voxels.moments import sym3_eig_min as _sym3_eig_min
    from tls_registration.io import messages as M
    from tls_registration.io import reduced

    rng = np.random.default_rng(5)
    wall = np.c_[rng.uniform(0, 4, 20000), np.full(20000, 3.0) + rng.normal(0, 0.002, 20000), rng.uniform(0, 3, 20000)]
    sparse = rng.uniform(-20, 20, (300, 3))  # far apart: mostly single points
    vc = reduce(np.vstack([wall, sparse]), 0.05, viewpoint=np.zeros(3))
    small = vc.counts < 3
    assert small.sum() > 100 and (~small).sum() > 1000
    ev_ref, n_ref = _sym3_eig_min(vc.covariances)
    big = ~small
    assert np.array_equal(vc.eigenvalues[big], ev_ref[big])
    assert np.array_equal(np.abs(vc.normals[big]), np.abs(n_ref[big]))  # up to the viewpoint flip
    tr = np.trace(vc.covariances[small], axis1=1, axis2=2)
    assert np.allclose(vc.eigenvalues[small], np.c_[np.zeros((small.sum(), 2)), tr])
    assert np.allclose(ev_ref[small].sum(axis=1), tr)  # rank <= 1: the trace is the one eigenvalue
    assert not vc.planar(min_count=1)[small].any()
    e, n = voxel_eig(vc.covariances[big], vc.counts[big])
    assert np.array_equal(e, ev_ref[big])
    msg = M.deserialize(M.serialize(reduced.to_msg(1, "scan_0000", vc), M.POINTCLOUD2), M.POINTCLOUD2)
    back = reduced.from_msg(msg, 0.05)
    assert np.array_equal(back.keys, vc.keys) and np.array_equal(back.counts, vc.counts)
    assert np.array_equal(back.planar(4, 0.04), vc.planar(4, 0.04))
