"""The crew's warnings by practical effect: an action only when the suspect observation moves a scan by
more than the required stationing accuracy; the statistics in the details, never in the main text."""

import numpy as np
import pytest
from test_display import chain, stamp

from tls_registration.core.scan import status_record
from tls_registration.display.state import DisplayState

JARGON = ("|w|", "v^T", "Baarda", "s0", "qvv", "redundancy r", "alpha")


def removed(a, b, effect_mm):
    vals = {"a": f"scan_{a:04d}", "b": f"scan_{b:04d}", "effect_limit_mm": "10"}
    if effect_mm is not None:
        vals |= {"effect_mm": f"{effect_mm:.3f}", "effect_scan": f"scan_{b:04d}", "effect_determined": "true"}
    return status_record(
        f"registration scan_{a:04d}->scan_{b:04d}",
        "removed",
        "removed as a blunder by data snooping: |w| = 3.30 > 3.29 on component rz (residual 0.00014 rad; "
        "normalised residual w = v / (s0 sqrt(qvv)) (Baarda))",
        "block_adjuster",
        stamp(b),
        vals,
    )


@pytest.mark.parametrize("mm, level", [(0.12, 0), (42.0, 2), (None, 2)])
def test_removed_link_by_its_effect(mm, level):
    st = DisplayState()
    snap = chain(st, 4, dead_end_last=False, extra_regs=[removed(1, 3, mm)])
    w = [w for w in snap["warnings"] if w["k"] == "blunder"]
    assert len(w) == 1 and w[0]["lvl"] == level
    assert not any(j in w[0]["t"] for j in JARGON) and "|w| = 3.30" in w[0]["d"]
    if level == 0:
        assert "rescan" not in w[0]["t"] + w[0]["g"] and "0.12 mm" in w[0]["t"] and "nothing to do" in w[0]["t"]
        assert w[0]["mm"] == pytest.approx(0.12)
    else:
        assert "rescan" in w[0]["g"]
        if mm:
            assert "scan_0003 would move 4.2 cm" in w[0]["t"]


def _global(value, dof, lower, upper):
    return status_record(
        "network global test",
        "flagged",
        f"FAILED: v^T P v / s0^2 = {value} with {dof} dof, bounds [{lower}, {upper}] (alpha 0.05)",
        "block_adjuster",
        0,
        {"value": value, "dof": dof, "lower": lower, "upper": upper, "stationing_limit_mm": "10"},
    )


def test_a_too_small_global_test_says_the_uncertainties_look_pessimistic():
    st = DisplayState()
    chain(st, 3, dead_end_last=False)
    st.on_status([_global(25.0, 100, 74.2, 129.6)])
    w = [w for w in st.snapshot()["warnings"] if w["k"] == "global_test"][0]
    assert w["lvl"] == 0 and "pessimistic (by about 2.0\u00d7)" in w["t"] and "FAILED" not in w["t"]
    assert "v^T P v" in w["d"]
    st.on_status([_global(400.0, 100, 74.2, 129.6)])
    w = [w for w in st.snapshot()["warnings"] if w["k"] == "global_test"][0]
    assert w["lvl"] == 2 and "by about 2.0\u00d7" in w["t"] and not any(j in w["t"] for j in JARGON)


def test_a_weak_rotation_says_what_holds_the_scans():
    from test_display import pose

    st = DisplayState()
    chain(st, 3, dead_end_last=False)
    icp = status_record(
        "registration scan_0001->scan_0002",
        "flagged",
        "weak",
        "icp_registration",
        stamp(2),
        {
            "icp_status": "flagged",
            "weak_direction_0": "rotation about (0.00, 0.00, 1.00) weakly determined: sigma 0.4 deg",
        },
    )
    st.on_status([icp])
    w = [w for w in st.snapshot()["warnings"] if w["k"] == "weak_direction"][0]
    # chain(): orientation sigma 1e-4 rad per angle -> 1.7 mm at 10 m, within the required 10 mm
    assert w["lvl"] == 0 and "heading" in w["t"] and "1.7 mm at 10 m" in w["t"] and "sigma 0.4 deg" in w["d"]
    C = np.diag([1e-6, 1e-6, 1e-6, 1e-8, 1e-8, 4e-6])  # 2 mrad of heading: 20 mm at 10 m
    st.on_scan_pose(stamp(2), "scan_0002", pose(6.0, 0.0), C)
    w = [w for w in st.snapshot()["warnings"] if w["k"] == "weak_direction"][0]
    assert w["lvl"] == 1 and "2.0 cm only" in w["t"] and w["g"]
