"""Per-link figures: the cloud-to-cloud distance (core/cloud_to_cloud.py) against a known offset, and the
bundle summary line."""

import numpy as np
import pytest

from tls_registration.core.cloud_to_cloud import cloud_to_cloud
from tls_registration.display.links import bundle_summary


def _plane(n, x0, x1, seed):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(x0, x1, n), rng.uniform(0, 4, n), np.zeros(n)]


@pytest.mark.parametrize("normals", [True, False])
def test_cloud_to_cloud_measures_a_known_offset_and_the_overlap(normals):
    A = _plane(20_000, 0, 4, 1)
    B = _plane(20_000, 2, 6, 2)  # half of B over A
    Ta, Tb = np.eye(4), np.eye(4)
    Tb[2, 3] = 0.003  # B 3 mm above A
    na = np.tile([0.0, 0.0, 1.0], (len(A), 1)) if normals else None
    f = cloud_to_cloud(A, na, Ta, B, Tb)
    assert f["overlap"] == pytest.approx((2.0 + 0.10) / 4, abs=0.02)  # B over A, and within reach of its edge
    # the point spacing (~2 cm) does not count: only the offset along the normal
    assert f["median_mm"] == pytest.approx(3.0, abs=0.1) and f["p95_mm"] == pytest.approx(3.0, abs=0.2)
    Tb[2, 3] = 0.0
    assert cloud_to_cloud(A, na, Ta, B, Tb)["median_mm"] < 0.1


def test_bundle_summary_names_the_worst_link_and_the_global_test_in_words():
    rows = [
        {"a": "scan_0000", "b": "scan_0001", "st": "accepted", "md": 0.4, "p95": 1.1, "res": 0.1},
        {"a": "scan_0001", "b": "scan_0002", "st": "flagged", "md": 0.8, "p95": 2.9, "res": 0.3},
        {"a": "scan_0000", "b": "scan_0002", "st": "removed", "md": 9.0, "p95": 30.0, "res": None},
    ]
    gt = {"passed": False, "value": "25", "dof": "100", "lower": "74.2", "upper": "129.6"}
    b = bundle_summary(rows, gt)
    assert b["links"] == 2 and b["rms_mm"] == pytest.approx(np.sqrt((0.4**2 + 0.8**2) / 2), abs=0.01)
    assert b["worst"] == ["scan_0001", "scan_0002"] and b["worst_mm"] == 2.9
    assert "pessimistic (by about 2.0\u00d7)" in b["t"] and "FAILED" not in b["t"]


def test_foxglove_layout_shows_the_contracts_topics():
    """docs/foxglove/tls_field_display.json: one import shows session.mcap or the live graph (via the
    Foxglove bridge): the map, markers and poses in the project frame, the status as diagnostics."""
    import json
    from pathlib import Path

    from tls_registration.nodes.common import OUTPUT_TOPICS

    lay = json.loads(
        (Path(__file__).resolve().parent.parent / "docs" / "foxglove" / "tls_field_display.json").read_text()
    )
    panels = lay["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(lay["layout"])) == sorted(panels)
    three_d = panels["3D!tlsplan"]
    assert three_d["followTf"] == "project"
    assert set(three_d["topics"]) <= set(OUTPUT_TOPICS)
    assert {"/tls/map", "/tls/network/markers"} <= {t for t, c in three_d["topics"].items() if c["visible"]}
    diag = [p for k, p in panels.items() if k.startswith("Diagnostic")]
    assert len(diag) == 2 and all(p["topicToRender"] == "/tls/network/status" for p in diag)
