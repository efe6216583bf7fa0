"""Our ICP side by side with small_gicp (VGICP, GICP) and Open3D point-to-plane ICP (issue 5).

Same pairs, same starts, same machine, one run. Needs a benchmark-only environment with small_gicp and
open3d (not project dependencies):

    python3 -m venv /tmp/benchenv && /tmp/benchenv/bin/pip install open3d-cpu small_gicp numpy scipy pyyaml \
        rosbags mcap mcap-ros2-support filterpy kiss-icp tqdm matplotlib pytest && \
        /tmp/benchenv/bin/pip install --no-deps -e .
    /tmp/benchenv/bin/python bench/bench_icp_compare.py [--rays 450000] [--pairs 2-3 4-5] [--repeat 3]

Pairs of the simulated two_rooms campaign (seed 7), start 3 deg / 300 mm off the truth, 5 cm voxels
(the others: 1 m maximum correspondence distance, as the start needs),
2 threads. Time = everything from the raw points of both scans (reduction, target model, alignment);
best of --repeat. Errors against the simulator's truth.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from tls_registration.core import icp
from tls_registration.core.transforms import boxplus, delta, inv
from tls_registration.core.voxels import reduce
from tls_registration.sim.campaign import simulate_campaign


def ours(A, B, T0, v):
    cfg = icp.ICPConfig.preset("small_interior")
    ref = icp.ReferenceModel.build(A, config=cfg)
    r = icp.register_voxels(reduce(B, v, viewpoint=np.zeros(3)), ref, T0, cfg)
    return r.T


def small_gicp_align(kind):
    def run(A, B, T0, v):
        import small_gicp
        r = small_gicp.align(A, B, T0, registration_type=kind, voxel_resolution=2 * v, downsampling_resolution=v,
                             max_correspondence_distance=1.0, num_threads=2)
        return np.asarray(r.T_target_source)
    return run


def open3d_p2plane(A, B, T0, v):
    import open3d as o3d
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    pa = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(A)).voxel_down_sample(v)
    pb = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(B)).voxel_down_sample(v)
    pa.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * v, max_nn=20))
    r = o3d.pipelines.registration.registration_icp(
        pb, pa, 1.0, T0, o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=60))
    return np.asarray(r.transformation)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--rays", type=int, default=450_000)
    ap.add_argument("--pairs", nargs="*", default=["2-3", "4-5", "5-6"])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    camp = simulate_campaign("two_rooms", seed=7, points_per_scan=a.rays)
    methods = {"ours (robust point-to-plane on voxel planes)": ours,
               "small_gicp VGICP": small_gicp_align("VGICP"), "small_gicp GICP": small_gicp_align("GICP"),
               "Open3D point-to-plane ICP": open3d_p2plane}
    rows = []
    for pair in a.pairs:
        i, j = (int(x) for x in pair.split("-"))
        A, B = camp.scans[i].points, camp.scans[j].points
        T = inv(camp.truth[i]) @ camp.truth[j]
        rng = np.random.default_rng(i * 100 + j)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        T0 = boxplus(T, np.r_[0.3 * u, 0.0, 0.0, np.radians(3.0)])
        for name, fn in methods.items():
            best, T_est = np.inf, None
            for _ in range(a.repeat):
                t = time.perf_counter()
                T_est = fn(A, B, T0, 0.05)
                best = min(best, time.perf_counter() - t)
            d = delta(T_est, T)
            rows.append((f"{i}->{j}", len(A), len(B), name, best, 1000 * np.linalg.norm(d[:3]),
                         np.degrees(np.linalg.norm(d[3:]))))
    print("| pair | points A / B | method | time [s] | translation error [mm] | rotation error [deg] |")
    print("|---|---|---|---|---|---|")
    for p, na, nb, name, t, et, er in rows:
        print(f"| {p} | {na:,} / {nb:,} | {name} | {t:.3f} | {et:.3f} | {er:.4f} |")


if __name__ == "__main__":
    main()
