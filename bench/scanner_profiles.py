"""Scanner-profile bench (issue 18): registration and noise estimate over random scanner profiles.

    .venv/bin/python bench/scanner_profiles.py [--profiles 20] [--scenes two_rooms large_hall courtyard]
        [--setups 5] [--pps 30000] [--jobs 2] [--out out/scanner_profiles] [--json FILE] [--reuse]
        [--scene-preset config|auto|small_interior|...]

For each random profile (sim/scanner_profiles.py random_profile(seed), seeds 0 .. N-1: range noise 0.5-20
mm at 10 m, a + b r, incidence dependence, full / half sphere or 16/32/64-beam pattern) and each scene
(its first ``--setups`` setups, ``--pps`` rays per scan: the profile's angular step gives way to the ray
budget, the effective step is in the table):

* the campaign is simulated and run through the offline process (app/offline.py process_bag, the scene's
  params preset; ``--scene-preset auto``: that file with ``scene_preset: auto`` and no ``voxel_size`` /
  ``map_voxel_size``, the voxel chosen from the first scan, core/voxels/choice.py; a Table 2 name: that
  preset's voxel) with manual priors for every scan (app/priors.py JSON) drawn from the truth with a fixed
  seed: position N(0, 0.25 m) per axis, heading N(0, 4 deg), roll / pitch N(0, 0.5 deg) (a levelled or
  IMU-levelled instrument), each prior stating exactly these sigmas;
* the truth of the noise is the simulator's own model per point (sim/scanner.py true_range_sigma: the
  profile's sigma at the point's range and incidence); a campaign's "noise" is the median over its
  surface points (along the ray), the band it falls in is its noise band;
* results against the truth: scans registered (status registered or flagged), pose RMS (datum-free,
  core/evaluation.py) and its ratio to the noise, pair NEES/dof of the registrations the network uses
  (accepted and flagged: d = delta(inv(T_a) T_b, T_a_b), NEES/dof = d^T C^-1 d / 6 as in
  bench/adjustment_nees.py), and CONFIDENTLY WRONG counts: a registration (or an adjusted pose, its truth
  moved onto the datum scan as in bench/adjustment_nees.py) whose error exceeds 5 sigma of its stated
  covariance on one of the 6 axes AND 5 mm / 0.05 deg;
* the noise estimate of tls_registration.core.noise (if the module exists: imported guardedly; the output
  says when it is absent), as the pipeline measured and used it (poses.json ``noise``), per scan against the
  truth (ratio; issue 18's bar: within 20 % for 0.5-20 mm).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import re
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tls_registration.core.scan import PLACED, scan_index  # noqa: E402
from tls_registration.core.transforms import delta, from_xyz_rpy, inv, rpy_of  # noqa: E402
from tls_registration.core.voxels import PRESETS as VOXEL_PRESETS  # noqa: E402

PRESET = {"two_rooms": "small_interior", "large_hall": "large_interior", "courtyard": "urban_outdoor"}
#: noise bands (mm, the campaign's median true range noise): a 1-2-5 series per decade
BANDS = [(0.0, 1.0), (1.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, math.inf)]
WRONG_SIGMA, WRONG_MM, WRONG_DEG = 5.0, 5.0, 0.05


def band_of(mm: float) -> str:
    for lo, hi in BANDS:
        if lo <= mm < hi:
            return f"{lo:g}-{hi:g}" if math.isfinite(hi) else f">= {lo:g}"
    return "?"


def draw_priors(truth: list[np.ndarray], seed: int, sig_m: float, sig_yaw: float, sig_tilt: float) -> dict:
    """Manual priors (app/priors.py format) drawn from the truth: errors N(0, sigma), sigmas stated."""
    rng = np.random.default_rng([seed, 2525])
    scans = []
    for i, T in enumerate(truth):
        dx = rng.standard_normal(3) * sig_m
        dr = np.radians(rng.standard_normal(3) * [sig_tilt, sig_tilt, sig_yaw])
        xyz, rpy = T[:3, 3] + dx, rpy_of(T) + dr
        scans.append(
            {
                "index": i,
                "T_project_scan": from_xyz_rpy(xyz, rpy).tolist(),
                "sigma_xyz_m": [sig_m] * 3,
                "sigma_rpy_deg": [sig_tilt, sig_tilt, sig_yaw],
            }
        )
    return {"scans": scans}


def _wrong(d: np.ndarray, C: np.ndarray) -> bool:
    """Error beyond 5 sigma of the stated covariance on an axis and beyond 5 mm / 0.05 deg."""
    sd = np.sqrt(np.maximum(np.diag(C), 1e-30))
    big = 1000 * np.linalg.norm(d[:3]) > WRONG_MM or np.degrees(np.linalg.norm(d[3:])) > WRONG_DEG
    return bool(big and np.max(np.abs(d) / sd) > WRONG_SIGMA)


def _nees(d: np.ndarray, C: np.ndarray) -> float:
    C = 0.5 * (C + C.T)
    try:
        return float(d @ np.linalg.solve(C, d)) / len(d)
    except np.linalg.LinAlgError:
        return float(d @ np.linalg.pinv(C) @ d) / len(d)


def noise_estimator():
    """(None, note): whether tls_registration.core.noise (another helper's work in parallel) is there.  The
    estimate compared with the truth is the one the pipeline measured and used, from poses.json ``noise``
    (core/noise.py ScanNoise: sigma_m, a_m + b r, fallback), not a second call made here."""
    try:
        from tls_registration.core import noise  # noqa: F401, PLC0415
    except ImportError as e:
        return None, f"tls_registration.core.noise is absent in this tree ({e}): no noise estimate to compare"
    return None, "noise estimate: tls_registration.core.noise, as the pipeline wrote it to poses.json (`noise`)"


def code_version() -> str | None:
    """The git tree hashes of tls_registration/ and config/ (what a campaign's result depends on besides
    the settings), None if either has uncommitted changes or git is not there (then nothing is reused)."""
    import subprocess

    try:
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "tls_registration", "config"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        if dirty:
            return None
        h = [
            subprocess.run(
                ["git", "rev-parse", f"HEAD:{d}"], cwd=REPO, capture_output=True, text=True, check=True
            ).stdout.strip()[:12]
            for d in ("tls_registration", "config")
        ]
        return "-".join(h)
    except (OSError, subprocess.CalledProcessError):
        return None


def _key(a) -> str:
    """The cache key of ``--reuse``: the settings and the code's version."""
    mode = "" if a.scene_preset == "config" else f"_{a.scene_preset}"
    return f"setups{a.setups}_pps{a.pps}_prior{a.prior_m}_{a.prior_deg}_{a.tilt_deg}{mode}_code{a.code}"


def _worker(job) -> dict:
    k, sc, a, out = job
    cache = out / f"random_{k}_{sc}.{_key(a)}.result.json"
    if a.reuse and a.code and cache.exists():
        r = json.loads(cache.read_text())
        r["reused"] = True
        if "scans_total" not in r:  # a result of the run before "scans" counted the scans placed by prior
            r["scans"] = r["scans_total"] = r["scans"] + r.get("placed_by_prior", 0)
        return r
    c0 = time.process_time()
    r = run_one(k, sc, a, out)
    r["cpu_s"] = time.process_time() - c0
    cache.write_text(json.dumps(r))
    return r


def run_one(k: int, scene_name: str, a, out: Path) -> dict:
    from tls_registration.app.offline import process_bag
    from tls_registration.core.evaluation import evaluate
    from tls_registration.io.results import read_poses
    from tls_registration.sim.bag import write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.raycast import RayCaster
    from tls_registration.sim.scanner import LABEL_SURFACE, true_range_sigma
    from tls_registration.sim.scanner_profiles import random_profile
    from tls_registration.sim.scenes import load_scene

    prof = random_profile(k)
    cfg = replace(prof.scanner, points_per_scan=a.pps)
    scene = load_scene(scene_name)
    scene = replace(scene, setups=scene.setups[: a.setups])
    name = f"{prof.name}_{scene_name}"
    t0 = time.perf_counter()
    camp = simulate_campaign(scene, seed=k, scanner=cfg)
    bag = out / f"{name}.mcap"
    write_campaign_bag(camp, bag)
    caster = RayCaster(scene.primitives)
    sig_scan = []
    all_sig, all_r, all_cos = [], [], []
    for s, st in zip(camp.scans, camp.setups, strict=True):
        sig, cos = true_range_sigma(s, cfg, scene, st.T_world_scanner, caster)
        surf = s.attributes["label"] == LABEL_SURFACE
        sig_scan.append(float(np.median(sig[surf])) if surf.any() else float("nan"))
        all_sig.append(sig[surf])
        all_r.append(np.linalg.norm(s.points[surf], axis=1))
        all_cos.append(cos[surf])
    noise_mm = 1000 * float(np.median(np.concatenate(all_sig)))
    truth = {i: T for i, T in enumerate(camp.truth)}
    pri = out / f"{name}.priors.json"
    pri.write_text(json.dumps(draw_priors(camp.truth, k * 10 + len(scene_name), a.prior_m, a.prior_deg, a.tilt_deg)))
    t_sim = time.perf_counter() - t0
    res = out / name
    t0 = time.perf_counter()
    params = scene_params(scene_name, a.scene_preset, out / f"{name}.params.yaml")
    process_bag(bag, res, params_file=params, priors_file=pri, progress=False)
    t_proc = time.perf_counter() - t0
    poses_doc = read_poses(res / "poses.json")
    poses = poses_doc["scans"]
    voxel = poses_doc.get("voxel") or {}
    # registered = placed through registrations (status registered / flagged, not "placed by prior": a scan
    # not connected to the datum keeps its prior and is no registration); the pose RMS is over those
    _, summ = evaluate([s for s in poses if s.get("placed_by") != "prior"], truth)
    by_prior = sum(1 for s in poses if s.get("placed_by") == "prior" and s["status"] in PLACED)
    # the noise the pipeline measured and used (poses.json "noise", core/noise.py ScanNoise) against the truth:
    # its sigma_m against the scan's median true noise, and its model (a + b r) (1 + c (1 / cos i - 1)) at the
    # scan's surface points
    # against the true noise of those points (median ratio)
    piped = []
    for s in poses:
        n, i = s.get("noise"), s["index"]
        if not n or i >= len(all_sig) or n.get("sigma_m") is None:
            piped.append(None)
            continue
        # (a + b r) (1 + c (1 / cos i - 1)) at each point's range and true incidence (secant capped at 80 deg,
        # as core/noise.py ScanNoise.at_range; c absent: a tree without the incidence term)
        model = float(n.get("a_m") or 0.0) + float(n.get("b") or 0.0) * all_r[i]
        sec = np.minimum(1.0 / np.maximum(all_cos[i], 1e-9), 1.0 / np.cos(np.radians(80.0)))
        model = model * (1.0 + float(n.get("c") or 0.0) * (sec - 1.0))
        piped.append(
            {
                "sigma_mm": 1000 * float(n["sigma_m"]),
                "model_ratio": float(np.median(model / all_sig[i]))
                if len(all_sig[i]) and n.get("a_m") is not None
                else None,
                "fallback": bool(n.get("fallback")),
                "reason": (n.get("reason") or "")[:120],
            }
        )
    regs = json.loads((res / "registrations.json").read_text())
    pairs = []
    for r in regs["registrations"]:
        if r.get("status") not in ("accepted", "flagged") or r.get("T_a_b") is None:
            continue
        ia, ib = scan_index(r["a"]), scan_index(r["b"])
        if ia not in truth or ib not in truth:
            continue
        C = np.asarray(r["covariance"], float)
        if not np.all(np.isfinite(C)):
            continue
        d = delta(inv(truth[ia]) @ truth[ib], np.asarray(r["T_a_b"], float))
        pairs.append(
            {
                "a": ia,
                "b": ib,
                "status": r["status"],
                "sigma_mm": 1000 * float(np.sqrt(max(np.trace(C[:3, :3]), 0.0))),
                "reason": (r.get("reason") or "")[:200],
                "nees": _nees(d, C),
                "err_mm": 1000 * float(np.linalg.norm(d[:3])),
                "wrong": _wrong(d, C),
            }
        )
    # adjusted poses against the truth moved onto the datum scan (levelled: position and heading)
    est = {s["index"]: s for s in poses if s["T_project_scan"] is not None and s["status"] in PLACED}
    datum = regs.get("network", {}).get("datum", {}).get("datum_scan")
    wrong_poses = 0
    scan_rows = []  # per placed scan: error against the datum-aligned truth, stated sigmas, how it was placed
    if datum in est and datum in truth:
        Td, Tt = np.asarray(est[datum]["T_project_scan"], float), truth[datum]
        A = from_xyz_rpy([0.0, 0.0, 0.0], [0.0, 0.0, rpy_of(Td)[2] - rpy_of(Tt)[2]])
        A[:3, 3] = Td[:3, 3] - A[:3, :3] @ Tt[:3, 3]
        for i, s in est.items():
            C = None if s.get("covariance") is None else np.asarray(s["covariance"], float)
            if i == datum or i not in truth or C is None or not np.all(np.isfinite(C)) or np.trace(C) <= 0:
                continue
            d = delta(A @ truth[i], np.asarray(s["T_project_scan"], float))
            wrong_poses += _wrong(d, C)
            scan_rows.append(
                {
                    "index": i,
                    "placed_by": s.get("placed_by") or "",
                    "err_mm": 1000 * float(np.linalg.norm(d[:3])),
                    "err_deg": float(np.degrees(np.linalg.norm(d[3:]))),
                    "sigma_mm": 1000 * float(np.sqrt(np.trace(C[:3, :3]))),
                    "nees": _nees(d, C),
                    # the largest error over the 6 axes in its own stated sigma (confidently wrong above 5)
                    "z": float(np.max(np.abs(d) / np.sqrt(np.maximum(np.diag(C), 1e-30)))),
                    "wrong": _wrong(d, C),
                }
            )
    dv, dh = cfg.angular_steps_deg()
    return {
        "profile": prof.name,
        "scene": scene_name,
        "pattern": cfg.pattern + (f"{len(cfg.beam_elevations_deg)}" if cfg.pattern == "multibeam" else ""),
        "noise_10m_mm": 1000 * prof.noise_at_reference_m,
        "a_mm": 1000 * cfg.range_noise_a_m,
        "b_ppm": cfg.range_noise_b_ppm,
        "c_inc": cfg.range_noise_incidence,
        "step_profile_deg": prof.scanner.angular_step_deg,
        "step_deg": [dv, dh],
        "noise_mm": noise_mm,
        "band": band_of(noise_mm),
        "scan_noise_mm": [1000 * x for x in sig_scan],
        "pipeline_noise": piped,
        "scans": len(poses),
        "registered": summ["registered"],
        "scans_total": len(poses),
        "placed_by_prior": by_prior,
        "scan_rows": scan_rows,
        # datum-free: with one scan placed there is no error to speak of
        "rms_t_mm": summ["rms_translation_mm"] if summ["registered"] >= 2 else None,
        "rms_r_deg": summ["rms_rotation_deg"] if summ["registered"] >= 2 else None,
        "pairs": pairs,
        "wrong_poses": int(wrong_poses),
        "failed_reasons": sorted({s.get("reason") or s["status"] for s in poses if s["status"] not in PLACED}),
        "voxel_m": voxel.get("voxel_m"),
        "voxel_reason": voxel.get("reason"),
        "sim_s": t_sim,
        "proc_s": t_proc,
    }


def scene_params(scene_name: str, mode: str, path: Path) -> Path:
    """The params file of a campaign: the scene's bundled preset file (``mode`` config), or that file with
    ``scene_preset: mode`` and without ``voxel_size`` / ``map_voxel_size`` (auto: both follow the first
    scan; a Table 2 name: its voxel), written to ``path``."""
    import yaml

    from tls_registration.io.params import load_params

    f = REPO / "config" / f"{PRESET.get(scene_name, 'small_interior')}.yaml"
    if mode == "config":
        return f
    p = load_params(f)
    p.pop("voxel_size", None)
    p.pop("map_voxel_size", None)
    p["scene_preset"] = mode
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": p}}, sort_keys=False))
    return path


def configured_noise_m(scene_name: str) -> float | None:
    """icp.noise_m of the scene's params preset (the noise the registration assumes without an estimate;
    None where it is an optional override left unset)."""
    from tls_registration.core.settings import Settings
    from tls_registration.io.params import load_params

    f = REPO / "config" / f"{PRESET.get(scene_name, 'small_interior')}.yaml"
    v = Settings.from_params(load_params(f)).icp.noise_m
    return None if v is None else float(v)


def _f(v, f=".2f"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, f)


def report(rs: list[dict], a, note: str) -> str:
    L = []
    P = lambda s="": L.append(s)  # noqa: E731
    P(
        f"{len({r['profile'] for r in rs})} random scanner profiles x {len(a.scenes)} scenes ({', '.join(a.scenes)}), "
        f"the first {a.setups} setups, {a.pps:,} rays per scan; manual priors N(0, {a.prior_m} m) per axis, heading "
        f"N(0, {a.prior_deg} deg), roll / pitch N(0, {a.tilt_deg} deg), stated as such; the scene's params preset "
        + ("" if a.scene_preset == "config" else f"with scene_preset {a.scene_preset} (no voxel_size) ")
        + "(its configured ICP noise: icp.noise_m). Noise = the campaign's median true range noise (1 sigma, along "
        "the ray, the simulator's model at each point's range and incidence). Confidently wrong = error > 5 sigma "
        "of the stated covariance on an axis and > 5 mm / 0.05 deg (pairs: the registrations the network uses, "
        "accepted + flagged; poses: adjusted, datum-aligned)."
    )
    P()
    P("Per profile (scans registered per scene in the order above; pose RMS datum-free):")
    P()
    P(
        "| profile | pattern | noise at 10 m [mm] (a + b r, c) | step [deg] (profile / run) | noise [mm] | "
        "voxel [m] | registered | pose RMS [mm] | RMS / noise | pairs | mean NEES/dof | wrong pairs / poses |"
    )
    P("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for p in dict.fromkeys(r["profile"] for r in rs):
        g = [r for r in rs if r["profile"] == p]
        r0 = g[0]
        prs = [x for r in g for x in r["pairs"]]
        rms = [r["rms_t_mm"] for r in g]
        ratio = [r["rms_t_mm"] / r["noise_mm"] if r["rms_t_mm"] is not None else None for r in g]
        P(
            f"| {p} | {r0['pattern']} | {r0['noise_10m_mm']:.2f} ({r0['a_mm']:.2f} mm + {r0['b_ppm']:.0f} ppm, "
            f"{r0['c_inc']:.2f}) | {r0['step_profile_deg']:.3f} / {r0['step_deg'][0]:.2f} x {r0['step_deg'][1]:.2f} | "
            + " / ".join(_f(r["noise_mm"], ".1f") for r in g)
            + " | "
            + " / ".join(_f(r.get("voxel_m")) for r in g)
            + " | "
            + " / ".join(f"{r['registered']}/{r['scans']}" for r in g)
            + " | "
            + " / ".join(_f(x, ".1f") for x in rms)
            + " | "
            + " / ".join(_f(x, ".1f") for x in ratio)
            + f" | {len(prs)} | {_f(float(np.mean([x['nees'] for x in prs])) if prs else None)} | "
            f"{sum(x['wrong'] for x in prs)} / {sum(r['wrong_poses'] for r in g)} |"
        )
    P()
    P("Per noise band (campaigns by their noise; the issue's bars: >= 95 % registered, pose RMS <= 3 x noise, pair")
    P("NEES/dof in [0.5, 2], no confidently wrong result):")
    P()
    P(
        "| noise band [mm] | campaigns | scans registered (placed by prior: not registered) | "
        "campaigns with RMS <= 3 x noise | median RMS / noise | "
        "pairs | mean NEES/dof | median NEES/dof | max NEES/dof | wrong pairs | wrong poses |"
    )
    P("|---|---|---|---|---|---|---|---|---|---|---|")
    tot = {"n": 0, "reg": 0, "scans": 0, "ok": 0, "prs": [], "wp": 0, "pri": 0}
    for lo, _hi in BANDS:
        b = band_of(lo)
        g = [r for r in rs if r["band"] == b]
        if not g:
            continue
        reg, n = sum(r["registered"] for r in g), sum(r["scans"] for r in g)
        pri = sum(r.get("placed_by_prior", 0) for r in g)
        ratio = [r["rms_t_mm"] / r["noise_mm"] for r in g if r["rms_t_mm"] is not None]
        ok = sum(1 for r in g if r["rms_t_mm"] is not None and r["rms_t_mm"] <= 3 * r["noise_mm"] and r["registered"])
        prs = [x for r in g for x in r["pairs"]]
        ne = [x["nees"] for x in prs]
        wp = sum(r["wrong_poses"] for r in g)
        P(
            f"| {b} | {len(g)} | {reg}/{n} ({100 * reg / max(n, 1):.0f} %; {pri} by prior) | {ok}/{len(g)} | "
            f"{_f(float(np.median(ratio)) if ratio else None, '.1f')} | {len(prs)} | "
            f"{_f(float(np.mean(ne)) if ne else None)} | {_f(float(np.median(ne)) if ne else None)} | "
            f"{_f(float(np.max(ne)) if ne else None, '.3g')} | {sum(x['wrong'] for x in prs)} | {wp} |"
        )
        tot["n"] += len(g)
        tot["reg"] += reg
        tot["scans"] += n
        tot["pri"] += pri
        tot["ok"] += ok
        tot["prs"] += prs
        tot["wp"] += wp
    ne = [x["nees"] for x in tot["prs"]]
    P(
        f"| all | {tot['n']} | {tot['reg']}/{tot['scans']} ({100 * tot['reg'] / max(tot['scans'], 1):.0f} %; "
        f"{tot['pri']} by prior) | "
        f"{tot['ok']}/{tot['n']} | - | {len(ne)} | {_f(float(np.mean(ne)) if ne else None)} | "
        f"{_f(float(np.median(ne)) if ne else None)} | {_f(float(np.max(ne)) if ne else None, '.3g')} | "
        f"{sum(x['wrong'] for x in tot['prs'])} | {tot['wp']} |"
    )
    reasons: dict[str, int] = {}
    for r in rs:  # grouped: the first clause, figures and scan names replaced
        for x in {
            re.sub(r"scan_\d+", "scan_K", re.sub(r"\d+(\.\d+)?", "N", x.split(";")[0]))[:110]
            for x in r["failed_reasons"]
        }:
            reasons[x] = reasons.get(x, 0) + 1
    if reasons:
        P()
        P("Why scans were not registered (campaigns with a scan of that reason, most frequent first):")
        P()
        for x, n in sorted(reasons.items(), key=lambda kv: -kv[1])[:8]:
            P(f"- {n} x `{x}`")
    P()
    P("Noise estimate from the scan against the truth:")
    P()
    P(f"- {note}")
    pn = [(t, x) for r in rs for t, x in zip(r["scan_noise_mm"], r.get("pipeline_noise") or [], strict=False) if x]
    if pn:
        P()
        P(
            "The noise the pipeline measured and used per scan (poses.json `noise`): sigma_m / the scan's median true "
            "noise, and its model (a + b r) (1 + c (1 / cos i - 1)) at the scan's points (their range and true "
            "incidence) / their true noise (median over the points); "
            "fallback = too few planar voxels, the default used:"
        )
        P()
        P(
            "| noise band [mm] | scans | measured | fallback | median sigma_m / true | sigma_m within 20 % | "
            "median model / true | model within 20 % |"
        )
        P("|---|---|---|---|---|---|---|---|")
        for lo, _hi in BANDS:
            rows = [x for t, x in pn if band_of(t) == band_of(lo)]
            ts = [t for t, x in pn if band_of(t) == band_of(lo)]
            if not rows:
                continue
            q = [x["sigma_mm"] / t for t, x in zip(ts, rows, strict=True) if not x["fallback"] and t > 0]
            m = [x["model_ratio"] for x in rows if not x["fallback"] and x["model_ratio"] is not None]
            P(
                f"| {band_of(lo)} | {len(rows)} | {len(q)} | {sum(x['fallback'] for x in rows)} | "
                f"{_f(float(np.median(q)) if q else None)} | {sum(abs(v - 1) <= 0.2 for v in q)}/{len(rows)} | "
                f"{_f(float(np.median(m)) if m else None)} | {sum(abs(v - 1) <= 0.2 for v in m)}/{len(rows)} |"
            )
    # what the code without a noise estimate assumes for every scan: the params preset's icp.noise_m
    P()
    P("For comparison, the configured noise the registration uses for every scan (icp.noise_m of the scene's preset) ")
    P("against the same truth:")
    P()
    P("| noise band [mm] | scans | configured [mm] | median ratio configured / true | within 20 % |")
    P("|---|---|---|---|---|")
    conf = {sc: configured_noise_m(sc) for sc in {r["scene"] for r in rs}}
    if any(v is None for v in conf.values()):
        P("| - | - | not set (icp.noise_m is an override; the measured noise is used) | - | - |")
        conf = {}
    conf = {k: 1000 * v for k, v in conf.items()}
    for lo, _hi in BANDS if conf else ():
        rows = [(t, conf[r["scene"]]) for r in rs for t in r["scan_noise_mm"] if band_of(t) == band_of(lo)]
        if rows:
            q = [c / t for t, c in rows if t > 0]
            P(
                f"| {band_of(lo)} | {len(rows)} | {', '.join(f'{x:g}' for x in sorted({c for _, c in rows}))} | "
                f"{float(np.median(q)):.2f} | {sum(1 for x in q if abs(x - 1) <= 0.2)}/{len(rows)} |"
            )
    P()
    t = sum(r["sim_s"] + r["proc_s"] for r in rs)
    cpu = sum(r.get("cpu_s", 0.0) for r in rs)
    n_re = sum(1 for r in rs if r.get("reused"))
    P(
        f"Simulation + processing {t:.0f} s wall, {cpu:.0f} s CPU over {len(rs)} campaigns "
        f"({cpu / 2 / 60:.1f} min on 2 idle cores)"
        + (f"; {n_re} campaigns' results reused from an earlier run of the same code (--reuse)." if n_re else ".")
    )
    return "\n".join(L)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profiles", type=int, default=20, help="random profiles: seeds 0 .. N-1")
    ap.add_argument("--first-profile", type=int, default=0)
    ap.add_argument("--scenes", nargs="*", default=["two_rooms", "large_hall", "courtyard"])
    ap.add_argument("--setups", type=int, default=5)
    ap.add_argument("--pps", type=int, default=30_000)
    ap.add_argument("--jobs", type=int, default=2, help="campaigns run in parallel (processes)")
    ap.add_argument("--prior-m", type=float, default=0.25)
    ap.add_argument("--prior-deg", type=float, default=4.0, help="heading sigma of the priors")
    ap.add_argument("--tilt-deg", type=float, default=0.5, help="roll / pitch sigma of the priors")
    ap.add_argument("--out", default=str(REPO / "out" / "scanner_profiles"))
    ap.add_argument("--json")
    ap.add_argument(
        "--scene-preset",
        default="config",
        choices=["config", "auto", *VOXEL_PRESETS],
        help="config: each scene's bundled params file as it is; auto or a Table 2 name: that file with this "
        "scene_preset and no voxel_size / map_voxel_size",
    )
    ap.add_argument("--time-limit", type=float, help="start no campaign after this many seconds (a loaded machine)")
    ap.add_argument(
        "--reuse",
        action="store_true",
        help="take a campaign's result from --out if an earlier run left it (same profile, scene, settings and git "
        "tree of tls_registration/ and config/; never with uncommitted changes there)",
    )
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    _, note = noise_estimator()
    print(note, file=sys.stderr)
    a.code = code_version()
    if a.reuse and not a.code:
        print("--reuse: tls_registration/ or config/ has uncommitted changes: every campaign is run", file=sys.stderr)
    jobs = [(k, sc, a, out) for k in range(a.first_profile, a.first_profile + a.profiles) for sc in a.scenes]
    rs = []
    t = time.perf_counter()
    with ProcessPoolExecutor(a.jobs, mp_context=multiprocessing.get_context("spawn")) as ex:
        futs, todo = [], list(jobs)
        # at most --jobs campaigns in flight; none started after --time-limit (results in job order: the output
        # does not depend on --jobs)
        while todo or futs:
            while todo and len([f for f in futs if not f.done()]) < a.jobs:
                if a.time_limit is not None and time.perf_counter() - t > a.time_limit:
                    todo = []
                    break
                futs.append(ex.submit(_worker, todo.pop(0)))
            if not futs:
                break
            if not futs[0].done():
                time.sleep(0.2)
                continue
            r = futs.pop(0).result()
            rs.append(r)
            sc = r["scene"]
            print(
                f"{r['profile']} {sc} ({r['pattern']}, noise {r['noise_mm']:.1f} mm): {r['registered']}/{r['scans']} "
                f"registered, RMS {_f(r['rms_t_mm'])} mm, {len(r['pairs'])} pairs, wrong "
                f"{sum(x['wrong'] for x in r['pairs'])}/{r['wrong_poses']} ({r['sim_s'] + r['proc_s']:.0f} s; "
                f"{len(rs)}/{len(jobs)} at {time.perf_counter() - t:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
    text = report(rs, a, note)
    if len(rs) < len(jobs):
        text = (
            f"**Time limit ({a.time_limit:.0f} s) reached on a loaded machine: {len(rs)} of the {len(jobs)} planned "
            f"campaigns were run; the tables cover those.**\n\n" + text
        )
    print(text)
    if a.json:
        Path(a.json).write_text(json.dumps(rs, indent=1))


if __name__ == "__main__":
    main()
