"""The field display page in headless Chromium, against the display's own server in this process (no
DDS: the state is fed the records the graph publishes): warnings by their effect in mm, the slice view of a
link, writes refused without the token, a scan placed by hand and sent, the final state kept after the
end of a run. Screenshots for docs/ with ``TLS_DISPLAY_DOCS=docs``.

Needs Debian's ``chromium`` + ``chromium-driver`` and ``selenium`` (as test_display_browser.py)."""

import os
from pathlib import Path

import numpy as np
import pytest
from live import free_port, wait_for
from test_display import chain, pose, reg_rec, scan_rec, stamp
from test_display_browser import CHROMIUM, DRIVER, webdriver
from test_display_warnings import removed

from tls_registration.display.server import DisplayServer
from tls_registration.display.slices import ScanClouds
from tls_registration.display.state import DisplayState

pytestmark = pytest.mark.skipif(
    webdriver is None or not CHROMIUM or not DRIVER, reason="needs chromium, chromium-driver and selenium"
)
DOCS = os.environ.get("TLS_DISPLAY_DOCS")


@pytest.fixture(scope="module")
def browser():
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars"):
        opts.add_argument(a)
    opts.add_argument("--window-size=1280,800")
    d = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    d.set_page_load_timeout(20)
    try:
        yield d
    finally:
        d.quit()


def room(n=6000, seed=0):
    """Points of a 12 m x 6 m x 3 m room (walls, floor, ceiling) in the project frame."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    k = rng.integers(0, 6, n)
    X = np.c_[12 * u, 6 * v, 3 * rng.uniform(0, 1, n)]
    X[k == 0, 0] = 0.0
    X[k == 1, 0] = 12.0
    X[k == 2, 1] = 0.0
    X[k == 3, 1] = 6.0
    X[k == 4, 2] = 0.0
    X[k == 5, 2] = 3.0
    return X


def network():
    """Five scans in a room; link 1->3 left out by the adjustment with an effect of 0.12 mm (a note),
    link 2->4 with 42 mm (a warning); scan 4 failed."""
    st = DisplayState()
    st.limit_mm = 10.0
    xs = [1.5, 4.0, 6.5, 9.0]
    chain(st, 4, xs=xs, dead_end_last=False, extra_regs=[removed(1, 3, 0.12), removed(0, 2, 42.0)])
    for i in range(4):
        st.on_scan_pose(stamp(i), f"scan_{i:04d}", pose(xs[i], 3.0), np.diag([1e-6, 1e-6, 1e-6, 1e-8, 1e-8, 1e-8]))
    st.on_prior(stamp(4), "scan_0004", pose(10.5, 1.0), np.eye(6) * 0.5)
    st.on_status(
        [scan_rec(i, "registered", "3 registrations; stationing accuracy 0.4 mm", 0.4) for i in range(4)]
        + [reg_rec(i - 1, i, "accepted", "", 0.45) for i in range(1, 4)]
        + [removed(1, 3, 0.12), removed(0, 2, 42.0)]
        + [scan_rec(4, "failed", "not registered: overlap 3 % with scan_0003 (needs 20 %); no other scan near")]
    )
    clouds = ScanClouds()
    for i, x in enumerate(xs):
        T = pose(x, 3.0)
        clouds.put(f"scan_{i:04d}", stamp(i), room(40_000, seed=i) - T[:3, 3], None)
    return st, clouds


@pytest.fixture()
def page(browser):
    st, clouds = network()
    calls = []

    def on_write(kind, payload):
        calls.append((kind, payload))
        return {}

    def slice_source(a, b, thick):
        with st.lock:
            poses = {k: st.poses.get(k) for k in (a, b)}
        return clouds.slice(a, b, poses, thick)

    srv = DisplayServer(
        st, "127.0.0.1", free_port(), min_interval_s=0.05, on_write=on_write, slice_source=slice_source
    ).start()
    try:
        yield browser, srv, st, calls
    finally:
        srv.stop()


def _js(d, script, *args):
    return d.execute_script(script, *args)


def _tap_scan(d, sid):
    js = "document.querySelector(`#scans g.scan[data-id='${arguments[0]}']`)"
    _js(d, js + ".dispatchEvent(new MouseEvent('click', {bubbles: true}))", sid)


SCALE_JS = (
    "const t = document.getElementById('scale').textContent;"
    "return parseFloat(t.split(' ')[1]) / parseFloat(t.split('= ')[1])"
)


def _loaded(d):
    return wait_for(lambda: _js(d, "return document.querySelectorAll('#scans g.scan').length") >= 5, 10, "the scans")


def test_warning_states_its_effect_in_mm_and_no_action_below_the_limit(page):
    d, srv, st, _ = page
    d.get(srv.url)
    _loaded(d)
    view = _js(
        d,
        """return {
        warnings: Array.from(document.querySelectorAll('#warnings li.warning')).map(l => ({k: l.dataset.kind,
            mm: l.dataset.effectMm, t: l.innerText, s: l.dataset.subject})),
        notes: Array.from(document.querySelectorAll('#notes li.note')).map(l => ({k: l.dataset.kind,
            mm: l.dataset.effectMm, t: l.textContent, s: l.dataset.subject})),
        flagged: parseInt(document.getElementById('n-flagged').textContent),
        main: document.querySelector('aside').innerText};""",
    )
    small = [n for n in view["notes"] if n["s"] == "scan_0001 scan_0003"]
    assert small and small[0]["k"] == "blunder" and float(small[0]["mm"]) == pytest.approx(0.12)
    assert "0.12 mm" in small[0]["t"] and "nothing to do" in small[0]["t"] and "rescan" not in small[0]["t"]
    assert not any(w["s"] == "scan_0001 scan_0003" for w in view["warnings"])
    big = [w for w in view["warnings"] if w["s"] == "scan_0000 scan_0002"]
    assert big and "4.2 cm" in big[0]["t"] and "rescan" in big[0]["t"] and float(big[0]["mm"]) == 42.0
    assert view["flagged"] == 0
    # no statistics on the main view; one tap away
    for j in ("|w|", "v^T", "Baarda", "qvv"):
        assert j not in view["main"]
    _js(d, "document.querySelector('#warnings li.warning[data-subject=\"scan_0000 scan_0002\"]').click()")
    det = wait_for(
        lambda: _js(d, "const e = document.querySelector('#warnings li .d'); return e && e.textContent"), 5, "details"
    )
    assert "|w| = 3.30" in det
    if DOCS:
        d.save_screenshot(str(Path(DOCS) / "field_display_1280x800.png"))


def test_slice_view_of_a_link_renders_both_scans(page):
    d, srv, st, _ = page
    d.get(srv.url)
    _loaded(d)
    _js(
        d,
        'document.querySelector(\'#edges line.reg-hit[data-a="scan_0001"][data-b="scan_0002"]\')'
        ".dispatchEvent(new MouseEvent('click', {bubbles: true}))",
    )
    wait_for(lambda: _js(d, "return document.getElementById('details').dataset.kind === 'link'"), 5, "link details")
    assert "link scan_0001 \u2192 scan_0002" in _js(d, "return document.getElementById('details').innerText")
    _js(d, "document.getElementById('slicebtn').click()")
    wait_for(lambda: _js(d, "return document.getElementById('slice').dataset.na"), 10, "the slice")
    got = _js(
        d,
        """const c = document.getElementById('slice'), ctx = c.getContext('2d');
        const px = ctx.getImageData(0, 0, c.width, c.height).data;
        const cs = getComputedStyle(document.body);
        const hex = (v) => { const m = /#(..)(..)(..)/.exec(v.trim()); return [1, 2, 3].map(i => parseInt(m[i], 16)); };
        const A = hex(cs.getPropertyValue('--gfx-scan-a')), B = hex(cs.getPropertyValue('--gfx-scan-b'));
        let na = 0, nb = 0;
        for (let i = 0; i < px.length; i += 4) {
          if (px[i] === A[0] && px[i+1] === A[1] && px[i+2] === A[2]) na++;
          if (px[i] === B[0] && px[i+1] === B[1] && px[i+2] === B[2]) nb++;
        }
        return {na: na, nb: nb, pa: +c.dataset.na, pb: +c.dataset.nb, scale: c.dataset.scale,
                legend: document.getElementById('slicelegend').textContent};""",
    )
    # both scans' points drawn, each in its own colour, with a scale bar
    assert got["pa"] > 50 and got["pb"] > 50, got
    assert got["na"] > 100 and got["nb"] > 100, got
    assert got["scale"] and "scan_0001" in got["legend"] and "scan_0002" in got["legend"]


def test_a_write_without_the_token_is_refused_and_with_it_the_dragged_scan_is_sent(page):
    from selenium.webdriver.common.action_chains import ActionChains

    d, srv, st, calls = page
    for url, want in ((srv.url, "403"), (srv.url_with_token, "200")):
        d.get(url)
        _loaded(d)
        _tap_scan(d, "scan_0004")
        wait_for(lambda: _js(d, "return !!document.getElementById('placebtn')"), 5, "the place-by-hand button")
        _js(d, "document.getElementById('placebtn').click()")
        ghost = wait_for(lambda: d.find_elements("css selector", "#ghost circle.grab"), 5, "the ghost")[0]
        # drag it 60 px to the right and 40 px up, turn it twice by 5 degrees, send
        ActionChains(d).move_to_element(ghost).click_and_hold().move_by_offset(30, -20).move_by_offset(
            30, -20
        ).release().perform()
        _js(d, "document.getElementById('rotl').click(); document.getElementById('rotl').click()")
        scale = _js(d, SCALE_JS)
        _js(d, "document.getElementById('movesend').click()")
        status = wait_for(
            lambda: _js(d, "const r = document.querySelector('#details .reply'); return r && r.dataset.status"),
            5,
            "the reply",
        )
        assert status == want
        if want == "403":
            assert calls == []  # refused before it reached the graph
    assert len(calls) == 1 and calls[0][0] == "manual_prealignment"
    p = calls[0][1]
    assert p["scan"] == "scan_0004" and p["yaw_deg"] == pytest.approx(10.0)
    assert p["x"] == pytest.approx(10.5 + 60 / scale, abs=0.05) and p["y"] == pytest.approx(1.0 + 40 / scale, abs=0.05)
    assert p["sigma_xy_m"] == pytest.approx(max(0.05, 12 / scale), rel=0.01) and p["sigma_yaw_deg"] == 5


def test_final_state_survives_the_end_of_the_run(page):
    d, srv, st, _ = page
    d.get(srv.url)
    _loaded(d)
    st.on_run_ended(True)
    text = wait_for(
        lambda: _js(d, "const e = document.getElementById('ended'); return !e.hidden && e.textContent"), 5, "the end"
    )
    assert "The run has ended" in text and "final state" in text
    srv.stop()  # the display itself goes too (run --display stops it with the graph)
    import time

    time.sleep(1.5)
    view = _js(
        d,
        "const q = (s) => document.querySelectorAll(s), t = (id) => document.getElementById(id).textContent;"
        "return {n: q('#scans g.scan').length, ended: t('ended'), warnings: q('#warnings li.warning').length,"
        " conn: t('conn')}",
    )
    assert view["n"] == 5 and view["warnings"] >= 1 and "final state" in view["ended"], view
    assert "run ended" in view["conn"]


def test_tablet_portrait_puts_the_details_on_top_and_high_contrast(page):
    d, srv, st, _ = page
    d.set_window_size(768, 1024)
    try:
        d.get(srv.url)
        _loaded(d)
        _tap_scan(d, "scan_0004")
        wait_for(lambda: _js(d, "return document.getElementById('details').dataset.id === 'scan_0004'"), 5, "details")
        geo = _js(
            d,
            """const r = (id) => document.getElementById(id).getBoundingClientRect();
            return {det: r('details').top, warn: r('warnings').top, plan: r('planbox').bottom, h: window.innerHeight,
                    label: parseFloat(getComputedStyle(document.querySelector('#scans text')).fontSize),
                    legend: parseFloat(getComputedStyle(document.getElementById('legend')).fontSize)};""",
        )
        assert geo["det"] < geo["warn"] and geo["det"] >= geo["plan"] - 1 and geo["det"] < geo["h"], geo
        assert geo["label"] >= 16 and geo["legend"] >= 16
        if DOCS:
            d.save_screenshot(str(Path(DOCS) / "field_display_768x1024.png"))
        _js(d, "document.getElementById('hc').click()")
        assert _js(d, "return document.body.classList.contains('hc')")
        if DOCS:
            d.save_screenshot(str(Path(DOCS) / "field_display_768x1024_high_contrast.png"))
        _js(d, "document.getElementById('hc').click()")
    finally:
        d.set_window_size(1280, 800)


def test_wheel_zoom_changes_the_scale(page):
    d, srv, st, _ = page
    d.get(srv.url)
    _loaded(d)
    before = _js(d, "return document.getElementById('scale').textContent")
    _js(
        d,
        "const o = {deltaY: -100, clientX: 400, clientY: 300, bubbles: true, cancelable: true};"
        "document.getElementById('planbox').dispatchEvent(new WheelEvent('wheel', o))",
    )
    after = _js(d, "return document.getElementById('scale').textContent")
    assert before != after
