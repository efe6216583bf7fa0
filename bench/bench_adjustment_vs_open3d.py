"""Block adjustment against Open3D's pose-graph global_optimization on the same graph (issue 6).

Run in a benchmark-only environment that has open3d (it is not a project dependency):

    python3 -m venv /tmp/benchenv && /tmp/benchenv/bin/pip install open3d-cpu numpy scipy pyyaml rosbags mcap \
        mcap-ros2-support filterpy && /tmp/benchenv/bin/pip install --no-deps -e .
    /tmp/benchenv/bin/python bench/bench_adjustment_vs_open3d.py [--scans 1000 --regs 5000]

Same random geometric network as bench/bench_adjustment.py (registrations only, scan 0 fixed, chained
initial poses). Ours: Gauss-Newton to convergence *plus* partial redundancies of every observation
and stationing accuracy of every scan. Open3D: Levenberg-Marquardt, poses only. Prints times, the
speed ratio and the largest pose difference between the two solutions.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "test"))

from bench_adjustment import network  # noqa: E402

from tls_registration.core.adjustment import BlockAdjustment  # noqa: E402
from tls_registration.core.transforms import delta, inv  # noqa: E402


def chained(ba: BlockAdjustment, n: int) -> dict:
    """Initial poses by breadth-first chaining of the registrations from scan 0 (both solvers start here)."""
    adj = {}
    for o in ba.obs.values():
        if o.kind == "registration":
            adj.setdefault(o.i, []).append((o.j, o.T))
            adj.setdefault(o.j, []).append((o.i, inv(o.T)))
    P = {0: np.eye(4)}
    todo = [0]
    while todo:
        k = todo.pop(0)
        for m, T in adj.get(k, []):
            if m not in P:
                P[m] = P[k] @ T
                todo.append(m)
    return P


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scans", type=int, default=1000)
    ap.add_argument("--regs", type=int, default=5000)
    a = ap.parse_args(argv)
    import open3d as o3d

    rng = np.random.default_rng(3)
    ba_full, P_true, ne = network(a.scans, a.regs, rng)
    ba = BlockAdjustment()  # registrations only: what a pose graph can hold
    ba.set_datum("first", scan=0)  # the same datum as Open3D's reference node
    for o in ba_full.obs.values():
        if o.kind == "registration":
            ba.add_registration(o.i, o.j, o.T, o.cov)
    P0 = chained(ba, a.scans)
    t, c = time.perf_counter(), time.process_time()
    res = ba.solve({k: v.copy() for k, v in P0.items()}, snooping=False)
    t_ours, c_ours = time.perf_counter() - t, time.process_time() - c

    pg = o3d.pipelines.registration.PoseGraph()
    for k in range(a.scans):
        pg.nodes.append(o3d.pipelines.registration.PoseGraphNode(P0[k]))
    perm = [3, 4, 5, 0, 1, 2]  # ours (t, r) -> Open3D (r, t)
    for o in ba.obs.values():
        info = np.linalg.inv(o.cov)[np.ix_(perm, perm)]
        pg.edges.append(o3d.pipelines.registration.PoseGraphEdge(o.j, o.i, o.T, info, uncertain=False))
    opt = o3d.pipelines.registration.GlobalOptimizationOption(
        max_correspondence_distance=1.0, edge_prune_threshold=0.0, reference_node=0
    )
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    t, c = time.perf_counter(), time.process_time()
    o3d.pipelines.registration.global_optimization(
        pg,
        o3d.pipelines.registration.GlobalOptimizationLevenbergMarquardt(),
        o3d.pipelines.registration.GlobalOptimizationConvergenceCriteria(),
        opt,
    )
    t_o3d, c_o3d = time.perf_counter() - t, time.process_time() - c
    dt = max(np.linalg.norm(delta(np.asarray(pg.nodes[k].pose), res.poses[k])[:3]) for k in range(1, a.scans))
    dr = max(np.linalg.norm(delta(np.asarray(pg.nodes[k].pose), res.poses[k])[3:]) for k in range(1, a.scans))
    Tr = {k: inv(P_true[0]) @ P_true[k] for k in range(a.scans)}
    e_ours = max(np.linalg.norm(delta(Tr[k], res.poses[k])[:3]) for k in range(1, a.scans))
    e_o3d = max(np.linalg.norm(delta(Tr[k], np.asarray(pg.nodes[k].pose))[:3]) for k in range(1, a.scans))
    print(
        "| graph | ours: GN + partial redundancies + stationing accuracy [s] | Open3D LM, poses only [s] | "
        "speed-up | max pose difference ours vs Open3D |"
    )
    print("|---|---|---|---|---|")
    print(
        f"| {a.scans} scans / {ne} registrations | {t_ours:.2f} ({res.iterations} it) | {t_o3d:.2f} | "
        f"{t_o3d / t_ours:.1f}x | {1000 * dt:.3f} mm, {math.degrees(dr) * 3600:.2f} arcsec |"
    )
    print(
        f"\nCPU time (all threads): ours {c_ours:.2f} s, Open3D {c_o3d:.2f} s ({c_o3d / c_ours:.1f}x); "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(f"largest position error against the truth: ours {1000 * e_ours:.2f} mm, Open3D {1000 * e_o3d:.2f} mm")


if __name__ == "__main__":
    main()
