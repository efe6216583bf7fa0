"""Georeferencing with control points as the datum (issue 19): the simulated courtyard_georef campaign
(10 setups, RTK GNSS, ten 145 mm sphere targets on poles surveyed at 2 mm) with its control points given in
ETRS89 / UTM 32N (EPSG:25832), processed offline.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_georeference.py [--pps 600000]

Runs: (a) GNSS fixes only (no control points: the ENU datum as before); (b) seven control points as the
datum, three check points; (c) as (b) with control point GCP1 4 cm off in the file (a blunder); (d), (e):
(a) and (b) with standalone GNSS (sensor profile 'standalone': metres), where the targets are beyond the
matching gate until the rigid fit over triangles of targets finds the control points; (f) as (b) in the
levelled first-scan project frame (``project_frame: first_scan``, as without a GNSS fix at the first
scan): the control points tie it to the site through the levelled transform project -> ENU, four unknowns
of the adjustment; (g) as (f) with the blunder of (c). Prints per
run the scan positions in the CRS against the simulated truth (PROJ's transform of the true origins), the
count of confidently wrong poses (error > 5 sigma of the stated covariance and > 5 mm / 0.05 deg), the
residual tables of guide Figure 31 for control and check points, what data snooping removed, and whether
the LAS export carries the CRS (pyproj reads the WKT back).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from tls_registration.app.offline import process_bag  # noqa: E402
from tls_registration.core.quality import format_control_point_table  # noqa: E402
from tls_registration.core.transforms import delta  # noqa: E402
from tls_registration.sim.campaign import simulate_campaign  # noqa: E402
from tls_registration.sim.georeferenced import georeferenced_campaign  # noqa: E402

CHECK = {"GCP3": "check", "GCP6": "check", "GCP9": "check"}


def scan_errors(run, out: Path) -> tuple[list[dict], int]:
    """Per scan: the position error in the CRS (mm), its stated sigma, the rotation error; and the number of
    confidently wrong poses."""
    poses = json.loads((out / "poses.json").read_text())
    truth = run.truth_in_crs()
    geo = run.geo()
    rows, wrong = [], 0
    for sc, p, t, st in zip(poses["scans"], poses["crs"]["scans"], truth, run.campaign.setups):
        e_crs = 1000 * (np.array(p["position"]) - t)
        if poses["project_frame"] == "enu":
            d = delta(st.T_world_scanner, np.array(sc["T_project_scan"]))  # ENU: the world frame
            sig = np.sqrt(np.diag(np.array(sc["covariance"])))
        else:  # first-scan frame: the pose in the CRS (through the site transform) against the true one there
            d = delta(geo.rigid_at(st.T_world_scanner), np.array(p["T_crs_scan"]))
            sig = np.sqrt(np.diag(np.array(p["covariance"])))
        big = np.linalg.norm(d[:3]) > 0.005 or math.degrees(np.linalg.norm(d[3:])) > 0.05
        conf = bool(big and np.any(np.abs(d) > 5 * sig))
        wrong += conf
        rows.append(
            {
                "id": sc["id"],
                "e": e_crs,
                "e3": float(np.linalg.norm(e_crs)),
                "s3": float(1000 * np.linalg.norm(sig[:3])),
                "rot_mdeg": float(1000 * math.degrees(np.linalg.norm(d[3:]))),
                "confidently_wrong": conf,
            }
        )
    return rows, wrong


def run_one(label: str, run, out: Path) -> dict:
    t0 = time.perf_counter()
    s = process_bag(run.bag, out, params_file=run.params, progress=False)
    dt = time.perf_counter() - t0
    rows, wrong = scan_errors(run, out)
    regs = json.loads((out / "registrations.json").read_text())
    e3 = np.array([r["e3"] for r in rows])
    print(f"### {label}\n")
    print(
        f"{s['registered']}/{s['scans']} scans registered in {dt:.0f} s; datum {regs['network']['datum']['kind']} "
        f"({regs['network']['datum'].get('heading', '')}); scan positions in EPSG:25832 against the truth: "
        f"3D RMS {math.sqrt(np.mean(e3**2)):.1f} mm, max {e3.max():.1f} mm; confidently wrong poses: {wrong}\n"
    )
    print("| scan | dE [mm] | dN [mm] | dU [mm] | 3D [mm] | stated sigma 3D [mm] | rotation error [mdeg] |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['id']} | {r['e'][0]:.1f} | {r['e'][1]:.1f} | {r['e'][2]:.1f} | {r['e3']:.1f} | {r['s3']:.1f} | "
            f"{r['rot_mdeg']:.1f} |"
        )
    cp = regs.get("control_points")
    st = (cp or {}).get("datum", {}).get("site_transform")
    if st:
        T0 = run.campaign.setups[0].T_world_scanner  # the project frame: the first scan, levelled, yaw 0
        e_t = 1000 * (np.array(st["t_m"]) - T0[:3, 3])
        e_k = 3600 * (st["kappa_deg"] - math.degrees(math.atan2(T0[1, 0], T0[0, 0])))
        sg = st["sigma"]
        print(
            "\nSite transform project -> ENU (levelled; estimated with the poses): error against the truth t ["
            + ", ".join(f"{v:.1f}" for v in e_t)
            + "] mm (sigma ["
            + ", ".join(f"{1000 * v:.1f}" for v in sg["t_m"])
            + f'] mm), kappa {e_k:.1f}" (sigma {3600 * sg["kappa_deg"]:.1f}")\n'
        )
    if cp:
        dat = cp["datum"]
        print(
            f"\nControl points: {dat['n']} observed in the adjustment ({', '.join(dat['control_points'])}), "
            f"datum = control points: {dat['holds_datum']}; not seen: {', '.join(cp['not_seen']) or 'none'}; "
            f"removed by data snooping: {', '.join(r['control_point'] for r in cp['rejected']) or 'none'}; "
            f"removed while the network was weak, restored when re-tested: {', '.join(cp['restored']) or 'none'}\n"
        )
        print("Control points (in the adjustment; residuals d = crs(T p) - X_known, CRS axes):\n```")
        print(format_control_point_table(cp["table"]))
        print("```\nCheck points (not in the adjustment):\n```")
        print(format_control_point_table(cp["check"]["table"]))
        print("```")
        for r in cp["rows"]:
            if not r["used"]:
                print(
                    f"- {r['target']} in {r['scan']}: not used ({r.get('rejected', '')}), "
                    f"dist {1000 * r['dist']:.1f} mm"
                )
    print()
    return {"wrong": wrong, "rms": float(math.sqrt(np.mean(e3**2)))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pps", type=int, default=600_000)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    base = Path(a.out or tempfile.mkdtemp(prefix="georef_"))
    camp = simulate_campaign("courtyard_georef", seed=a.seed, points_per_scan=a.pps)
    print(
        f"Scene courtyard_georef, seed {a.seed}, {a.pps} rays per scan, {len(camp.scans)} setups; control points "
        "in EPSG:25832 (ETRS89 / UTM 32N) with 2 mm noise, heights ellipsoidal; GCP3, GCP6, GCP9 check points.\n"
    )
    total = 0
    gnss = georeferenced_campaign(base / "gnss", campaign=camp, control_points=False)
    total += run_one("(a) GNSS fixes only (RTK), no control points", gnss, base / "gnss" / "out")["wrong"]
    ctl = georeferenced_campaign(base / "control", campaign=camp, roles=CHECK)
    total += run_one("(b) control points as the datum", ctl, base / "control" / "out")["wrong"]
    bl = georeferenced_campaign(base / "blunder", campaign=camp, roles=CHECK, offsets={"GCP1": (0.03, -0.025, 0.0)})
    total += run_one("(c) as (b), GCP1 4 cm off in the file", bl, base / "blunder" / "out")["wrong"]
    from tls_registration.sim.sensor_profiles import sensor_profile

    sa = simulate_campaign(
        "courtyard_georef", seed=a.seed, points_per_scan=a.pps, sensor_config=sensor_profile("standalone", a.seed)
    )
    sa_gnss = georeferenced_campaign(base / "sa_gnss", campaign=sa, control_points=False)
    total += run_one("(d) standalone GNSS (metres), no control points", sa_gnss, base / "sa_gnss" / "out")["wrong"]
    sa_ctl = georeferenced_campaign(base / "sa_control", campaign=sa, roles=CHECK)
    total += run_one(
        "(e) standalone GNSS, control points as the datum (matched from metres off)",
        sa_ctl,
        base / "sa_control" / "out",
    )["wrong"]
    fs = georeferenced_campaign(base / "first", campaign=camp, roles=CHECK, project_frame="first_scan")
    total += run_one(
        "(f) as (b) in the levelled first-scan project frame: the control points through the site transform",
        fs,
        base / "first" / "out",
    )["wrong"]
    fb = georeferenced_campaign(
        base / "first_blunder",
        campaign=camp,
        roles=CHECK,
        offsets={"GCP1": (0.03, -0.025, 0.0)},
        project_frame="first_scan",
    )
    total += run_one("(g) as (f), GCP1 4 cm off in the file", fb, base / "first_blunder" / "out")["wrong"]
    import laspy
    from pyproj import CRS

    from tls_registration.io.export import export_result

    info = export_result(
        base / "control" / "out", "las", base / "control.las", crs="EPSG:25832", bag=ctl.bag, voxel=0.1
    )
    las = laspy.read(str(base / "control.las"))
    crs = CRS(las.header.parse_crs())
    print(
        f"LAS export of (b) in EPSG:25832: {las.header.point_count} points; the CRS read back by pyproj from the "
        f"LAS WKT: EPSG:{crs.to_epsg()} ({crs.name}); transformation: {info['transformation'][:160]}...\n"
    )
    print(f"Confidently wrong poses over the seven runs: {total}")


if __name__ == "__main__":
    main()
