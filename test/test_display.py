"""Field display without DDS: the state model fed with the records the graph publishes, and the
read-only HTTP/SSE server."""

import json
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from live import free_port

from tls_registration.core.scan import status_record
from tls_registration.display.server import DisplayServer
from tls_registration.display.state import DisplayState, decimate_plan, ellipse, redundancy_class

S0 = 1_700_000_000_000_000_000


def stamp(i):
    return S0 + i * 10**9


def pose(x, y, yaw=0.0):
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


def scan_rec(i, status, reason, mm=None, st=None):
    vals = {"index": i}
    if mm is not None:
        vals["stationing_sigma_position_mm"] = f"{mm:.3f}"
    return status_record(f"scan_{i:04d}", status, reason, "block_adjuster", stamp(i) if st is None else st, vals)


def reg_rec(a, b, status, reason, r=None):
    vals = {"a": f"scan_{a:04d}", "b": f"scan_{b:04d}"}
    if r is not None:
        vals["partial_redundancy_mean"] = f"{r:.4f}"
    return status_record(f"registration scan_{a:04d}->scan_{b:04d}", status, reason, "block_adjuster", stamp(b), vals)


def chain(st, n, xs=None, extra_regs=(), cov_mm=2.0, dead_end_last=True, session_stamp=stamp):
    """n scans on a line 3 m apart, registered in a chain; the last one a dead end."""
    xs = xs if xs is not None else [3.0 * i for i in range(n)]
    C = np.diag([(cov_mm / 1000) ** 2, (0.5 * cov_mm / 1000) ** 2, 1e-6, 1e-8, 1e-8, 1e-8])
    for i in range(n):
        st.on_prior(session_stamp(i), f"scan_{i:04d}", pose(xs[i] + 0.05, 0.02), np.eye(6) * 0.01)
        st.on_scan_pose(session_stamp(i), f"scan_{i:04d}", pose(xs[i], 0.0), C)
    recs = []
    for i in range(n):
        if i == n - 1 and dead_end_last and n > 1:
            recs.append(
                scan_rec(
                    i,
                    "flagged",
                    "dead end: one registration (add a connecting scan or a control point)",
                    2.0,
                    st=session_stamp(i),
                )
            )
        else:
            recs.append(scan_rec(i, "registered", "2 registrations", 1.0, st=session_stamp(i)))
    for i in range(1, n):
        recs.append(reg_rec(i - 1, i, "accepted", "controlled", 0.45))
    recs += list(extra_regs)
    recs.append(status_record("network global test", "registered", "passed", "block_adjuster", 0, {}))
    st.on_status(recs)
    return st.snapshot()


def test_scans_statuses_and_edges_coloured_by_redundancy():
    st = DisplayState()
    snap = chain(
        st,
        4,
        extra_regs=[
            reg_rec(0, 2, "accepted", "", 0.2),
            reg_rec(1, 3, "flagged", "uncontrolled", 0.05),
            reg_rec(0, 3, "removed", "removed as a blunder by data snooping: |w| = 9 > 3.3"),
        ],
    )
    assert [s["id"] for s in snap["scans"]] == ["scan_0000", "scan_0001", "scan_0002", "scan_0003"]
    assert [s["st"] for s in snap["scans"]] == ["registered"] * 3 + ["flagged"]
    assert all(s["src"] == "adjusted" for s in snap["scans"])
    cls = {(r["a"], r["b"]): r["c"] for r in snap["regs"]}
    assert cls[("scan_0000", "scan_0001")] == "controlled"
    assert cls[("scan_0000", "scan_0002")] == "weak"
    assert cls[("scan_0001", "scan_0003")] == "uncontrolled"
    assert cls[("scan_0000", "scan_0003")] == "removed"
    assert (
        redundancy_class(0.3) == "controlled"
        and redundancy_class(0.1) == "weak"
        and redundancy_class(0.099) == "uncontrolled"
    )
    kinds = {w["k"] for w in snap["warnings"]}
    assert {"dead_end", "uncontrolled", "blunder"} <= kinds
    # stationing ellipse from the scan_poses covariance: 1-sigma semi-axes in m, major along x
    e = snap["scans"][1]["e"]
    assert e[0] == pytest.approx(0.002, rel=1e-3) and e[1] == pytest.approx(0.001, rel=1e-3)
    assert abs(np.sin(e[2])) < 1e-6
    assert snap["counts"] == {"registered": 3, "pending": 0, "failed": 0, "flagged": 1}


def test_dead_end_warning_names_the_scan_and_guides_the_next_setup():
    st = DisplayState()
    # an L: scan_0000..0003 along x, scan_0004 back near scan_0001, a dead end off scan_0003
    xs = [0.0, 4.0, 8.0, 12.0, 9.0]
    snap = chain(st, 5, xs=xs)
    # put scan_0004 at (9, 5): near scan_0002 (not connected) -> the guidance closes a loop towards it
    C = np.diag([4e-6, 4e-6, 1e-6, 1e-8, 1e-8, 1e-8])
    st.on_scan_pose(stamp(4), "scan_0004", pose(9.0, 5.0), C)
    # the ICP stage already paired a newer scan with it: not yet adjusted, so still one registration
    st.on_status(
        [
            status_record(
                "registration scan_0004->scan_0005",
                "accepted",
                "ok",
                "icp_registration",
                stamp(5),
                {"icp_status": "accepted"},
            )
        ]
    )
    snap = st.snapshot()
    w = [w for w in snap["warnings"] if w["k"] == "dead_end"]
    assert "only scan_0003 connects it" in w[0]["t"]
    assert len(w) == 1 and w[0]["s"] == ["scan_0004"]
    assert "scan_0004 is a dead end" in w[0]["t"] and "connecting scan or a control point" in w[0]["t"]
    g = snap["guides"][0]
    assert g["scan"] == "scan_0004"
    assert "place the next setup within ~" in g["t"] and "of scan_0004" in g["t"]
    assert "towards scan_0002" in g["t"] and "closes a loop" in g["t"]
    # the suggested spot lies between the dead end and scan_0002
    assert 8.0 < g["tx"] < 9.0 + 1e-9 and 0.0 < g["ty"] < 5.0


def test_failed_scan_prior_far_and_weak_direction():
    st = DisplayState()
    chain(st, 3, dead_end_last=False)
    # scan_0001's prior heading 30 deg off the adjusted pose with a tight prior: compass disturbed?
    st.on_prior(stamp(1), "scan_0001", pose(3.0, 0.0, np.radians(30)), np.diag([0.01] * 5 + [np.radians(2) ** 2]))
    icp = status_record(
        "registration scan_0001->scan_0002",
        "flagged",
        "weak",
        "icp_registration",
        stamp(2),
        {
            "icp_status": "flagged",
            "weak_direction_0": "translation along (1.00, 0.00, 0.00) weakly determined: "
            "sigma 12.0 mm vs 0.4 mm median",
        },
    )
    ingest = status_record(
        "scan_0003", "failed", "too few points after filtering (1200 < 5000)", "scan_ingest", stamp(3)
    )
    st.on_status([icp])
    st.on_status([ingest])
    recs = [scan_rec(i, "registered", "ok", 1.0) for i in range(3)] + [
        reg_rec(0, 1, "accepted", "", 0.4),
        reg_rec(1, 2, "flagged", "translation along (1.00, 0.00, 0.00) weakly ...", 0.4),
        scan_rec(3, "failed", "too few points after filtering (1200 < 5000)"),
    ]
    st.on_status(recs)
    snap = st.snapshot()
    by = {}
    for w in snap["warnings"]:
        by.setdefault(w["k"], []).append(w)
    assert "scan_0003 failed: too few points" in by["failed"][0]["t"]
    assert by["failed"][0]["lvl"] == 2 and snap["warnings"][0]["lvl"] == 2  # errors first
    assert "compass disturbed?" in by["prior_far"][0]["t"] and by["prior_far"][0]["s"] == ["scan_0001"]
    # the adjusted scans are known to 2 mm along it (within the required 10 mm): a quiet note that says
    # what holds them, the ICP figures one tap away
    wd = by["weak_direction"][0]
    assert wd["lvl"] == 0 and wd["s"] == ["scan_0001", "scan_0002"] and "left-right axis" in wd["t"]
    assert "hold" in wd["t"] and "2.0 mm" in wd["t"] and "sigma" not in wd["t"] and "sigma 12.0 mm" in wd["d"]
    # known to 30 mm only along it: a warning with the action
    st.on_scan_pose(stamp(2), "scan_0002", pose(6.0, 0.0), np.diag([0.03**2, 1e-6, 1e-6, 1e-8, 1e-8, 1e-8]))
    wd = [w for w in st.snapshot()["warnings"] if w["k"] == "weak_direction"][0]
    assert wd["lvl"] == 1 and "corridor" in wd["t"] and "3.0 cm" in wd["t"] and wd["mm"] == pytest.approx(30.0)
    assert len(snap["arrows"]) == 1 and abs(snap["arrows"][0]["dx"]) == pytest.approx(1.0)
    assert "scan_0003" not in {s["id"] for s in snap["scans"] if s["x"] is not None}  # no position known


def test_pending_scan_is_drawn_at_its_prior_and_stage_events_do_not_override_the_adjuster():
    st = DisplayState()
    chain(st, 2, dead_end_last=False)
    st.on_prior(stamp(2), "scan_0002", pose(6.0, 1.0), np.eye(6) * 0.04)
    st.on_status([status_record("scan_0002", "pending", "prior from imu", "prealignment", stamp(2))])
    st.on_status([status_record("scan_0001", "pending", "prior from imu", "prealignment", stamp(1))])
    snap = st.snapshot()
    s2 = snap["scans"][2]
    assert s2["st"] == "pending" and s2["src"] == "prior" and s2["x"] == pytest.approx(6.0)
    assert snap["scans"][1]["st"] == "registered"


def test_republished_ids_after_a_graph_restart():
    st = DisplayState()
    chain(st, 5)
    assert len(st.snapshot()["scans"]) == 5
    # the same bag replayed again: same ids and stamps, the restarted adjuster knows only 2 scans so far
    chain(st, 2)
    snap = st.snapshot()
    assert [s["id"] for s in snap["scans"]] == ["scan_0000", "scan_0001"]
    assert len(snap["regs"]) == 1
    # a new acquisition: scan_0000 comes back with another stamp -> a new session, nothing old left
    other = lambda i: S0 + 10**12 + i * 10**9  # noqa: E731
    chain(st, 3, session_stamp=other)
    snap = st.snapshot()
    assert snap["session"] == 2 and len(snap["scans"]) == 3


def test_map_is_decimated_to_the_limit():
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(0, 80, (400_000, 2)), rng.uniform(0, 3, 400_000)]
    plan = decimate_plan(pts, 50_000)  # its speed is a benchmark's business, not a test's
    assert 10_000 < plan["n"] <= 50_000 and len(plan["xy"]) == 2 * plan["n"] and len(plan["z"]) == plan["n"]
    assert all(isinstance(v, int) for v in plan["xy"][:100])
    assert decimate_plan(np.zeros((0, 3)))["n"] == 0
    assert ellipse(np.full((2, 2), np.nan)) is None


def test_500_scans_2000_registrations_give_a_complete_compact_snapshot():
    st = DisplayState()
    n = 500
    rng = np.random.default_rng(2)
    xy = np.c_[np.arange(n) % 25 * 6.0, np.arange(n) // 25 * 6.0] + rng.normal(0, 0.3, (n, 2))
    C = np.diag([4e-6, 1e-6, 1e-6, 1e-8, 1e-8, 1e-8])
    for i in range(n):
        st.on_prior(stamp(i), f"scan_{i:04d}", pose(*xy[i]), np.eye(6) * 0.01)
        st.on_scan_pose(stamp(i), f"scan_{i:04d}", pose(*xy[i]), C)
    recs = [
        scan_rec(
            i, "flagged" if i % 50 == 0 else "registered", "dead end: one registration" if i % 50 == 0 else "ok", 1.5
        )
        for i in range(n)
    ]
    pairs = set()
    while len(pairs) < 2000:
        a = int(rng.integers(0, n - 1))
        b = min(n - 1, a + int(rng.choice([1, 2, 24, 25, 26])))
        if a != b:
            pairs.add((a, b))
    recs += [reg_rec(a, b, "accepted", "", float(rng.uniform(0, 0.8))) for a, b in sorted(pairs)]
    st.on_status(recs)
    snap = st.snapshot()
    body = json.dumps(snap, separators=(",", ":"))
    assert len(snap["scans"]) == 500 and len(snap["regs"]) == 2000
    assert len(body) < 600_000, len(body)


def test_server_escapes_nothing_as_html_and_streams_updates():
    st = DisplayState()
    chain(st, 3)
    srv = DisplayServer(st, "127.0.0.1", free_port(), min_interval_s=0.05).start()
    try:
        assert srv.sock.getsockname()[0] == "127.0.0.1"
        with urllib.request.urlopen(srv.url, timeout=5) as r:
            html = r.read().decode()
            assert (
                "Content-Security-Policy" in r.headers and "script-src 'self'" in r.headers["Content-Security-Policy"]
            )
        assert "<svg" in html and "/static/app.js" in html
        js = urllib.request.urlopen(srv.url + "static/app.js", timeout=5).read().decode()
        assert "innerHTML" not in js  # every graph string goes in as textContent / attribute
        state = json.loads(urllib.request.urlopen(srv.url + "api/state", timeout=5).read())
        assert len(state["scans"]) == 3
        json.loads(urllib.request.urlopen(srv.url + "api/map", timeout=5).read())
        for method in ("POST", "PUT", "DELETE"):  # the reads take no writes
            req = urllib.request.Request(srv.url + "api/state", data=b"{}", method=method)
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(req, timeout=5)
            assert e.value.code == 405
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(srv.url + "../../etc/passwd", timeout=5)
        # SSE: the current state at once, then a new event after a change
        r = urllib.request.urlopen(srv.url + "events", timeout=5)
        assert r.headers["Content-Type"].startswith("text/event-stream")

        def next_event():
            data = None
            while True:
                line = r.readline().decode()
                if line.startswith("data: "):
                    data = json.loads(line[6:])
                elif line == "\n" and data is not None:
                    return data

        first = next_event()
        assert len(first["scans"]) == 3
        t0 = time.monotonic()
        chain(st, 4)
        second = next_event()
        assert len(second["scans"]) == 4 and time.monotonic() - t0 < 1.0
        r.close()
    finally:
        srv.stop()
