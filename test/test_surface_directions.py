"""What a scan's surfaces can give a registration (core/surface_directions.py): a scan of one plane and a scan
with too few planes fail at ingest with their reason; a room, two planes and undulating ground do not."""

from __future__ import annotations

import re

import numpy as np
from test_icp import pose, room_scene, scan

from tls_registration.core.ingest import ScanIngest
from tls_registration.core.scan import Scan, ScanStatus
from tls_registration.core.surface_directions import normal_spread, one_plane_reason
from tls_registration.core.voxels import reduce

T_ROOM = pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2)


def _room(n_rays: int = 60_000) -> np.ndarray:
    return scan(room_scene("a"), T_ROOM, n_rays, noise_m=0.002, ppm=0.0, seed=3)


def _ingest(pts: np.ndarray, params: dict | None = None):
    return ScanIngest(params or {}).process(Scan(index=1, stamp_ns=1, points=pts, frame_id="scanner"))


def _grid(xs, ys, f, noise=0.002, seed=0):
    rng = np.random.default_rng(seed)
    X, Y = np.meshgrid(xs, ys)
    Z = f(X, Y) + rng.normal(0, noise, X.shape)
    return np.c_[X.ravel(), Y.ravel(), Z.ravel()]


def test_a_room_passes_and_its_floor_alone_fails_as_one_plane():
    room = _room()
    res = _ingest(room)
    assert res.ok, res.scan.reason
    # the same rays with every point put on the floor plane 1.5 m below the scanner (the corpus' plane_only)
    flat = np.c_[room[:, 0], room[:, 1], np.full(len(room), -1.5)]
    res = _ingest(flat)
    assert res.scan.status == ScanStatus.FAILED and res.reduced is None
    assert re.match(r"one plane only: 0 of its \d+ surface voxels face away from the plane normal to", res.scan.reason)
    assert "(0.00, 0.00, 1.00)" in res.scan.reason
    assert "rotation about its normal cannot be registered" in res.scan.reason
    # the test can be turned off
    assert _ingest(flat, {"min_off_plane": 0}).ok


def test_normal_spread_counts_the_directions_of_the_surfaces():
    xs = np.arange(-6, 6, 0.02)
    floor = _grid(xs, xs, lambda x, y: -1.5 + 0 * x)
    v = 0.2
    ns = normal_spread(reduce(floor, v, viewpoint=np.zeros(3)))
    assert ns.n_planar > 1000 and ns.eigenvalues[1] < 1e-4 and ns.spread_deg < 0.5
    # a floor and one wall (guide Figure 8, the folded sheet): two directions, one translation left open;
    # not one plane (the ICP's weak-direction test speaks for the open one)
    zs = np.arange(-1.5, 1.5, 0.02)
    Y, Z = np.meshgrid(xs, zs)
    wall = np.c_[np.full(Y.size, 3.0), Y.ravel(), Z.ravel()]
    vc = reduce(np.r_[floor, wall], v, viewpoint=np.zeros(3))
    ns = normal_spread(vc)
    assert ns.eigenvalues[0] < 1e-4 < 0.05 < ns.eigenvalues[1] and ns.n_off > 100
    assert one_plane_reason(vc, 10) is None
    # ground undulating by a few degrees (the slope of a field, RMS ~4 deg) is not one plane either
    ground = _grid(xs, xs, lambda x, y: -1.5 + 0.3 * np.sin(x / 3.0) * np.cos(y / 4.0))
    vc = reduce(ground, v, viewpoint=np.zeros(3))
    assert normal_spread(vc).spread_deg > 2.5 and one_plane_reason(vc, 10) is None
    assert one_plane_reason(reduce(floor, v, viewpoint=np.zeros(3)), 10) is not None


def test_a_floor_with_target_stands_is_registered_on_its_targets():
    """The simulator's targets scene (flat ground, target stands): one plane for the ICP, registered on its
    targets (core/targets.py), so its scans are not refused for their surfaces."""
    import tempfile

    from tls_registration.app.offline import process_bag
    from tls_registration.sim.bag import write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign

    with tempfile.TemporaryDirectory() as d:
        camp = simulate_campaign("targets", seed=5, points_per_scan=30_000).first(3)
        bag = f"{d}/t.mcap"
        write_campaign_bag(camp, bag)
        summary = process_bag(bag, f"{d}/out", progress=False)
        scans = __import__("json").loads(open(f"{d}/out/poses.json").read())["scans"]
    assert len(scans) == 3 and not any("one plane only" in s["reason"] for s in scans), scans
    assert summary["registered"] >= 2


def test_a_scan_in_millimetres_has_too_few_surfaces_and_says_units():
    room = _room(30_000)
    res = _ingest(room * 1000.0)
    assert res.scan.status == ScanStatus.FAILED
    why = res.scan.reason
    m = re.match(r"too few surfaces to register: (\d+) of (\d+) voxels", why)
    assert m and int(m[1]) < 100 < int(m[2]), why
    assert "icp.min_correspondences 100" in why and "check the units (millimetres read as metres?)" in why
    assert " km" in why  # its median range, in kilometres
    # the same rays in metres register as usual
    assert _ingest(room).ok
