"""The demo bag as the field display shows it at the end (the offline session's /tls/* topics read into the
display's state, display/replay.py): no "rescan" and no "to check" for a scan whose doubtful link moves it
by less than the required stationing accuracy. The demo's link scan_0003 -> scan_0005 (|w| about 3.2, next
largest 2.6) is left out by data snooping at alpha0 = 0.003 (critical value 2.97); putting it back moves scans 3 and
5 by less than 0.1 mm. (At the config's 0.001, critical value 3.29, it is kept or left out by a few hundredths, as
the priors and their stamps change: too close to the edge for a test.)"""

import re
from pathlib import Path

import pytest
import yaml

from tls_registration.app.offline import process_bag
from tls_registration.display.replay import load

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    params = yaml.safe_load((REPO / "config" / "small_interior.yaml").read_text())
    params["/**"]["ros__parameters"]["adjustment"]["alpha0"] = 0.003
    (out / "params.yaml").write_text(yaml.safe_dump(params))
    process_bag(
        str(REPO / "bags" / "demo_two_rooms.mcap"),
        str(out),
        params_file=str(out / "params.yaml"),
        progress=False,
    )
    st, clouds = load(out / "session.mcap")
    return st.snapshot(), out


def test_no_action_for_a_link_whose_removal_moves_no_scan_beyond_the_limit(demo):
    snap, _ = demo
    limit = snap["limit_mm"]
    by = {s["id"]: s for s in snap["scans"]}
    assert snap["counts"]["flagged"] == 0 and snap["counts"]["failed"] == 0
    assert by["scan_0003"]["st"] == by["scan_0005"]["st"] == "registered"
    left_out = [w for w in snap["warnings"] if w["k"] == "blunder"]
    assert left_out, "the demo's borderline link is still reported (as a note)"
    for w in left_out:
        assert w["mm"] is not None and w["mm"] < 0.1 * limit
        assert w["lvl"] == 0 and "rescan" not in w["t"] + w["g"] and "nothing to do" in w["t"]
        assert re.search(r"\|w\| = \d+\.\d\d > ", w["d"]), w["d"]  # the statistic one tap away
    for w in snap["warnings"]:
        if w["mm"] is not None and w["mm"] <= limit:
            assert w["lvl"] == 0 and "rescan" not in w["t"] + w["g"], w
    # the bundle line and the per-link figures (cloud-to-cloud at the adjusted poses)
    assert snap["bundle"]["links"] >= 15 and snap["bundle"]["rms_mm"] < 2.0
    rows = [r for r in snap["regs"] if r["st"] == "accepted" and r["md"] is not None]
    assert len(rows) >= 10 and all(0 < r["ov"] <= 1 and r["md"] <= r["p95"] for r in rows)
