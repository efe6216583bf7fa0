"""Honest priors under random sensor profiles (issue 23): the relative prior of every setup against the truth.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/prealignment_profiles.py [--profiles 48]

Each profile ``k`` is ``sim.sensor_profiles.random_profile(k)`` (IMU rates 10-400 Hz with a rate change
between carried and set up, gaps, timestamp jitter, reordering, accelerometer turn-on bias up to 5 mg,
gyro bias up to 0.05 deg/s, settle time 0.3-12 s, compass disturbed at random setups, GNSS off /
standalone / RTK, barometer drift) on one of three scenes in turn: ``corridor`` (the simulator's 60 m
corridor, indoor), ``courtyard`` (outdoor, open sky: GNSS where the profile has it) and a symmetric hall
(9 setups on a 3 x 3 grid of a 30 x 20 m hall, turned by 0 or 180 deg at random, indoor).  No point
clouds are simulated: only the setups' poses and timeline (``sim.campaign.make_setups``) and the sensor
streams (``sim.sensors.simulate_sensors``) - the prior is all that is measured.  Each scan's stamp is
drawn anywhere in its still window (from the settle before the scan to 95 % of the scan); the filter
runs with the default ``PrealignmentConfig``, from the sensors alone (no manual priors), in two modes:

* ``sensors only``: nothing is fed back (every prior is carried from the previous prior);
* ``registered``: the TRUE pose of each scan is fed back after its prior (sigma 2 mm / 0.005 deg), as
  the pipeline feeds back the adjusted pose after ICP.

Per setup (from the second): the relative prior (relative to the scan it was carried from) against the
true relative pose, over its determined components: NEES/dof, ``> 5 sigma`` = some component more than
5 of its stated sigma off, ``confidently wrong`` = that and more than 5 mm / 0.05 deg off.  Where the
relative yaw is undetermined the tilt error is the swing of the z axis (not the rotation vector, which
mixes a large yaw error into the tilt).  Prints markdown tables for docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from tls_registration.core.prealignment import Prealigner, PrealignmentConfig  # noqa: E402
from tls_registration.core.transforms import delta, from_xyz_rpy, inv, make_T, rpy_of  # noqa: E402
from tls_registration.sim.campaign import T0_NS, _site, make_setups  # noqa: E402
from tls_registration.sim.scenes import load_scene  # noqa: E402
from tls_registration.sim.sensor_profiles import profile_class, random_profile  # noqa: E402
from tls_registration.sim.sensors import simulate_sensors  # noqa: E402
from tls_registration.sim.setups import Setup  # noqa: E402

DEG = np.pi / 180.0
REG_SIGMA = np.r_[[0.002] * 3, [0.005 * DEG] * 3]
SCENES = ("corridor", "courtyard", "symmetric hall")
MODES = ("sensors only", "registered")


def symmetric_hall(seed: int) -> list[Setup]:
    """9 setups on a 3 x 3 grid (10 m x 7 m apart) of a 30 x 20 m hall, each turned by 0 or 180 deg plus a
    little, residual tilt ~0.5 deg, 12-20 s carries and 40 s scans; indoor (no sky)."""
    rng = np.random.default_rng([seed, 77])
    out, t = [], T0_NS
    for i in range(9):
        x, y = 10.0 * (i % 3), 7.0 * (i // 3 if (i // 3) % 2 == 0 else 2 - i // 3)
        yaw = np.pi * rng.integers(0, 2) + rng.normal(0.0, 0.1)
        T = from_xyz_rpy([x, y, 0.0], [rng.normal(0.0, 0.5 * DEG), rng.normal(0.0, 0.5 * DEG), yaw])
        out.append(Setup(T, t + int(3e9), t + int(43e9)))
        t += int((43.0 + rng.uniform(12.0, 20.0)) * 1e9)
    return out


def scene_setups(name: str, seed: int):
    if name == "symmetric hall":
        return symmetric_hall(seed), _site(load_scene("two_rooms"))
    sc = load_scene(name)
    return make_setups(sc, seed), _site(sc)


def truth_project(setups: list[Setup]) -> list[np.ndarray]:
    T0 = setups[0].T_world_scanner
    T_wp = make_T(from_xyz_rpy([0, 0, 0], [0, 0, rpy_of(T0)[2]])[:3, :3], T0[:3, 3])
    return [inv(T_wp) @ s.T_world_scanner for s in setups]


def rel_error(T_true: np.ndarray, T_est: np.ndarray, yaw_determined: bool, up: np.ndarray) -> np.ndarray:
    """delta(T_true, T_est); with the yaw undetermined the tilt error is that of the scan's own levelling
    (the direction of ``up``, the vertical in the predecessor's axes, seen from the scan: invariant to a
    yaw about the vertical, unlike the rotation vector, which mixes a large yaw error into the tilt)."""
    d = delta(T_true, T_est)
    if not yaw_determined:
        w = T_est[:3, :3] @ T_true[:3, :3].T @ up  # = Exp(-dtheta) up for a small tilt error dtheta
        d[3:5] = [w[1] - up[1], -(w[0] - up[0])]
    return d


def run_profile(k: int, mode: str) -> list[dict]:
    scene = SCENES[k % len(SCENES)]
    prof = random_profile(k)
    setups, site = scene_setups(scene, 100 + k)
    log = simulate_sensors(setups, site, prof, np.random.default_rng([k, 2024]))
    pa = Prealigner(PrealignmentConfig(), site)
    pa.add_log(log)
    truth = truth_project(setups)
    psi_true = float(rpy_of(setups[0].T_world_scanner)[2])  # the world is the site's ENU
    rng = np.random.default_rng([k, 5])
    rows = []
    for i, s in enumerate(setups):
        stamp = int(s.t_start_ns + rng.uniform(0.0, 0.95) * (s.t_end_ns - s.t_start_ns))
        pr = pa.prior_for_scan(i, stamp, s.t_end_ns)
        psi_e = psi_s = np.nan
        if pr.psi is not None and pr.psi_sigma is not None and 0.0 < pr.psi_sigma < 10.0 * DEG:
            psi_e = (pr.psi - psi_true + np.pi) % (2 * np.pi) - np.pi
            psi_s = pr.psi_sigma
        if pr.T_relative is not None:
            C = pr.relative_cov
            sig = np.sqrt(np.diag(C))
            det = np.r_[sig[:3] < 5.0, sig[3:] < 10.0 * DEG]
            Trt = inv(truth[pr.relative_to]) @ truth[i]
            up = truth[pr.relative_to][:3, :3].T @ np.array([0.0, 0.0, 1.0])
            d = rel_error(Trt, pr.T_relative, bool(det[5]), up)
            if det.any():
                Cd = C[np.ix_(det, det)]
                nees = float(d[det] @ np.linalg.solve(Cd, d[det])) / int(det.sum())
                z = np.abs(d[det]) / sig[det]
                big = np.r_[np.abs(d[:3]) > 0.005, np.abs(d[3:]) > 0.05 * DEG][det]
                rows.append(
                    dict(
                        cls=profile_class(prof),
                        stream=imu_stream(prof),
                        scene=scene,
                        nees=nees,
                        off5=bool(np.any(z > 5.0)),
                        wrong=bool(np.any((z > 5.0) & big)),
                        pos_err=float(np.linalg.norm(d[:3])) if det[:3].all() else np.nan,
                        pos_sig=float(np.linalg.norm(sig[:3])) if det[:3].all() else np.nan,
                        yaw_err=abs(d[5]) / DEG if det[5] else np.nan,
                        yaw_sig=sig[5] / DEG if det[5] else np.nan,
                        inflated=pr.inflation > 1.0,
                        floored=pr.floored,
                        profile=k,
                        psi_nees=float((psi_e / psi_s) ** 2),
                        psi_off5=bool(abs(psi_e) > 5.0 * psi_s),
                        psi_wrong=bool(abs(psi_e) > 5.0 * psi_s and abs(psi_e) > 0.05 * DEG),
                    )
                )
        if mode == "registered":
            pa.set_registered_pose(i, truth[i], np.diag(REG_SIGMA**2))
    return rows


def imu_stream(p: dict) -> str:
    """The IMU stream of a profile: clean, or what is wrong with it."""
    bad = [
        name
        for name, on in (
            ("gaps", p.get("imu_gaps", 0)),
            ("jitter", p.get("imu_jitter_s", 0)),
            ("reordered", p.get("imu_reorder_fraction", 0)),
            ("rate change", p.get("imu_still_rate_hz")),
        )
        if on
    ]
    return " + ".join(bad) if bad else "clean"


def table(rows: list[dict], key: str) -> str:
    groups = defaultdict(list)
    for r in rows:
        groups[r[key]].append(r)
    lines = [
        f"| {key} | profiles | setups | NEES/dof mean / median | > 5 sigma | confidently wrong "
        "| pos err median / max (m) "
        "| pos sigma median (m) | yaw err median / max (deg) | yaw sigma median (deg) | inflated / floored "
        "| psi: setups / NEES mean / > 5 sigma / confidently wrong |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in sorted(groups) + ["all"]:
        g = rows if name == "all" else groups[name]
        nees = np.array([r["nees"] for r in g])
        pe = np.array([r["pos_err"] for r in g])
        ps = np.array([r["pos_sig"] for r in g])
        ye = np.array([r["yaw_err"] for r in g])
        ys = np.array([r["yaw_sig"] for r in g])
        off5 = sum(r["off5"] for r in g)
        wrong = sum(r["wrong"] for r in g)
        pn = np.array([r["psi_nees"] for r in g if np.isfinite(r["psi_nees"])])
        psi = (
            f"{len(pn)} / {pn.mean():.2f} / {sum(r['psi_off5'] for r in g)} / {sum(r['psi_wrong'] for r in g)}"
            if len(pn)
            else "-"
        )
        lines.append(
            f"| {'**all**' if name == 'all' else name} | {len({r['profile'] for r in g})} | {len(g)} "
            f"| {nees.mean():.2f} / {np.median(nees):.2f} | {off5} ({100.0 * off5 / len(g):.1f} %) | {wrong} "
            f"| {np.nanmedian(pe):.3f} / {np.nanmax(pe):.3f} | {np.nanmedian(ps):.3f} "
            f"| {np.nanmedian(ye):.3f} / {np.nanmax(ye):.2f} | {np.nanmedian(ys):.3f} "
            f"| {sum(r['inflated'] for r in g)} / {sum(r['floored'] for r in g)} | {psi} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--profiles", type=int, default=48, help="random profiles (seeds 0..N-1), scenes in turn")
    ap.add_argument("--only", type=int, nargs="+", help="run only these profiles k")
    a = ap.parse_args(argv)
    t0 = time.time()
    ks = list(a.only) if a.only else list(range(a.profiles))
    res = {m: [r for k in ks for r in run_profile(k, m)] for m in MODES}
    kdesc = ", ".join(map(str, ks)) if a.only else f"0..{a.profiles - 1}"
    print(
        f"{len(ks)} random sensor profiles (`sim/sensor_profiles.py random_profile(k)`, k = {kdesc}) "
        f"over the scenes {', '.join(SCENES)} in turn; relative priors of the 2nd and later setups against the "
        f"truth, default PrealignmentConfig, no manual priors; {time.time() - t0:.0f} s.\n"
    )
    for m in MODES:
        print(
            f"**{m}** ({'nothing fed back' if m == 'sensors only' else 'true pose fed back after each prior'}), "
            "per profile class:\n"
        )
        print(table(res[m], "cls"))
        print("\nper scene:\n")
        print(table(res[m], "scene"))
        print("\nper IMU stream:\n")
        print(table(res[m], "stream"))
        print()
    print(
        "NEES/dof over the determined components of each relative prior (target [0.5, 2]); '> 5 sigma': some "
        "component more than 5 stated sigma off (target <= 1 % of the setups); 'confidently wrong': that and "
        "more than 5 mm / 0.05 deg off; position error and sigma: 3D norms where the position is determined; "
        "'inflated': a failed arrival test inflated the carry; 'floored': the relative prior was raised to "
        "the carry's floor; psi: the filter's heading of the project frame in ENU after each of these setups (where "
        "its sigma is below 10 deg) against the true one, (error / sigma)^2 mean, more than 5 sigma off, and that "
        "and more than 0.05 deg off."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
