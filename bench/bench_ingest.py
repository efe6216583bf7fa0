"""Benchmark of scan ingest: a 20 M-point scan to a reduced scan, by the topic path and the file paths.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_ingest.py [--points 20000000]
        [--cases topic,ply,pcd,las] [--voxel 0.05] [--keep DIR [--reuse]] [--json FILE]

The scan: a RIEGL-VZ-like sweep (regular azimuth x elevation grid, published unorganised, layout
x, y, z, r, deviation float32 = 20 B/point) of a 30 x 20 x 6 m hall with 2 mm noise. Every case runs
in its own subprocess, timed from the bytes in memory (topic: the CDR message as the transport hands
it over) or the file on disk (ply/pcd/las: read_scan_file) to the published reduced scan (ScanIngest:
filters + voxel reduction, then the /tls/scans PointCloud2 made and serialised to CDR as the scan_ingest
node hands it to the transport; 'publish s' is that last step); peak RSS = VmHWM of that subprocess
(/proc/self/status: the high-water mark of its own address space; ru_maxrss is not used because Linux
carries the parent's RSS at fork over into the child's ru_maxrss, which made every case report at least
the parent's ~2 GB). 'raw size'
= points x 16 B (x, y, z, r float32); the target is <= 6 s and peak <= 3x raw on 2 cores.
The machine may be shared: every row also gives the CPU time (user + sys, all threads) of the timed
part and the 1-minute load average after the case, so a slow wall time can be told from a slow code.
``--reuse`` keeps the inputs already in ``--keep DIR`` (same --points) instead of writing them again.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def make_scan(n: int, seed: int = 0):
    """(points (n,3) float32, reflectance, deviation) of a hall seen from (4, 3, 1.6)."""
    rng = np.random.default_rng(seed)
    n_el = int(np.sqrt(n / 2.2))
    n_az = -(-n // n_el)
    az = np.linspace(0, 2 * np.pi, n_az, endpoint=False)
    el = np.linspace(np.radians(-60), np.radians(88), n_el)
    out = np.empty((n_az * n_el, 3), np.float32)
    lo = np.array([-4.0, -3.0, -1.6])
    hi = np.array([26.0, 17.0, 4.4])
    ce, se = np.cos(el), np.sin(el)
    for k0 in range(0, n_az, 512):  # in blocks (bounded temporaries)
        a = az[k0 : k0 + 512]
        d = np.stack([np.outer(np.cos(a), ce), np.outer(np.sin(a), ce), np.broadcast_to(se, (len(a), n_el))], -1)
        d = d.reshape(-1, 3)
        with np.errstate(divide="ignore"):
            t = np.where(d > 0, hi / d, lo / d)
        r = np.min(np.where(t > 0, t, np.inf), axis=1)
        r += rng.normal(0, 0.002, r.shape)
        out[k0 * n_el : (k0 + len(a)) * n_el] = d * r[:, None]
    out = out[:n]
    refl = rng.normal(-10, 3, n).astype(np.float32)
    dev = rng.gamma(2.0, 1.5, n).astype(np.float32)
    return out, refl, dev


def prepare(n: int, d: Path, cases):
    from tls_registration.io import messages as M
    from tls_registration.io.scan_files import write_scan_file

    pts, refl, dev = make_scan(n)
    if "topic" in cases:
        msg = M.pointcloud(1_700_000_000_000_000_000, "riegl_vz_socs", pts, {"reflectance": refl, "deviation": dev})
        (d / "scan.cdr").write_bytes(M.serialize(msg, M.POINTCLOUD2))
        del msg
    attrs = {"reflectance": refl, "deviation": dev}
    p64 = pts.astype(np.float64)
    for ext in cases:
        if ext != "topic":
            write_scan_file(d / f"scan.{ext}", p64, attrs)


CHILD = r"""
import json, sys, time
from pathlib import Path
from _memory import peak_rss_bytes as peak_rss


case, path, voxel = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3])
import numpy as np
from tls_registration.app.ingest import CloudIngest
from tls_registration.core.scan import Scan
from tls_registration.io import messages as M
from tls_registration.io import reduced
from tls_registration.io.scan_files import read_scan_file
ing = CloudIngest({"voxel_size": voxel})
# warm-up (imports, first-call costs) on a small scan so the timing is the ingest itself
ing.process(Scan(0, 0, np.random.default_rng(0).uniform(-5, 5, (20000, 3))))
base = peak_rss()
if case == "topic":
    data = path.read_bytes()
    c0 = time.process_time()
    t0 = time.perf_counter()
    msg = M.deserialize(data, M.POINTCLOUD2)
    t_dec = time.perf_counter()
    res, n = ing.process_cloud(0, msg)
else:
    c0 = time.process_time()
    t0 = time.perf_counter()
    e = read_scan_file(path)[0]
    t_dec = time.perf_counter()
    n = len(e)
    res = ing.process(Scan(0, 0, e.points, "scanner", e.attributes, grid_shape=e.grid_shape))
t_pub = time.perf_counter()   # the /tls/scans message, as the scan_ingest node publishes it
out = M.serialize(reduced.to_msg(1, "0", res.reduced), M.POINTCLOUD2) if res.ok else b""
t1 = time.perf_counter()
c1 = time.process_time()
peak = peak_rss()
print(json.dumps({"case": case, "n": n, "ok": res.ok, "reason": res.scan.reason,
                  "voxels": 0 if res.reduced is None else len(res.reduced), "read_s": t_dec - t0,
                  "total_s": t1 - t0, "publish_s": t1 - t_pub, "out_mb": len(out) / 1e6, "cpu_s": c1 - c0,
                  "peak": peak, "base": base}))
"""


def run_case(case, path, voxel):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "bench"), env.get("PYTHONPATH", "")])  # bench/_memory.py
    p = subprocess.run(
        [sys.executable, "-c", CHILD, case, str(path), str(voxel)], env=env, capture_output=True, text=True
    )
    if p.returncode != 0:
        raise RuntimeError(f"{case}: {p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=20_000_000)
    ap.add_argument("--cases", default="topic,ply,pcd,las")
    ap.add_argument("--voxel", type=float, default=0.05)
    ap.add_argument("--keep", help="directory for the generated inputs (kept)")
    ap.add_argument("--reuse", action="store_true", help="use the inputs already in --keep DIR")
    ap.add_argument("--json", help="also write the rows to this JSON file")
    a = ap.parse_args(argv)
    cases = a.cases.split(",")
    d = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bench_ingest_"))
    d.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    todo = [
        c for c in cases if not (a.reuse and a.keep and (d / ("scan.cdr" if c == "topic" else f"scan.{c}")).is_file())
    ]
    if todo:
        prepare(a.points, d, todo)
    print(
        f"inputs for {a.points:,} points written to {d} in {time.perf_counter() - t0:.1f} s "
        f"({os.cpu_count()} cores; reused: {', '.join(c for c in cases if c not in todo) or 'none'}; "
        f"load average {open('/proc/loadavg').read().split()[0] if os.path.exists('/proc/loadavg') else '?'})",
        file=sys.stderr,
    )
    raw = a.points * 16
    rows = []
    for c in cases:
        path = d / ("scan.cdr" if c == "topic" else f"scan.{c}")
        r = run_case(c, path, a.voxel)
        r["input_mb"] = path.stat().st_size / 1e6
        r["load"] = open("/proc/loadavg").read().split()[0] if os.path.exists("/proc/loadavg") else "?"
        rows.append(r)
    print(
        f"\n{a.points / 1e6:.0f} M points, raw scan size {raw / 1e6:.0f} MB (x, y, z, r float32), voxel {a.voxel} m, "
        f"{os.cpu_count()} cores\n"
    )
    print(
        "| path | input MB | read/decode s | publish s | total s | CPU s | peak RSS MB | peak / raw | over "
        "baseline / raw | voxels | ok | load avg |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        name = "topic (CDR PointCloud2)" if r["case"] == "topic" else f"file ({r['case'].upper()})"
        print(
            f"| {name} | {r['input_mb']:.0f} | {r['read_s']:.2f} | {r['publish_s']:.2f} | {r['total_s']:.2f} "
            f"| {r['cpu_s']:.2f} | {r['peak'] / 1e6:.0f} | "
            f"{r['peak'] / raw:.2f} | {(r['peak'] - r['base']) / raw:.2f} | {r['voxels']:,} | "
            f"{'yes' if r['ok'] else r['reason']} | {r['load']} |"
        )
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    if not a.keep:
        for f in d.iterdir():
            f.unlink()
        d.rmdir()


if __name__ == "__main__":
    main()
