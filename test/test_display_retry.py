"""A hand on the network, end to end (issue 20): the graph runs (as next to a live scanner), a short
replay gives scan 4 a prior that is 3 m off and stated at 5 cm (a wrong manual prior in the bag) and the
global search is off (``network.global_search: false``: with it, two agreeing global results overcome
that prior - the automatic way), so it is not registered; on the field display page in headless
Chromium the crew taps it, drags it to where it was set up and sends it; the graph registers it again
from there (prealignment -> ICP -> block adjustment) and the page shows it registered, at the pose an
offline run without the wrong prior finds.

Needs Debian's ``chromium`` + ``chromium-driver`` and ``selenium`` (as test_display_browser.py)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from live import free_port
from supervision import REPO, Run, cut_demo, domain, wait_for
from test_display_browser import CHROMIUM, DRIVER, webdriver
from test_display_page import SCALE_JS, _js, _tap_scan

from tls_registration.app.offline import process_bag
from tls_registration.core.transforms import delta
from tls_registration.io import messages as M
from tls_registration.io.bags import BagReader, BagWriter

pytestmark = [
    pytest.mark.skipif(
        webdriver is None or not CHROMIUM or not DRIVER, reason="needs chromium, chromium-driver, selenium"
    ),
    pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning"),
]
N = 5
OFF_M = 3.0


def _scans(out):
    try:
        return {s["id"]: s for s in json.loads((out / "poses.json").read_text())["scans"]}
    except (OSError, ValueError, KeyError):
        return {}


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """The demo's first 5 scans (offline: the reference poses) and the same with a manual prior for
    scan 4, 3 m off along x at 5 cm / 0.5 deg, just after scan 3."""
    d = tmp_path_factory.mktemp("retry_live")
    cut = cut_demo(d / "cut.mcap", N)
    process_bag(cut, d / "ref", progress=False)
    ref = {k: np.array(s["T_project_scan"]) for k, s in _scans(d / "ref").items() if s["T_project_scan"]}
    assert len(ref) == N
    wrong = ref["scan_0004"].copy()
    wrong[0, 3] += OFF_M
    C = np.diag([0.05**2] * 3 + [np.radians(0.05) ** 2] * 2 + [np.radians(0.5) ** 2])
    msgs = list(BagReader(cut))
    t = [m.log_time_ns for m in msgs if m.topic == "/scanner/points"][3] + 1_000_000_000
    bag = d / "wrong_prior.mcap"
    with BagWriter(bag) as w:
        put = False
        for m in msgs:
            if not put and m.log_time_ns > t:
                w.write_msg(
                    "/tls/manual_prealignment",
                    M.POSE_WITH_COV_STAMPED,
                    M.pose_with_covariance_stamped(t, "scan_0004", wrong, C),
                    t,
                )
                put = True
            w.write(m.topic, m.msgtype, m.data, m.log_time_ns)
    params = d / "no_global.yaml"
    text = (REPO / "config" / "small_interior.yaml").read_text()
    assert "global_search: true" in text
    params.write_text(text.replace("global_search: true", "global_search: false"))
    return bag, ref, params


def test_a_scan_dragged_on_the_page_is_registered_by_the_graph(bags, tmp_path):
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.action_chains import ActionChains

    from tls_registration.launcher import graph_env

    bag, ref, params = bags
    out = tmp_path / "out"
    port = free_port()
    dom = domain(17)
    run = Run(None, out, dom, "--display", "--display-port", str(port), "--params", str(params))
    player = None
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,800"):
        opts.add_argument(a)
    driver = None
    try:
        url = wait_for(
            lambda: next((ln.split(" on ", 1)[1] for ln in run.lines if ln.startswith("field display on ")), None),
            30,
            "the display's address with its token",
        )
        wait_for(lambda: "graph running" in run.text, 60, "the graph")
        player = subprocess.Popen(
            [sys.executable, "-m", "tls_registration.nodes.player", "--ros-args", "-p", f"bag:={bag}"]
            + ["-p", "rate:=10.0", "-p", "wait_for_subscribers:=1", "-p", "shutdown_when_done:=true"],
            env=graph_env(int(dom)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
        )
        # every scan final; scan 4 not registered (placed by its wrong prior, or failed)
        s4 = wait_for(
            lambda: (lambda s: s if len(s) == N and all(v["status"] != "pending" for v in s.values()) else None)(
                _scans(out)
            ),
            240,
            "the 5 scans final",
        )["scan_0004"]
        assert s4["status"] == "failed" or s4["placed_by"] == "prior", s4
        driver = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
        driver.set_page_load_timeout(20)
        driver.get(url)
        wait_for(lambda: _js(driver, "return document.querySelectorAll('#scans g.scan').length") >= N, 20, "the scans")
        # the crew: tap scan 4, place it by hand: drag it 3 m back along x (the plan's scale), send
        _tap_scan(driver, "scan_0004")
        wait_for(lambda: _js(driver, "return !!document.getElementById('placebtn')"), 5, "the place-by-hand button")
        _js(driver, "document.getElementById('placebtn').click()")
        ghost = wait_for(lambda: driver.find_elements("css selector", "#ghost circle.grab"), 5, "the ghost")[0]
        scale = _js(driver, SCALE_JS)  # px per m
        dx = int(round(-OFF_M * scale))
        ActionChains(driver).move_to_element(ghost).click_and_hold().move_by_offset(dx // 2, 0).move_by_offset(
            dx - dx // 2, 0
        ).release().perform()
        _js(driver, "document.getElementById('movesend').click()")
        status = wait_for(
            lambda: _js(driver, "const r = document.querySelector('#details .reply'); return r && r.dataset.status"),
            10,
            "the reply",
        )
        assert status == "200"
        # the graph registers it again from there: on poses.json and on the page
        done = wait_for(
            lambda: (lambda s: s if s.get("placed_by") == "adjustment" and s["status"] != "failed" else None)(
                _scans(out).get("scan_0004", {})
            ),
            120,
            "scan 4 registered after the drag",
        )
        err = delta(ref["scan_0004"], np.array(done["T_project_scan"]))
        assert np.linalg.norm(err[:3]) < 0.003 and np.degrees(np.linalg.norm(err[3:])) < 0.03, err
        drawn = wait_for(
            lambda: (lambda st: st if st in ("registered", "flagged") else None)(
                _js(
                    driver,
                    "const g = document.querySelector(\"#scans g.scan[data-id='scan_0004']\");"
                    " return g && g.dataset.status",
                )
            ),
            20,
            "the page to show scan 4 registered",
        )
        assert drawn in ("registered", "flagged")
        for k in ("scan_0001", "scan_0002", "scan_0003"):  # the others where they were
            e = delta(ref[k], np.array(_scans(out)[k]["T_project_scan"]))
            assert np.linalg.norm(e[:3]) < 0.005, (k, e)
    finally:
        if driver is not None:
            driver.quit()
        if player is not None and player.poll() is None:
            player.kill()
        if run.proc.poll() is None:
            run.proc.send_signal(2)
            try:
                run.wait(30)
            except subprocess.TimeoutExpired:
                run.stop()
        print(run.text[-3000:])  # shown when the test fails
        log = out / "logs"
        if os.environ.get("TLS_KEEP_LOGS") and log.exists():
            print("\n".join(p.read_text()[-3000:] for p in sorted(log.glob("*.log"))))
