"""Real scans of sensors that are not our simulator (../shared/realdata beside the repository, read in
place; see its README):
the robot hall (3 SICK scans) and the mobile lidar pair through the offline path (io/scan_files.py reads
the PLY files, an app Session registers them) at the default configuration (no icp.noise_m: each scan's
noise measured from its own data), with manual priors drawn from the reference poses at 0.15 m / 0.5 deg
tilt / 3 deg yaw (1 sigma, stated so; fixed seed; scan 0 is the datum at its reference pose).

What is asserted, and why that and no more: every scan is placed (registered or flagged); its pose
relative to scan 0 is within the reference's own accuracy (robot hall: 5 cm / 1 deg, the README's "a few
cm and about 1 deg"; lidar pair: 2 cm / 0.25 deg, the two published references differ by 19 mm / 0.23
deg); and the stated sigma is consistent with the difference: the error is within 10 stated sigmas (3D
translation, 3D rotation) and the stated translation sigma is at least 1 mm. An error below the
reference's accuracy cannot test a sigma more tightly than that (it is noise in the truth), so no
NEES bound is asserted; bench/realdata.py prints it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))
import realdata as R  # noqa: E402

pytestmark = pytest.mark.skipif(not R.ROOT.is_dir(), reason=f"no real data at {R.ROOT}")


@pytest.fixture(scope="module", params=sorted(R.FOLDERS))
def case(request):
    folder = R.ROOT / request.param
    if not folder.is_dir():
        pytest.skip(f"no {folder}")
    pts, T_ref = R.load_folder(folder)
    s = R.run_session(pts, R.priors_of(T_ref, seed=0))
    return request.param, s, R.evaluate(s, T_ref)


def test_every_scan_is_registered(case):
    name, s, rows = case
    for r in rows:
        assert r["status"] in ("registered", "flagged"), (name, r["scan"], r["status"], r["reason"])


def test_pose_within_the_references_accuracy(case):
    name, _, rows = case
    acc_t, acc_r = R.FOLDERS[name]
    for r in rows:
        assert r["dt_m"] <= acc_t and r["dr_deg"] <= acc_r, (name, r)


def test_stated_sigma_consistent_with_the_difference(case):
    name, _, rows = case
    for r in rows:
        assert r["sigma_t_m"] >= 0.001, (name, r)  # not a tenth of a millimetre
        assert r["dt_m"] <= 10.0 * r["sigma_t_m"], (name, r)
        assert r["dr_deg"] <= 10.0 * r["sigma_r_deg"], (name, r)
        assert not r["confidently_wrong"], (name, r)


def test_the_measured_noise_is_published(case):
    name, s, _ = case
    poses = s.poses_json()
    for sc in poses["scans"]:
        nz = sc["noise"]
        assert nz is not None and not nz["fallback"], (name, sc["id"], nz)
        # real scans: more than a survey scanner's 0.5 mm, less than the 3 cm a voxel could not carry
        assert 0.0005 < nz["sigma_m"] < 0.03, (name, sc["id"], nz)
        assert nz["spacing_method"] == "nearest neighbour" and nz["spacing_m"] > 0
    regs = s.registrations_json()["registrations"]
    assert regs and all("noise_mm" in r["icp"] for r in regs), regs
