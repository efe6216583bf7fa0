"""The field display's screenshots in docs/ (1280x800 desktop, 768x1024 tablet portrait, a slice view),
made from a session the offline command recorded: its /tls/* topics fed to the display's state in this
process (no DDS, deterministic), the page opened in headless Chromium (Debian's chromium +
chromium-driver, selenium).

    tls-registration process bags/demo_two_rooms.mcap --out out/demo_offline --params config/small_interior.yaml
    python bench/display_screenshots.py out/demo_offline/session.mcap docs/
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

from tls_registration.display.replay import load
from tls_registration.display.server import DisplayServer


def main(argv: list[str]) -> int:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    session, out = Path(argv[0]), Path(argv[1] if len(argv) > 1 else "docs")
    st, clouds = load(session)

    def slice_source(a, b, thick):
        with st.lock:
            poses = {k: st.poses.get(k) for k in (a, b)}
        return clouds.slice(a, b, poses, thick)

    srv = DisplayServer(st, "127.0.0.1", 0, slice_source=slice_source).start()
    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or shutil.which("chromium-browser")
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars"):
        opts.add_argument(a)
    d = webdriver.Chrome(service=Service(executable_path=shutil.which("chromedriver")), options=opts)
    click = "arguments[0].dispatchEvent(new MouseEvent('click', {bubbles: true}))"
    try:
        for w, h in ((1280, 800), (768, 1024)):
            d.set_window_size(w, h)
            d.get(srv.url)
            time.sleep(2.0)
            if w > h:  # a link's details
                link = d.find_element("css selector", "#edges line.reg-hit[data-a='scan_0004'][data-b='scan_0005']")
                d.execute_script(click, link)
            else:  # a scan's details on top, in portrait
                d.execute_script(click, d.find_element("css selector", "#scans g.scan[data-id='scan_0005']"))
            time.sleep(0.8)
            d.save_screenshot(str(out / f"field_display_{w}x{h}.png"))
        d.set_window_size(1280, 800)
        d.get(srv.url)
        time.sleep(2.0)
        link = d.find_element("css selector", "#edges line.reg-hit[data-a='scan_0004'][data-b='scan_0005']")
        d.execute_script(click, link)
        time.sleep(0.5)
        d.find_element("id", "slicebtn").click()
        time.sleep(2.0)
        d.save_screenshot(str(out / "field_display_slice.png"))
    finally:
        d.quit()
        srv.stop()
    print(f"wrote {out}/field_display_1280x800.png, field_display_768x1024.png, field_display_slice.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
