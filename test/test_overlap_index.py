"""The footprint index of the overlap ranking (core/overlap.py FootprintIndex, issue 21): the candidates it
gives are those of the ranking over every registered scan, and those that share space in truth."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tls_registration.core import overlap
from tls_registration.core.transforms import apply, from_xyz_rpy


def _corridor(n: int, rng) -> tuple[dict, dict]:
    """Scans along a 2 m wide corridor with side rooms (scan frame points, true poses): 3 m apart, each
    seeing 6-12 m of corridor, so each overlaps a few neighbours; the walk goes out and comes back."""
    pts, poses = {}, {}
    for i in range(n):
        x = 3.0 * (i if i < n // 2 else n - 1 - i) + 0.7 * (i >= n // 2)
        reach = rng.uniform(6, 12)
        p = np.column_stack(
            [rng.uniform(-reach, reach, 4000), rng.choice([-1.0, 1.0], 4000), rng.uniform(0, 2.8, 4000)]
        )
        poses[i] = from_xyz_rpy([x, 0.0, 0.0], [0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        pts[i] = apply(np.linalg.inv(poses[i]), p + [x, 0.0, -1.5])
    return pts, poses


def test_the_index_gives_the_ranking_over_all_scans():
    rng = np.random.default_rng(4)
    pts, poses = _corridor(60, rng)
    keys = {i: overlap.scan_keys(pts[i], poses[i], 0.5, presample=0) for i in pts}
    ix = overlap.FootprintIndex()
    for i in range(50):
        ix.set(i, keys[i])
    for j in range(50, 60):
        for dil in (0, 2):
            k = overlap.dilate_keys(keys[j], dil)
            full = overlap.candidate_neighbours(
                k, {i: keys[i] for i in range(50)}, k=50, base_keys=keys[j], dilation=dil
            )
            near = ix.near(k)
            assert len(near) < 50  # it does not hand back every scan
            got = overlap.candidate_neighbours(k, {i: keys[i] for i in near}, k=50, base_keys=keys[j], dilation=dil)
            assert got == full and full  # the same scans, counts and fractions, in the same order
            # and those are the scans whose true footprint reaches the new scan's (the corridor's truth)
            x = poses[j][0, 3]
            assert {i for i, _, _ in full} <= {i for i in range(50) if abs(poses[i][0, 3] - x) < 2 * 12 + 1}


def test_a_moved_scan_leaves_its_old_tiles():
    rng = np.random.default_rng(5)
    pts, poses = _corridor(6, rng)
    ix = overlap.FootprintIndex()
    ix.set(0, overlap.scan_keys(pts[0], poses[0], 0.5, presample=0))
    far = poses[0].copy()
    far[0, 3] += 200.0
    ix.set(0, overlap.scan_keys(pts[0], far, 0.5, presample=0))
    assert ix.near(overlap.scan_keys(pts[0], poses[0], 0.5, presample=0)) == []
    assert ix.near(overlap.scan_keys(pts[0], far, 0.5, presample=0)) == [0]
    ix.remove(0)
    assert len(ix) == 0 and ix.near(overlap.scan_keys(pts[0], far, 0.5, presample=0)) == []


def test_the_stage_ranks_through_the_index_as_over_all_references():
    """RegistrationStage._ranked_neighbours (through the index) against the brute-force ranking over all of
    its references, with a prior's dilation."""
    from tls_registration.core.registration import RegistrationStage

    rng = np.random.default_rng(6)
    pts, poses = _corridor(40, rng)
    st = RegistrationStage({}, 0.05)
    for i in range(40):
        st.voxels[i], st.centroids[i] = SimpleNamespace(centroids=pts[i]), pts[i]  # what the ranking reads
        st.models[i] = object()  # the ICP model is not used by the ranking
        st.set_pose(i, poses[i])
    cov = np.diag([0.3**2] * 3 + [np.radians(0.5) ** 2] * 3)
    for j in (5, 20, 33):
        k0 = overlap.scan_keys(pts[j], poses[j], st.overlap_voxel, presample=0)
        nd = overlap.dilation_cells(pts[j], cov, st.overlap_voxel)
        assert nd > 0
        brute = overlap.candidate_neighbours(
            overlap.dilate_keys(k0, nd),
            {i: r.keys_project for i, r in st.refs.items()},
            k=len(st.refs),
            base_keys=k0,
            dilation=nd,
        )
        vc = st.voxels[j]
        assert st._ranked_neighbours(vc, poses[j], cov) == brute
        assert {i: c for i, c, _ in brute}[j] == brute[0][1]  # the scan itself (a reference here): all shared
        assert len(brute) < len(st.refs)
