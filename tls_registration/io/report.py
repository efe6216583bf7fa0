"""report.html: the session's network and quality measures, printable (simple for now; issue 8 deepens it)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from ..core.scan import PLACED, scan_id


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
        st = d.get("site_transform")
        if st:
            sg = st["sigma"]
            head += (
                "<p><b>Site transform</b> (levelled transform project -> site ENU, estimated with the poses): t = ["
                + ", ".join(f"{v:.4f}" for v in st["t_m"])
                + "] m &plusmn; ["
                + ", ".join(f"{1000 * v:.1f}" for v in sg["t_m"])
                + f'] mm, kappa {st["kappa_deg"]:.5f} deg &plusmn; {sg["kappa_deg"] * 3600:.1f}".</p>'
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


#: the report's style: 16 px type, colours within WCAG contrast (the display's palette), status by word and
#: symbol as well as colour, long reasons folded
_CSS = """body{font:16px/1.45 system-ui,sans-serif;margin:2em;color:#1d1f23;background:#fff}
table{border-collapse:collapse} td,th{border:1px solid #5f6670;padding:4px 7px;font-size:16px;vertical-align:top}
th{background:#eef3f8} tr.failed,tr.removed,tr.rejected{background:#fde8e8} tr.flagged{background:#fff4e0}
details summary{cursor:pointer;color:#4a4f57} details p{margin:2px 0;color:#4a4f57;max-width:60em}
.bundle{font-weight:600} .sym{font-weight:700}"""
_SYMBOL = {
    "registered": "\u25cf",
    "flagged": "\u25c6",
    "failed": "\u2716",
    "pending": "\u25cb",
    "accepted": "\u2501",
    "removed": "\u2504",
    "rejected": "\u2716",
}


#: the adjuster's reasons that open with a statistic, in plain words (the statistic stays in the details)
_PLAIN = (
    ("removed as a blunder by data snooping", "left out by the adjustment: it disagrees with the other links"),
    ("controlled: partial redundancy", "checked by other links"),
    ("uncontrolled: partial redundancy", "not checked by any other link"),
    ("data snooping: |w|", "kept, though it disagrees a little with the other links"),
)


def short_reason(reason: str, limit: int = 110) -> str:
    """The first clause of a reason (what the crew reads) in plain words, at most ``limit`` characters."""
    first = (reason or "").split("; ")[0]
    for prefix, words in _PLAIN:
        if first.startswith(prefix):
            return words
    first = first.split(" (")[0]
    return first if len(first) <= limit else first[: limit - 1] + "\u2026"


def folded(reason: str) -> str:
    """A reason cell: its first clause, the whole text (and its statistics) folded."""
    e = html.escape
    head = short_reason(reason)
    if head == (reason or ""):
        return e(head)
    return f"{e(head)}<details><summary>details</summary><p>{e(reason)}</p></details>"


def link_figures(session) -> dict:
    """Per registration its overlap and cloud-to-cloud distance at the adjusted poses (core/cloud_to_cloud.py,
    the display's measure), from the session's reduced scans; {} where a scan is missing."""
    from ..core.cloud_to_cloud import cloud_to_cloud, pca_normals

    by = {s.index: s for s in session.state.scans}
    cents = getattr(session, "centroids", {}) or {}
    normals: dict = {}  # per scan, once (a scan is in several links)

    def nrm(k):
        if k not in normals:
            normals[k] = pca_normals(cents[k])
        return normals[k]

    out = {}
    for r in session.state.registrations:
        a, b = by.get(r.a), by.get(r.b)
        if r.status == "rejected" or a is None or b is None or a.T is None or b.T is None:
            continue
        if r.a not in cents or r.b not in cents:
            continue
        try:
            out[r.name] = cloud_to_cloud(cents[r.a], nrm(r.a), a.T, cents[r.b], b.T, nb=nrm(r.b))
        except (ValueError, np.linalg.LinAlgError):
            continue
    return out


def _mm(v) -> str:
    return "" if v is None else f"{v:.2f}"


def write_report(path: str | Path, session, link_figures_too: bool = True) -> None:
    """report.html of the session; ``link_figures_too``: with the cloud-to-cloud figures of every link (a
    few seconds of CPU: the offline command's report has them, the block adjuster's live report does not,
    the field display computes them itself)."""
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
            f"<tr class='{e(s.status)}'><td>{e(s.id)}</td><td><span class='sym'>{_SYMBOL.get(s.status, '')}</span> "
            f"{e(s.status)}</td><td>{pos}</td>"
            f"<td>{sp}</td><td>{so}</td><td>{nz_txt}</td><td>{sp_txt}</td><td>{folded(s.reason)}</td></tr>"
        )
    regs, c2c_rows = [], []
    figs = link_figures(session) if link_figures_too else {}
    for r in st.registrations:
        red = "" if r.redundancy_mean is None else f"{r.redundancy_mean:.3f}"
        res = "" if r.residuals is None else f"{1000 * np.linalg.norm(r.residuals[:3]):.2f} mm"
        w = "" if r.w_max is None else f"{r.w_max:.2f}"
        f = figs.get(r.name) or {}
        ov = f.get("overlap") if f.get("n") else _float(r.icp.get("overlap"))
        fx = _float((r.values or {}).get("effect_mm"))
        c2c_rows.append(
            {
                "a": scan_id(r.a),
                "b": scan_id(r.b),
                "st": r.status,
                "md": f.get("median_mm"),
                "p95": f.get("p95_mm"),
                "res": None,
            }
        )
        regs.append(
            f"<tr class='{e(r.status)}'><td>{e(r.name)}</td><td><span class='sym'>{_SYMBOL.get(r.status, '')}</span> "
            f"{e(r.status)}</td><td>{'' if ov is None else f'{100 * ov:.0f} %'}</td>"
            f"<td>{_mm(f.get('median_mm'))}</td><td>{_mm(f.get('p95_mm'))}</td><td>{red}</td>"
            f"<td>{res}</td><td>{w}</td><td>{_mm(fx)}</td><td>{folded(r.reason)}</td></tr>"
        )
    g = st.global_test or {}
    bundle = _bundle_line(c2c_rows, g)
    try:
        img = f"<img src='data:image/png;base64,{_plan_png(session)}' alt='network plan view'>"
    except Exception as ex:  # a report without a picture is better than none
        img = f"<p>(plan view not available: {e(str(ex))})</p>"
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>tls_registration report</title>
<style>{_CSS}</style></head><body>
<h1>Registration report</h1>
<p>{len(st.scans)} scans, {sum(1 for s in st.scans if s.status in PLACED)} registered,
{sum(1 for s in st.scans if s.status == "failed")} failed; {len(st.registrations)} pairwise registrations.</p>
<p class="bundle">Bundle: {e(bundle)}</p>
<p><b>Global test:</b> {e(_global_words(g))}<details><summary>statistics</summary><p>{e(str(g.get("text", "n/a")))}</p>
</details></p>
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
{"" if link_figures_too else _NO_C2C}
<p>Overlap: the share of scan B's points within 10 cm of a surface of scan A facing the same way, at the adjusted poses;
cloud-to-cloud: their distance along A's surface normal (median and 95 %); effect: how far the scans would move
if the registration were removed (or, left out, put back), in mm (external reliability, one rank-6 update of the
adjustment; core/adjustment/reliability.py), against the required {session.network.limit_mm:g} mm.</p>
<table><tr><th>registration</th><th>status</th><th>overlap</th><th>C2C median [mm]</th><th>C2C 95 % [mm]</th>
<th>r</th><th>|v_t|</th><th>w_max</th><th>effect [mm]</th><th>reason</th></tr>
{"".join(regs)}</table>
{control_point_section(getattr(session, "control_report", None))}
</body></html>"""
    Path(path).write_text(doc)


_NO_C2C = "<p>(Cloud-to-cloud figures: on the field display and in the report of the offline command.)</p>"


def _float(v):
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None


def _global_words(g: dict) -> str:
    """The global test in words (the display's wording, display/links.py)."""
    from ..display.links import global_words

    return global_words(g)


def _bundle_line(rows: list[dict], g: dict) -> str:
    from ..display.links import bundle_summary

    return bundle_summary(rows, g)["t"]
