"""Our ICP side by side with small_gicp (VGICP, GICP) and Open3D point-to-plane ICP (issue 5).

Same pairs, same starts, same machine, one run. Needs a benchmark-only environment with small_gicp and
open3d (not project dependencies):

    python3 -m venv /tmp/benchenv && /tmp/benchenv/bin/pip install open3d-cpu small_gicp numpy scipy pyyaml \
        rosbags mcap mcap-ros2-support filterpy kiss-icp tqdm matplotlib pytest && \
        /tmp/benchenv/bin/pip install --no-deps -e .
    /tmp/benchenv/bin/python bench/bench_icp_compare.py [--rays 450000] [--pairs 2-3 4-5] [--repeat 3]

Pairs of the simulated two_rooms campaign (seed 7), start 3 deg / 300 mm off the truth, 5 cm voxels
(downsampling of every method), 2 threads. Time = everything from the raw points of both scans
(reduction, target model, alignment); best of --repeat, wall clock and CPU (user + sys of all threads)
of that run. Errors against the simulator's truth.

Settings of the others - each as its documentation recommends for a start this far off, so that each
converges from it if it can:

* small_gicp (``small_gicp.align``, README / RegistrationSetting): the documented defaults pair a
  1.0 m VGICP voxel with 0.25 m downsampling; we keep that ratio, ``voxel_resolution = 4 x 5 cm``
  (a VGICP voxel of 2 x 5 cm is smaller than the start error: the source points fall into the
  wrong voxels and two of three pairs stayed 243 mm off).  ``max_correspondence_distance`` 1.0 m,
  ``max_iterations`` 20 and the convergence tolerances (0.1 deg, 1 mm per step) are the documented
  defaults (tighter tolerances, 1e-6 rad / 1e-5 m, changed no error by more than 0.01 mm: both
  converge in 2 to 12 iterations).  GICP: the same defaults (its 10 neighbours per covariance).
* Open3D (legacy ``registration_icp``, point-to-plane): coarse to fine as in Open3D's multi-scale
  ICP tutorial - correspondence distance 1.0 m (the start needs it), then 0.3 m, then 0.1 m
  (2 voxels), 30 iterations each (the default criteria) - with the Tukey robust kernel of its
  robust-kernel tutorial on the last stage (k = 1 cm, 5 x the 2 mm range noise).  Normals of the
  target: radius 3 voxels, at most 20 neighbours (its hybrid search).  One stage at 1 m alone left
  it 11 to 33 mm off.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from tls_registration.core import icp
from tls_registration.core.transforms import boxplus, delta, inv
from tls_registration.sim.campaign import simulate_campaign


def ours(A, B, T0, v):
    # = ReferenceModel.build(A) + register_voxels(reduce(B)), bit for bit, the two scans' work side by side
    return icp.register_pair(A, B, T0, icp.ICPConfig.preset("small_interior")).T


def small_gicp_align(kind):
    def run(A, B, T0, v):
        import small_gicp

        r = small_gicp.align(
            A,
            B,
            T0,
            registration_type=kind,
            voxel_resolution=4 * v,
            downsampling_resolution=v,
            max_correspondence_distance=1.0,
            num_threads=2,
        )
        return np.asarray(r.T_target_source)

    return run


def open3d_p2plane(A, B, T0, v):
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    pa = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(A)).voxel_down_sample(v)
    pb = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(B)).voxel_down_sample(v)
    pa.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * v, max_nn=20))
    T = T0
    stages = (1.0, 0.3, 2 * v)
    for k, d in enumerate(stages):
        est = (
            reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.01))
            if k == len(stages) - 1
            else reg.TransformationEstimationPointToPlane()
        )
        T = reg.registration_icp(pb, pa, d, T, est, reg.ICPConvergenceCriteria(max_iteration=30)).transformation
    return np.asarray(T)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--rays", type=int, default=450_000)
    ap.add_argument("--pairs", nargs="*", default=["2-3", "4-5", "5-6"])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    load0 = f"{os.getloadavg()[0]:.2f}"
    camp = simulate_campaign("two_rooms", seed=7, points_per_scan=a.rays)
    methods = {
        "ours (robust point-to-plane on voxel planes)": ours,
        "small_gicp VGICP": small_gicp_align("VGICP"),
        "small_gicp GICP": small_gicp_align("GICP"),
        "Open3D point-to-plane ICP": open3d_p2plane,
    }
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
            best, cpu, T_est = np.inf, np.nan, None
            for _ in range(a.repeat):
                t, c = time.perf_counter(), time.process_time()
                T_est = fn(A, B, T0, 0.05)
                wall = time.perf_counter() - t
                if wall < best:
                    best, cpu = wall, time.process_time() - c
            d = delta(T_est, T)
            rows.append(
                (
                    f"{i}->{j}",
                    len(A),
                    len(B),
                    name,
                    best,
                    cpu,
                    1000 * np.linalg.norm(d[:3]),
                    np.degrees(np.linalg.norm(d[3:])),
                )
            )
    print(f"load average at start {load0}, at end {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print("| pair | points A / B | method | time [s] | CPU [s] | translation error [mm] | rotation error [deg] |")
    print("|---|---|---|---|---|---|---|")
    for p, na, nb, name, t, c, et, er in rows:
        print(f"| {p} | {na:,} / {nb:,} | {name} | {t:.3f} | {c:.3f} | {et:.3f} | {er:.4f} |")


if __name__ == "__main__":
    main()
