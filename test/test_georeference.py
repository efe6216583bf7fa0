"""A georeferenced run: a simulated RTK campaign (courtyard) with ``site.crs: EPSG:25832`` (ETRS89 / UTM 32N)
processed offline ends with every scan's position in UTM within the GNSS accuracy of the truth (PROJ's own
transform of the true ENU position), the transformation stated, and the LAS export carrying the CRS (pyproj
reads it back from the WKT); a rigid per-scan format is refused where the UTM scale makes it wrong."""

import json
from dataclasses import asdict

import laspy
import numpy as np
import pytest
import yaml
from pyproj import CRS, Transformer

from tls_registration.app.offline import process_bag
from tls_registration.core import geodesy
from tls_registration.core.config import ConfigError
from tls_registration.io.export import export_result
from tls_registration.io.export_source import ExportError
from tls_registration.io.params import load_params
from tls_registration.sim.bag import write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign

N = 3


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("geo")
    camp = simulate_campaign("courtyard", seed=3, points_per_scan=40_000).first(N)
    write_campaign_bag(camp, d / "c.mcap")
    p = load_params("config/urban_outdoor.yaml")
    p["site"] = asdict(camp.site) | {"crs": "EPSG:25832"}
    p["prealignment"] = {"project_frame": "auto"}
    (d / "p.yaml").write_text(yaml.safe_dump({"/**": {"ros__parameters": p}}))
    summary = process_bag(d / "c.mcap", d / "out", params_file=d / "p.yaml", progress=False)
    return camp, summary, d / "out"


def test_scan_positions_in_utm_within_the_gnss_accuracy(run):
    camp, summary, out = run
    assert summary["registered"] == N
    poses = json.loads((out / "poses.json").read_text())
    crs = poses["crs"]
    assert crs["code"] == "EPSG:25832" and "UTM zone 32N" in crs["name"] and "topocentric" in crs["transformation"]
    ref = (camp.site.lat_deg, camp.site.lon_deg, camp.site.h_m)
    to_utm = Transformer.from_crs(4979, 25832, always_xy=True)
    by_id = {s["id"]: s for s in poses["scans"]}
    for row, st in zip(crs["scans"], camp.setups):
        lat, lon, h = geodesy.enu_to_llh(st.T_world_scanner[:3, 3], ref)
        truth = np.array(to_utm.transform(lon, lat, h))
        err = np.asarray(row["position"]) - truth
        sig = np.sqrt(np.maximum(np.diag(np.asarray(by_id[row["id"]]["covariance"]))[:3], 0))
        assert np.linalg.norm(err) < 0.04, (row["id"], err)  # RTK: centimetres
        assert np.all(np.abs(err) <= 4 * sig + 1e-4), (row["id"], err, sig)  # and within its stated sigma
        assert 0.999 < row["scale_factor"] < 1.0  # UTM 32N at 8.27 deg E: 0.99974
        # the rigid pose's rotation turns grid north by the meridian convergence (~ -0.56 deg here)
        R = np.asarray(row["T_crs_scan"])[:3, :3] @ np.asarray(by_id[row["id"]]["T_project_scan"])[:3, :3].T
        assert -0.7 < np.degrees(np.arctan2(R[1, 0], R[0, 0])) < -0.4


def test_las_export_in_the_site_crs_carries_it(run, tmp_path):
    _, _, out = run
    info = export_result(out, "las", tmp_path / "g.las", crs="site", voxel=0.2)
    las = laspy.read(str(tmp_path / "g.las"))
    assert CRS(las.header.parse_crs()).to_epsg() == 25832
    assert info["frame"] == "EPSG:25832" and "EPSG:25832" in info["transformation"]
    assert 440_000 < float(np.mean(las.x)) < 460_000 and 5_530_000 < float(np.mean(las.y)) < 5_545_000
    with pytest.raises(ExportError, match="scale factor"):
        export_result(out, "ptx", tmp_path / "ptx", crs="site", rigid_tolerance_m=0.002)


def test_a_bad_site_crs_is_a_config_error():
    from tls_registration.app.session import Session

    with pytest.raises(ConfigError, match="not a projected CRS"):
        Session({"site": {"crs": "EPSG:4326"}})
    with pytest.raises(ConfigError, match="unknown CRS"):
        Session({"site": {"crs": "EPSG:999999"}})
