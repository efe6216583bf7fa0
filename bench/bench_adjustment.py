"""Benchmark and figures of the block adjustment (core/adjustment/).

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_adjustment.py
        [--scans 100 1000 5000] [--regs-per-scan 5]

Prints: loop-closure figures (20-setup loop, 5 cm gap), and the timing of a full solve incl. all partial
redundancies and stationing accuracies for a random geometric network (scans on a 2-D site, each
registered to its nearest neighbours), plus the memory of the factor.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tracemalloc

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "test"))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from _memory import peak_rss_bytes  # noqa: E402  (bench/, the script's directory)

from tls_registration.core.adjustment import BlockAdjustment  # noqa: E402
from tls_registration.core.transforms import from_xyz_rpy, rpy_of  # noqa: E402


def network(n_scans, n_regs, rng):
    from test_adjustment import noisy_reg, random_cov

    side = math.sqrt(n_scans) * 12.0
    xy = rng.uniform(0, side, (n_scans, 2))
    P = {
        k: from_xyz_rpy(
            [xy[k, 0], xy[k, 1], rng.normal(0, 0.5)],
            [rng.normal(0, 0.02), rng.normal(0, 0.02), rng.uniform(-np.pi, np.pi)],
        )
        for k in range(n_scans)
    }
    tree = cKDTree(xy)
    kk = max(2, int(round(2 * n_regs / n_scans)) + 1)
    _, idx = tree.query(xy, kk + 1)
    edges = set()
    for i in range(n_scans):
        for j in idx[i, 1:]:
            edges.add((min(i, int(j)), max(i, int(j))))
    edges = sorted(edges)
    rng.shuffle(edges)
    edges = edges[:n_regs]
    ba = BlockAdjustment()
    for i, j in edges:
        C = random_cov(rng)
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C, rng), C)
    for k in range(0, n_scans, 5):
        r, p, _ = rpy_of(P[k])
        ba.add_inclination(k, r + rng.normal(0, math.radians(0.01)), p + rng.normal(0, math.radians(0.01)))
    return ba, P, len(edges)


def bench(n_scans, n_regs, seed=0):
    rng = np.random.default_rng(seed)
    ba, P, ne = network(n_scans, n_regs, rng)
    t = time.perf_counter()
    res = ba.solve({0: P[0]}, snooping=False)  # cold: chained initial poses
    t_cold = time.perf_counter() - t
    it_cold = res.iterations
    t = time.perf_counter()
    res = ba.solve(snooping=False)  # warm start (incremental use)
    t_warm = time.perf_counter() - t
    tracemalloc.start()
    ba.solve(snooping=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    red = res.redundancy
    print(
        f"{n_scans} scans / {ne} registrations: cold solve {t_cold:.2f} s ({it_cold} it), "
        f"warm solve {t_warm:.2f} s ({res.iterations} it) [GN {res.timing['gauss_newton_s']:.2f} s, quality "
        f"{res.timing['quality_s']:.2f} s], n={red['n']} u={red['u']} n-u={red['n_minus_u']} "
        f"sum r={red['sum_r']:.3f}, peak python memory {peak / 1e6:.0f} MB (tracemalloc of one solve), "
        f"process peak RSS so far {peak_rss_bytes() / 2**20:.0f} MB"
    )
    return t_warm


def loop():
    from test_adjustment import loop_figures

    f = loop_figures()
    res = f.pop("result")
    f.pop("errors_adj_mm")
    print("loop closure, 20 setups, chain with 1 mm / 0.005 deg noise + systematic heading drift (5 cm gap):")
    print(f"  gap at closure: chained {f['gap_chain_mm']:.1f} mm -> adjusted {f['gap_adjusted_mm']:.1f} mm")
    print(
        f"  position error vs truth: chained mean {f['chain_err_mean_mm']:.1f} / max {f['chain_err_max_mm']:.1f} mm"
        f" -> adjusted mean {f['adj_err_mean_mm']:.1f} / max {f['adj_err_max_mm']:.1f} mm"
        f" (largest stationing sigma {f['sigma_max_mm']:.1f} mm)"
    )
    g = res.global_test
    print(
        f"  global test: {g['value']:.1f} in [{g['lower']:.2f}, {g['upper']:.2f}] -> "
        f"{'pass' if g['passed'] else 'FAIL (the systematic drift is detected)'}"
    )


def cluster_vs_full(seed=400):
    from test_adjustment import C_REG, grid_network, noisy_reg

    from tls_registration.core.adjustment import cluster_adjustment

    rng = np.random.default_rng(seed)
    P, E = grid_network(6, 3, rng)
    ba = BlockAdjustment()
    for i, j in E:
        ba.add_registration(i, j, noisy_reg(P[i], P[j], C_REG, rng), C_REG, id=f"r{i}-{j}")
    for k in (0, 2, 15, 17):
        ba.add_gnss(k, P[k][:3, 3] + rng.normal(0, 0.003, 3), np.eye(3) * 0.003**2)
    for k in P:
        r, p, _ = rpy_of(P[k])
        ba.add_inclination(k, r + rng.normal(0, 1.7e-4), p + rng.normal(0, 1.7e-4))
    ba.set_datum("control")
    res = cluster_adjustment(ba, {"A": list(range(9)), "B": list(range(9, 18))})
    st = res.cluster["stress"]
    cl = np.mean([e["translation_mm_cluster"] for e in st.values()])
    fu = np.mean([e["translation_mm_full"] for e in st.values()])
    print(
        f"cluster mode (2 clusters of 9 scans, {len(st)} border registrations): mean border residual "
        f"{cl:.2f} mm (cluster) vs {fu:.2f} mm (full adjustment)"
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--scans", type=int, nargs="*", default=[100, 1000, 5000]
    )  # 5000: the memory of a large network (issue 6)
    ap.add_argument("--regs-per-scan", type=float, default=5.0)
    a = ap.parse_args()
    loop()
    cluster_vs_full()
    for n in a.scans:
        bench(n, int(n * a.regs_per_scan))
