"""Batch reprocessing on Dask (issue 21): a 200-setup campaign's pairwise registrations with 1, 2 and 4
local workers; identical poses.json across worker counts, wall times side by side, and the scaling to 16
and 64 workers extrapolated from the measured per-task costs.

The finished project is a `process` run of the interior_200 scene (fewer points per setup than the
campaign benchmark, to keep the three reprocessing runs within minutes on a shared 2-core machine), with
manual priors at the truth perturbed by 10 mm / 0.1 deg per axis (stated sigma 30 mm / 0.3 deg): so every
setup is placed whatever the state of the prealignment (issue 23's open interior_200 regression), and
the reprocessing has a whole network to redo. The reprocessing itself starts every pair from the
project's adjusted poses (app/reprocess.py).

    PYTHONPATH=. .venv/bin/python bench/reprocess.py [--setups 200] [--points 15000] [--workers 1 2 4]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

GBIT = 1e9 / 8  # bytes per second of a 1 Gbit/s link


def _project(out: Path, setups: int, points: int, seed: int) -> tuple[Path, Path, float]:
    """The bag and the finished project (process with manual priors); reused when already there."""
    from tls_registration.app.offline import process_bag
    from tls_registration.core.transforms import boxplus
    from tls_registration.sim.bag import read_truth, write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    bag = out / f"interior_{setups}_{points}.mcap"
    proj = out / f"project_{setups}_{points}"
    t0 = time.perf_counter()
    if not bag.exists():
        scene = "interior_200" if setups == 200 else load_scene("scaled_interior", n_setups=setups)
        write_campaign_bag(simulate_campaign(scene, seed=seed, points_per_scan=points), bag)
    if not (proj / "poses.json").exists():
        rng = np.random.default_rng(seed)
        truth = read_truth(bag)
        pri = out / f"priors_{setups}.json"
        entries = []
        for i, T in sorted(truth.items()):
            d = np.r_[rng.normal(0, 0.010, 3), np.radians(rng.normal(0, 0.1, 3))] if i else np.zeros(6)
            entries.append(
                {
                    "index": int(i),
                    "T_project_scan": boxplus(T, d).tolist(),
                    "sigma_xyz_m": [0.03] * 3,
                    "sigma_rpy_deg": [0.3] * 3,
                }
            )
        pri.write_text(json.dumps({"scans": entries}))
        process_bag(bag, proj, params_file=REPO / "config" / "small_interior.yaml", priors_file=pri, progress=False)
    return bag, proj, time.perf_counter() - t0


def _confident_wrong(poses: dict, truth: dict) -> tuple[int, float, float]:
    """(confidently wrong scans, RMS mm, max mm): error relative to the datum scan > 5 sigma of its stated
    covariance and > 5 mm / 0.05 deg; the errors are datum-free (relative to the first placed scan)."""
    from tls_registration.core.evaluation import relative_errors
    from tls_registration.core.scan import PLACED
    from tls_registration.core.transforms import delta, inv

    scans = [s for s in poses["scans"] if s["T_project_scan"] is not None and s["status"] in PLACED]
    est = {s["index"]: s["T_project_scan"] for s in scans}
    errs = relative_errors(est, truth)
    ref = min(est)
    n_wrong = 0
    for s in scans:
        i = s["index"]
        if i == ref or s["covariance"] is None:
            continue
        # the truth carried into the estimate's frame by the reference scan: the error in project axes,
        # the axes of the stated covariance (the reference is the datum)
        E = delta(est[ref] @ inv(truth[ref]) @ truth[i], est[i])
        C = np.asarray(s["covariance"])
        try:
            m2 = float(E @ np.linalg.solve(C + np.eye(6) * 1e-18, E))
        except np.linalg.LinAlgError:
            m2 = np.inf
        t_mm, r_deg = errs[i][0] * 1e3, errs[i][1]
        if m2 > 25.0 * 6 and (t_mm > 5.0 or r_deg > 0.05):
            n_wrong += 1
    t = np.array([e[0] * 1e3 for e in errs.values()])
    return n_wrong, float(np.sqrt(np.mean(t**2))), float(t.max())


def _sizes(params: dict, bag: Path, project: Path) -> dict:
    """Pickled sizes of a scan message, a reduced scan and a reference model (what moves over the network)."""
    from tls_registration.app import reprocess as R

    p = R.load_project(project, bag)
    stamps = {int(s["index"]): int(s["stamp_ns"]) for s in p.scans}
    msg_b, red_b, ref_b = [], [], []
    for index, msg, stamp, frame in R.scan_messages(p.bag, stamps, {1, 2, 3}):
        red = R.ingest_scan(params, index, msg, stamp, frame)
        msg_b.append(len(pickle.dumps(msg, protocol=5)))
        red_b.append(len(pickle.dumps(red, protocol=5)))
        ref_b.append(len(pickle.dumps(R.build_reference(params, red), protocol=5)))
    return {"message": float(np.mean(msg_b)), "reduced": float(np.mean(red_b)), "reference": float(np.mean(ref_b))}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--setups", type=int, default=200)
    ap.add_argument("--points", type=int, default=15_000)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="/tmp/tls_bench_reprocess")
    ap.add_argument("--reuse", action="store_true", help="take the runs already in --out (their reprocess.json)")
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from tls_registration.app.reprocess import ReprocessResult, reprocess
    from tls_registration.io.params import load_params
    from tls_registration.io.results import read_poses
    from tls_registration.sim.bag import read_truth

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    params_file = REPO / "config" / "small_interior.yaml"
    bag, project, t_project = _project(out, a.setups, a.points, a.seed)
    truth = read_truth(bag)
    prev = read_poses(project / "poses.json")
    runs = []
    load = os.getloadavg()[0]
    reused = []
    for n in a.workers:
        d = out / f"w{n}"
        if a.reuse and (d / "reprocess.json").exists():
            reused.append(n)
        else:
            reprocess(project, d, params_file=params_file, workers=n)
        r = json.loads((d / "reprocess.json").read_text())
        r = ReprocessResult(r["summary"], r["tasks"])
        wall = r.summary["seconds"]
        runs.append((n, d, wall, r))
        print(f"workers {n}: {wall:.1f} s (load average {os.getloadavg()[0]:.1f})", file=sys.stderr, flush=True)
    ref_bytes = (runs[0][1] / "poses.json").read_bytes()
    identical = all((d / "poses.json").read_bytes() == ref_bytes for _, d, _, _ in runs)
    identical_regs = all(
        (d / "registrations.json").read_bytes() == (runs[0][1] / "registrations.json").read_bytes()
        for _, d, _, _ in runs
    )
    res = read_poses(runs[0][1] / "poses.json")
    wrong, rms, mx = _confident_wrong(res, truth)
    wrong0, rms0, mx0 = _confident_wrong(prev, truth)
    s0 = runs[0][3].summary
    t = runs[0][3].tasks
    pair_cpu = np.array(list(t["pair_cpu_s"].values()))
    ingest_cpu, ref_cpu = float(np.sum(t["ingest_cpu_s"])), float(np.sum(t["reference_cpu_s"]))
    work = ingest_cpu + ref_cpu + float(pair_cpu.sum())
    sizes = _sizes(load_params(params_file), bag, project)
    n_scans, n_pairs = len(t["ingest_cpu_s"]), len(pair_cpu)

    print(
        f"Campaign: interior_{a.setups} (scene `interior_200`), {a.points} points per setup, seed {a.seed}; "
        f"the finished project: `process` with manual priors (truth + 10 mm / 0.1 deg, sigma 30 mm / 0.3 deg; "
        f"see the script's docstring), {t_project:.0f} s to build (0 when reused). Reprocessing: "
        f"`tls-registration reprocess PROJECT --workers N --params config/small_interior.yaml`, the pairs of the "
        f"project's registrations.json, every pair from the project's adjusted poses (start sigma 50 mm / 0.5 deg).\n"
    )
    print(
        "| workers | wall [s] (reprocess, the bag read incl.) | of which cluster start [s] | "
        "speed-up (wall less start) | pairs | accepted | "
        "scans placed | poses.json identical to 1 worker |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for n, d, wall, r in runs:
        same = (d / "poses.json").read_bytes() == ref_bytes
        s = r.summary
        w1 = runs[0][2] - runs[0][3].summary["startup_s"]
        print(
            f"| {n} | {wall:.1f} | {s['startup_s']:.1f} | {w1 / (wall - s['startup_s']):.2f} | {s['pairs']} | "
            f"{s['accepted']} | "
            f"{s['registered']}/{s['scans']} | {'yes' if same else 'NO'} |"
        )
    if reused:
        print(f"\n(The runs with {reused} workers were taken from {out}, made by the same code: `--reuse`.)")
    if not reused:
        print(
            f"\nLoad average {load:.1f} at the first run, {os.getloadavg()[0]:.1f} after the last "
            f"({os.cpu_count()} cores): the wall times follow the other jobs on the machine; the CPU times below "
            "follow the work."
        )
    print(
        f"\nposes.json byte-identical across worker counts: **{'yes' if identical else 'NO'}**; "
        f"registrations.json: **{'yes' if identical_regs else 'NO'}**.\n"
    )
    print(
        f"Against the truth (datum-free): reprocessed RMS {rms:.2f} mm, max {mx:.2f} mm, confidently wrong "
        f"(> 5 sigma of the stated covariance and > 5 mm / 0.05 deg) **{wrong}**; the project before: RMS "
        f"{rms0:.2f} mm, max {mx0:.2f} mm, confidently wrong {wrong0}.\n"
    )
    # the extrapolation: the tasks spread over N workers, the rest stays serial
    files_s = max(0.0, s0["seconds"] - s0["startup_s"] - s0["tasks_s"] - s0["adjust_s"])
    serial = t["read_and_send_s"] + s0["adjust_s"] + files_s
    moved = n_scans * sizes["message"]  # each scan sent once
    # a pair needs a's model and b's reduced scan on its worker: with N workers and no locality
    # (worst case) a fraction (N-1)/N of them come from another worker
    per_pair = sizes["reference"] + sizes["reduced"]
    crit = float(pair_cpu.max()) + max(t["ingest_cpu_s"]) + max(t["reference_cpu_s"])
    print(
        f"Measured per task (1-worker run, CPU s): ingest {ingest_cpu / n_scans:.3f} x {n_scans}, reference model "
        f"{ref_cpu / max(1, len(t['reference_cpu_s'])):.3f} x {len(t['reference_cpu_s'])}, pair "
        f"{pair_cpu.mean():.3f} (median {np.median(pair_cpu):.3f}, max {pair_cpu.max():.2f}) x {n_pairs}: "
        f"{work:.0f} CPU s of tasks. Serial (client): reading the bag and sending the scans "
        f"{t['read_and_send_s']:.1f} s, the block adjustment {s0['adjust_s']:.1f} s, result files "
        f"{files_s:.1f} s (the cluster's start and the workers' first import, {s0['startup_s']:.1f} s, not counted). "
        f"Moved over the network: each scan "
        f"once ({sizes['message'] / 1e6:.2f} MB pickled message), per pair at most a reference model "
        f"({sizes['reference'] / 1e6:.2f} MB) and a reduced scan ({sizes['reduced'] / 1e6:.2f} MB), the "
        f"results back (small).\n"
    )
    print("| workers | tasks [s] = work / N | serial [s] | network at 1 Gbit/s [s] | total [s] | speed-up |")
    print("|---|---|---|---|---|---|")
    t1 = None
    for n in (1, 2, 4, 16, 64):
        par = max(work / n, crit)
        # the client's link carries the scans once; the pair transfers between workers share a switch
        net = moved / GBIT + n_pairs * per_pair * (n - 1) / n / GBIT / max(1, min(n, 8))
        tot = par + serial + net
        t1 = t1 or tot
        print(f"| {n} | {par:.1f} | {serial:.1f} | {net:.1f} | {tot:.1f} | {t1 / tot:.1f} |")
    print(
        "\nThe extrapolation assumes one worker per core with the measured task costs, the pair transfers "
        "spread over up to 8 parallel links of a switch (the client's link alone carries the scans once), "
        f"and no task shorter than the critical path (ingest + reference + the longest pair, {crit:.1f} s). "
        "What stays serial is the client's bag read and the one block adjustment: at 64 workers they "
        "dominate; the bag read is the client's decode of every PointCloud2 and its scatter, and was measured on "
        "this loaded machine (a multiple of its cost on a quiet one). The measured speed-ups on this 2-core machine "
        "shared with other jobs follow the free cores and the other jobs' load during each run as much as the "
        "worker count."
    )


if __name__ == "__main__":
    main()
