"""Simulator speed: N setups of M rays each (default 10 x 1 M) of a scene, on this machine.

    .venv/bin/python bench/bench_simulator.py [--scene two_rooms] [--setups 10] [--rays 1000000]

Prints a markdown table: scene, setups, rays per scan, returned points, wall time, CPU time.
"""

from __future__ import annotations

import argparse
import os
import time


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="*", default=["two_rooms", "large_hall", "courtyard"])
    ap.add_argument("--setups", type=int, default=10)
    ap.add_argument("--rays", type=int, default=1_000_000)
    a = ap.parse_args(argv)
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    print("| scene | setups | rays per scan | points returned | wall [s] | CPU [s] |")
    print("|---|---|---|---|---|---|")
    for name in a.scenes:
        scene = load_scene(name)
        scene.setups = scene.setups[: a.setups]
        t0, c0 = time.perf_counter(), os.times()
        camp = simulate_campaign(scene, seed=1, points_per_scan=a.rays)
        wall = time.perf_counter() - t0
        c1 = os.times()
        cpu = (c1.user - c0.user) + (c1.system - c0.system)
        n = sum(len(s) for s in camp.scans)
        print(f"| {name} | {len(camp.scans)} | {a.rays:,} | {n:,} | {wall:.1f} | {cpu:.1f} |", flush=True)


if __name__ == "__main__":
    main()
