"""Real scans with reference poses (../shared/realdata beside the repository, read in place) through the offline path.

    .venv/bin/python bench/realdata.py [--root DIR] [--seeds N] [--no-yardsticks]

Each folder's PLY scans are read by io/scan_files.py and registered one after the other by an app Session
(the code `tls-registration process` runs) at the default configuration (no ``icp.noise_m``: the scans'
own measured noise), with manual priors drawn from the reference poses at 0.15 m (xyz), 0.5 deg (roll,
pitch) and 3 deg (yaw) 1-sigma, stated with those sigmas; the first scan is the datum at its reference
pose. Per scan: the error of its pose relative to the first scan against the reference, the stated
sigma (block adjustment), NEES/dof (error^T C^-1 error / 6) and the status; a "confidently wrong"
scan has an error > 5 stated sigma and > 5 mm / 0.05 deg. The references are themselves only good to a
few cm / ~1 deg (robot hall) and ~2 cm / 0.25 deg (lidar pair, realdata README), so errors below that
are noise in the truth and the NEES there bounds the stated sigma only from below.

Side by side, if /tmp/benchenv has small_gicp (never a project dependency): small_gicp's GICP from the
same priors (chain: each scan to the one before), and kiss-icp's adaptive-threshold registration and
its voxel downsampling (both scan-to-scan, from the same priors).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

#: the shared real scans beside the repository (the project's `../shared/realdata`), or TLS_REALDATA
ROOT = Path(os.environ.get("TLS_REALDATA", REPO.parent / "shared" / "realdata"))
#: folder -> (the reference's accuracy: translation m, rotation deg), from the realdata README
FOLDERS = {"robot_hall_3dtk": (0.05, 1.0), "mobile_lidar_pair": (0.02, 0.25)}
PRIOR_SIGMA_XYZ_M = 0.15
PRIOR_SIGMA_RPY_DEG = (0.5, 0.5, 3.0)
BENCHENV = Path("/tmp/benchenv/bin/python")


def load_folder(folder: Path):
    """(points per scan (float64, scanner frame), reference poses T_world_scan) of a realdata folder."""
    from tls_registration.io.scan_files import read_scan_file

    truth = json.loads((folder / "truth.json").read_text())
    pts, T = [], []
    for s in truth["scans"]:
        e = read_scan_file(folder / s["file"])[0]
        pts.append(np.asarray(e.points, float))
        T.append(np.asarray(s["T_world_scan"], float))
    return pts, T


def perturbed(T: np.ndarray, rng) -> np.ndarray:
    """T moved by a draw of the stated prior sigmas (translation, then roll/pitch/yaw in the world axes)."""
    d = rng.normal(size=3) * PRIOR_SIGMA_XYZ_M
    a = np.radians(rng.normal(size=3) * np.asarray(PRIOR_SIGMA_RPY_DEG))
    P = np.eye(4)
    P[:3, :3] = Rotation.from_euler("xyz", a).as_matrix()
    out = P @ T
    out[:3, 3] = T[:3, 3] + d
    return out


def priors_of(T_ref: list[np.ndarray], seed: int) -> list[np.ndarray]:
    """The priors: scan 0 at its reference pose (the datum), the others perturbed (fixed seed)."""
    rng = np.random.default_rng(seed)
    return [T_ref[0]] + [perturbed(T, rng) for T in T_ref[1:]]


def run_session(pts: list[np.ndarray], priors: list[np.ndarray], params: dict | None = None):
    """The scans through one app Session (the offline path after the bag decode), manual priors at
    the stated sigmas; returns the session."""
    from tls_registration.app.session import Session
    from tls_registration.core.scan import Scan

    manual = [
        {
            "index": i,
            "stamp_ns": None,
            "T": T,
            "sigma_xyz_m": [PRIOR_SIGMA_XYZ_M] * 3,
            "sigma_rpy_deg": list(PRIOR_SIGMA_RPY_DEG),
        }
        for i, T in enumerate(priors)
    ]
    s = Session(params or {}, priors=manual)
    for i, p in enumerate(pts):
        s.on_scan(Scan(index=s.new_index(), stamp_ns=(i + 1) * 10**9, points=p, frame_id="scanner"))
    s.network_outputs((len(pts) + 1) * 10**9, full=True)
    return s


def pose_error(T_est0, T_est, T_ref0, T_ref) -> np.ndarray:
    """delta (x y z rx ry rz; m, rad) of the pose relative to the first scan, estimated vs reference, in
    the first scan's axes."""
    from tls_registration.core.transforms import delta

    return delta(np.linalg.inv(T_est0) @ T_est, np.linalg.inv(T_ref0) @ T_ref)


def reference_covariance(acc_t_m: float, acc_r_deg: float) -> np.ndarray:
    """The covariance of a reference pose of the stated accuracy (the realdata README's figure read as the
    RMS length of its 3-D error: acc / sqrt(3) per axis): the difference of our pose and the reference has
    the covariance C + C_ref, so its NEES says whether our sigma is consistent with the difference, not
    whether the reference is exact."""
    return np.diag([(acc_t_m / np.sqrt(3.0)) ** 2] * 3 + [np.radians(acc_r_deg / np.sqrt(3.0)) ** 2] * 3)


def evaluate(session, T_ref: list[np.ndarray], C_ref: np.ndarray | None = None) -> list[dict]:
    """Per scan after the first: error vs the reference, stated sigmas, NEES/dof (with ``C_ref``: also
    against C + C_ref, ``nees_ref``), status."""
    st = session.state
    scans = {s.index: s for s in st.scans}
    rows = []
    T0 = scans[0].T
    for i in range(1, len(T_ref)):
        s = scans.get(i)
        row = {"scan": i, "status": None if s is None else s.status, "reason": "" if s is None else s.reason}
        noise = session.registration.noise.get(i)
        row["noise_mm"] = None if noise is None else 1e3 * noise.sigma_m
        if s is None or s.T is None or s.covariance is None or T0 is None:
            rows.append(row)
            continue
        e = pose_error(T0, s.T, T_ref[0], T_ref[i])
        # the stated covariance of the pose relative to the datum: the datum scan's own is ~0 (held), so the
        # scan's stationing covariance, rotated into the first scan's axes
        R0 = T0[:3, :3]
        Rb = np.kron(np.eye(2), R0.T)
        C = Rb @ np.asarray(s.covariance, float) @ Rb.T
        sig = np.sqrt(np.maximum(np.diag(C), 0))
        try:
            nees = float(e @ np.linalg.solve(C, e)) / 6.0
        except np.linalg.LinAlgError:
            nees = float("nan")
        nees_ref = float("nan") if C_ref is None else float(e @ np.linalg.solve(C + C_ref, e)) / 6.0
        dt, dr = float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:])))
        st_t = float(np.sqrt(np.trace(C[:3, :3])))
        st_r = float(np.degrees(np.sqrt(np.trace(C[3:, 3:]))))
        wrong = bool((dt > 5 * st_t and dt > 0.005) or (dr > 5 * st_r and dr > 0.05))
        row |= {
            "dt_m": dt,
            "dr_deg": dr,
            "sigma_t_m": st_t,
            "sigma_r_deg": st_r,
            "sigmas": sig,
            "nees": nees,
            "nees_ref": nees_ref,
        }
        row["confidently_wrong"] = wrong
        rows.append(row)
    return rows


# ------------------------------------------------------------------------------- the yardsticks
_YARDSTICK = r"""
import json, sys, time
import numpy as np
out = {}
d = np.load(sys.argv[1])
n = int(d["n"])
pts = [d[f"p{i}"] for i in range(n)]
pri = [d[f"T{i}"] for i in range(n)]
try:
    import small_gicp
    res = []
    T_prev = pri[0]
    for i in range(1, n):
        t0 = time.perf_counter()
        T_init = np.linalg.inv(pri[i - 1]) @ pri[i]
        r = small_gicp.align(pts[i - 1], pts[i], init_T_target_source=T_init, registration_type="GICP",
                             downsampling_resolution=0.25, max_correspondence_distance=1.0, num_threads=2)
        res.append({"T": r.T_target_source.tolist(), "converged": bool(r.converged), "s": time.perf_counter() - t0})
    out["small_gicp"] = res
except Exception as e:
    out["small_gicp_error"] = repr(e)
try:
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP
    from kiss_icp.voxelization import voxel_down_sample
    res = []
    for i in range(1, n):
        t0 = time.perf_counter()
        cfg = KISSConfig()
        cfg.data.max_range = 100.0
        cfg.data.min_range = 0.0
        cfg.data.deskew = False
        cfg.mapping.voxel_size = 0.25
        k = KissICP(cfg)
        k.register_frame(pts[i - 1], np.zeros(len(pts[i - 1])))
        # the second frame from the prior: kiss-icp predicts with its constant-velocity model (none yet),
        # so the source is given in the first scan's frame by the prior
        T_init = np.linalg.inv(pri[i - 1]) @ pri[i]
        src = pts[i] @ T_init[:3, :3].T + T_init[:3, 3]
        k.register_frame(src, np.zeros(len(src)))
        T = k.last_pose @ T_init
        res.append({"T": T.tolist(), "s": time.perf_counter() - t0})
    out["kiss_icp"] = res
except Exception as e:
    out["kiss_icp_error"] = repr(e)
print(json.dumps(out))
"""


def yardsticks(pts, priors, python: Path = BENCHENV) -> dict:
    """small_gicp and kiss-icp scan-to-scan from the same priors, in their own venv (None without it)."""
    if not python.exists():
        return {}
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "in.npz"
        np.savez(f, n=len(pts), **{f"p{i}": p for i, p in enumerate(pts)}, **{f"T{i}": T for i, T in enumerate(priors)})
        r = subprocess.run([str(python), "-c", _YARDSTICK, str(f)], capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1] if r.stderr else "failed"}
    return json.loads(r.stdout.strip().splitlines()[-1])


def chain_errors(rel: list[np.ndarray], T_ref: list[np.ndarray]) -> list[tuple[float, float]]:
    """(dt m, drot deg) of the chained relative poses against the reference, relative to the first scan."""
    T = np.eye(4)
    out = []
    for i, R in enumerate(rel, start=1):
        T = T @ R
        e = pose_error(np.eye(4), T, T_ref[0], T_ref[i])
        out.append((float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:])))))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=ROOT)
    ap.add_argument("--seeds", type=int, default=3, help="prior draws per folder (seeds 0..N-1)")
    ap.add_argument("--no-yardsticks", action="store_true")
    a = ap.parse_args(argv)
    if not a.root.is_dir():
        print(f"(no real data at {a.root}: nothing to run)")
        return 0
    print(
        f"Priors: the reference poses perturbed by N(0, {PRIOR_SIGMA_XYZ_M} m) per axis and N(0, "
        f"{PRIOR_SIGMA_RPY_DEG[0]} / {PRIOR_SIGMA_RPY_DEG[1]} / {PRIOR_SIGMA_RPY_DEG[2]} deg) in roll / pitch / "
        "yaw, stated with these sigmas; scan 0 = the datum at its reference pose. Default configuration "
        "(no icp.noise_m). dt / drot: error of the pose relative to scan 0 against the reference; sigma: the "
        "stated (block adjustment) sigma, sqrt(trace); NEES = e^T C^-1 e / 6; NEES incl. ref. = e^T (C + C_ref)^-1 e / "
        "6 with C_ref the reference's stated accuracy (README) as acc / sqrt(3) per axis: the difference of two "
        "uncertain poses; wrong = error > 5 sigma and "
        "> 5 mm / 0.05 deg.\n"
    )
    print(
        "| data | seed | scan | noise [mm] | status | dt [mm] | sigma t [mm] | drot [deg] | sigma rot [deg] | "
        "NEES/dof | NEES/dof incl. ref. | wrong | small_gicp dt [mm] / drot [deg] | kiss-icp dt [mm] / drot [deg] | "
        "time [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    n_reg = n_all = n_wrong = 0
    cmp: dict[str, list] = {"ours": [], "small_gicp": [], "kiss_icp": []}  # (dt, drot) per scan and seed
    for name, (acc_t, acc_r) in FOLDERS.items():
        folder = a.root / name
        if not folder.is_dir():
            continue
        pts, T_ref = load_folder(folder)
        for seed in range(a.seeds):
            priors = priors_of(T_ref, seed)
            t0 = time.perf_counter()
            s = run_session(pts, priors)
            dt_s = time.perf_counter() - t0
            rows = evaluate(s, T_ref, reference_covariance(acc_t, acc_r))
            ys = {} if a.no_yardsticks else yardsticks(pts, priors)
            sg = chain_errors([np.array(r["T"]) for r in ys.get("small_gicp", [])], T_ref)
            kc = kiss_chain = []
            if "kiss_icp" in ys:
                # kiss-icp's poses are of each scan relative to the one before: chain them
                kiss_chain = [np.array(r["T"]) for r in ys["kiss_icp"]]
                kc = chain_errors(kiss_chain, T_ref)
            for k, r in enumerate(rows):
                n_all += 1
                ok = r["status"] in ("registered", "flagged")
                n_reg += ok
                n_wrong += bool(r.get("confidently_wrong"))
                if "dt_m" in r:
                    cmp["ours"].append((name, r["dt_m"], r["dr_deg"]))
                if k < len(sg):
                    cmp["small_gicp"].append((name, *sg[k]))
                if k < len(kc):
                    cmp["kiss_icp"].append((name, *kc[k]))
                y1 = f"{sg[k][0] * 1e3:.1f} / {sg[k][1]:.3f}" if k < len(sg) else "-"
                y2 = f"{kc[k][0] * 1e3:.1f} / {kc[k][1]:.3f}" if k < len(kc) else "-"
                if "dt_m" in r:
                    print(
                        f"| {name} | {seed} | {r['scan']} | {r['noise_mm']:.2f} | {r['status']} | "
                        f"{r['dt_m'] * 1e3:.1f} | "
                        f"{r['sigma_t_m'] * 1e3:.1f} | {r['dr_deg']:.3f} | {r['sigma_r_deg']:.3f} | {r['nees']:.2f} | "
                        f"{r['nees_ref']:.2f} | "
                        f"{'yes' if r['confidently_wrong'] else 'no'} | {y1} | {y2} | {dt_s:.1f} |"
                    )
                else:
                    print(
                        f"| {name} | {seed} | {r['scan']} | - | {r['status']} | - | - | - | - | - | - | - | {y1} | "
                        f"{y2} | "
                        f"{dt_s:.1f} |"
                    )
            if "error" in ys or "small_gicp_error" in ys or "kiss_icp_error" in ys:
                print(f"\n(yardstick errors: {ys})\n")
        print(f"\n{name}: reference accuracy {acc_t * 1e3:.0f} mm / {acc_r} deg (realdata README)\n")
    print(f"\n{n_reg} of {n_all} scans registered, {n_wrong} confidently wrong.\n")
    print("RMS error against the reference over the seeds (mm / deg), each method from the same priors:\n")
    print("| data | ours | small_gicp GICP (0.25 m) | kiss-icp (adaptive threshold, 0.25 m voxels) |")
    print("|---|---|---|---|")
    for name in FOLDERS:
        cells = []
        for m in ("ours", "small_gicp", "kiss_icp"):
            e = np.array([(t, r) for n, t, r in cmp[m] if n == name])
            cells.append(
                "-"
                if not len(e)
                else f"{np.sqrt(np.mean(e[:, 0] ** 2)) * 1e3:.1f} / {np.sqrt(np.mean(e[:, 1] ** 2)):.3f}"
            )
        print(f"| {name} | " + " | ".join(cells) + " |")
    ours = {(n, i % 10**6): (t, r) for i, (n, t, r) in enumerate(cmp["ours"])}
    kiss = {(n, i % 10**6): (t, r) for i, (n, t, r) in enumerate(cmp["kiss_icp"])}
    if kiss:
        wins = sum(1 for k in kiss if k in ours and kiss[k][0] < ours[k][0] and kiss[k][1] < ours[k][1])
        print(
            f"\nkiss-icp closer to the reference than ours in translation and rotation on {wins} of {len(kiss)} scans."
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
