"""Errors of estimated scan poses against ground truth, datum-free (relative to the first scan)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scan import PLACED
from .transforms import inv, rotation_angle_deg


@dataclass
class PoseError:
    index: int
    id: str
    status: str
    translation_mm: float | None
    rotation_deg: float | None


def relative_errors(
    est: dict[int, np.ndarray], truth: dict[int, np.ndarray], ref: int | None = None
) -> dict[int, tuple[float, float]]:
    """For each scan i in both: the error of its pose relative to scan ``ref`` (default the lowest index):
    E = (T_est_ref^-1 T_est_i)^-1 (T_true_ref^-1 T_true_i); returns {i: (translation m, rotation deg)}."""
    common = sorted(set(est) & set(truth))
    if not common:
        return {}
    ref = common[0] if ref is None else ref
    out = {}
    for i in common:
        rel_e = inv(est[ref]) @ est[i]
        rel_t = inv(truth[ref]) @ truth[i]
        E = inv(rel_e) @ rel_t
        out[i] = (float(np.linalg.norm(E[:3, 3])), rotation_angle_deg(E[:3, :3]))
    return out


def evaluate(scans: list[dict], truth: dict[int, np.ndarray]) -> tuple[list[PoseError], dict]:
    """``scans``: entries of poses.json. Returns per-scan errors and a summary (RMS, max, counts)."""
    est = {s["index"]: s["T_project_scan"] for s in scans if s["T_project_scan"] is not None and s["status"] in PLACED}
    errs = relative_errors(est, truth)
    rows = []
    for s in scans:
        e = errs.get(s["index"])
        rows.append(
            PoseError(
                s["index"], s["id"], s["status"], None if e is None else e[0] * 1000.0, None if e is None else e[1]
            )
        )
    t = np.array([r.translation_mm for r in rows if r.translation_mm is not None])
    r = np.array([r.rotation_deg for r in rows if r.rotation_deg is not None])
    summary = {
        "scans": len(scans),
        "in_truth": len(truth),
        "registered": len(est),
        "rms_translation_mm": float(np.sqrt(np.mean(t**2))) if len(t) else None,
        "max_translation_mm": float(t.max()) if len(t) else None,
        "rms_rotation_deg": float(np.sqrt(np.mean(r**2))) if len(r) else None,
        "max_rotation_deg": float(r.max()) if len(r) else None,
    }
    return rows, summary


def format_table(rows: list[PoseError], summary: dict) -> str:
    lines = [f"{'scan':<10} {'status':<11} {'dt [mm]':>9} {'drot [deg]':>11}"]
    for r in rows:
        t = "-" if r.translation_mm is None else f"{r.translation_mm:9.3f}"
        a = "-" if r.rotation_deg is None else f"{r.rotation_deg:11.5f}"
        lines.append(f"{r.id:<10} {r.status:<11} {t:>9} {a:>11}")
    f = lambda v, fmt: "-" if v is None else format(v, fmt)  # noqa: E731
    lines.append(
        f"registered {summary['registered']}/{summary['scans']} scans; "
        f"RMS {f(summary['rms_translation_mm'], '.3f')} mm, {f(summary['rms_rotation_deg'], '.5f')} deg; "
        f"max {f(summary['max_translation_mm'], '.3f')} mm, {f(summary['max_rotation_deg'], '.5f')} deg "
        "(relative to the first scan)"
    )
    return "\n".join(lines)
