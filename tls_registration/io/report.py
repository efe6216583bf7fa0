"""report.html: the session's network and quality measures, printable (simple for now; issue 8 deepens it)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from ..core.scan import PLACED


def _plan_png(session) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..core.transforms import apply
    from .outputs import accuracy_colour, redundancy_colour

    st = session.state
    fig, ax = plt.subplots(figsize=(8, 6), dpi=90)
    clouds = [
        apply(s.T, session.centroids[s.index][::3])
        for s in st.scans
        if s.T is not None and s.index in session.centroids and s.status in PLACED
    ]
    if clouds:
        p = np.concatenate(clouds)
        ax.scatter(p[:, 0], p[:, 1], s=0.15, c="0.7", linewidths=0)
        # the extent of the bulk of the map and every scan (stray far returns do not shrink the picture)
        pos = np.array([s.T[:3, 3] for s in st.scans if s.T is not None])
        lo = np.minimum(np.percentile(p[:, :2], 1, axis=0), pos[:, :2].min(axis=0)) - 2.0
        hi = np.maximum(np.percentile(p[:, :2], 99, axis=0), pos[:, :2].max(axis=0)) + 2.0
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    by = {s.index: s for s in st.scans}
    for r in st.registrations:
        a, b = by.get(r.a), by.get(r.b)
        if a is None or b is None or a.T is None or b.T is None or r.status == "rejected":
            continue
        col = (0.9, 0.1, 0.1) if r.status == "removed" else redundancy_colour(r.redundancy_mean)[:3]
        ax.plot([a.T[0, 3], b.T[0, 3]], [a.T[1, 3], b.T[1, 3]], color=col, lw=2)
    for s in st.scans:
        if s.T is None:
            continue
        col = (
            accuracy_colour(s.sigma_position_mm, session.network.limit_mm)[:3]
            if s.status == "registered"
            else ((1.0, 0.5, 0.0) if s.status == "flagged" else (0.9, 0.1, 0.1))
        )
        ax.scatter([s.T[0, 3]], [s.T[1, 3]], s=80, color=col, edgecolors="k", zorder=3)
        ax.annotate(str(s.index), (s.T[0, 3], s.T[1, 3]), xytext=(5, 5), textcoords="offset points")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (project)")
    ax.set_ylabel("y [m] (project)")
    ax.set_title("plan view: scans coloured by stationing accuracy, registrations by partial redundancy")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


_STATS = (
    ("minimum", "Minimum deviation"),
    ("maximum", "Maximum deviation"),
    ("mean", "Mean deviation"),
    ("std", "Standard deviation"),
    ("median_abs_dev_std", "Median abs. dev. (std)"),
)


def control_point_section(cp: dict | None) -> str:
    """The guide's Figure 31 table of the control- and check-point residuals, per-point rows, method and
    thresholds (check points after a rigid fit, or the control datum's tables: core/control_datum.py)."""
    if cp is None:
        return ""
    e = html.escape
    fit = cp.get("fit")
    head = (
        f"<h2>Control points: residuals (guide Fig. 31)</h2>"
        f"<p>{cp['n_control_points']} control points from {e(str(cp.get('file', '')))}; "
        f"{cp['n_targets']} targets extracted from the registered scans; role <b>{e(cp['role'])}</b>.</p>"
        f"<p><b>Method:</b> {e(cp['method'])}.<br><b>Matching:</b> {e(cp['matching'])}.</p>"
    )
    if cp.get("note"):
        head += f"<p><b>Note:</b> {e(cp['note'])}.</p>"
    if not cp.get("ok"):
        return head + f"<p><b>No residual table:</b> {e(cp.get('reason', ''))}</p>"
    if fit is not None:
        rot = ", ".join(f"{v:.4f}" for v in fit["rotation_deg"])
        tr = ", ".join(f"{v:.4f}" for v in fit["translation_m"])
        head += (
            f"<p><b>Rigid fit project -> control:</b> {fit['n']} matched targets of {fit['n_distinct']} control "
            f"points, {fit['parameters']} parameters, redundancy {fit['redundancy']} (3 n - 6); translation "
            f"[{tr}] m, roll/pitch/yaw [{rot}] deg, RMS {1000 * fit['rms_m']:.1f} mm. {e(fit['method'])}.</p>"
        )
    d = cp.get("datum")
    if d:
        head += (
            f"<p><b>Datum:</b> {'the control points' if d['holds_datum'] else 'not yet the control points'} "
            f"({d['n']} observed: {e(', '.join(d['control_points']))}; rule: {e(d['rule'])}).</p>"
        )
    for r in cp.get("rejected", []):
        head += f"<p><b>Control point {e(r['control_point'])} removed by data snooping</b> (wrong coordinates?).</p>"
    body = _residual_tables(cp["table"], cp["rows"])
    if cp.get("check", {}).get("rows"):
        body += "<h3>Check points (not in the adjustment)</h3>" + _residual_tables(
            cp["check"]["table"], cp["check"]["rows"]
        )
    extra = []
    if cp.get("not_seen"):
        extra.append(f"not matched to any target: {e(', '.join(cp['not_seen']))}")
    if cp.get("unmatched_targets"):
        extra.append(
            f"{len(cp['unmatched_targets'])} target(s) farther than the gate from every control point "
            f"(tie points only): " + e(", ".join(f"{u['scan']} ({u['kind']})" for u in cp["unmatched_targets"]))
        )
    note = (
        "<p>Small check-point residuals alone do not prove a good network (guide 6.3.1): read them with the "
        "stationing accuracy and the partial redundancies above.</p>"
    )
    return head + body + "".join(f"<p>{x}.</p>" for x in extra) + note


def _residual_tables(tab: dict, cp_rows: list) -> str:
    """The statistics table (Figure 31) and the per-point rows of one set of residuals."""
    e = html.escape
    cols = tab["columns"]
    rows = "".join(
        f"<tr><th style='text-align:left'>{label}</th>"
        + "".join(f"<td>{tab['rows'][k][c]:.4f}</td>" for c in cols)
        + "</tr>"
        for k, label in _STATS
        if k in tab["rows"]
    )
    stat_tab = (
        f"<table><tr><th></th>{''.join(f'<th>{c} [m]</th>' for c in cols)}</tr>{rows}"
        f"<tr><th style='text-align:left'>Number of points</th><td colspan='{len(cols)}'>{tab['n']}</td></tr></table>"
        f"<p>Statistics: {e('; '.join(f'{k}: {v}' for k, v in tab['method'].items()))}.</p>"
    )
    pts = "".join(
        f"<tr><td>{e(r['target'])}</td><td>{e(r['scan'])}</td><td>{e(r.get('kind', ''))}</td>"
        f"<td>{r.get('n_points', '')}</td><td>{r['dX']:.4f}</td><td>{r['dY']:.4f}</td><td>{r['dZ']:.4f}</td>"
        f"<td>{r['dist']:.4f}</td><td>{1000 * r.get('sigma_dist', float('nan')):.1f}</td>"
        f"<td>{e(r.get('rejected', '' if r.get('used', True) else 'not used'))}</td></tr>"
        for r in sorted(cp_rows, key=lambda r: (r["target"], r["scan"]))
    )
    per = (
        f"<table><tr><th>control point</th><th>scan</th><th>target</th><th>points</th><th>dX [m]</th>"
        f"<th>dY [m]</th><th>dZ [m]</th><th>dist [m]</th><th>sigma [mm]</th><th></th></tr>{pts}</table>"
        f"<p>sigma = predicted 3D standard deviation of the residual from the target centre's covariance and "
        f"the control point's sigma (without the fit's or the pose's share).</p>"
    )
    return stat_tab + per


def write_report(path: str | Path, session) -> None:
    st = session.state
    e = html.escape
    rows = []
    noise = getattr(getattr(session, "registration", None), "noise", {}) or {}
    for s in st.scans:
        nz = noise.get(s.index)
        nz_txt = "" if nz is None else f"{nz.sigma_m * 1e3:.2f}" + (" (default)" if nz.fallback else "")
        sp_txt = "" if nz is None or not np.isfinite(nz.spacing_m) else f"{nz.spacing_m * 1e3:.1f}"
        pos = "" if s.T is None else " ".join(f"{x:.3f}" for x in s.T[:3, 3])
        sp = "" if s.sigma_position_mm is None else f"{s.sigma_position_mm:.2f}"
        so = "" if s.sigma_orientation_mgon is None else f"{s.sigma_orientation_mgon:.2f}"
        rows.append(
            f"<tr class='{e(s.status)}'><td>{e(s.id)}</td><td>{e(s.status)}</td><td>{pos}</td>"
            f"<td>{sp}</td><td>{so}</td><td>{nz_txt}</td><td>{sp_txt}</td><td>{e(s.reason)}</td></tr>"
        )
    regs = []
    for r in st.registrations:
        red = "" if r.redundancy_mean is None else f"{r.redundancy_mean:.3f}"
        res = "" if r.residuals is None else f"{1000 * np.linalg.norm(r.residuals[:3]):.2f} mm"
        w = "" if r.w_max is None else f"{r.w_max:.2f}"
        regs.append(
            f"<tr class='{e(r.status)}'><td>{e(r.name)}</td><td>{e(r.status)}</td><td>{red}</td>"
            f"<td>{res}</td><td>{w}</td><td>{e(r.reason)}</td></tr>"
        )
    g = st.global_test or {}
    try:
        img = f"<img src='data:image/png;base64,{_plan_png(session)}' alt='network plan view'>"
    except Exception as ex:  # a report without a picture is better than none
        img = f"<p>(plan view not available: {e(str(ex))})</p>"
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>tls_registration report</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse}} td,th{{border:1px solid
 #ccc;padding:3px 6px;font-size:12px}}
tr.failed,tr.removed,tr.rejected{{background:#fdd}} tr.flagged{{background:#ffe9c6}}</style></head><body>
<h1>Registration report</h1>
<p>{len(st.scans)} scans, {sum(1 for s in st.scans if s.status in PLACED)} registered,
{sum(1 for s in st.scans if s.status == "failed")} failed; {len(st.registrations)} pairwise registrations.</p>
<p><b>Global test:</b> {e(str(g.get("text", "n/a")))}</p>
{img}
<h2>Scans: stationing accuracy</h2>
<p>Method: square root of the 6x6 pose covariance block of the block adjustment (a-priori variance factor),
position 3D = 1000 sqrt(trace C_tt) mm, orientation = norm of the three rotation sigmas in mgon; datum = first scan.</p>
<p>Range noise: measured from the scan's own planar voxels (core/noise.py; 'default' where too few planar
voxels); spacing: the median point spacing on the surfaces.</p>
<table><tr><th>scan</th><th>status</th><th>position [m]</th><th>sigma pos [mm]</th><th>sigma rot [mgon]</th>
<th>range noise [mm]</th><th>spacing [mm]</th><th>reason</th></tr>
{"".join(rows)}</table>
<h2>Registrations: residuals and partial redundancy</h2>
<p>Residual v = delta(T_a^-1 T_b, T_ab) after adjustment (translation norm shown); partial redundancy r = mean of
diag(Q_vv P) over 6 components (uncontrolled below 0.01); w_max = largest normalised residual |v|/(s0 sqrt(qvv)),
critical value {session.network.ba.critical_w:.2f} (alpha0 = {session.network.ba.alpha0}).</p>
<table><tr><th>registration</th><th>status</th><th>r</th><th>|v_t|</th><th>w_max</th><th>reason</th></tr>
{"".join(regs)}</table>
{control_point_section(getattr(session, "control_report", None))}
</body></html>"""
    Path(path).write_text(doc)
