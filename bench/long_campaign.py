"""The 1000-setup campaign of issue 21 through `process`: peak memory and per-scan cost along the campaign.

    .venv/bin/python bench/long_campaign.py [--setups N] [--points 30000] [--out out/long_campaign]
        [--keep-bag] [--json FILE] [--from-json FILE]

Scene ``long_building_1000`` (sim/scenes/buildings.py: two parallel corridors 1 km long, cross corridors
every block, side rooms, loops closed on the way back), seed 11, ``--points`` rays per setup, params
config/small_interior.yaml with ``scene_preset: auto`` (the project voxel chosen from the first scan's
point spacing, core/voxels/choice.py: 0.1 m for these 30k-ray scans; at the preset's fixed 0.05 m a
30k-ray scan has too few points per voxel along the corridors for planes, and the campaign loses the
network at setup 5). ``--setups N``: the first N setups of that campaign (a cut of the same walk; the
loops close only on the way back, past setup ~500).

The bag is simulated in this process; `process` runs in a child process (peak memory = that process's
VmHWM), with the session's per-scan timings (app/session.py ScanTiming, CPU time of the process) and the
child's VmRSS / VmHWM read after every scan. Printed: peak RSS at setup 100 and at the end; per-scan CPU
(ICP + adjustment, and the whole scan: ingest to outputs) as means over setups 10-19 and over the last ten
(990-999 for the full run), with the ratio; pose errors against the truth (moved onto the datum,
bench/campaign_profiles.py ``evaluate_scans``), the confidently wrong count (error > 5 sigma of the stated
covariance and > 5 mm / 0.05 deg); the network's weak links in its own words (the flagged scans' reasons,
the registrations with the lowest partial redundancy).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
BENCH = Path(__file__).resolve().parent
CONFIG = REPO / "config" / "small_interior.yaml"


def auto_params(out: Path) -> Path:
    """config/small_interior.yaml with ``scene_preset: auto`` and no fixed voxel (see the docstring)."""
    lines = CONFIG.read_text().splitlines()
    keep = [ln for ln in lines if not ln.strip().startswith(("voxel_size:", "map_voxel_size:"))]
    text = "\n".join(ln.replace("scene_preset: small_interior", "scene_preset: auto") for ln in keep) + "\n"
    f = out / "params_auto.yaml"
    f.write_text(text)
    return f


_RUN = """
import json, sys, time
from _memory import peak_rss_bytes
from tls_registration.app import session as S
from tls_registration.app.offline import process_bag

rss = []

def _rss_kb(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key):
                return int(line.split()[1])
    return 0

_timed = S.Session._timed

def _timed_rss(self, outs, t0, c0):
    out = _timed(self, outs, t0, c0)
    rss.append((len(self.timings), _rss_kb("VmRSS:") / 1024, _rss_kb("VmHWM:") / 1024, time.time()))
    if len(rss) % 25 == 0:  # a run stopped early still leaves its figures so far
        with open(sys.argv[4] + ".partial", "w") as fh:
            json.dump({"rss": rss, "timings": [t.__dict__ for t in self.timings]}, fh)
    return out

S.Session._timed = _timed_rss
try:
    s = process_bag(sys.argv[1], sys.argv[2], params_file=sys.argv[3], progress=False)
finally:
    with open(sys.argv[4], "w") as fh:
        json.dump(rss, fh)
s["peak_rss_mb"] = peak_rss_bytes() / 2**20
print(json.dumps(s))
"""


def simulate(n: int, points: int, bag: Path) -> float:
    """The bag of the first ``n`` setups of long_building_1000 (reused when it exists)."""
    from tls_registration.sim.bag import write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    if bag.exists():
        return 0.0
    t0 = time.perf_counter()
    scene = load_scene("long_building_1000")
    if n < len(scene.setups):
        scene = replace(scene, setups=scene.setups[:n])
    part = bag.with_suffix(".part.mcap")  # a bag whose writing was stopped is not reused
    write_campaign_bag(simulate_campaign(scene, seed=11, points_per_scan=points), part)
    part.rename(bag)
    return time.perf_counter() - t0


def window(tim: list[dict], lo: int, hi: int, parts: tuple[str, ...]) -> float | None:
    """Mean over the scans with index lo..hi-1 of the sum of ``parts`` (CPU seconds)."""
    w = [t for t in tim if lo <= t["index"] < hi]
    return sum(sum(t.get(p, 0.0) for p in parts) for t in w) / len(w) if w else None


def weak_links(poses: dict, regs: dict, n: int = 5) -> dict:
    """The network's weak links in its own words: the flagged scans by their reason's first clause (its
    numbers as ``#``, with the range of the first), and the accepted registrations with the lowest partial
    redundancy (a link nothing else checks)."""
    import re

    kinds: dict[str, list] = {}
    for s in poses["scans"]:
        if s["status"] == "flagged":
            clause = str(s.get("reason") or "").split(";")[0].split(" (")[0][:80]
            nums = re.findall(r"\d+(?:\.\d+)?", clause)
            kinds.setdefault(re.sub(r"\d+(?:\.\d+)?", "#", clause), []).append(
                (s["id"], float(nums[0]) if nums else None)
            )
    known = {s["id"] for s in poses["scans"]}
    low = sorted(
        (
            r
            for r in regs["registrations"]
            if r["status"] in ("accepted", "flagged")
            and r.get("partial_redundancy")
            and all(x in known for x in r["name"].split(" ")[-1].split("->"))
        ),
        key=lambda r: r["partial_redundancy"]["mean"] if r["partial_redundancy"]["mean"] is not None else 1.0,
    )[:n]
    flagged = {}
    for k, v in sorted(kinds.items(), key=lambda kv: -len(kv[1])):
        x = [b for _, b in v if b is not None]
        flagged[k] = {"n": len(v), "scans": [a for a, _ in v][:4], "range": [min(x), max(x)] if x else None}
    return {"flagged": flagged, "lowest_redundancy": [(r["name"], r["partial_redundancy"]["mean"]) for r in low]}


def session_state(session_mcap: Path, work: Path) -> tuple[dict, dict]:
    """poses.json- and registrations.json-like dicts of a run stopped before its end (the deadline of a
    shared machine): its session.mcap recovered (io/recover.py: the chunks written so far), each scan's
    latest pose and covariance from /tls/scan_poses and its latest status and reason from the block
    adjuster's /tls/network/status records, the registrations' partial redundancy from theirs."""
    import shutil

    from tls_registration.core.scan import scan_index
    from tls_registration.io import messages as M
    from tls_registration.io.bags import BagReader
    from tls_registration.io.recover import recover

    cut = work / "session_cut.mcap"
    shutil.copyfile(session_mcap, cut)  # the run may still be writing it
    rec = work / "session_recovered.mcap"
    recover(cut, rec)
    poses: dict[int, tuple] = {}
    status: dict[str, dict] = {}
    for m in BagReader(rec, ["/tls/scan_poses", "/tls/network/status"]):
        msg = m.decode()
        if m.topic == "/tls/scan_poses":
            _, _, child, T, C = M.read_odometry(msg)
            poses[scan_index(child)] = (T, C)
        else:
            for r in M.read_diagnostics(msg):
                if r["hardware_id"] == "block_adjuster" or r["name"] not in status:
                    status[r["name"]] = r
    scans = []
    for name, r in status.items():
        if not name.startswith("scan_"):
            continue
        i = scan_index(name)
        st, why = r["values"].get("status", ""), r["values"].get("reason", "")
        T, C = poses.get(i, (None, None))
        placed = st in ("registered", "flagged") and T is not None
        scans.append(
            {
                "id": name,
                "index": i,
                "status": st,
                "reason": why,
                "placed_by": "prior" if why.startswith("placed by prior") else "adjustment",
                "T_project_scan": T if placed else None,
                "covariance": C if placed else None,
            }
        )
    regs = []
    for name, r in status.items():
        if name.startswith("registration "):
            v = r["values"]
            pr = v.get("partial_redundancy_mean")
            regs.append(
                {
                    "name": name,
                    "status": v.get("status"),
                    "partial_redundancy": {"mean": float(pr)} if pr is not None else None,
                }
            )
    return {"scans": sorted(scans, key=lambda s: s["index"])}, {"registrations": regs}


def figures(tim: list[dict], rss: list, rows: list[dict], poses: dict, regs: dict) -> dict:
    """The bench's figures from the per-scan timings, the RSS after each scan and the evaluated scans."""
    err = [r["err_mm"] for r in rows if "err_mm" in r]
    at100 = next((r for r in rss if r[0] >= 100), None)
    last = tim[-1]["index"] + 1
    icp_adj = ("icp_cpu_s", "adjust_cpu_s")
    return {
        "voxel_m": poses.get("voxel", {}).get("voxel_m"),
        "scans": len(rows),
        "placed": sum(r["placed"] for r in rows),
        "registered": sum(r["registered"] for r in rows),
        "rms_mm": float(np.sqrt(np.mean(np.square(err)))) if err else None,
        "max_mm": float(max(err)) if err else None,
        "wrong": sum(r["wrong"] for r in rows),
        "peak_rss_mb": max(r[2] for r in rss),
        "rss_100_mb": None if at100 is None else at100[1],
        "hwm_100_mb": None if at100 is None else at100[2],
        "rss_curve": [r[:3] for r in rss[:: max(1, len(rss) // 20)]],
        "cpu_10": window(tim, 10, 20, icp_adj),
        "cpu_last": window(tim, last - 10, last, icp_adj),
        "adjust_10": window(tim, 10, 20, ("adjust_cpu_s",)),
        "adjust_last": window(tim, last - 10, last, ("adjust_cpu_s",)),
        "scan_10": window(tim, 10, 20, ("scan_cpu_s",)),
        "scan_last": window(tim, last - 10, last, ("scan_cpu_s",)),
        "trend": [
            (k, window(tim, k, k + 10, icp_adj), window(tim, k, k + 10, ("scan_cpu_s",)))
            for k in range(10, last - 9, max(10, (last // 10) // 10 * 10))
        ],
        "weak": weak_links(poses, regs),
    }


def from_session(out: Path, n_planned: int, points: int) -> dict:
    """The figures of a run stopped before its end: the scans it finished (the largest cut)."""
    from campaign_profiles import evaluate_scans

    from tls_registration.sim.bag import read_truth

    part = json.loads((out / f"rss_{n_planned}.json.partial").read_text())
    tim, rss = part["timings"], part["rss"]
    n = len(tim)
    poses, regs = session_state(out / f"long_building_{n_planned}" / "session.mcap", out)
    poses["scans"] = [s for s in poses["scans"] if s["index"] < n]
    truth = {int(i): np.asarray(T) for i, T in read_truth(out / f"long_building_{n_planned}_{points}.mcap").items()}
    rows = evaluate_scans(poses["scans"], truth)
    head = {"setups": n, "points": points, "sim_s": 0.0, "process_s": rss[-1][3] - rss[0][3], "stopped": n_planned}
    return head | figures(tim, rss, rows, poses, regs)


def run(n: int, points: int, out: Path, keep_bag: bool) -> dict:
    from campaign_profiles import evaluate_scans

    from tls_registration.io.results import read_poses
    from tls_registration.sim.bag import read_truth

    out.mkdir(parents=True, exist_ok=True)
    bag = out / f"long_building_{n}_{points}.mcap"
    t_sim = simulate(n, points, bag)
    res = out / f"long_building_{n}"
    rss_file = out / f"rss_{n}.json"
    from run_campaigns import run_child

    t0 = time.perf_counter()
    s = run_child(_RUN, [bag, res, auto_params(out), rss_file], "process")
    truth = {int(i): np.asarray(T) for i, T in read_truth(bag).items()}
    if not keep_bag:
        bag.unlink(missing_ok=True)
    poses = read_poses(res / "poses.json")
    regs = json.loads((res / "registrations.json").read_text())
    rows = evaluate_scans(poses["scans"], truth)
    tim = json.loads((res / "timing.json").read_text())["scans"]
    rss = json.loads(rss_file.read_text())
    head = {"setups": n, "points": points, "sim_s": t_sim, "process_s": time.perf_counter() - t0}
    return head | figures(tim, rss, rows, poses, regs) | {"peak_rss_mb": s["peak_rss_mb"]}


def report(r: dict) -> str:
    def ratio(a, b):
        return "-" if a is None or b is None or b == 0 else f"{a / b:.2f}"

    n = r["setups"]
    lines = [
        f"Campaign: the first {n} setups of `long_building_1000` (seed 11), {r['points']:,} rays per setup, "
        f"config/small_interior.yaml with scene_preset auto"
        + (f" (voxel {r['voxel_m']} m)" if r.get("voxel_m") else "")
        + (f"; simulated in {r['sim_s']:.0f} s" if r.get("sim_s") else "")
        + f", `process` {r['process_s']:.0f} s wall "
        "(nice 19 on a shared machine: the CPU times below are the process's own)."
        + (
            f" **The run of {r['stopped']} setups was stopped after setup {n - 1}** (a deadline): the figures are "
            "those of the setups it finished, poses and statuses as its session.mcap recorded them "
            "(/tls/scan_poses, /tls/network/status)."
            if r.get("stopped")
            else ""
        ),
        "",
        "| setups | placed | registered | RMS error [mm] | max [mm] | confidently wrong | peak RSS at setup 100 [MB] | "
        "peak RSS at the end [MB] | ratio |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {n} | {r['placed']} | {r['registered']} | {r['rms_mm'] or float('nan'):.2f} | "
        f"{r['max_mm'] or float('nan'):.2f} | {r['wrong']} | {r['hwm_100_mb'] or float('nan'):.0f} | "
        f"{r['peak_rss_mb']:.0f} | {ratio(r['peak_rss_mb'], r['hwm_100_mb'])} |",
        "",
        f"Per-scan CPU [s], means over setups 10-19 and {n - 10}-{n - 1}:",
        "",
        "| part | setups 10-19 | last ten | ratio |",
        "|---|---|---|---|",
    ]
    for name, a, b in (
        ("ICP + adjustment", r["cpu_10"], r["cpu_last"]),
        ("adjustment alone", r["adjust_10"], r["adjust_last"]),
        ("whole scan (ingest to outputs)", r["scan_10"], r["scan_last"]),
    ):
        lines.append(f"| {name} | {a:.3f} | {b:.3f} | {ratio(b, a)} |")
    lines += [
        "",
        "Trend (mean CPU over ten setups from k): "
        + "; ".join(f"{k}: {a:.2f} / {b:.2f} s" for k, a, b in r["trend"] if a is not None)
        + " (ICP + adjustment / whole scan).",
    ]
    w = r["weak"]
    lines += [
        "",
        "Weak links (the network's words): flagged scans by reason: "
        + (
            "; ".join(
                f"{k} ({v['n']} scans"
                + (f", # = {v['range'][0]:g} to {v['range'][1]:g}" if v["range"] and "#" in k else "")
                + f": {', '.join(v['scans'])}{' ...' if v['n'] > 4 else ''})"
                for k, v in w["flagged"].items()
            )
            or "none"
        )
        + ". Lowest partial redundancy: "
        + ", ".join(f"{a} {b:.2f}" for a, b in w["lowest_redundancy"] if b is not None)
        + ".",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", type=int, default=1000)
    ap.add_argument("--points", type=int, default=30_000)
    ap.add_argument("--out", default=str(REPO / "out" / "long_campaign"))
    ap.add_argument("--keep-bag", action="store_true")
    ap.add_argument("--json", default=None, help="write the figures to this file too")
    ap.add_argument("--from-json", default=None, help="print the report of an earlier run's --json")
    ap.add_argument(
        "--from-session",
        action="store_true",
        help="the figures of a run in --out stopped before its end (the scans it finished; needs --keep-bag)",
    )
    a = ap.parse_args()
    sys.path.insert(0, str(BENCH))
    if a.from_json:
        r = json.loads(Path(a.from_json).read_text())
    elif a.from_session:
        r = from_session(Path(a.out), a.setups, a.points)
        if a.json:
            Path(a.json).write_text(json.dumps(r, indent=1))
    else:
        r = run(a.setups, a.points, Path(a.out), a.keep_bag)
        if a.json:
            Path(a.json).write_text(json.dumps(r, indent=1))
    print(report(r))


if __name__ == "__main__":
    main()
