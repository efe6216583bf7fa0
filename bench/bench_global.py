"""Global search without a prior (core/global_search.py): fraction of overlapping pairs found and
time per pair, on consecutive scans of simulated campaigns.

A pair (i, i+1) counts as overlapping when at least ``MIN_SHARED`` of the new scan's 0.5 m voxels
(true poses) are also occupied by the previous scan.  Each pair is registered from NO prior
(identity start, unknown yaw, translation): ``global_then_icp``.  Found = accepted and within 1 cm /
0.05 deg of the truth; wrong = accepted but farther (the dangerous case).  Non-overlapping pairs must
be rejected.  Prints a markdown table.

    .venv/bin/python bench/bench_global.py [--campaigns two_rooms small_interior courtyard] [--pps N]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from tls_registration.core import global_search as gs
from tls_registration.core import icp, overlap
from tls_registration.core.transforms import delta, inv
from tls_registration.core.voxels import reduce
from tls_registration.sim.campaign import simulate_campaign

#: name, seed, points per scan, ICP preset
CAMPAIGNS = {
    "two_rooms": (7, 100_000, "small_interior"),
    "small_interior": (3, 100_000, "small_interior"),
    "courtyard": (3, 150_000, "urban_outdoor"),
    "large_hall": (3, 300_000, "large_interior"),
    "corridor": (3, 200_000, "small_interior"),
}
MIN_SHARED = 0.2
N_DISJOINT = 4


def run(name: str, pps: int | None = None) -> dict:
    seed, n, preset = CAMPAIGNS[name]
    c = simulate_campaign(name, seed=seed, points_per_scan=pps or n)
    cfg = icp.ICPConfig.preset(preset)
    v = cfg.voxel_size
    vox = [reduce(s.points, v, viewpoint=np.zeros(3)) for s in c.scans]
    keys = [overlap.scan_keys(x.centroids, T, 0.5, presample=0) for x, T in zip(vox, c.truth)]

    def shared_of(a, b):
        return len(np.intersect1d(keys[a], keys[b], assume_unique=True)) / max(len(keys[b]), 1)

    pairs = [(a, a + 1) for a in range(len(vox) - 1)]
    # plus up to N_DISJOINT pairs that share (almost) nothing (< 2 %, true poses): must be rejected
    far = [(a, b) for a in range(len(vox)) for b in range(a + 2, len(vox)) if shared_of(a, b) < 0.02]
    far.sort(key=lambda p: -np.linalg.norm(c.truth[p[0]][:3, 3] - c.truth[p[1]][:3, 3]))
    pairs += far[:N_DISJOINT]
    rows = []
    for a, b in pairs:
        shared = len(np.intersect1d(keys[a], keys[b], assume_unique=True)) / max(len(keys[b]), 1)
        model = icp.ReferenceModel.from_voxels(vox[a], config=cfg)
        T_true = inv(c.truth[a]) @ c.truth[b]
        t0 = time.perf_counter()
        t_s = time.perf_counter()
        hyps = gs.global_hypotheses(vox[b], model)
        t_search = time.perf_counter() - t_s
        res = gs.global_then_icp(vox[b], model, cfg)
        dt_total = time.perf_counter() - t0 - t_search
        d = delta(T_true, res.T)
        et, er = float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))
        ok = res.accepted and et < 0.01 and er < 0.05
        k = next(
            (
                i + 1
                for i, h in enumerate(hyps)
                if np.linalg.norm(delta(T_true, h.T)[:3]) < 0.5 and np.degrees(abs(delta(T_true, h.T)[5])) < 3.0
            ),
            None,
        )
        rows.append(
            dict(
                pair=(a, b),
                shared=shared,
                overlapping=shared >= MIN_SHARED,
                accepted=res.accepted,
                found=ok,
                wrong=res.accepted and not ok,
                et=et,
                er=er,
                time=dt_total,
                search=t_search,
                rank=k,
                voxels=len(vox[b]),
            )
        )
    return {"name": name, "voxel": v, "rows": rows}


def run_cross(n_pairs: int = 5) -> dict:
    """Scans of two different interior campaigns (two_rooms vs small_interior): nothing in common,
    every pair must be rejected."""
    cfg = icp.ICPConfig.preset("small_interior")
    A = simulate_campaign("two_rooms", seed=7, points_per_scan=100_000)
    B = simulate_campaign("small_interior", seed=3, points_per_scan=100_000)
    rows = []
    for i in range(n_pairs):
        va = reduce(A.scans[i].points, cfg.voxel_size, viewpoint=np.zeros(3))
        vb = reduce(B.scans[i + 1].points, cfg.voxel_size, viewpoint=np.zeros(3))
        model = icp.ReferenceModel.from_voxels(va, config=cfg)
        t0 = time.perf_counter()
        res = gs.global_then_icp(vb, model, cfg)
        rows.append(dict(pair=(i, i + 1), accepted=res.accepted, time=time.perf_counter() - t0))
    return {"rows": rows}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--campaigns", nargs="+", default=["two_rooms", "small_interior", "courtyard"])
    ap.add_argument("--pps", type=int, default=None)
    ap.add_argument("--pairs", action="store_true", help="also print every pair")
    a = ap.parse_args()
    print(f"cores: {len(os.sched_getaffinity(0))}")
    lines = [
        "| campaign | voxel [m] | voxels/scan | overlapping pairs | found (no prior) | wrong accepted | "
        "non-overlapping rejected | median / max time per pair [s] | search [s] | max err found [mm / deg] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    tot_o = tot_f = 0
    for name in a.campaigns:
        r = run(name, a.pps)
        R = r["rows"]
        ov = [x for x in R if x["overlapping"]]
        no = [x for x in R if not x["overlapping"]]
        fo = [x for x in ov if x["found"]]
        tot_o += len(ov)
        tot_f += len(fo)
        tm = [x["time"] for x in R]
        srch = [x["search"] for x in R]
        emax = (max(x["et"] for x in fo) * 1e3, max(x["er"] for x in fo)) if fo else (float("nan"),) * 2
        lines.append(
            f"| {name} | {r['voxel']:.2f} | {int(np.median([x['voxels'] for x in R]))} | {len(ov)} | "
            f"{len(fo)} ({len(fo) / max(len(ov), 1):.0%}) | {sum(x['wrong'] for x in R)} | "
            f"{sum(not x['accepted'] for x in no)} of {len(no)} | {np.median(tm):.2f} / {max(tm):.2f} | "
            f"{np.median(srch):.2f} | {emax[0]:.2f} / {emax[1]:.4f} |"
        )
        if a.pairs:
            for x in R:
                print(name, x)
    cr = run_cross()["rows"]
    lines.append(
        f"| two_rooms x small_interior (no overlap) | 0.05 | | 0 | | {sum(x['accepted'] for x in cr)} | "
        f"{sum(not x['accepted'] for x in cr)} of {len(cr)} | "
        f"{np.median([x['time'] for x in cr]):.2f} / {max(x['time'] for x in cr):.2f} | | |"
    )
    lines.append(f"\nall: {tot_f} of {tot_o} overlapping pairs found with no prior ({tot_f / max(tot_o, 1):.0%})")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
