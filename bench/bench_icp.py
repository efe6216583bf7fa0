"""Benchmark of core/icp/: a pair of ~300k-point scans at 5 cm voxels, start 3 deg / 300 mm off.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_icp.py [--pairs N] [--own]

Uses the team simulator (tls_registration.sim, scene two_rooms) when it imports, and the box room
of test/test_icp.py with --own (or if the simulator is missing).  Prints per pair: time of the
target model build, of the registration, errors against the truth and the result's own sigmas.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from tls_registration.core import transforms as tf  # noqa: E402
from tls_registration.core.icp import ICPConfig, ReferenceModel, register  # noqa: E402


def start_offset(T, dt_m, drot_deg, rng):
    u = rng.normal(size=3)
    a = rng.normal(size=3)
    return tf.boxplus(T, np.r_[u / np.linalg.norm(u) * dt_m, a / np.linalg.norm(a) * np.radians(drot_deg)])


def pairs_sim(n_points, n_pairs):
    from tls_registration.sim.campaign import simulate_campaign

    c = simulate_campaign("two_rooms", seed=0, points_per_scan=n_points)
    best = sorted(range(1, len(c.scans)), key=lambda i: -min(len(c.scans[i]), len(c.scans[i - 1])))
    for i in sorted(best[:n_pairs]):
        yield (
            f"sim two_rooms {i - 1}->{i}",
            c.scans[i - 1].points,
            c.scans[i].points,
            tf.inv(c.truth[i - 1]) @ c.truth[i],
        )


def pairs_own(n_points, n_pairs):
    from test_icp import pose, room_scene, scan

    sc = room_scene("a")
    poses = [
        pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2),
        pose(4.0, 2.8, 1.4, 75.0, -0.2, 0.4),
        pose(1.5, 3.8, 1.6, -30.0, 0.1, 0.2),
        pose(5.0, 1.5, 1.5, 160.0, -0.3, -0.1),
    ]
    for i in range(1, min(n_pairs, len(poses) - 1) + 1):
        A = scan(sc, poses[i - 1], n_points, seed=2 * i)
        B = scan(sc, poses[i], n_points, seed=2 * i + 1)
        yield f"box room {i - 1}->{i}", A, B, tf.inv(poses[i - 1]) @ poses[i]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=300_000)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--own", action="store_true", help="use the test's box room instead of the simulator")
    ap.add_argument("--dt", type=float, default=0.3, help="start offset, m")
    ap.add_argument("--drot", type=float, default=3.0, help="start offset, deg")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    gen = pairs_own
    if not a.own:
        try:
            import tls_registration.sim.campaign  # noqa: F401

            gen = pairs_sim
        except ImportError:
            print("simulator not available, using the box room")
    cfg = ICPConfig()
    rng = np.random.default_rng(0)
    print(f"voxel {cfg.voxel_size} m, start offset {a.dt * 1e3:.0f} mm / {a.drot:.1f} deg, best of {a.repeat}")
    for name, A, B, T_true in gen(a.points, a.pairs):
        T0 = start_offset(T_true, a.dt, a.drot, rng)
        tb, tr = [], []
        for _ in range(a.repeat):
            t = time.perf_counter()
            ref = ReferenceModel.build(A, config=cfg)
            tb.append(time.perf_counter() - t)
            t = time.perf_counter()
            res = register(B, ref, T0, cfg)
            tr.append(time.perf_counter() - t)
        d = tf.delta(T_true, res.T)
        s = res.sigmas
        print(
            f"{name}: {len(A)} / {len(B)} points | build {min(tb):.3f} s, register {min(tr):.3f} s, "
            f"total {min(tb) + min(tr):.3f} s | error {np.linalg.norm(d[:3]) * 1e3:.3f} mm, "
            f"{np.degrees(np.linalg.norm(d[3:])):.5f} deg | sigma t {np.linalg.norm(s[:3]) * 1e3:.3f} mm, "
            f"r {np.degrees(np.linalg.norm(s[3:])):.5f} deg | {res.status}, {res.iterations} it, "
            f"rms {res.rms_m * 1e3:.2f} mm, overlap {res.overlap_fraction:.0%}"
            + ("" if not res.reasons else " | " + "; ".join(res.reasons))
        )


if __name__ == "__main__":
    main()
