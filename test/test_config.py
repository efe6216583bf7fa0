"""One configuration pattern: every section of a params file is a dataclass read by one loader that
refuses unknown keys (listing the valid ones), wrong types and values out of range; the voxel size is
resolved in one place; ``tls-registration config --dump`` writes the effective configuration."""

import dataclasses
import os
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from tls_registration.app.session import Session
from tls_registration.cli import main
from tls_registration.core.config import ConfigError, voxel_size_of
from tls_registration.core.icp import ICPConfig
from tls_registration.core.network import Network
from tls_registration.core.registration import RegistrationStage
from tls_registration.core.settings import TOP_LEVEL, NodeConfig, Settings
from tls_registration.core.voxels import PRESETS
from tls_registration.io.params import load_params, settings_file_text

REPO = Path(__file__).resolve().parent.parent
PARAMS_FILES = sorted(p for p in (REPO / "config").glob("*.yaml") if "ros__parameters" in p.read_text())

#: (section, misspelt key, the key meant); '' is the top level
MISSPELT = [
    ("", "voxel_sise", "voxel_size"),
    ("outputs", "snapshot_evry", "snapshot_every"),
    ("filters", "min_rang_m", "min_range_m"),
    ("targets", "min_point", "min_points"),
    ("icp", "max_iteration", "max_iterations"),
    ("noise", "default_mm", "default_m"),
    ("prealignment", "gyro_arw_deg_sqrth", "gyro_arw_deg_sqrt_h"),
    ("network", "max_neighbors", "max_neighbours"),
    ("network.global_search_params", "cel_m", "cell_m"),
    ("adjustment", "snoping", "snooping"),
    ("control_points", "match_gate", "match_gate_m"),
    ("site", "lat", "lat_deg"),
]


def _nested(section: str, key: str, value) -> dict:
    d = {key: value}
    for part in reversed(section.split(".") if section else []):
        d = {part: d}
    return d


def _valid_keys(section: str) -> list[str]:
    if not section:
        return [f.name for g in TOP_LEVEL.values() for f in dataclasses.fields(g)] + Settings.section_names()
    cls = Settings
    for part in section.split("."):
        tp = typing.get_type_hints(cls)[part]
        cls = next((a for a in typing.get_args(tp) if a is not type(None)), tp)  # X | None: X
    return [f.name for f in dataclasses.fields(cls)]


def test_every_section_has_a_misspelling_case():
    assert {s.split(".")[0] for s, _, _ in MISSPELT} == {""} | set(Settings.section_names())


@pytest.mark.parametrize("section,wrong,meant", MISSPELT)
def test_a_misspelt_key_is_refused_with_the_valid_keys(section, wrong, meant):
    with pytest.raises(ConfigError) as e:
        Settings.from_params(_nested(section, wrong, 1))
    msg = str(e.value)
    name = f"{section}.{wrong}" if section else wrong
    assert f"unknown setting {name}" in msg
    assert f"did you mean {section + '.' if section else ''}{meant}?" in msg
    for k in _valid_keys(section):
        assert k in msg


def test_the_entry_points_refuse_a_misspelt_key():
    with pytest.raises(ConfigError, match=r"adjustment\.snoping"):
        Session({"adjustment": {"snoping": True}})
    with pytest.raises(ConfigError, match="map_voxel_sise"):
        Session({"map_voxel_sise": 0.1})
    with pytest.raises(ConfigError, match=r"adjustment\.snoping"):
        Network({"adjustment": {"snoping": True}})
    with pytest.raises(ConfigError, match=r"network\.max_neighbors"):
        RegistrationStage({"network": {"max_neighbors": 3}}, voxel_size=0.05)
    # the ICP section also takes its preset and lists it
    with pytest.raises(ConfigError, match=r"icp\.voxel_sise.*preset"):
        ICPConfig.from_dict({"voxel_sise": 0.1})


@pytest.mark.parametrize(
    "params,name,what",
    [
        ({"icp": {"noise_m": "0.002"}}, "icp.noise_m", "a number"),
        ({"network": {"max_neighbours": True}}, "network.max_neighbours", "an integer"),
        ({"network": {"max_neighbours": 2.5}}, "network.max_neighbours", "an integer"),
        ({"adjustment": {"snooping": "yes"}}, "adjustment.snooping", "true or false"),
        ({"targets": {"sphere_radii_m": 0.0725}}, "targets.sphere_radii_m", "a list of numbers"),
        (
            {"prealignment": {"gnss_default_sigma_m": [3.0, 6.0]}},
            "prealignment.gnss_default_sigma_m",
            "a list of 3 numbers",
        ),
        ({"control_points": {"file": 3}}, "control_points.file", "a string"),
        ({"outputs": 10}, "outputs", "a mapping"),
        ({"max_points": "many"}, "max_points", "an integer"),
    ],
)
def test_a_wrong_type_is_refused_naming_the_parameter(params, name, what):
    with pytest.raises(ConfigError) as e:
        Settings.from_params(params)
    assert name in str(e.value) and what in str(e.value)


@pytest.mark.parametrize(
    "params,name,what",
    [
        ({"adjustment": {"alpha0": 1.5}}, "adjustment.alpha0 = 1.5", "in (0, 1)"),
        ({"adjustment": {"datum": "fixed"}}, "adjustment.datum = 'fixed'", "one of levelled, first, free, control"),
        ({"outputs": {"snapshot_every": 0}}, "outputs.snapshot_every = 0", ">= 1"),
        ({"filters": {"flying_radius": 9}}, "filters.flying_radius = 9", "in [1, 4]"),
        ({"filters": {"max_range_m": -1.0}}, "filters.max_range_m = -1.0", "> 0"),
        ({"targets": {"flat_radius_m": [0.2, 0.1]}}, "targets.flat_radius_m", "increasing"),
        ({"icp": {"covariance_model": "textbook"}}, "icp.covariance_model", "surface_bias, inflation"),
        ({"icp": {"preset": "moon"}}, "icp.preset = 'moon'", "small_interior"),
        ({"prealignment": {"project_frame": "utm"}}, "prealignment.project_frame", "first_scan, enu, auto"),
        ({"network": {"global_search_params": {"cell_m": 0.0}}}, "network.global_search_params.cell_m", "> 0"),
        ({"site": {"lat_deg": 91.0}}, "site.lat_deg = 91.0", "in [-90, 90]"),
        ({"control_points": {"min_points": 2}}, "control_points.min_points = 2", ">= 3"),
        ({"voxel_size": -0.05}, "voxel_size = -0.05", "> 0"),
        ({"scene_preset": "moon_base"}, "scene_preset = 'moon_base'", "outer_urban"),
        ({"wait_for_previous_s": -1.0}, "wait_for_previous_s = -1.0", ">= 0"),
    ],
)
def test_a_value_out_of_range_is_refused_naming_the_parameter(params, name, what):
    with pytest.raises(ConfigError) as e:
        Settings.from_params(params)
    assert name in str(e.value) and what in str(e.value)


def test_an_int_is_a_float_and_ros_own_parameters_pass():
    s = Settings.from_params({"filters": {"min_range_m": 1}, "map_voxel_size": 1, "use_sim_time": False})
    assert s.filters.min_range_m == 1.0 and isinstance(s.filters.min_range_m, float)
    assert s.map.map_voxel_size == 1.0 and isinstance(s.map.map_voxel_size, float)


def test_scene_preset_alone_scales_the_icp_to_its_voxel():
    p = {"scene_preset": "urban_outdoor"}
    s = Settings.from_params(p)
    assert s.voxel_size == 0.25 and s.icp == ICPConfig.preset("urban_outdoor")
    assert s.icp.max_correspondence_distance == pytest.approx(1.0) and s.icp.coarse_max_distance == pytest.approx(7.5)
    assert RegistrationStage(p, voxel_size_of(p)).config == s.icp
    assert s.map.map_voxel_size == 0.5 and s.network.overlap_voxel_m == 2.5


def test_the_voxel_size_decides_and_an_explicit_icp_preset_wins():
    assert Settings.from_params({}).icp == ICPConfig() == ICPConfig.preset("small_interior")
    s = Settings.from_params({"scene_preset": "urban_outdoor", "voxel_size": 0.5})
    assert s.voxel_size == 0.5 and s.icp == ICPConfig.preset("outer_urban")
    # a voxel between the presets: every length scaled with it (0.08 m: 1.6 x the small interior's)
    s = Settings.from_params({"voxel_size": 0.08})
    assert s.icp == ICPConfig.at_voxel(0.08) and s.icp.voxel_size == 0.08
    assert s.icp.max_correspondence_distance == pytest.approx(1.6 * ICPConfig().max_correspondence_distance)
    s = Settings.from_params({"scene_preset": "urban_outdoor", "icp": {"preset": "small_interior"}})
    assert s.icp == dataclasses.replace(ICPConfig.preset("small_interior"), voxel_size=0.25)
    s = Settings.from_params({"voxel_size": 0.25, "icp": {"voxel_size": 0.2, "noise_m": 0.004}})
    assert s.icp.voxel_size == 0.2 and s.icp.noise_m == 0.004
    assert s.icp.max_correspondence_distance == pytest.approx(1.0)


@pytest.mark.parametrize("path", PARAMS_FILES, ids=lambda p: p.name)
def test_the_bundled_params_files_validate(path):
    p = load_params(path)
    s = Settings.from_params(p)
    name = p["scene_preset"]
    assert s.voxel_size == PRESETS[name]
    # the ICP of each bundled preset: its own, the one the registration stage uses
    assert s.icp == ICPConfig.preset(name) == RegistrationStage(p, voxel_size_of(p)).config


@pytest.mark.parametrize("path", [None, *PARAMS_FILES], ids=lambda p: p.name if p else "defaults")
def test_the_dump_round_trips(path, tmp_path, capsys):
    settings = Settings.from_params(load_params(path))
    argv = ["config", "--dump"] + (["--params", str(path)] if path else [])
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].startswith("#") and "/**:\n  ros__parameters:\n" in text
    out = tmp_path / "effective.yaml"
    out.write_text(text)
    back = Settings.from_params(load_params(out))
    assert back == settings
    assert settings_file_text(back, str(path) if path else "the defaults") == text
    # every default is written out: each section lists each of its fields (None ones as comments)
    for name in Settings.section_names():
        value = getattr(settings, name)
        if value is not None:
            for f in dataclasses.fields(value):
                assert f"{f.name}:" in text


def test_a_set_optional_and_a_site_round_trip(tmp_path):
    params = {"filters": {"max_range_m": 25.0}, "site": {"lat_deg": 50.0, "lon_deg": 8.0}, "voxel_size": 0.1}
    settings = Settings.from_params(params)
    out = tmp_path / "p.yaml"
    out.write_text(settings_file_text(settings))
    assert Settings.from_params(load_params(out)) == settings
    assert "# reflectance_max_db: (none)" in out.read_text()


def test_the_config_command_checks_a_file(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    adjustment: {snoping: true}\n")
    assert main(["config", "--params", str(bad)]) == 2
    assert "adjustment.snoping" in capsys.readouterr().err
    assert main(["config", "--params", str(PARAMS_FILES[0])]) == 0


def test_the_defaults_written_twice_agree():
    """The watch folder's prior sigmas are defaults of io/scan_sources and of the nodes' section: the same."""
    from tls_registration.io.scan_sources import DEFAULT_SIGMA_RPY_DEG, DEFAULT_SIGMA_XYZ_M

    n = NodeConfig()
    assert n.watch_prior_sigma_xyz_m == DEFAULT_SIGMA_XYZ_M and n.watch_prior_sigma_rpy_deg == DEFAULT_SIGMA_RPY_DEG


def test_a_node_stops_on_a_misspelt_key(tmp_path):
    from tls_registration.launcher import graph_env

    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    filters: {min_rang_m: 0.5}\n")
    env = graph_env(int(os.environ.get("ROS_DOMAIN_ID", "50")) % 100 + 105)
    r = subprocess.run(
        [sys.executable, "-m", "tls_registration.nodes.ingest", "--ros-args", "--params-file", str(bad)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0
    assert "filters.min_rang_m (did you mean filters.min_range_m?)" in r.stdout + r.stderr
