"""Accuracy and covariance honesty (NEES) of the prealignment filter on simulated campaigns.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/prealignment_nees.py [--setups 40] [--campaigns 4]

For every sensor configuration several independent campaigns (own seed: own sensor biases, own path)
of ``--setups`` setups are simulated with ``tls_registration.sim.sensors.simulate_sensors`` (15 s
carries, 40 s scans). Each scan's prior is requested after its data; then the TRUE pose of that scan is
given back with ``set_registered_pose`` (sigma 2 mm / 0.005 deg), as the pipeline does after ICP, so
every prior is relative to the previous true pose. The first scan (which defines the project frame)
is not counted.

NEES = d^T C^-1 d / n over the *determined* components of each prior (d = parent-frame error, C the
prior's covariance); mean NEES per degree of freedom should lie in [0.5, 2]. Truth:
``T_project_scan_i = inv(T_world_project) T_world_scanner_i`` with ``T_world_project`` = position and
yaw of setup 0 (levelled). Rows marked "ENU frame" run the filter with ``project_frame: enu``: the
project frame is the local ENU frame of the SiteReference, which is the simulator's world frame
(``sim/sensors.py`` converts world positions with ``geodesy.enu_to_llh`` about the SiteReference), so
the truth is ``T_enu_scanner_i = T_world_scanner_i``; there the first scan (prior = its GNSS position and
compass heading) is reported in its own column "1st scan". Prints a markdown table for
docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from tls_registration.core.prealignment import Prealigner, PrealignmentConfig  # noqa: E402
from tls_registration.core.sensors import SiteReference  # noqa: E402
from tls_registration.core.transforms import delta, from_xyz_rpy, inv, make_T, rpy_of  # noqa: E402
from tls_registration.sim.sensors import simulate_sensors  # noqa: E402
from tls_registration.sim.setups import Setup  # noqa: E402

DEG = np.pi / 180.0
REG_SIGMA = np.r_[[0.002] * 3, [0.005 * DEG] * 3]

SENSOR_CONFIGS = {
    "IMU only": dict(imu=True, mag=False, gnss=False, baro=False),
    "IMU + compass": dict(imu=True, mag=True, gnss=False, baro=False),
    "IMU + compass + baro": dict(imu=True, mag=True, gnss=False, baro=True),
    "IMU + compass + RTK": dict(imu=True, mag=True, gnss=True, baro=True),
    "IMU + compass + standalone GNSS": dict(imu=True, mag=True, gnss=True, baro=True),
    "IMU + compass + RTK, ENU frame": dict(imu=True, mag=True, gnss=True, baro=True),
    "IMU + compass + standalone GNSS, ENU frame": dict(imu=True, mag=True, gnss=True, baro=True),
}


def make_setups(
    n: int,
    rng: np.random.Generator,
    *,
    outdoor: bool = False,
    rtk: bool = False,
    steel_every: int = 0,
    steel_T: float = 8e-6,
    carry_s: float = 15.0,
    scan_s: float = 40.0,
    settle_s: float = 3.0,
    step_m: tuple = (4.0, 10.0),
    loop: bool = False,
) -> list[Setup]:
    """A line (corridor walk with turns) or a loop of ``n`` setups; every ``steel_every``-th setup stands
    next to steel (a horizontal disturbance of ``steel_T``)."""
    setups = []
    t = 0
    pos = np.zeros(3)
    heading = rng.uniform(-np.pi, np.pi)
    yaw = rng.uniform(-np.pi, np.pi)
    for i in range(n):
        if i:
            if loop:
                heading += 2 * np.pi / n
            else:
                heading += rng.normal(0.0, 0.6)
            pos = pos + rng.uniform(*step_m) * np.array([np.cos(heading), np.sin(heading), 0.0])
            pos[2] = rng.normal(0.0, 0.3) if not outdoor else pos[2] + rng.normal(0.0, 0.2)
            yaw = yaw + rng.uniform(-np.pi, np.pi) * 0.5
        rpy = [rng.normal(0.0, 1.0 * DEG), rng.normal(0.0, 1.0 * DEG), yaw]
        dist = (0.0, 0.0, 0.0)
        if steel_every and i % steel_every == steel_every - 1:
            a = rng.uniform(-np.pi, np.pi)
            dist = (steel_T * np.cos(a), steel_T * np.sin(a), 0.0)
        setups.append(
            Setup(
                from_xyz_rpy(pos.copy(), rpy),
                t,
                t + int(scan_s * 1e9),
                sky_open=outdoor,
                rtk=rtk,
                mag_disturbance_T=dist,
            )
        )
        t += int((scan_s + carry_s + settle_s) * 1e9)
    return setups


def truth_project(setups: list[Setup]) -> list[np.ndarray]:
    T0 = setups[0].T_world_scanner
    T_wp = make_T(from_xyz_rpy([0, 0, 0], [0, 0, rpy_of(T0)[2]])[:3, :3], T0[:3, 3])
    return [inv(T_wp) @ s.T_world_scanner for s in setups]


def truth_enu(setups: list[Setup]) -> list[np.ndarray]:
    """``T_enu_scanner``: the simulator's world frame is the ENU frame of the SiteReference."""
    return [s.T_world_scanner.copy() for s in setups]


def run_campaign(
    setups,
    site,
    sensor_cfg: dict,
    seed: int,
    filter_cfg: PrealignmentConfig | None = None,
    register: bool = True,
    first: bool = False,
):
    """Simulate and filter one campaign. Returns a list of dicts per scan (from the second one; with
    ``first`` from the first one). The truth follows the filter's project frame (see the docstring)."""
    log = simulate_sensors(setups, site, sensor_cfg, np.random.default_rng(seed))
    cfg = filter_cfg or PrealignmentConfig()
    pa = Prealigner(cfg, site)
    pa.add_log(log)
    truth = truth_enu(setups) if cfg.project_frame == "enu" else truth_project(setups)
    rows = []
    for i, s in enumerate(setups):
        prior = pa.prior_for_scan(i, s.t_start_ns, s.t_end_ns)
        if i or first:
            d = delta(truth[i], prior.T_project_scan)
            det = prior.determined
            C = prior.covariance[np.ix_(det, det)]
            nees = float(d[det] @ np.linalg.solve(C, d[det])) / max(int(det.sum()), 1) if det.any() else np.nan
            rows.append(
                dict(
                    index=i,
                    d=d,
                    sigma=prior.sigma,
                    det=det,
                    nees=nees,
                    prior=prior,
                    rel_yaw_err_deg=abs(d[5]) / DEG,
                    pos_err_m=float(np.linalg.norm(d[:3])),
                    tilt_err_deg=float(np.max(np.abs(d[3:5]))) / DEG,
                )
            )
        if register:
            pa.set_registered_pose(i, truth[i], np.diag(REG_SIGMA**2))
    return rows


def campaign_kind(name: str):
    if "RTK" in name:
        return dict(outdoor=True, rtk=True)
    if "standalone" in name:
        return dict(outdoor=True, rtk=False)
    return dict(outdoor=False, steel_every=7)


def evaluate(n_setups: int, n_campaigns: int, seed0: int = 7):
    site = SiteReference()
    out = {}
    for name, scfg in SENSOR_CONFIGS.items():
        rows = []
        t0 = time.time()
        enu = "ENU frame" in name
        fcfg = PrealignmentConfig(project_frame="enu") if enu else None
        for c in range(n_campaigns):
            rng = np.random.default_rng([seed0, c])
            setups = make_setups(n_setups, rng, loop=(c % 2 == 1), **campaign_kind(name))
            rows += run_campaign(setups, site, scfg, seed=1000 * seed0 + c, filter_cfg=fcfg, first=enu)
        out[name] = (rows, time.time() - t0)
    return out


def table(results) -> str:
    lines = [
        "| sensors | setups | determined | mean NEES/dof | pos err RMS / max (m) | yaw err RMS / max (deg) "
        "| roll/pitch err max (deg) | sigma pos / yaw (median) | 1st scan: pos err max (m) / NEES | time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    labels = np.array(["x", "y", "z", "rx", "ry", "rz"])
    for name, (all_rows, secs) in results.items():
        firsts = [r for r in all_rows if r["index"] == 0]
        rows = [r for r in all_rows if r["index"] > 0]
        nees = np.array([r["nees"] for r in rows])
        dets = np.array([r["det"] for r in rows])
        det_str = ",".join(labels[dets.all(axis=0)]) or "-"
        if not dets.all(axis=0).any() or (dets.any(axis=0) != dets.all(axis=0)).any():
            det_str += " (varies)"
        pe = np.array([r["pos_err_m"] for r in rows])
        ye = np.array([r["rel_yaw_err_deg"] for r in rows])
        te = np.array([r["tilt_err_deg"] for r in rows])
        sp = np.median([np.linalg.norm(r["sigma"][:3]) for r in rows])
        sy = np.median([r["sigma"][5] for r in rows]) / DEG
        fe = (
            f"{max(r['pos_err_m'] for r in firsts):.3f} / {np.nanmean([r['nees'] for r in firsts]):.2f}"
            if firsts
            else "-"
        )
        lines.append(
            f"| {name} | {len(rows)} | {det_str} | {np.nanmean(nees):.2f} | "
            f"{np.sqrt(np.mean(pe**2)):.3f} / {pe.max():.3f} | {np.sqrt(np.mean(ye**2)):.3f} / {ye.max():.3f} "
            f"| {te.max():.4f} | {sp:.3f} / {sy:.3f} | {fe} | {secs:.1f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--setups", type=int, default=40, help="setups per campaign")
    ap.add_argument("--campaigns", type=int, default=4, help="independent campaigns per configuration")
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args(argv)
    res = evaluate(a.setups, a.campaigns, a.seed)
    print(
        f"Prealignment priors relative to the previous true pose, {a.campaigns} campaigns x {a.setups} setups "
        f"per configuration (15 s carries, 40 s scans; indoor campaigns have steel at every 7th setup).\n"
    )
    print(table(res))
    print(
        "\nNEES over the determined components (column 'determined'); position error = 3D norm; errors are the "
        "parent-frame perturbation of transforms.delta. All columns but '1st scan' are over the second and later "
        "scans; '1st scan' (ENU frame only: its prior = GNSS position + compass heading) gives the first scans' "
        "largest position error and their mean NEES/dof."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
