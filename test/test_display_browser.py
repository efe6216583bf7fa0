"""The field display as a person sees it: the demo bag (with a malformed scan) replayed through the node
graph, the field_display node started on its own next to it (conftest.demo_graph, the run test_graph_e2e
checks), the page opened in headless Chromium.

Needs Debian's ``chromium`` + ``chromium-driver`` and the ``selenium`` package; skipped (with the
reason) only where they are missing. ``TLS_DISPLAY_SCREENSHOT=out.png`` also saves the last view with a
dead-end warning there, ``TLS_DISPLAY_DOCS=dir`` the final view at 1280x800 and 768x1024 (the pictures in
docs/ are made by bench/display_screenshots.py from a recorded session, deterministically).
"""

import json
import os
import shutil
import time
from pathlib import Path

import pytest
from live import LiveDemo, wait_for

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
DRIVER = shutil.which("chromedriver") or ("/usr/bin/chromedriver" if os.path.exists("/usr/bin/chromedriver") else None)

try:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
except ImportError:  # pragma: no cover
    webdriver = None

pytestmark = pytest.mark.skipif(
    webdriver is None or not CHROMIUM or not DRIVER,
    reason="headless browser test needs `apt-get install chromium chromium-driver` and `pip install selenium` "
    f"(selenium {'ok' if webdriver else 'missing'}, chromium {CHROMIUM or 'missing'}, chromedriver "
    f"{DRIVER or 'missing'})",
)


def _registered_in(out: Path) -> int | None:
    try:
        d = json.loads((out / "poses.json").read_text())
        return sum(1 for s in d["scans"] if s["status"] in ("registered", "flagged"))
    except (OSError, ValueError, KeyError):
        return None


@pytest.fixture(scope="module")
def running(demo_graph, targets_bag):
    """The page opened on the field display of conftest.demo_graph (the display node started on its own,
    then the demo bag with a malformed scan replayed through the graph at rate 8) while the graph runs."""
    live = demo_graph
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1400,900",
        "--hide-scrollbars",
        "--no-first-run",
        "--disable-extensions",
    ):
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    driver.set_page_load_timeout(20)
    driver.get(live.url)
    try:
        yield driver, live.out, live.graph, live.display, live.tmp, live.start_graph
    finally:
        driver.quit()
        # the display and the restarted graph; the first run (test_graph_e2e checks what it left) ends alone
        live.stop(live.procs[1:] + [live.display])


# The page redraws itself on every update, so element handles go stale between two reads. Every
# look at the page is therefore one script run inside it: one consistent view, read atomically.
_SNAPSHOT_JS = r"""
const q = (s) => Array.from(document.querySelectorAll(s));
const num = (id) => parseInt((document.getElementById(id) || {}).textContent || "0") || 0;
return {
  title: document.title,
  adjustments: parseInt(document.body.getAttribute("data-adjustments") || "0") || 0,
  session: parseInt(document.body.getAttribute("data-session") || "0") || 0,
  adjusted_text: (document.getElementById("adjusted") || {}).textContent,
  map_points: parseInt(document.body.getAttribute("data-map-points") || "0") || 0,
  warnings: q("#warnings li.warning, #notes li.note").map(w => ({kind: w.getAttribute("data-kind"),
                                                subject: w.getAttribute("data-subject"), text: w.innerText})),
  scans: q("#scans g.scan").map(g => ({id: g.getAttribute("data-id"), status: g.getAttribute("data-status"),
                                        label: (g.querySelector("text") || {}).textContent})),
  counts: {registered: num("n-registered"), flagged: num("n-flagged"), pending: num("n-pending"),
           failed: num("n-failed")},
  guidance: q("#guidance li").map(li => li.innerText),
  guide_spots: q("#guides circle.guide-spot").length,
  edges: q("#edges line.reg").map(e => e.getAttribute("data-class")),
  ellipses: q("#ellipses ellipse").length,
};
"""


def _snap(driver) -> dict:
    return driver.execute_script(_SNAPSHOT_JS)


def _n_registered(snap) -> int:
    return snap["counts"]["registered"] + snap["counts"]["flagged"]


def test_page_shows_the_network_live_with_a_dead_end_warning(running, targets_bag):
    driver, out, graph, disp, tmp, start_graph = running
    assert _snap(driver)["title"] == "TLS field display"

    # early in the replay the newest scan hangs on one registration: the adjuster flags it a dead end.
    # Wait for a view that shows the warning, checked all in one snapshot
    def dead_end_view():
        v = _snap(driver)
        dead = [w for w in v["warnings"] if w["kind"] == "dead_end"]
        return (v, dead[0]) if dead and v["guidance"] else None

    view, dead = wait_for(dead_end_view, 60, "a dead-end warning on the page")
    sid = dead["subject"]
    assert sid.startswith("scan_") and f"{sid} is a dead end" in dead["text"]
    assert "add a connecting scan or a control point" in dead["text"].lower()
    drawn = {g["id"]: g["status"] for g in view["scans"]}
    assert drawn.get(sid) == "flagged", drawn
    n_early = len(drawn)
    assert n_early >= 2
    # the next-setup guidance names the dead-end scan and is drawn on the plan
    assert any(f"of {sid}" in g and "place the next setup within" in g for g in view["guidance"]), view["guidance"]
    assert view["guide_spots"] >= 1
    assert view["edges"]
    if os.environ.get("TLS_DISPLAY_SCREENSHOT_EARLY"):
        driver.save_screenshot(os.environ["TLS_DISPLAY_SCREENSHOT_EARLY"])

    # the page follows the adjustments: each one the adjuster writes shows up within a second or two
    adj0 = view["adjustments"]
    k0 = _registered_in(out) or 0
    k1 = wait_for(lambda: (_registered_in(out) or 0) > k0 and _registered_in(out), 60, "a new adjustment")
    t_file = time.monotonic()
    later = wait_for(
        lambda: (lambda v: v if _n_registered(v) >= k1 else None)(_snap(driver)),
        3.0,
        f"the page to show {k1} registered scans after the adjustment",
    )
    latency = time.monotonic() - t_file
    print(f"page updated {latency:.2f} s after poses.json")
    assert len(later["scans"]) > n_early or len(later["scans"]) >= k1
    # the adjuster writes its files with the full snapshots only, while the page also applies the changes
    # sent after every adjustment: the page may be ahead of poses.json (then k1 was already drawn), so
    # that it counts new adjustments is checked on the page itself
    wait_for(lambda: _snap(driver)["adjustments"] > adj0, 60, "the page to count a new adjustment")

    # the end of the replay: every scan of the bag is drawn, numbered, with the adjuster's statuses.
    # Meanwhile the last view with a dead-end warning is kept (the screenshot in docs/ when asked for)
    doc_shot = os.environ.get("TLS_DISPLAY_SCREENSHOT")
    t0 = time.monotonic()

    def has_dead(v):
        return any(w["kind"] == "dead_end" for w in v["warnings"])

    while graph.poll() is None and time.monotonic() - t0 < 150 + LiveDemo.TIMEOUT_S:
        if doc_shot:
            v = _snap(driver)
            if has_dead(v) and len(v["scans"]) >= 5:
                png = driver.get_screenshot_as_png()
                if has_dead(_snap(driver)):  # still the same kind of view
                    Path(doc_shot).write_bytes(png)
        time.sleep(0.5)
    rc = graph.wait(timeout=10)
    assert rc == 0, (tmp / "graph.log").read_text()[-3000:]
    poses = json.loads((out / "poses.json").read_text())["scans"]
    placed = [s for s in poses if s["T_project_scan"] is not None]  # drawn: all but the malformed scan
    assert len(placed) >= len(poses) - 1
    final = {s["id"]: s["status"] for s in placed}
    end = wait_for(
        lambda: (lambda v: v if {g["id"]: g["status"] for g in v["scans"]} == final else None)(_snap(driver)),
        5,
        "the final statuses on the page",
    )
    labels = sorted(int(g["label"]) for g in end["scans"])
    assert labels == sorted(s["index"] for s in placed)
    assert _n_registered(end) == sum(1 for s in poses if s["status"] in ("registered", "flagged"))
    assert end["counts"]["failed"] == sum(1 for s in poses if s["status"] == "failed") >= 1  # the malformed one
    assert end["map_points"] > 1000
    assert end["ellipses"] >= len(placed) - 1  # datum: none
    assert len(end["edges"]) >= len(placed) - 1
    assert set(end["edges"]) <= {"controlled", "weak", "uncontrolled", "removed", "unknown"}
    # warnings by practical effect: no action for a doubt that moves no scan beyond the required accuracy
    # (the demo's link scan_0003->scan_0005, left out at |w| 3.30 vs 3.29, moves its scans by < 0.1 mm)
    acts = driver.execute_script(
        "return Array.from(document.querySelectorAll('#warnings li.warning, #notes li.note')).map(l => "
        "({mm: l.dataset.effectMm ? parseFloat(l.dataset.effectMm) : null, t: l.textContent, lvl: l.dataset.level,"
        " kind: l.dataset.kind, subject: l.dataset.subject}))"
    )
    for w in acts:
        if w["mm"] is not None and w["mm"] <= 10.0:
            assert "rescan" not in w["t"] and w["lvl"] == "0", w
    # a scan flagged for a link the adjustment left out: only when that link matters (moves it > 10 mm) or
    # its effect is unknown
    for s in poses:
        if s["status"] == "flagged" and "registration of this scan was removed" in s.get("reason", ""):
            ws = [w for w in acts if w["kind"] == "blunder" and s["id"] in (w["subject"] or "")]
            assert ws and all(w["mm"] is None or w["mm"] > 10.0 for w in ws), (s, ws)
    docs = os.environ.get("TLS_DISPLAY_DOCS")
    if docs:  # the screenshots of docs/: desktop and tablet portrait
        for w, h in ((1280, 800), (768, 1024)):
            driver.set_window_size(w, h)
            time.sleep(1.5)
            driver.save_screenshot(str(Path(docs) / f"field_display_demo_{w}x{h}.png"))
        driver.set_window_size(1400, 900)
    shot = tmp / "field_display.png"
    driver.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
    # the display node outlived the graph and still serves
    assert disp.poll() is None
    assert "field display on http://127.0.0.1:" in (tmp / "field_display.log").read_text()

    # the graph is restarted on a new acquisition (another site: the targets room, 5 setups) while the
    # display keeps running: the page, never reloaded, drops the old network and follows the new one
    bag2 = targets_bag  # 5 setups of the targets scene (conftest.py, made before the display started)
    out2 = tmp / "run2"
    graph2 = start_graph(bag2, out2, "graph2")
    session0 = end["session"]
    restarted = wait_for(
        lambda: (lambda v: v if v["session"] > session0 else None)(_snap(driver)),
        60,
        "the page to start a new session after the graph restart",
    )
    assert "graph restarted" in restarted["adjusted_text"]
    rc2 = graph2.wait(timeout=120)
    assert rc2 == 0, (tmp / "graph2.log").read_text()[-3000:]
    poses2 = json.loads((out2 / "poses.json").read_text())["scans"]
    assert len(poses2) == 5
    final2 = {s["id"]: s["status"] for s in poses2}
    end2 = wait_for(
        lambda: (lambda v: v if {g["id"]: g["status"] for g in v["scans"]} == final2 else None)(_snap(driver)),
        5,
        "the restarted graph's final statuses on the page",
    )
    assert len(end2["scans"]) == 5  # nothing of the first acquisition's 10 scans is left over
    assert _n_registered(end2) == sum(1 for s in poses2 if s["status"] in ("registered", "flagged"))
    assert end2["map_points"] > 100
    assert disp.poll() is None
