"""When sensors lie, end to end (issue 23): whole campaigns from the sensors alone under random sensor profiles.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/campaign_profiles.py [--profiles 40]
        [--pps 20000] [--jobs 1] [--out out/campaign_profiles]

Profile ``k`` is ``sim.sensor_profiles.random_profile(k)`` (IMU rates 10-400 Hz with a change of rate
when set up, gaps, timestamp jitter, reordering, accelerometer bias up to 5 mg, gyro bias up to 0.05
deg/s, settle time, compass disturbed at random setups, GNSS off / standalone / RTK, barometer drift),
on one of three scenes in turn: ``corridor`` (the simulator's corridor with side rooms, indoor),
``courtyard`` (outdoor, open sky: GNSS where the profile has it) and ``symmetric_hall`` (a plain 30 x 20 x 5 m
hall, four walls, floor and ceiling: it repeats under a 180-degree turn; 9 setups on a 3 x 3 grid, each
turned by 0 or 180 deg at random).  Each campaign is simulated with point clouds (``--pps`` rays per
scan), written to a bag and run through the offline command (app/offline.py ``process_bag``, the scene's
params preset) with no manual priors: the prealignment filter's priors from the sensors are all the start
there is.

Per scan, against the truth moved onto the datum scan (the first registered scan, as the project frame is):
``placed`` = a pose (registered, or flagged with its reason: dead end, placed by prior, ...),
``registered`` = status registered or flagged with a pose from the block adjustment (not from the prior),
``CONFIDENTLY WRONG`` = error above 5 sigma of the scan's own stated covariance on one of the 6 axes AND above
5 mm / 0.05 deg; pose NEES/dof = e^T C^-1 e / dof over placed scans and their components with a variance (the datum
scan's position and heading have none; median per class).  Prints markdown
tables for docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from bench_ambiguity import plain_hall  # noqa: E402

from tls_registration.core.transforms import delta, from_xyz_rpy, make_T, rpy_of  # noqa: E402
from tls_registration.sim.scenes import Scene  # noqa: E402
from tls_registration.sim.scenes.model import SetupSpec  # noqa: E402
from tls_registration.sim.sensor_profiles import profile_class, random_profile  # noqa: E402

SCENES = ("corridor", "courtyard", "symmetric_hall")
PRESET = {"corridor": "small_interior", "courtyard": "urban_outdoor", "symmetric_hall": "large_interior"}
DEG = np.pi / 180.0


def symmetric_hall(seed: int) -> Scene:
    """A 30 x 20 x 5 m hall with nothing in it: symmetric under a 180-degree turn about its centre; 9
    setups on a 3 x 3 grid (10 m x 7 m apart, walked as a serpentine), each turned by 0 or 180 deg plus a
    little (``seed``)."""
    prims = plain_hall(30.0, 20.0, 5.0, t=0.25).primitives
    rng = np.random.default_rng([seed, 77])
    setups = []
    for i in range(9):
        row = i // 3
        col = i % 3 if row % 2 == 0 else 2 - i % 3
        yaw = 180.0 * rng.integers(0, 2) + rng.normal(0.0, 6.0)
        setups.append(SetupSpec(x=5.0 + 10.0 * col, y=3.0 + 7.0 * row, yaw_deg=float(yaw)))
    return Scene("symmetric_hall", prims, setups, description="plain hall, symmetric under a 180-degree turn")


def _truth_on_datum(truth: dict[int, np.ndarray], est: dict[int, np.ndarray], datum: int) -> dict[int, np.ndarray]:
    """The true poses moved as the datum defines the project frame: the datum scan's position and heading
    (its roll and pitch are measured - by the inclinometers, with their error - not defined: the
    project frame is levelled by gravity, as the truth's is)."""
    dpsi = rpy_of(est[datum])[2] - rpy_of(truth[datum])[2]
    R = from_xyz_rpy([0.0, 0.0, 0.0], [0.0, 0.0, dpsi])[:3, :3]
    A = make_T(R, est[datum][:3, 3] - R @ truth[datum][:3, 3])
    return {i: A @ T for i, T in truth.items()}


def evaluate_scans(scans: list[dict], truth: dict[int, np.ndarray]) -> list[dict]:
    """Per scan: placed, registered, error (mm, deg), max |e| / sigma, NEES/dof, confidently wrong."""
    est = {s["index"]: np.asarray(s["T_project_scan"]) for s in scans if s.get("T_project_scan") is not None}
    datum = next((s["index"] for s in scans if str(s.get("reason", "")).startswith("datum")), None)
    rows = []
    moved = _truth_on_datum(truth, est, datum) if datum is not None and datum in truth else None
    for s in scans:
        i = s["index"]
        placed = s["status"] in ("registered", "flagged") and i in est
        row = dict(index=i, status=s["status"], placed=placed, placed_by=s.get("placed_by"), wrong=False)
        row["registered"] = placed and s.get("placed_by") != "prior"
        if placed and moved is not None and i in moved:
            e = delta(moved[i], est[i])
            dt, dr = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            C = np.asarray(s["covariance"], float) if s.get("covariance") is not None else None
            row.update(err_mm=dt * 1e3, err_deg=dr / DEG)
            if C is not None and np.all(np.isfinite(C)):
                # the components the datum defines (the datum scan's position and heading) have no
                # variance and, by construction, no error: the tests run over the others
                m = np.diag(C) > 1e-18
                sig = np.sqrt(np.diag(C)[m])
                z = float(np.max(np.abs(e[m]) / sig)) if m.any() else 0.0
                try:
                    nees = float(e[m] @ np.linalg.solve(C[np.ix_(m, m)], e[m])) / max(int(m.sum()), 1)
                except np.linalg.LinAlgError:
                    nees = float("nan")
                row.update(z=z, nees=nees, wrong=bool(z > 5.0 and (dt > 0.005 or dr > 0.05 * DEG)))
        rows.append(row)
    return rows


def run_campaign(k: int, pps: int, out: Path, manual: tuple[float, float] | None = None) -> dict:
    """Simulate, process and evaluate campaign ``k``; returns its rows with the profile's class.
    ``manual`` = (sigma m, heading sigma deg): manual priors for every scan but the datum drawn from the truth with
    those errors and stated as such (roll / pitch 0.5 deg; bench/scanner_profiles.py ``draw_priors``),
    to tell whether the scene's geometry determines the scans at this ray count when the start is honest."""
    from tls_registration.app.offline import process_bag
    from tls_registration.io.results import read_poses
    from tls_registration.sim.bag import read_truth, write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign

    scene_name = SCENES[k % len(SCENES)]
    prof = random_profile(k)
    scene = symmetric_hall(100 + k) if scene_name == "symmetric_hall" else scene_name
    t0 = time.perf_counter()
    camp = simulate_campaign(scene, seed=100 + k, points_per_scan=pps, sensor_config=prof)
    bag = out / f"p{k:03d}_{scene_name}.mcap"
    write_campaign_bag(camp, bag)
    res_dir = out / f"p{k:03d}_{scene_name}"
    params = REPO / "config" / f"{PRESET[scene_name]}.yaml"
    priors = None
    if manual is not None:
        from scanner_profiles import draw_priors

        # every scan but the first (the datum: its sensors' prior is the project frame's origin, as the
        # truth's), so that the errors are against the frame the priors are given in
        drawn = draw_priors(camp.truth, 100 + k, manual[0], manual[1], 0.5)
        drawn["scans"] = drawn["scans"][1:]
        priors = out / f"p{k:03d}_{scene_name}.priors.json"
        priors.write_text(json.dumps(drawn))
    summary = process_bag(
        str(bag), str(res_dir), params_file=str(params), priors_file=priors and str(priors), progress=False
    )
    truth = {int(i): np.asarray(T) for i, T in read_truth(bag).items()}
    rows = evaluate_scans(read_poses(res_dir / "poses.json")["scans"], truth)
    bag.unlink(missing_ok=True)  # the bags are large; the results stay
    return dict(
        k=k,
        scene=scene_name,
        cls=profile_class(prof),
        rows=rows,
        seconds=time.perf_counter() - t0,
        ok=summary.get("ok"),
    )


def _median(v):
    v = [x for x in v if x is not None and np.isfinite(x)]
    return f"{np.median(v):.2f}" if v else "-"


def table(results: list[dict], key: str) -> str:
    groups = defaultdict(list)
    for r in results:
        groups[r[key]].extend(r["rows"])
    lines = [
        f"| {key} | campaigns | scans | placed | registered | CONFIDENTLY WRONG | pose NEES/dof median "
        "| max err [mm] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    n_camp = defaultdict(int)
    for r in results:
        n_camp[r[key]] += 1
    allrows = []
    for g in sorted(groups):
        rows = groups[g]
        allrows += rows
        lines.append(_line(g, n_camp[g], rows))
    lines.append(_line("**all**", len(results), allrows))
    return "\n".join(lines)


def _line(name, n_camp, rows) -> str:
    n = len(rows)
    placed = sum(r["placed"] for r in rows)
    reg = sum(r["registered"] for r in rows)
    wrong = sum(r["wrong"] for r in rows)
    errs = [r["err_mm"] for r in rows if "err_mm" in r]
    mx = f"{max(errs):.1f}" if errs else "-"
    return (
        f"| {name} | {n_camp} | {n} | {placed} ({100 * placed / max(n, 1):.0f} %) | "
        f"{reg} ({100 * reg / max(n, 1):.0f} %) | {wrong} | {_median([r.get('nees') for r in rows])} | {mx} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profiles", type=int, default=40)
    ap.add_argument("--only", type=int, nargs="+", help="run only these profiles k (default: 0..profiles-1)")
    ap.add_argument("--pps", type=int, default=20_000, help="rays per scan")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=str(REPO / "out" / "campaign_profiles"))
    ap.add_argument("--json", help="write the per-scan rows here")
    ap.add_argument(
        "--manual-priors",
        type=float,
        nargs=2,
        metavar=("SIGMA_M", "SIGMA_DEG"),
        help="manual priors for every scan drawn from the truth with these sigmas (position, heading), stated "
        "honestly: does the geometry determine the scans at this ray count? (default: the sensors alone)",
    )
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    t0 = time.perf_counter()
    ks = list(args.only) if args.only else list(range(args.profiles))
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            n = len(ks)
            results = list(ex.map(run_campaign, ks, [args.pps] * n, [out] * n, [args.manual_priors] * n))
    else:
        results = []
        for k in ks:
            results.append(run_campaign(k, args.pps, out, args.manual_priors))
            print(f"profile {k}: {results[-1]['scene']} {results[-1]['seconds']:.0f} s", file=sys.stderr, flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    start = (
        "from the sensors alone (no manual priors)"
        if args.manual_priors is None
        else f"with manual priors for every scan but the first (truth + N(0, {args.manual_priors[0]} m) per axis, "
        f"heading N(0, {args.manual_priors[1]} deg), roll / pitch N(0, 0.5 deg), stated as such)"
    )
    print(
        f"{len(ks)} random sensor profiles (`sim/sensor_profiles.py random_profile(k)`, "
        f"k = {', '.join(map(str, ks)) if args.only else f'0..{args.profiles - 1}'}) "
        f"over the scenes {', '.join(SCENES)} in turn, {args.pps:,} rays per scan, {start}, each scene's params "
        f"preset; {time.perf_counter() - t0:.0f} s. Errors against the truth moved onto the datum scan; "
        "confidently wrong = error > 5 sigma of the stated covariance on an axis and > 5 mm / 0.05 deg."
    )
    print("\nPer scene:\n")
    print(table(results, "scene"))
    print("\nPer profile class:\n")
    print(table(results, "cls"))
    wrong = [
        (r["k"], r["scene"], w["index"], round(w["err_mm"], 1), round(w["z"], 1))
        for r in results
        for w in r["rows"]
        if w["wrong"]
    ]
    if wrong:
        print(
            "\nConfidently wrong scans (profile, scene, scan, error mm, max |e|/sigma): " + "; ".join(map(str, wrong))
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
