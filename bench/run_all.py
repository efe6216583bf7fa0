"""Run every benchmark and write docs/BENCHMARKS.md with each command and what it printed.

    make bench            # = .venv/bin/python bench/run_all.py [--only NAME ...]

Each benchmark runs as its own process (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); its stdout (markdown
tables) goes into the file under the command that produced it, with the date and the machine's load.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BENCHES = [
    ("campaigns", "Registration of simulated campaigns against ground truth (issue 3)", ["bench/run_campaigns.py"]),
    ("simulator", "Simulator speed: 10 setups x 1 M rays (issue 3)", ["bench/bench_simulator.py"]),
    ("icp", "Pairwise ICP: ~300k-point pairs, start 300 mm / 3 deg off (issue 5)", ["bench/bench_icp.py"]),
    ("adjustment", "Block adjustment: loop closure and scale (issue 6)", ["bench/bench_adjustment.py"]),
    (
        "georeference",
        "Georeferencing: control points in EPSG:25832 as the datum of the block adjustment (issue 19)",
        ["bench/bench_georeference.py"],
    ),
    (
        "prealignment",
        "Prealignment accuracy and covariance honesty, NEES (issue 4)",
        ["bench/prealignment_nees.py", "--campaigns", "4", "--setups", "40"],
    ),
    (
        "campaign_profiles",
        "When sensors lie, end to end: whole campaigns from the sensors alone under random sensor profiles (issue 23)",
        ["bench/campaign_profiles.py", "--profiles", "40", "--pps", "50000", "--json", "out/campaign_profiles.json"],
    ),
    (
        "prealignment_profiles",
        "Honest priors under 48 random sensor profiles: relative-prior NEES and 5-sigma misses (issue 23)",
        ["bench/prealignment_profiles.py", "--profiles", "48"],
    ),
    (
        "filters",
        "Ingest filter precision / recall on simulated scans (issue 7)",
        ["bench/filter_quality.py", "--source", "sim"],
    ),
    (
        "filters_suite",
        "Ingest filter precision / recall on 7 simulated campaigns, held out from the choice of parameters (issue 7)",
        ["bench/filter_quality.py", "--suite"],
    ),
    ("ingest", "Ingest of a 20 M-point scan, file and topic (issue 7)", ["bench/bench_ingest.py"]),
    ("global", "Global fallback: overlapping pairs found with no prior (issue 5)", ["bench/bench_global.py"]),
    (
        "adjustment_nees",
        "Honest uncertainty on simulated campaigns: NEES of registrations and adjusted poses (issue 6)",
        [
            "bench/adjustment_nees.py",
            "--campaigns",
            "two_rooms",
            "small_interior",
            "courtyard",
            "corridor",
            "--seeds",
            "1",
            "2",
            "--pps",
            "80000",
        ],
    ),
    (
        "adjustment_nees_inflation",
        "Honest uncertainty, ICP covariance_model=inflation, the former default (issues 5, 6)",
        [
            "bench/adjustment_nees.py",
            "--campaigns",
            "two_rooms",
            "small_interior",
            "courtyard",
            "corridor",
            "--seeds",
            "1",
            "2",
            "--pps",
            "80000",
            "--icp",
            "covariance_model=inflation",
        ],
    ),
    (
        "icp_robustness",
        "ICP robustness: priors 0.5 m / 5 deg off, and deliberately wrong cases (issue 5)",
        ["bench/icp_robustness.py", "--seeds", "0", "1", "--starts", "1"],
    ),
    (
        "ambiguity",
        "No confidently wrong pose in a symmetric hall: the global search's ambiguity test and the prior's gate "
        "(issue 23)",
        ["bench/bench_ambiguity.py", "--pairs", "10"],
    ),
    (
        "realdata",
        "Real scans (shared/realdata) at the default configuration, small_gicp and kiss-icp side by side (issue 18)",
        ["bench/realdata.py", "--seeds", "3"],
    ),
    (
        "long_campaign",
        "A 1000-setup campaign through process: peak memory and per-scan cost along it (issue 21)",
        # about an hour of CPU; --setups N for a cut of the same walk
        ["bench/long_campaign.py", "--setups", "1000", "--json", "out/long_campaign.json"],
    ),
    (
        "adjustment_growth",
        "The block adjustment's cost per scan along a long campaign: the network's growth replayed, local "
        "adjustments between full ones (issue 21)",
        # 20-40 min at nice 19 (the full adjustment after every scan of 1000 is most of it); needs the session
        # of a long_campaign run (--session) for the recorded network
        ["bench/adjustment_growth.py", "--setups", "550", "--synthetic", "1000", "--growth", "0", "0.02"],
    ),
    (
        "reprocess",
        "Batch reprocessing on Dask: a 200-setup campaign with 1, 2 and 4 local workers, scaling to 16 and 64 "
        "(issue 21)",
        # --reuse: the runs already in /tmp/tls_bench_reprocess (delete it after a change to the code)
        ["bench/reprocess.py", "--setups", "200", "--points", "15000", "--workers", "1", "2", "4", "--reuse"],
    ),
    (
        "scanner_profiles",
        "Scanner profiles: random profiles x 3 scenes from priors 0.25 m / 4 deg at scene_preset auto, and the noise "
        "estimate (issue 18)",
        # --reuse: results of campaigns already run with this very code (git tree of tls_registration/ and config/)
        # are taken from out/scanner_profiles; --time-limit: on a loaded machine the section covers what was run;
        # --scene-preset auto: each scene's params file with the voxel chosen from the first scan (the default
        # configuration's voxel; `--scene-preset config` runs the files' named Table 2 presets)
        [
            "bench/scanner_profiles.py",
            "--profiles",
            "10",
            "--jobs",
            "2",
            "--scene-preset",
            "auto",
            "--reuse",
            "--json",
            "out/scanner_profiles/auto.json",
            "--time-limit",
            "2100",
        ],
    ),
]
#: these need small_gicp / open3d, which are not project dependencies: run with --compare-python
#: pointing at a benchmark-only environment (see each script's docstring)
COMPARE = [
    (
        "icp_compare",
        "ICP side by side with small_gicp and Open3D, same pairs and starts (issue 5)",
        ["bench/bench_icp_compare.py"],
    ),
    (
        "adjustment_vs_open3d",
        "Block adjustment vs Open3D pose-graph optimisation, same graph (issue 6)",
        ["bench/bench_adjustment_vs_open3d.py"],
    ),
]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--out", default=str(REPO / "docs" / "BENCHMARKS.md"))
    ap.add_argument("--compare-python", help="python of an environment with small_gicp and open3d")
    a = ap.parse_args(argv)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = Path(a.out)
    sections = {}
    if out.exists():  # keep the sections of benchmarks not re-run now
        cur, buf = None, []
        for line in out.read_text().splitlines():
            if line.startswith("## ") and "<!-- bench:" in line:
                if cur:
                    sections[cur] = "\n".join(buf)
                cur, buf = line.split("<!-- bench:")[1].split("-->")[0].strip(), [line]
            elif cur:
                buf.append(line)
        if cur:
            sections[cur] = "\n".join(buf)
    todo = [(k, t, c, sys.executable) for k, t, c in BENCHES]
    if a.compare_python:
        todo += [(k, t, c, a.compare_python) for k, t, c in COMPARE]
    for key, title, cmd, py in todo:
        if a.only and key not in a.only:
            continue
        print(f"running {key}: {' '.join(cmd)}", file=sys.stderr, flush=True)
        load = os.getloadavg()[0]
        t0 = datetime.datetime.now(datetime.UTC)
        p = subprocess.run([py, *cmd], cwd=REPO, env=env, capture_output=True, text=True)
        dt = (datetime.datetime.now(datetime.UTC) - t0).total_seconds()
        body = p.stdout.strip() or "(no output)"
        if p.returncode != 0:
            body += f"\n\n(exit code {p.returncode})\n```\n{p.stderr[-2000:]}\n```"
        sections[key] = (
            f"## {title} <!-- bench: {key} -->\n\n"
            f"Command: `{'.venv/bin/python' if py == sys.executable else py} {' '.join(cmd)}` - run "
            f"{t0:%Y-%m-%d %H:%M} UTC, "
            f"{dt:.0f} s, load average at start {load:.1f} on {os.cpu_count()} cores.\n\n{body}\n"
        )
    head = (
        "# Benchmarks\n\nLatest figures, each under the command that produced it (`make bench` reruns all and "
        f"rewrites this file). Machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}. Simulated campaigns: see bench/run_campaigns.py for scenes, seeds and "
        "points per scan; errors are datum-free (relative to the first scan); 'registered' counts registered and "
        "flagged scans (a flagged scan has a pose and a reason to check it: dead end, stationing accuracy, ...); "
        "failed scans have no pose and are not in the errors.\n\n"
    )
    order = [k for k, _, _ in BENCHES + COMPARE]
    out.write_text(head + "\n".join(sections[k] for k in order if k in sections) + "\n")
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
