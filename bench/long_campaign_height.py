"""The height of a long traverse against its stated sigma: a recorded cut of long_building_1000 re-adjusted.

    .venv/bin/python bench/long_campaign_height.py [--session out/long_campaign/long_building_1000/session.mcap]
        [--bag out/long_campaign/long_building_1000_30000.mcap] [--setups 150 550] [--json FILE]

The session of a `process` run of long_building_1000 (bench/long_campaign.py --keep-bag; finished, stopped or
still running: recovered first) holds each scan's prior (/tls/prealignment: its roll and pitch are the
scan's inclination observation) and the accepted pairwise registrations (/tls/registrations).  For each
``--setups`` K the first K setups are re-adjusted from them (core/network ``Network``: the registrations, the
inclinations, the levelled datum, data snooping; started at the session's last poses) twice: with the
inclinations independent (``adjustment.common_tilt: false``, the model before) and with the tilt common to
them as an unknown held by its prior (the default, core/adjustment/observations.py ``CommonTiltPrior``).
Printed, against the truth of the bag (moved onto the datum: scan 0's position and heading):

* the cause: the prior inclinations' errors about the project axes - their mean against the standard error
  of that mean (a mean many standard errors off zero is a tilt common to all setups, which independent
  inclinations average down as if it were noise), RMS, stated sigma, NEES/dof; and the registrations' NEES
  per direction (parent frame; and their project-frame vertical and tilt);
* per model: the poses' NEES per direction (height z), the largest |e_z| / sigma_z, the confidently wrong
  count (> 5 sigma on a component and > 5 mm / 0.05 deg), by blocks of 50 setups.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

DEG = np.pi / 180.0
REPO = Path(__file__).resolve().parent.parent
BENCH = Path(__file__).resolve().parent
OUT = REPO / "out" / "long_campaign"


def tilt_errors(priors: dict, truth: dict) -> np.ndarray:
    """Per scan (index, ex, ey, sigma) of the prior's tilt error (rad, project frame rotation vector
    R_prior R_true^T, its horizontal part) and the inclination sigma the adjustment weights it with."""
    from scipy.spatial.transform import Rotation

    from tls_registration.core.prealignment import inclination_variance

    rows = []
    for i, (T, C) in sorted(priors.items()):
        if i in truth and i > 0:
            e = Rotation.from_matrix(T[:3, :3] @ truth[i][:3, :3].T).as_rotvec()
            rows.append((i, e[0], e[1], np.sqrt(inclination_variance(C))))
    return np.array(rows)


def pair_nees(regs: dict, truth: dict) -> dict:
    """NEES per component of the registrations (parent frame) and of their project-frame vertical and tilt."""
    from tls_registration.core.transforms import delta

    z, zv = [], []
    for (a, b), (T, C) in regs.items():
        if a in truth and b in truth:
            e = delta(T, np.linalg.inv(truth[a]) @ truth[b])
            z.append(e / np.sqrt(np.diag(C)))
            R = truth[a][:3, :3]
            Ct, Cr = R @ C[:3, :3] @ R.T, R @ C[3:, 3:] @ R.T
            et, er = R @ e[:3], R @ e[3:]
            zv.append((et[2] / np.sqrt(Ct[2, 2]), er[0] / np.sqrt(Cr[0, 0]), er[1] / np.sqrt(Cr[1, 1])))
    z, zv = np.array(z), np.array(zv)
    return {
        "n": len(z),
        "nees": dict(zip(("x", "y", "z", "rx", "ry", "rz"), np.mean(z**2, axis=0).round(2).tolist())),
        "nees_vertical": float(np.mean(zv[:, 0] ** 2)),
        "nees_tilt": float(np.mean(zv[:, 1:] ** 2)),
    }


def read_session(session: Path, upto: int | None = None) -> tuple[dict, dict, dict]:
    """(poses, priors, registrations) of a session.mcap, each {index or (a, b): (T, C)}: the latest pose of
    every scan on /tls/scan_poses, the priors (/tls/prealignment), the registrations (/tls/registrations).
    ``upto``: only what was written before scan ``upto`` came in (its /tls/scans message): the state of the
    run after its first ``upto`` setups, for a run stopped later or still running (the file recovered first,
    io/recover.py)."""
    import shutil
    import tempfile

    from tls_registration.core.scan import scan_index
    from tls_registration.io import messages as M
    from tls_registration.io.bags import BagReader
    from tls_registration.io.recover import recover

    with tempfile.TemporaryDirectory() as tmp:
        cut, rec = Path(tmp) / "cut.mcap", Path(tmp) / "rec.mcap"
        shutil.copyfile(session, cut)  # the run may still be writing it
        recover(cut, rec)
        poses, priors, regs = {}, {}, {}
        for m in BagReader(rec, ["/tls/prealignment", "/tls/registrations", "/tls/scan_poses", "/tls/scans"]):
            if m.topic == "/tls/scans":
                if upto is not None and scan_index(M.cdr_frame_id(m.data)) >= upto:
                    break
                continue
            _, fr, ch, T, C = M.read_odometry(m.decode())
            if m.topic == "/tls/prealignment":
                priors[scan_index(ch)] = (T, C)
            elif m.topic == "/tls/registrations":
                regs[(scan_index(fr), scan_index(ch))] = (T, C)
            else:
                poses[scan_index(ch)] = (T, C)
    if upto is not None:
        priors = {i: v for i, v in priors.items() if i < upto}
    return poses, priors, regs


def readjust(poses: dict, priors: dict, regs: dict, k: int, common_tilt: bool):
    """The network of the first ``k`` setups from the recorded priors and registrations, adjusted once."""
    from tls_registration.core.network import Network

    net = Network({"adjustment": {"common_tilt": common_tilt}})
    for i in range(k):
        T, C = priors[i]
        net.add_scan(i, i, T, C)
        if i == 0:
            net.add_inclination(0, T, C, measured=True)
            net.set_datum(0, poses[0][0])
            continue
        for (a, b), (Tab, Cab) in regs.items():
            if b == i and a < k:
                start = poses[b][0] if b in poses else None
                net.add_registration(a, b, Tab, Cab, {"values": {"status": "accepted"}}, T_b_initial=start)
        net.add_inclination(i, T, C, measured=True)
    return net.adjust()


def pose_figures(state, truth: dict) -> dict:
    """The adjusted poses against the truth (moved onto the datum, scan 0): NEES per direction, height by
    blocks of 50 setups, the confidently wrong count."""
    from campaign_profiles import _truth_on_datum

    from tls_registration.core.transforms import delta

    est = {s.index: s.T for s in state.scans if s.T is not None}
    moved = _truth_on_datum(truth, est, 0)
    per = []
    for s in state.scans:
        if s.index == 0 or s.T is None or s.covariance is None:
            continue
        e = delta(moved[s.index], s.T)
        sig = np.sqrt(np.diag(s.covariance))
        z = e / sig
        wrong = np.max(np.abs(z)) > 5.0 and (np.linalg.norm(e[:3]) > 0.005 or np.linalg.norm(e[3:]) > 0.05 * DEG)
        per.append((s.index, *z, e[2] * 1e3, sig[2] * 1e3, float(wrong), np.linalg.norm(e[:3]) * 1e3))
    P = np.array(per)
    blocks = []
    for a in range(0, int(P[:, 0].max()) + 1, 50):
        p = P[(P[:, 0] >= a) & (P[:, 0] < a + 50)]
        if len(p):
            blocks.append(
                {
                    "setups": f"{a}-{a + 49}",
                    "nees_z": float(np.mean(p[:, 3] ** 2)),
                    "max_z": float(np.max(np.abs(p[:, 3]))),
                    "err_z_mm": float(np.mean(p[:, 7])),
                    "sigma_z_mm": float(np.median(p[:, 8])),
                    "wrong": int(p[:, 9].sum()),
                }
            )
    return {
        "scans": len(P) + 1,
        "rms_mm": float(np.sqrt(np.mean(P[:, 10] ** 2))),
        "wrong": int(P[:, 9].sum()),
        "nees": dict(zip(("x", "y", "z", "rx", "ry", "rz"), np.mean(P[:, 1:7] ** 2, axis=0).round(2).tolist())),
        "max_z": float(np.max(np.abs(P[:, 3]))),
        "max_any": float(np.max(np.abs(P[:, 1:7]))),
        "blocks": blocks,
    }


def cause_figures(priors: dict, regs: dict, truth: dict, k: int) -> dict:
    """The prior inclinations' errors (project axes) and the registrations' NEES of the first ``k`` setups."""
    E = tilt_errors({i: v for i, v in priors.items() if i < k}, truth)
    mean = E[:, 1:3].mean(axis=0)
    sem = E[:, 1:3].std() / np.sqrt(len(E))
    return {
        "tilt": {
            "mean_mrad": (mean * 1e3).round(4).tolist(),
            "sem_mrad": float(sem * 1e3),
            "mean_in_sem": (mean / sem).round(1).tolist(),
            "rms_mrad": float(np.sqrt(np.mean(E[:, 1:3] ** 2)) * 1e3),
            "sigma_mrad": float(np.median(E[:, 3]) * 1e3),
            "nees": float(np.mean((E[:, 1:3] / E[:, 3:4]) ** 2)),
        },
        "pairs": pair_nees({ab: v for ab, v in regs.items() if max(ab) < k}, truth),
    }


def report(r: dict) -> str:
    t, p = r["tilt"], r["pairs"]
    lines = [
        f"First {r['setups']} setups: prior inclinations' error mean (x, y) {t['mean_mrad']} mrad = "
        f"{t['mean_in_sem']} standard errors of the mean ({t['sem_mrad']:.4f} mrad); RMS {t['rms_mrad']:.4f} "
        f"mrad per setup, stated sigma {t['sigma_mrad']:.4f} mrad, NEES/dof {t['nees']:.2f}. Registrations "
        f"({p['n']}): NEES {p['nees']}; project vertical {p['nees_vertical']:.2f}, tilt {p['nees_tilt']:.2f}.",
        "",
        "| model | RMS [mm] | pose NEES x / y / z / rx / ry / rz | max e_z/sigma_z | confidently wrong |",
        "|---|---|---|---|---|",
    ]
    for name, m in (("independent inclinations (before)", r["independent"]), ("common tilt (after)", r["common"])):
        n = m["nees"]
        lines.append(
            f"| {name} | {m['rms_mm']:.1f} | {n['x']} / {n['y']} / **{n['z']}** / {n['rx']} / {n['ry']} / {n['rz']} "
            f"| {m['max_z']:.1f} | {m['wrong']} |"
        )
    lines += [
        "",
        "| setups | height NEES before / after | mean e_z [mm] | sigma_z [mm] before / after | "
        "confidently wrong before / after |",
        "|---|---|---|---|---|",
    ]
    for a, b in zip(r["independent"]["blocks"], r["common"]["blocks"]):
        lines.append(
            f"| {a['setups']} | {a['nees_z']:.2f} / {b['nees_z']:.2f} | {a['err_z_mm']:.2f} | "
            f"{a['sigma_z_mm']:.2f} / {b['sigma_z_mm']:.2f} | {a['wrong']} / {b['wrong']} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", default=str(OUT / "long_building_1000" / "session.mcap"))
    ap.add_argument("--bag", default=str(OUT / "long_building_1000_30000.mcap"))
    ap.add_argument("--setups", type=int, nargs="+", default=[150, 550])
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    sys.path.insert(0, str(BENCH))
    from tls_registration.sim.bag import read_truth

    truth = {int(i): np.asarray(T) for i, T in read_truth(a.bag).items()}
    poses, priors, regs = read_session(Path(a.session))
    out = []
    for k in a.setups:
        k = min(k, len(priors), len(poses))
        t0 = time.perf_counter()
        r = {"setups": k} | cause_figures(priors, regs, truth, k)
        r["independent"] = pose_figures(readjust(poses, priors, regs, k, False), truth)
        r["common"] = pose_figures(readjust(poses, priors, regs, k, True), truth)
        r["seconds"] = time.perf_counter() - t0
        out.append(r)
        print(report(r) + "\n", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
