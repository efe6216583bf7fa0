"""Quality reports of a block adjustment that state how each number was computed and its threshold.

* :func:`control_point_table` - residuals of scanned control points against their total-station
  coordinates, summarised as in the guide's Figure 31 (min, max, mean, std, median abs. deviation of
  dX, dY, dZ and the distance).
* :func:`registration_rows`, :func:`scan_rows`, :func:`summary` - AdjustmentResult -> report rows
  (plain dicts / lists, JSON-ready).

Note (guide 6.3.1, "unfair whitewashing"): small control-point residuals alone do not prove a good
network; the summary therefore always carries the partial redundancies (uncontrolled registrations,
dead ends) and the stationing accuracy next to the residual table.
"""

from __future__ import annotations

import math

import numpy as np

from tls_registration.core.adjustment import RHO_MGON, AdjustmentResult

__all__ = ["control_point_residuals", "control_point_table", "registration_rows", "scan_rows", "summary"]

MAD_TO_STD = 1.482602218505602  # 1 / Phi^-1(3/4): MAD of a normal sample -> its std


def control_point_residuals(result: AdjustmentResult, include_unused: bool = False) -> list[dict]:
    """One row per scanned control point: d = T_project_scan p_scan - X_known (project frame, metres)."""
    rows = []
    for cp in result.control_points:
        if not cp["used"] and not include_unused:
            continue
        d = np.asarray(cp["X_scan"]) - np.asarray(cp["X_known"])
        rows.append(
            {
                "target": cp["target"],
                "scan": cp["scan"],
                "id": cp["id"],
                "used": cp["used"],
                "dX": float(d[0]),
                "dY": float(d[1]),
                "dZ": float(d[2]),
                "dist": float(np.linalg.norm(d)),
                "method": "adjusted pose applied to the scanned target minus its total-station "
                "coordinates: d = R p_scan + t - X_known",
            }
        )
    return rows


def control_point_table(result_or_rows, include_unused: bool = False) -> dict:
    """Figure 31 table: for dX, dY, dZ and dist the minimum, maximum, mean, standard deviation and
    median absolute deviation (also scaled to a std), plus the count."""
    rows = (
        control_point_residuals(result_or_rows, include_unused)
        if isinstance(result_or_rows, AdjustmentResult)
        else list(result_or_rows)
    )
    cols = ("dX", "dY", "dZ", "dist")
    table = {
        "n": len(rows),
        "unit": "m",
        "columns": list(cols),
        "rows": {},
        "method": {
            "minimum": "min(d)",
            "maximum": "max(d)",
            "mean": "mean(d)",
            "std": "sample standard deviation (n - 1)",
            "median_abs_dev": "median(|d - median(d)|)",
            "median_abs_dev_std": "1.4826 median(|d - median(d)|) (robust std)",
        },
    }
    if not rows:
        return table
    data = {c: np.array([r[c] for r in rows]) for c in cols}
    for stat, fn in (
        ("minimum", np.min),
        ("maximum", np.max),
        ("mean", np.mean),
        ("std", lambda x: np.std(x, ddof=1) if len(x) > 1 else float("nan")),
        ("median_abs_dev", lambda x: np.median(np.abs(x - np.median(x)))),
        ("median_abs_dev_std", lambda x: MAD_TO_STD * np.median(np.abs(x - np.median(x)))),
    ):
        table["rows"][stat] = {c: float(fn(data[c])) for c in cols}
    return table


def format_control_point_table(table: dict) -> str:
    """The table as text, laid out like the guide's Figure 31."""
    names = {
        "minimum": "Minimum deviation",
        "maximum": "Maximum deviation",
        "mean": "Mean deviation",
        "std": "Standard deviation",
        "median_abs_dev_std": "Median abs. dev. (std)",
    }
    lines = [f"{'':26s}" + "".join(f"{c + ' [m]':>11s}" for c in table["columns"])]
    for k, label in names.items():
        if k in table["rows"]:
            lines.append(f"{label:26s}" + "".join(f"{table['rows'][k][c]:11.4f}" for c in table["columns"]))
    lines.append(f"({table['n']} scanned control points)")
    return "\n".join(lines)


def registration_rows(result: AdjustmentResult, critical_w: float = 3.29) -> list[dict]:
    """One row per accepted registration: residual sizes, max |w| with its test, partial redundancy."""
    rows = []
    for o in result.registration_results():
        w = o.w_max
        rows.append(
            {
                "id": o.id,
                "scans": list(o.scans),
                "residual_translation_mm": {
                    "value": float(1000 * np.linalg.norm(o.v[:3])),
                    "method": "1000 |v_xyz| (adjusted minus registered, frame of scan i)",
                },
                "residual_rotation_mgon": {
                    "value": float(RHO_MGON * np.linalg.norm(o.v[3:])),
                    "method": "|v_rot| in mgon",
                },
                "w_max": {
                    "value": None if not math.isfinite(w) else float(w),
                    "threshold": critical_w,
                    "passed": None if not math.isfinite(w) else bool(w <= critical_w),
                    "method": "max normalised residual |w| = |v| / (s0 sqrt(qvv)) over the 6 components",
                },
                "partial_redundancy": {
                    "value": o.r_mean,
                    "sum": o.r_sum,
                    "class": o.controlled,
                    "threshold": 0.01,
                    "method": "mean of r_i = (Q_vv P)_ii over the 6 components",
                },
                "group_test": o.group_test,
            }
        )
    return rows


def scan_rows(result: AdjustmentResult, required_mm: float | None = None) -> list[dict]:
    """One row per scan: stationing accuracy (and whether it meets ``required_mm``), dead-end flag."""
    dead = {d["scan"]: d for d in result.dead_ends}
    rows = []
    for k, st in result.stationing.items():
        row = {
            "scan": k,
            "position_mm": st["position_mm"],
            "xyz_mm": st["xyz_mm"],
            "orientation_mgon": st["orientation_mgon"],
            "orientation_deg": st["orientation_deg"],
            "fixed": st["fixed"],
            "method": st["method"],
            "dead_end": dead.get(k),
        }
        if required_mm is not None:
            row["meets_requirement"] = {
                "value": st["position_mm"]["value"],
                "threshold": required_mm,
                "passed": bool(st["position_mm"]["value"] <= required_mm),
                "method": "3D stationing sigma <= required accuracy",
            }
        rows.append(row)
    return rows


def summary(result: AdjustmentResult) -> dict:
    """The network-level quality figures with their methods and thresholds."""
    return {
        "mode": result.mode,
        "datum": result.datum,
        "redundancy": result.redundancy,
        "variance_factor": result.variance_factor,
        "global_test": result.global_test,
        "data_snooping": result.snooping,
        "rejected": result.rejected,
        "uncontrolled_registrations": result.uncontrolled,
        "dead_end_scans": result.dead_ends,
        "unconnected_scans": result.unconnected,
        "control_points": control_point_table(result),
        "warnings": result.warnings,
        "iterations": result.iterations,
        "converged": result.converged,
        "cluster": result.cluster,
    }
