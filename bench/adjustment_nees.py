"""Honesty of the stated uncertainty on simulated campaigns (issue 6 B): NEES of the ICP registrations and
of the adjusted poses against the simulator's truth, and the variance factor of the final adjustment.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/adjustment_nees.py \
        [--campaigns two_rooms small_interior courtyard corridor] [--seeds 1 2 3] [--pps 80000] [--out out/nees]

Every campaign (scene, seed, points per scan) is simulated once (the bag is cached in ``--out``) and run
through the offline pipeline (app/offline.py:process_bag, the scene's preset).  Then:

* pairwise: for every registration the adjustment used (ICP status accepted / flagged, not removed by
  data snooping), ``d = delta(T_true_a^-1 T_true_b, T_a_b)`` (parent(a)-frame perturbation, the
  covariance convention of core/transforms.py) and ``NEES/dof = d^T C_icp^-1 d / 6``; also the same with
  the textbook covariance ``s0^2 H^-1`` (no surface-bias term, core/icp/covariance.py) for comparison; "inflation" is
  the factor by which the model widens the textbook translation variance (trace ratio);
* adjusted poses: the simulator's truth is ``T_project_scan`` in the *true* levelled first scan frame;
  the estimate's project frame is fixed by the datum scan's adjusted position and heading (levelled
  datum: its roll and pitch are estimated from the inclinometers and their uncertainty is part of every
  pose covariance).  So the truth is moved by the levelled rigid motion ``A = [Rz(psi) | t]`` that puts
  the true datum scan on the estimated one's position and heading, and
  ``NEES/dof = delta(A T_true_k, T_est_k)^T C_k^-1 delta(...) / 6`` with ``C_k`` the adjustment's pose
  covariance (s0_prior^2 Q_xx); the datum scan is excluded;
* the variance factor s0_post^2 = v^T P v / (n - u) of the final adjustment and its global test.

An honest covariance gives a mean NEES per DOF near 1 (chi-square(6)/6: mean 1, median 0.89) and a
variance factor near 1.  ``--calibrate`` additionally prints, per registration, the correlation model's
inputs (n inliers, n_eff, inflation) so a model can be fitted on some seeds and checked on others, and
where its chi-square lies: the error projected on the eigenvectors of the stated covariance, the two
largest shares (error / sigma, z2 = its part of d^T C^-1 d; an eigenvector mixes translation and
rotation, it is named by its larger part: "r(0, 0, 1)" with a translation share is a yaw about a
point away from the scanner).  ``--calibrate-variants NAME ...`` prints the same for covariance
variants computed on the same correspondences (bench/_covariance_study.py: ``inflation``,
``surface_bias_cells``, ``surface_bias_strips``, the cluster sandwiches, the jackknife); the JSON
(``--json``) holds the error ``d`` and the per-direction shares of every pair.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tls_registration.core.scan import PLACED, scan_index  # noqa: E402
from tls_registration.core.transforms import delta, from_xyz_rpy, inv, rpy_of  # noqa: E402

PRESET = {
    "two_rooms": "small_interior",
    "small_interior": "small_interior",
    "corridor": "small_interior",
    "courtyard": "urban_outdoor",
    "large_hall": "large_interior",
    "loop_block": "urban_outdoor",
    "sparse_outdoor": "urban_outdoor",
    "targets": "small_interior",
}


def _nees(d: np.ndarray, C: np.ndarray) -> float:
    C = 0.5 * (C + C.T)
    try:
        return float(d @ np.linalg.solve(C, d)) / len(d)
    except np.linalg.LinAlgError:
        return float(d @ np.linalg.pinv(C) @ d) / len(d)


def _directions(d: np.ndarray, C: np.ndarray) -> list[dict]:
    """The error ``d`` on the eigenvectors of ``C``: per direction its kind (translation / rotation,
    whichever dominates the eigenvector), axis, sigma and error (mm or mdeg) and its share ``z2`` of the
    chi-square ``d^T C^-1 d``; sorted by z2, largest first (where a covariance is too narrow or wide)."""
    e, V = np.linalg.eigh(0.5 * (C + C.T))
    e = np.maximum(e, 1e-300)
    out = []
    for k in range(len(e)):
        v = V[:, k]
        rot = float(np.linalg.norm(v[3:])) > float(np.linalg.norm(v[:3]))
        ax = v[3:] if rot else v[:3]
        ax = ax / max(float(np.linalg.norm(ax)), 1e-300)
        ax = ax * np.sign(ax[np.argmax(np.abs(ax))])
        sc = np.degrees(1.0) * 1e3 if rot else 1e3
        p = float(v @ d)
        out.append(
            {
                "kind": "r" if rot else "t",
                "axis": ax.round(2).tolist(),
                "sigma": float(np.sqrt(e[k]) * sc),
                "err": abs(p) * sc,
                "z2": p * p / float(e[k]),
            }
        )
    return sorted(out, key=lambda x: -x["z2"])


def _fmt_dirs(ds: list[dict], k: int = 2) -> str:
    return "; ".join(
        f"{x['kind']}({x['axis'][0]:+.2f},{x['axis'][1]:+.2f},{x['axis'][2]:+.2f}) "
        f"{x['err']:.2f}/{x['sigma']:.2f} {'mdeg' if x['kind'] == 'r' else 'mm'} z2 {x['z2']:.1f}"
        for x in ds[:k]
    )


def params_file(scene: str, out: Path, icp_overrides: dict | None) -> Path:
    """The scene's preset, with ``icp`` overrides (an experiment) written next to the results."""
    base = REPO / "config" / f"{PRESET[scene]}.yaml"
    if not icp_overrides:
        return base
    import yaml

    d = yaml.safe_load(base.read_text())
    d["/**"]["ros__parameters"].setdefault("icp", {}).update(icp_overrides)
    p = out / (
        "params_" + PRESET[scene] + "_" + "_".join(f"{k}-{v}" for k, v in sorted(icp_overrides.items())) + ".yaml"
    )
    p.write_text(yaml.safe_dump(d))
    return p


def run(scene: str, seed: int, pps: int, out: Path, reuse: bool = True, icp_overrides: dict | None = None) -> dict:
    from tls_registration.app.offline import process_bag
    from tls_registration.io.results import read_poses
    from tls_registration.sim.bag import read_truth, write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign

    name = f"{scene}_s{seed}_{pps // 1000}k"
    bag = out / f"{name}.mcap"
    t0 = time.perf_counter()
    if not (reuse and bag.exists()):
        camp = simulate_campaign(scene, seed=seed, points_per_scan=pps)
        write_campaign_bag(camp, bag)
    truth = read_truth(bag)
    t_sim = time.perf_counter() - t0
    res_dir = out / (
        name + ("" if not icp_overrides else "_" + "_".join(f"{k}-{v}" for k, v in sorted(icp_overrides.items())))
    )
    t0 = time.perf_counter()
    from _covariance_study import covariance_variants  # (bench/, the script's directory)

    from tls_registration.core import icp

    seen = []  # (result, its covariance variants) of every ICP run
    orig = icp.register_voxels

    def spy(vcs, target, T_init, config=None, *args, **kw):
        res = orig(vcs, target, T_init, config, *args, **kw)
        seen.append((res, covariance_variants(vcs, target, res, config)))
        return res

    icp.register_voxels = spy
    # the inclinometer observations the network receives (roll, pitch of the prior, its variance), to
    # compare with the truth per scan
    from tls_registration.core import network as network_mod

    incl = {}
    orig_incl = network_mod.Network.add_inclination

    def spy_incl(self, index, T_prior, cov, measured=None):
        incl[int(index)] = {
            "rpy": [float(x) for x in rpy_of(np.asarray(T_prior, float))],
            "var": float(0.5 * (cov[3, 3] + cov[4, 4])),
            "measured": measured,
        }
        return orig_incl(self, index, T_prior, cov, measured)

    network_mod.Network.add_inclination = spy_incl
    # the block adjustment of the last solve (its factor gives the joint pose covariance)
    from tls_registration.core import adjustment as adjustment_mod

    solved = []
    orig_solve = adjustment_mod.BlockAdjustment.solve

    def spy_solve(self, *args, **kw):
        res = orig_solve(self, *args, **kw)
        solved.append(self)
        return res

    adjustment_mod.BlockAdjustment.solve = spy_solve
    try:
        process_bag(bag, res_dir, params_file=params_file(scene, out, icp_overrides), progress=False)
    finally:
        icp.register_voxels = orig
        network_mod.Network.add_inclination = orig_incl
        adjustment_mod.BlockAdjustment.solve = orig_solve
    t_proc = time.perf_counter() - t0
    poses = read_poses(res_dir / "poses.json")["scans"]
    regs = json.loads((res_dir / "registrations.json").read_text())
    net = regs["network"]
    # ---- pairwise registrations
    pair = []
    for r in regs["registrations"]:
        if r["status"] in ("rejected", "removed") or r["T_a_b"] is None:
            continue
        a, b = scan_index(r["a"]), scan_index(r["b"])
        if a not in truth or b not in truth:
            continue
        T, C = np.array(r["T_a_b"], float), np.array(r["covariance"], float)
        if not np.all(np.isfinite(C)):
            continue
        d = delta(inv(truth[a]) @ truth[b], T)
        infl = float(r["icp"].get("covariance_inflation", 1.0))
        var, var_dirs = {}, {}
        C_tb = C / infl
        for res, variants in seen:  # the ICP result behind this registration (same pose): its covariance variants
            if variants and np.allclose(res.T, T, atol=1e-9, rtol=0):
                var = {k: _nees(d, V) for k, V in variants.items()}
                var_dirs = {k: _directions(d, V) for k, V in variants.items()}
                if res.covariance_textbook is not None:
                    C_tb = res.covariance_textbook
                break
        pair.append(
            {
                "variants": var,
                "variant_directions": var_dirs,
                "directions": _directions(d, C),
                "d": d.tolist(),
                "a": a,
                "b": b,
                "nees": _nees(d, C),
                "nees_t": _nees(d[:3], C[:3, :3]),
                "nees_r": _nees(d[3:], C[3:, 3:]),
                "nees_textbook": _nees(d, C_tb),
                "inflation": infl,
                "err_mm": 1000 * float(np.linalg.norm(d[:3])),
                "sigma_mm": 1000 * float(np.sqrt(np.trace(C[:3, :3]))),
                "n_corr": int(r["icp"].get("correspondences", 0)),
            }
        )
    # ---- adjusted poses
    est = {s["index"]: s for s in poses if s["T_project_scan"] is not None and s["status"] in PLACED}
    datum = net.get("datum", {}).get("datum_scan")
    pose = []
    if datum is not None and datum in est and datum in truth:
        Td, Tt = est[datum]["T_project_scan"], truth[datum]
        psi = rpy_of(Td)[2] - rpy_of(Tt)[2]
        A = from_xyz_rpy([0.0, 0.0, 0.0], [0.0, 0.0, psi])
        A[:3, 3] = Td[:3, 3] - A[:3, :3] @ Tt[:3, 3]
        for k, s in est.items():
            if k == datum or k not in truth or s["covariance"] is None:
                continue
            C = s["covariance"]
            if not np.all(np.isfinite(C)) or np.trace(C) <= 0:
                continue
            d = delta(A @ truth[k], s["T_project_scan"])
            pose.append(
                {
                    "scan": k,
                    "nees": _nees(d, C),
                    "nees_t": _nees(d[:3], C[:3, :3]),
                    "nees_r": _nees(d[3:], C[3:, 3:]),
                    "err_mm": 1000 * float(np.linalg.norm(d[:3])),
                    "sigma_mm": 1000 * float(np.sqrt(np.trace(C[:3, :3]))),
                    "status": s["status"],
                    "d": d.tolist(),
                    "sigmas": np.sqrt(np.maximum(np.diag(C), 0)).tolist(),
                }
            )
    campaign_test = _campaign_test(solved[-1] if solved else None, pose, est)
    # inclinometer observations against the truth (roll, pitch of the true levelled-frame pose)
    incl_err = []
    for k, o in sorted(incl.items()):
        if k in truth:
            rt = rpy_of(truth[k])
            incl_err.append(
                {
                    "scan": k,
                    "d_roll": o["rpy"][0] - float(rt[0]),
                    "d_pitch": o["rpy"][1] - float(rt[1]),
                    "yaw": float(rt[2]),
                    "sigma": math.sqrt(o["var"]),
                    "measured": o["measured"],
                }
            )
    vf = net.get("variance_factor", {}).get("value")
    gt = net.get("global_test", {})
    vc = {k: c.get("value") for k, c in net.get("variance_components", {}).items()}
    return {
        "name": name,
        "scene": scene,
        "seed": seed,
        "pps": pps,
        "scans": len(poses),
        "registered": len(est),
        "variance_factor": vf,
        "variance_components": vc,
        "global_passed": gt.get("passed"),
        "dof": gt.get("dof"),
        "removed": len(net.get("snooping", [])),
        "pairs": pair,
        "poses": pose,
        "campaign_test": campaign_test,
        "inclinations": incl_err,
        "sim_s": t_sim,
        "proc_s": t_proc,
    }


def _campaign_test(ba, pose: list, est: dict, draws: int = 20000, seed: int = 0) -> dict | None:
    """Is the campaign's mean pose NEES/dof consistent with the stated uncertainty?  The poses of one
    network are not independent samples: they share their registrations (every pose of a chain carries
    its first link's error), so under an honest covariance their mean NEES/dof spreads far wider than
    chi-square(6m)/(6m) - with all poses on one link, as wide as chi-square(6)/6 ([0.21, 2.41] at 95 %).
    With the joint covariance S of the adjusted poses (core/adjustment/marginals.py joint_pose_covariance, the same
    solve whose diagonal blocks C_k the poses state) the statistic q = sum_k d_k^T C_k^-1 d_k / (6m) has,
    for d ~ N(0, S), mean 1 and the distribution of a weighted sum of chi-square(1) (weights: the
    eigenvalues of W^1/2 S W^1/2, W = blockdiag(C_k^-1)); its 2.5 / 97.5 % quantiles are taken from
    ``draws`` samples (fixed seed), and its effective dof (2 E^2 / Var) is reported.  None when there is no
    joint covariance (no poses, or the stated blocks do not match the last solve's)."""
    if ba is None or not pose:
        return None
    from tls_registration.core.adjustment import joint_pose_covariance

    scans = [x["scan"] for x in pose]
    try:
        S = joint_pose_covariance(ba, scans)
    except ValueError:
        return None
    m = len(scans)
    W = np.zeros_like(S)
    for i, k in enumerate(scans):
        C = np.asarray(est[k]["covariance"], float)
        blk = S[6 * i : 6 * i + 6, 6 * i : 6 * i + 6]
        # the stated blocks must be the last solve's (else the test would mix two solutions)
        if not np.allclose(blk, C, rtol=1e-6, atol=1e-15 + 1e-6 * np.abs(C).max()):
            return None
        W[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = np.linalg.inv(0.5 * (C + C.T))
    ew, vw = np.linalg.eigh(W)
    Wh = (vw * np.sqrt(np.maximum(ew, 0.0))) @ vw.T
    lam = np.clip(np.linalg.eigvalsh(Wh @ S @ Wh), 0.0, None)
    return {**_nees_range(lam, m, float(np.mean([x["nees"] for x in pose])), draws, seed), "weights": lam.tolist()}


def _nees_range(lam: np.ndarray, n_poses: int, obs: float, draws: int = 20000, seed: int = 0) -> dict:
    """The 2.5 / 97.5 % quantiles of the mean NEES/dof of ``n_poses`` poses whose summed NEES is the
    weighted sum of chi-square(1) with weights ``lam`` (``draws`` samples, fixed seed), its effective
    dof (2 E^2 / Var) and where the observed mean ``obs`` lies."""
    q = (np.random.default_rng(seed).standard_normal((draws, len(lam))) ** 2) @ lam / (6 * n_poses)
    lo, hi = (float(v) for v in np.quantile(q, [0.025, 0.975]))
    return {
        "mean": obs,
        "lo": lo,
        "hi": hi,
        "dof_eff": float(lam.sum() ** 2 / max((lam**2).sum(), 1e-300)),
        "p_upper": float(np.mean(q >= obs)),
        "consistent": bool(lo <= obs <= hi),
    }


def _m(x):
    return float(np.mean(x)) if len(x) else float("nan")


def _md(x):
    return float(np.median(x)) if len(x) else float("nan")


def row(r: dict) -> str:
    p, q = r["pairs"], r["poses"]
    return (
        f"| {r['name']} | {r['registered']}/{r['scans']} | {len(p)} | "
        f"{_m([x['nees'] for x in p]):.2f} / {_md([x['nees'] for x in p]):.2f} | "
        f"{_m([x['nees_t'] for x in p]):.2f} / {_m([x['nees_r'] for x in p]):.2f} | "
        f"{_m([x['nees_textbook'] for x in p]):.2f} | {_md([x['inflation'] for x in p]):.1f} | "
        f"{r['variance_factor'] if r['variance_factor'] is None else format(r['variance_factor'], '.3f')} "
        f"({'pass' if r['global_passed'] else 'FAIL'}, {r['removed']} removed) | "
        f"{_fmt_vc(r.get('variance_components'))} | "
        f"{_m([x['nees'] for x in q]):.2f} / {_md([x['nees'] for x in q]):.2f} | "
        f"{_m([x['nees_t'] for x in q]):.2f} / {_m([x['nees_r'] for x in q]):.2f} | {_fmt_ct(r.get('campaign_test'))} |"
    )


def _fmt_vc(vc: dict | None) -> str:
    """The variance components of the final adjustment, by observation kind (reg., incl., ...)."""
    short = {
        "registration": "reg",
        "inclination": "incl",
        "heading": "head",
        "gnss": "gnss",
        "target": "tgt",
        "control": "ctrl",
    }
    return " / ".join(f"{short.get(k, k)} {v:.2f}" for k, v in (vc or {}).items() if v is not None) or "-"


def _fmt_ct(ct: dict | None) -> str:
    if not ct:
        return "-"
    return f"[{ct['lo']:.2f}, {ct['hi']:.2f}] ({ct['dof_eff']:.0f}): " + (
        "consistent" if ct["consistent"] else ("TOO NARROW" if ct["mean"] > ct["hi"] else "too wide")
    )


HEADER = (
    "| campaign | registered | pairs | pair NEES/dof mean / median | pair NEES t / r | pair NEES textbook "
    "(no inflation) | median inflation | variance factor (global test, snooping) | variance components "
    "s0_k^2 by kind | pose NEES/dof mean / median | pose NEES t / r | pose NEES/dof 95 % range if honest (eff. dof) |"
    "\n|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def _num(v: str):
    try:
        return float(v)
    except ValueError:
        return v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--campaigns", nargs="*", default=["two_rooms", "small_interior", "courtyard", "corridor"])
    ap.add_argument("--seeds", nargs="*", type=int, default=[1, 2])
    ap.add_argument("--pps", type=int, default=80_000)
    ap.add_argument("--out", default=str(REPO / "out" / "nees"))
    ap.add_argument("--json")
    ap.add_argument("--calibrate", action="store_true", help="per-registration detail")
    ap.add_argument(
        "--calibrate-variants",
        nargs="*",
        default=[],
        help="with --calibrate: also these covariance variants per registration",
    )
    ap.add_argument("--icp", nargs="*", default=[], help="ICPConfig overrides KEY=VALUE (experiments)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for scene in a.campaigns:
        for seed in a.seeds:
            r = run(scene, seed, a.pps, out, icp_overrides={k: _num(v) for k, v in (x.split("=") for x in a.icp)})
            results.append(r)
            print(f"{r['name']}: sim {r['sim_s']:.0f} s, process {r['proc_s']:.0f} s", file=sys.stderr, flush=True)
            if a.calibrate:
                for x in r["pairs"]:
                    print(
                        f"  pair {x['a']}-{x['b']}: nees {x['nees']:.2f} (t {x['nees_t']:.2f}, r {x['nees_r']:.2f}) "
                        f"textbook {x['nees_textbook']:.1f} inflation {x['inflation']:.1f} err {x['err_mm']:.2f} mm "
                        f"sigma {x['sigma_mm']:.2f} mm n {x['n_corr']}; largest shares (error / sigma): "
                        f"{_fmt_dirs(x['directions'])}",
                        file=sys.stderr,
                    )
                    for k in [k for k in a.calibrate_variants if k in x["variants"]]:
                        print(
                            f"    {k}: nees {x['variants'][k]:.2f}; {_fmt_dirs(x['variant_directions'][k])}",
                            file=sys.stderr,
                        )
                for x in r["poses"]:
                    dr, sr = np.degrees(x["d"][3:]) * 1e3, np.degrees(x["sigmas"][3:]) * 1e3
                    print(
                        f"  pose {x['scan']}: nees {x['nees']:.2f} (t {x['nees_t']:.2f}, r {x['nees_r']:.2f}) "
                        f"err {x['err_mm']:.2f} mm sigma {x['sigma_mm']:.2f} mm; rotation error (project frame) "
                        f"{dr[0]:+.1f} {dr[1]:+.1f} {dr[2]:+.1f} mdeg, sigma {sr[0]:.1f} {sr[1]:.1f} {sr[2]:.1f}",
                        file=sys.stderr,
                    )
                for x in r["inclinations"]:
                    print(
                        f"  inclination {x['scan']}: roll {np.degrees(x['d_roll']) * 1e3:+.1f} pitch "
                        f"{np.degrees(x['d_pitch']) * 1e3:+.1f} mdeg off, sigma "
                        f"{np.degrees(x['sigma']) * 1e3:.1f} mdeg, "
                        f"true yaw {np.degrees(x['yaw']):.0f} deg, measured {x['measured']}",
                        file=sys.stderr,
                    )
    keys = sorted({k for r in results for x in r["pairs"] for k in x["variants"]})
    if keys:
        print("| campaign | " + " | ".join(f"pair NEES/dof {k} mean / median" for k in keys) + " |")
        print("|---|" + "---|" * len(keys))
        for r in results:
            print(
                f"| {r['name']} | "
                + " | ".join(
                    f"{_m([x['variants'][k] for x in r['pairs'] if k in x['variants']]):.2f} / "
                    f"{_md([x['variants'][k] for x in r['pairs'] if k in x['variants']]):.2f}"
                    for k in keys
                )
                + " |"
            )
        print()
    print(HEADER)
    for r in results:
        print(row(r))
    allp = [x["nees"] for r in results for x in r["pairs"]]
    allq = [x["nees"] for r in results for x in r["poses"]]
    vfs = [r["variance_factor"] for r in results if r["variance_factor"] is not None]
    # the overall mean's own range if every stated covariance were honest (campaigns independent)
    lam = np.concatenate(
        [np.asarray(r["campaign_test"]["weights"]) for r in results if r.get("campaign_test")] or [np.zeros(0)]
    )
    n_all = sum(len(r["poses"]) for r in results if r.get("campaign_test"))
    all_ct = None
    if len(lam) and n_all == len(allq):
        all_ct = _nees_range(lam, n_all, _m(allq))
    kinds = sorted({k for r in results for k in (r.get("variance_components") or {})})
    vc_all = {
        k: _m([r["variance_components"][k] for r in results if (r.get("variance_components") or {}).get(k) is not None])
        for k in kinds
    }
    print(
        f"| **all** | | {len(allp)} | {_m(allp):.2f} / {_md(allp):.2f} | | | | mean {_m(vfs):.3f} | "
        f"mean {_fmt_vc(vc_all)} | {_m(allq):.2f} / {_md(allq):.2f} | | {_fmt_ct(all_ct)} |"
    )
    print(
        f"\nmean NEES per DOF of the adjusted poses over all campaigns: {_m(allq):.2f} "
        f"({'inside' if 0.5 <= _m(allq) <= 2 else 'OUTSIDE'} [0.5, 2]); of the registrations: {_m(allp):.2f}"
    )
    # the overall mean can sit inside the band while single campaigns do not: say so per campaign
    per = [(r["name"], _m([x["nees"] for x in r["poses"]])) for r in results if r["poses"]]
    outside = [f"{n} {v:.2f}" for n, v in per if not 0.5 <= v <= 2]
    print(
        f"per campaign, mean pose NEES/dof inside [0.5, 2]: {len(per) - len(outside)} of {len(per)}"
        + (f" (outside: {', '.join(outside)})" if outside else "")
        + f"; global test passed in {sum(1 for r in results if r.get('global_passed'))} of {len(results)} campaigns"
    )
    # the band above is the issue's; a campaign's poses share their registrations, so its own mean spreads
    # wider than that band even when honest: judged against its own 95 % range under the joint covariance
    cts = [(r["name"], r["campaign_test"]) for r in results if r.get("campaign_test")]
    bad = [
        f"{n} {c['mean']:.2f} > {c['hi']:.2f}" if c["mean"] > c["hi"] else f"{n} {c['mean']:.2f} < {c['lo']:.2f}"
        for n, c in cts
        if not c["consistent"]
    ]
    print(
        f"per campaign, mean pose NEES/dof within its own 95 % range under the stated joint covariance: "
        f"{len(cts) - len(bad)} of {len(cts)}" + (f" (outside: {', '.join(bad)})" if bad else "")
    )
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
