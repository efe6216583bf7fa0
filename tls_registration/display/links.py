"""Per link what the crew reads on tap (overlap, cloud-to-cloud distance, redundancy, effect) and the
bundle summary line of the whole network, in plain words (ROS-free).

The figures come from the ICP stage's pair record (overlap, RMS of the fit), the adjuster's record
(partial redundancy, residual, the effect of removing the link) and, where the display holds both
scans' points, its own cloud-to-cloud measure at the adjusted poses (display/slices.py)."""

from __future__ import annotations

import math

from .network import RegView, as_float


def link_row(g: RegView, figs: dict | None) -> dict:
    """The link's figures for the page: ``ov`` overlap (0..1), ``md`` / ``p95`` cloud-to-cloud median
    and 95 % (mm), ``res`` adjustment residual (mm), ``fx`` effect of removing it (mm)."""
    ov = as_float(g.icp.get("overlap", g.values.get("overlap")))
    out = {
        "ov": None,
        "md": None,
        "p95": None,
        "res": as_float(g.values.get("residual_translation_mm")),
        "fx": as_float(g.values.get("effect_mm")),
        "rms": as_float(g.icp.get("rms_mm")),
    }
    if figs is not None and figs.get("n"):
        out["ov"] = round(figs["overlap"], 3)
        out["md"] = None if figs["median_mm"] is None else round(figs["median_mm"], 2)
        out["p95"] = None if figs["p95_mm"] is None else round(figs["p95_mm"], 2)
    elif ov is not None:
        out["ov"] = round(ov, 3)
    return out


def global_words(gt: dict) -> str:
    """The global test in words (its statistic stays in the details)."""
    if not gt:
        return "not tested yet"
    if gt.get("passed") is not False:
        return "the links agree with their stated uncertainties"
    v, dof, lo = as_float(gt.get("value")), as_float(gt.get("dof")), as_float(gt.get("lower"))
    if v is not None and dof and lo is not None and v < lo:
        return f"the stated uncertainties look pessimistic (by about {math.sqrt(dof / max(v, 1e-12)):.1f}\u00d7)"
    if v is not None and dof:
        return f"the links disagree more than their uncertainties allow (by about {math.sqrt(v / dof):.1f}\u00d7)"
    return "the links disagree more than their uncertainties allow"


def bundle_summary(rows: list[dict], gt: dict) -> dict:
    """One line for the whole network: how many links, the cloud-to-cloud distance over them (RMS of
    the links' medians; the worst link by its 95 %), or the adjustment residuals while no cloud-to-cloud
    figure is known, and the global test in words."""
    used = [r for r in rows if r["st"] in ("accepted", "flagged")]
    c2c = [r for r in used if r.get("md") is not None]
    out = {"links": len(used), "global": global_words(gt), "rms_mm": None, "worst": None, "worst_mm": None}
    if c2c:
        out["rms_mm"] = round(math.sqrt(sum(r["md"] ** 2 for r in c2c) / len(c2c)), 2)
        w = max(c2c, key=lambda r: r["p95"] or 0.0)
        out["worst"], out["worst_mm"], out["of"] = [w["a"], w["b"]], w["p95"], "cloud-to-cloud"
    else:
        res = [r for r in used if r.get("res") is not None]
        if res:
            out["rms_mm"] = round(math.sqrt(sum(r["res"] ** 2 for r in res) / len(res)), 3)
            w = max(res, key=lambda r: r["res"])
            out["worst"], out["worst_mm"], out["of"] = [w["a"], w["b"]], w["res"], "adjustment residual"
    parts = [f"{out['links']} links"]
    if out["rms_mm"] is not None:
        parts.append(f"{out['of']} RMS {out['rms_mm']:.2f} mm")
        parts.append(f"worst {out['worst'][0]} \u2192 {out['worst'][1]} {out['worst_mm']:.2f} mm")
    parts.append(out["global"])
    out["t"] = "; ".join(parts)
    return out
