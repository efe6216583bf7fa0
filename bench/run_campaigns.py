"""Benchmark suite: fixed simulated campaigns through `tls-registration process`, against ground truth.

    .venv/bin/python bench/run_campaigns.py [--quick] [--only NAME ...] [--out out/bench] [--markdown FILE]

For every campaign (scene, seed and points per scan fixed): simulate the bag, run the offline command in
a fresh process (peak memory = that process's VmHWM), evaluate the poses against the truth (datum-free,
relative to the first scan) and print one markdown table row: scans, registered, RMS / max translation
and rotation error, per-scan latency (ingest + prior + ICP + adjustment) median / max, peak memory.
The scaled campaigns (50 and 200 setups) also give the per-scan cost at the 10th and the last scan (means over
10 scans).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "config"
BENCH = Path(__file__).resolve().parent  # bench/_memory.py for the child process

#: name, scene, seed, points per scan, params preset
CAMPAIGNS = [
    ("two_rooms", "two_rooms", 7, 100_000, "small_interior"),
    ("two_rooms_1M", "two_rooms", 7, 1_000_000, "small_interior"),  # latency of 1 M-point scans (issue 5)
    ("small_interior", "small_interior", 3, 100_000, "small_interior"),
    ("large_hall", "large_hall", 3, 300_000, "large_interior"),
    ("corridor", "corridor", 3, 200_000, "small_interior"),
    ("courtyard", "courtyard", 3, 150_000, "urban_outdoor"),
    ("sparse_outdoor", "sparse_outdoor", 3, 150_000, "urban_outdoor"),
    ("targets", "targets", 3, 100_000, "small_interior"),
    ("loop_block", "loop_block", 3, 100_000, "urban_outdoor"),
    ("interior_50", "interior_50", 1, 60_000, "small_interior"),
    ("interior_200", "interior_200", 1, 40_000, "small_interior"),
]

_RUN = """
import json, sys
from _memory import peak_rss_bytes
from tls_registration.app.offline import process_bag


s = process_bag(sys.argv[1], sys.argv[2], params_file=sys.argv[3], progress=False)
s["peak_rss_mb"] = peak_rss_bytes() / 2**20
print(json.dumps(s))
"""


def run_child(script: str, args: list, what: str) -> dict:
    """``python -c script args...`` in a fresh process (its own peak RSS; bench/ on its path for _memory.py):
    the JSON object its last line of output holds; a failure raises with the tail of its stderr."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(BENCH), os.environ.get("PYTHONPATH")])))
    p = subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"{what} failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def run_one(name, scene, seed, pps, preset, out: Path) -> dict:
    from tls_registration.core.evaluation import evaluate
    from tls_registration.io.results import read_poses
    from tls_registration.sim.bag import read_truth, write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign

    bag = out / f"{name}.mcap"
    t0 = time.perf_counter()
    camp = simulate_campaign(scene, seed=seed, points_per_scan=pps)
    write_campaign_bag(camp, bag)
    t_sim = time.perf_counter() - t0
    res_dir = out / name
    s = run_child(_RUN, [bag, res_dir, CONFIG / f"{preset}.yaml"], f"{name}: process")
    rows, summ = evaluate(read_poses(res_dir / "poses.json")["scans"], read_truth(bag))
    tim = json.loads((res_dir / "timing.json").read_text())["scans"]
    tot = [t["total_s"] for t in tim]
    growth = None
    if len(tim) >= 50:
        # mean over the 10 scans around k (scans k-5 .. k+4): each window holds one full network snapshot
        # (outputs.snapshot_every = 10; the map and all poses go out only then), so the whole-scan cost
        # is not flattered or penalised by where the snapshots fall
        def cost(k):  # ICP + adjustment, the parts that grow with the network
            w = tim[max(0, k - 5) : k + 5]
            return sum(t["icp_s"] + t["adjust_s"] for t in w) / len(w)

        def cpu(k, part=("icp_cpu_s", "adjust_cpu_s")):  # the same in CPU time (not the machine's load)
            w = tim[max(0, k - 5) : k + 5]
            return sum(sum(t.get(p, 0.0) for p in part) for t in w) / len(w)

        growth = {
            "cost_10_s": cost(10),
            "cost_last_s": cost(len(tim) - 5),
            "cpu_10_s": cpu(10),
            "cpu_last_s": cpu(len(tim) - 5),
            "adjust_cpu_10_s": cpu(10, ("adjust_cpu_s",)),
            "adjust_cpu_last_s": cpu(len(tim) - 5, ("adjust_cpu_s",)),
            "scan_cpu_10_s": cpu(10, ("scan_cpu_s",)),
            "scan_cpu_last_s": cpu(len(tim) - 5, ("scan_cpu_s",)),
        }
    pairs = pair_errors(res_dir / "registrations.json", read_truth(bag))
    return {
        "name": name,
        "scene": scene,
        "seed": seed,
        "points_per_scan": pps,
        "preset": preset,
        "pairs": pairs,
        "scans": summ["scans"],
        "registered": summ["registered"],
        "rms_t_mm": summ["rms_translation_mm"],
        "max_t_mm": summ["max_translation_mm"],
        "rms_r_deg": summ["rms_rotation_deg"],
        "max_r_deg": summ["max_rotation_deg"],
        "lat_median_s": sorted(tot)[len(tot) // 2],
        "lat_max_s": max(tot),
        "peak_rss_mb": s["peak_rss_mb"],
        "sim_s": t_sim,
        "process_s": s["seconds"],
        "growth": growth,
        "failed": [(r.id, r.status) for r in rows if r.status == "failed"],
    }


def pair_errors(reg_file: Path, truth: dict) -> dict:
    """Errors of the pairwise registrations against the truth, T_a_b vs inv(T_a) T_b (the issue's
    "pairwise accuracy"), for the accepted and the flagged ones separately (a flagged registration is in
    the network with a stated weakness: for those, the largest error along an axis in units of its own
    stated sigma on that axis, of the registration's 6x6 covariance, is given too)."""
    import numpy as np

    from tls_registration.core.scan import scan_index
    from tls_registration.core.transforms import delta, inv

    out = {}
    try:
        regs = json.loads(reg_file.read_text())["registrations"]
    except (OSError, KeyError, ValueError):
        return out
    T = {int(k): np.asarray(v, float) for k, v in truth.items()}
    for status in ("accepted", "flagged"):
        dt, dr, z = [], [], []
        for r in regs:
            if r.get("status") != status:
                continue
            a, b = scan_index(r["a"]), scan_index(r["b"])
            if a not in T or b not in T:
                continue
            e = delta(inv(T[a]) @ T[b], np.asarray(r["T_a_b"], float))
            dt.append(1000 * np.linalg.norm(e[:3]))
            dr.append(np.degrees(np.linalg.norm(e[3:])))
            sd = np.sqrt(np.maximum(np.diag(np.asarray(r["covariance"], float)), 1e-30))
            z.append(float(np.max(np.abs(e) / sd)))
        if dt:
            out[status] = {
                "n": len(dt),
                "rms_t_mm": float(np.sqrt(np.mean(np.square(dt)))),
                "max_t_mm": float(max(dt)),
                "rms_r_deg": float(np.sqrt(np.mean(np.square(dr)))),
                "max_z": float(max(z)),
            }
    return out


def fmt(v, f):
    return "-" if v is None else format(v, f)


def table(results: list[dict]) -> str:
    lines = [
        "| campaign | preset | pts/scan | scans | registered | RMS dt [mm] | max dt [mm] | RMS drot [deg] | "
        "max drot [deg] | latency median / max [s] | peak RSS [MB] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['name']} | {r['preset']} | {r['points_per_scan']:,} | {r['scans']} | {r['registered']} | "
            f"{fmt(r['rms_t_mm'], '.2f')} | {fmt(r['max_t_mm'], '.2f')} | {fmt(r['rms_r_deg'], '.4f')} | "
            f"{fmt(r['max_r_deg'], '.4f')} | {r['lat_median_s']:.2f} / {r['lat_max_s']:.2f} | "
            f"{r['peak_rss_mb']:.0f} |"
        )
    lines += [
        "",
        "Pairwise registrations against the truth (T_a_b vs inv(T_a) T_b; accepted, and flagged = in the "
        "network with a stated weakness, e.g. a weakly determined direction; max |error| / sigma = the "
        "largest error on one of the 6 axes in units of the registration's own stated sigma there):",
        "",
        "| campaign | accepted | RMS dt [mm] | max dt [mm] | RMS drot [deg] | flagged | RMS dt [mm] | max dt [mm] | "
        "RMS drot [deg] | max abs(error) / sigma |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        A, F = r.get("pairs", {}).get("accepted"), r.get("pairs", {}).get("flagged")

        def cells(X, z=False):
            if not X:
                return "0 | - | - | -" + (" | -" if z else "")
            c = f"{X['n']} | {X['rms_t_mm']:.2f} | {X['max_t_mm']:.2f} | {X['rms_r_deg']:.4f}"
            return c + (f" | {X['max_z']:.1f}" if z else "")

        lines.append(f"| {r['name']} | {cells(A)} | {cells(F, True)} |")
    g = [r for r in results if r["growth"]]
    if g:
        lines += [
            "",
            "Per-scan cost, each the mean over 10 scans (scans 5-14 = 'the 10th', the last 10 = 'the last'; each "
            "window holds one full network snapshot, outputs.snapshot_every = 10):",
            "",
            "| campaign | ICP + adjustment per scan at the 10th scan [s] | at the last scan [s] | ratio | "
            "the same in CPU time [s] | ratio | adjustment alone, CPU [s] | whole scan (ingest to outputs, "
            "incl. the map every 10th), "
            "CPU [s] | ratio |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in g:
            G = r["growth"]
            a, b = G["cost_10_s"], G["cost_last_s"]
            ca, cb = G.get("cpu_10_s") or float("nan"), G.get("cpu_last_s") or float("nan")
            lines.append(
                f"| {r['name']} | {a:.2f} | {b:.2f} | {b / a:.2f} | {ca:.2f} / {cb:.2f} | {cb / ca:.2f} | "
                f"{G.get('adjust_cpu_10_s', float('nan')):.3f} / {G.get('adjust_cpu_last_s', float('nan')):.3f} | "
                f"{G.get('scan_cpu_10_s', float('nan')):.2f} / {G.get('scan_cpu_last_s', float('nan')):.2f} | "
                f"{G.get('scan_cpu_last_s', float('nan')) / (G.get('scan_cpu_10_s') or float('nan')):.2f} |"
            )
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(REPO / "out" / "bench"))
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for c in CAMPAIGNS:
        if a.only and c[0] not in a.only:
            continue
        t = time.perf_counter()
        r = run_one(*c, out)
        results.append(r)
        print(
            f"{c[0]}: {r['registered']}/{r['scans']} registered, RMS {fmt(r['rms_t_mm'], '.2f')} mm / "
            f"{fmt(r['rms_r_deg'], '.4f')} deg, failed {r['failed']} ({time.perf_counter() - t:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    print(table(results))
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
