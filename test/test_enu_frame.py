"""The ENU project frame through the whole pipeline: a short simulated RTK campaign (courtyard) processed
offline with a site reference and ``prealignment.project_frame: auto`` ends with scan poses in the ENU
frame of the site reference, held by the GNSS fixes in the block adjustment. Real filter, ICP and
adjustment; the truth is the simulator's world frame, which is that ENU frame."""

import json
from dataclasses import asdict

import numpy as np
import pytest
import yaml

from tls_registration.app.offline import process_bag
from tls_registration.app.priors import prior_from_values, prior_values
from tls_registration.app.session import Session
from tls_registration.core.config import ConfigError
from tls_registration.core.prealignment import Prior
from tls_registration.core.transforms import delta
from tls_registration.io.params import load_params
from tls_registration.sim.bag import write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign

N = 5


@pytest.fixture(scope="module")
def courtyard(tmp_path_factory):
    d = tmp_path_factory.mktemp("enu")
    camp = simulate_campaign("courtyard", seed=3, points_per_scan=80_000).first(N)
    write_campaign_bag(camp, d / "courtyard.mcap")
    p = load_params("config/urban_outdoor.yaml")
    p["site"] = asdict(camp.site)
    p["prealignment"] = {"project_frame": "auto"}
    (d / "enu.yaml").write_text(yaml.safe_dump({"/**": {"ros__parameters": p}}))
    out = d / "out"
    summary = process_bag(d / "courtyard.mcap", out, params_file=d / "enu.yaml", progress=False)
    return (
        camp,
        summary,
        json.loads((out / "poses.json").read_text()),
        json.loads((out / "registrations.json").read_text()),
    )


def test_campaign_ends_in_enu_within_centimetres(courtyard):
    camp, summary, poses, regs = courtyard
    assert summary["scans"] == N and summary["registered"] == N
    assert poses["project_frame"] == "enu" and poses["site_reference"]["lat_deg"] == camp.site.lat_deg
    assert regs["network"]["datum"]["kind"] == "control" and regs["network"]["datum"]["project_frame"] == "enu"
    for s, st in zip(poses["scans"], camp.setups):
        T, C = np.array(s["T_project_scan"]), np.array(s["covariance"])
        e = delta(st.T_world_scanner, T)  # truth = T_enu_scanner
        sig = np.sqrt(np.diag(C))
        assert np.linalg.norm(e[:3]) < 0.04, (s["id"], e)
        assert np.degrees(abs(e[5])) < 0.1
        # the stationing sigmas (w.r.t. the GNSS datum) cover the errors
        assert np.all(np.abs(e) <= 4.0 * sig + 1e-6), (s["id"], e, sig)
        assert 0.002 < sig[2] < 0.02
    # the first scan is not at identity: it sits at its GNSS position, about 34 m from the ENU origin
    T0 = np.array(poses["scans"][0]["T_project_scan"])
    assert np.linalg.norm(T0[:3, 3]) > 30.0


def test_first_scan_mode_unchanged_without_site(courtyard, tmp_path):
    """Without a site reference 'auto' falls back to the levelled first scan (the datum at identity)."""
    camp = courtyard[0]
    p = load_params("config/urban_outdoor.yaml")
    p["prealignment"] = {"project_frame": "auto"}
    s = Session(p)
    assert s.site is None
    s.prealigner.add_log(camp.sensors)
    pr = s.prealigner.prior_for_scan(0, camp.setups[0].t_start_ns, camp.setups[0].t_end_ns)
    assert pr.frame == "first_scan" and np.allclose(pr.T_project_scan[:3, 3], 0.0, atol=1e-6)
    p["prealignment"] = {"project_frame": "enu"}
    with pytest.raises(ConfigError, match="SiteReference"):
        Session(p)
    p["site"] = {"lat_deg": 50.0, "altitude": 3.0}
    with pytest.raises(ConfigError, match="altitude"):
        Session(p)


def test_prior_values_round_trip():
    """The block_adjuster node gets the frame and GNSS fix of a prior from the prealignment's status record."""
    pr = Prior(
        3,
        0,
        np.eye(4),
        np.eye(6) * 1e-4,
        frame="enu",
        gnss_enu=np.array([10.123456, -3.5, 0.25]),
        gnss_cov=np.diag([6.4e-5, 6.4e-5, 2.25e-4]),
    )
    v = {k: str(x) for k, x in prior_values(pr).items()}
    back = prior_from_values(pr.T_project_scan, pr.covariance, v)
    assert back.frame == "enu" and np.allclose(back.gnss_enu, pr.gnss_enu, atol=1e-6)
    assert np.allclose(back.gnss_cov, pr.gnss_cov, rtol=1e-8)
    old = prior_from_values(np.eye(4), np.eye(6), {"notes": "x"})  # a record without the values
    assert old.frame == "first_scan" and old.gnss_enu is None


def test_without_compass_the_gnss_fixes_give_the_heading(tmp_path):
    """No magnetometer: the first prior's heading is unknown (its heading observation has sigma 180 deg);
    from the second GNSS setup on the fixes hold the heading and the prior heading is not used."""
    camp = simulate_campaign("courtyard", seed=3, points_per_scan=80_000, sensor_config={"mag": False}).first(4)
    p = load_params("config/urban_outdoor.yaml")
    p["site"] = asdict(camp.site)
    p["prealignment"] = {"project_frame": "enu"}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump({"/**": {"ros__parameters": p}}))
    write_campaign_bag(camp, tmp_path / "c.mcap")
    s = process_bag(tmp_path / "c.mcap", tmp_path / "out", params_file=tmp_path / "p.yaml", progress=False)
    assert s["registered"] == 4
    poses = json.loads((tmp_path / "out" / "poses.json").read_text())
    datum = json.loads((tmp_path / "out" / "registrations.json").read_text())["network"]["datum"]
    assert "not used" in datum["heading"] and "180.00 deg" in datum["heading"]
    for sc, st in zip(poses["scans"], camp.setups):
        e = delta(st.T_world_scanner, np.array(sc["T_project_scan"]))
        sig = np.sqrt(np.diag(np.array(sc["covariance"])))
        assert np.linalg.norm(e[:3]) < 0.04 and np.all(np.abs(e) <= 4.0 * sig + 1e-6), (sc["id"], e, sig)
