"""Control points: the CSV, matching scanned targets, the check-point table (guide Fig. 31), and a real
run of the offline command on the targets scene against the simulator's surveyed control points."""

import json

import numpy as np
import pytest

from tls_registration.core.control_points import ControlPoint, ControlPointCheck, ControlPointConfig, ControlPointError
from tls_registration.core.targets import KIND_SPHERE, Target
from tls_registration.core.transforms import from_xyz_rpy, inv
from tls_registration.io.control_points import load_control_points


@pytest.mark.parametrize(
    "text,match",
    [
        ("", "empty file"),
        ("name,x,y,z,sigma\n", "header only"),
        ("name;x;y;z\nA;1;2;3\n", "header must be"),
        ("name,x,y,z,sigma\nA,1,2,3,0.002\nB,1,2\n", r":3: 3 fields, expected 5"),
        ("name,x,y,z,sigma\nA,1,2,3,0.002\nB,1,2,three,0.002\n", r":3: not a number"),
        ("name,x,y,z,sigma\nA,1,2,nan,0.002\n", r":2: non-finite"),
        ("name,x,y,z,sigma\nA,1,2,3,-0.002\n", r":2: sigma must be positive"),
        ("name,x,y,z\nA,1,2,3\n# survey 2\nA,4,5,6\n", r":4: control point 'A' appears twice"),
        ("name,x,y,z\n,1,2,3\n", r":2: empty name"),
    ],
)
def test_corrupted_csv_gives_a_clear_error(tmp_path, text, match):
    f = tmp_path / "cp.csv"
    f.write_text(text)
    with pytest.raises(ControlPointError, match=match) as e:
        load_control_points(f)
    assert str(f) in str(e.value)


def test_csv_and_cli_errors(tmp_path, capsys):
    from tls_registration.cli import main

    f = tmp_path / "cp.csv"
    f.write_text("# total station, site grid\nname,x,y,z\nA,1,2,3\n B , 4 , 5 , 6 \n")
    cps = load_control_points(f, default_sigma=0.003)
    assert [c.name for c in cps] == ["A", "B"] and cps[1].sigma == 0.003 and np.allclose(cps[1].X, [4, 5, 6])
    with pytest.raises(ControlPointError, match="cannot read"):
        load_control_points(tmp_path / "missing.csv")
    with pytest.raises(ControlPointError, match="role"):
        ControlPointConfig.from_dict({"file": str(f), "role": "datum"})
    # the offline command stops before reading the bag, with the file and line in the message
    f.write_text("name,x,y,z,sigma\nT1,1,2,x,0.002\n")
    rc = main(
        ["process", str(tmp_path / "none.mcap"), "--out", str(tmp_path / "o"), "--quiet", "--control-points", str(f)]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "cp.csv:2: not a number" in err


def _synthetic(rng, T_control_project, n_scans=4, noise=0.001):
    """Scans on a line, 8 control points around them; targets = control points seen from each scan."""
    Xc = np.array(
        [[0, 0, 1.0], [8, 0, 1.5], [8, 6, 2.0], [0, 6, 1.2], [4, 3, 2.5], [2, 5, 0.5], [6, 1, 1.8], [5, 5.5, 1.1]]
    )
    T_project_control = inv(T_control_project)
    Xp = Xc @ T_project_control[:3, :3].T + T_project_control[:3, 3]
    poses = {k: from_xyz_rpy([1 + 2 * k, 3, 1.5], [0.001 * k, -0.002, 0.7 * k]) for k in range(n_scans)}
    targets = {}
    for k, T in poses.items():
        Ts = inv(T)
        seen = [i for i in range(len(Xc)) if (i + k) % 3 != 0]
        targets[k] = [
            Target(
                Ts[:3, :3] @ Xp[i] + Ts[:3, 3] + rng.normal(0, noise, 3),
                noise**2 * np.eye(3),
                KIND_SPHERE,
                50,
                0.0725,
                noise,
            )
            for i in seen
        ]
    return Xc, poses, targets


@pytest.mark.parametrize("T_cp", [np.eye(4), from_xyz_rpy([1234.5, -567.8, 91.0], [0.002, -0.001, 2.1])])
def test_check_points_after_a_rigid_fit(T_cp):
    """Control frame = project frame or a site grid far away and turned by 120 deg: the targets are matched
    (by triangles of equal sides when no transform is known), the rigid fit has redundancy 3 n - 6, the
    residuals are the simulated noise; a tie target outside the gate and an unseen control point are listed."""
    rng = np.random.default_rng(11)
    Xc, poses, targets = _synthetic(rng, T_cp)
    cps = [ControlPoint(f"P{i}", x, 0.001) for i, x in enumerate(Xc)] + [
        ControlPoint("FAR", np.array([50.0, 50, 0]), 0.001)
    ]
    chk = ControlPointCheck(cps, ControlPointConfig(match_gate_m=0.05))
    targets[1].append(Target(np.array([0.5, 0.5, 0.3]), 1e-6 * np.eye(3), KIND_SPHERE, 30, 0.0725, 0.001))
    for k, t in targets.items():
        chk.set_targets(k, t)
    out = chk.evaluate(poses)
    assert out["ok"], out.get("reason")
    n = sum(len(t) for t in targets.values()) - 1
    assert out["table"]["n"] == n and out["fit"]["redundancy"] == 3 * n - 6 and out["fit"]["n_distinct"] == 8
    T_fit = np.array(out["fit"]["T_control_project"])
    Xp = Xc @ inv(T_cp)[:3, :3].T + inv(T_cp)[:3, 3]  # the fitted transform maps the site like T_cp
    assert np.abs(Xp @ T_fit[:3, :3].T + T_fit[:3, 3] - Xc).max() < 0.002
    assert out["not_seen"] == ["FAR"] and len(out["unmatched_targets"]) == 1
    std = out["table"]["rows"]["std"]
    assert all(0.0004 < std[c] < 0.002 for c in ("dX", "dY", "dZ"))
    assert out["table"]["rows"]["maximum"]["dist"] < 0.006
    # a scan with a wrong pose (0.3 m off): its targets fall outside the gate and do not spoil the fit
    poses[2] = from_xyz_rpy([5.3, 3, 1.5], [0.002, -0.002, 1.4])
    out2 = chk.evaluate(poses)
    assert out2["ok"] and out2["table"]["rows"]["maximum"]["dist"] < 0.006
    assert len(out2["unmatched_targets"]) == 1 + len(targets[2])
    # too few points: a clear reason, no table
    chk3 = ControlPointCheck(cps[:2], ControlPointConfig())
    chk3.set_targets(0, targets[0])
    out3 = chk3.evaluate(poses)
    assert not out3["ok"] and "needs >= 3" in out3["reason"] and out3["table"]["n"] == 0


def test_process_targets_scene_with_control_points(tmp_path):
    """The offline command on two setups of the targets scene with the simulator's control-point CSV
    (total station sigma 1.5 mm, in the true project frame): the residual table of the sphere targets
    is at the level of the simulated noise, the whole table is consistent with the stated sigmas, and
    the report and registrations.json carry it."""
    from tls_registration.app.offline import process_bag
    from tls_registration.core.quality import format_control_point_table
    from tls_registration.sim.bag import write_campaign_bag
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    scene = load_scene("targets")
    scene.setups = scene.setups[:2]
    camp = simulate_campaign(scene, seed=3, points_per_scan=200_000)
    write_campaign_bag(camp, tmp_path / "t.mcap")
    camp.write_control_points_csv(tmp_path / "t.csv")
    s = process_bag(tmp_path / "t.mcap", tmp_path / "out", progress=False, control_points_file=tmp_path / "t.csv")
    assert s["registered"] == 2
    cp = json.loads((tmp_path / "out" / "registrations.json").read_text())["control_points"]
    print(format_control_point_table(cp["table"]), cp["fit"]["redundancy"], cp["fit"]["rms_m"])
    assert cp["ok"] and cp["table"]["n"] >= 14 and cp["fit"]["n_distinct"] >= 10
    assert cp["fit"]["redundancy"] == 3 * cp["table"]["n"] - 6
    sph = [r for r in cp["rows"] if r["kind"] == "sphere"]
    assert len(sph) >= 8 and max(r["dist"] for r in sph) < 0.008 and np.median([r["dist"] for r in sph]) < 0.004
    z = np.array([r["dist"] / r["sigma_dist"] for r in cp["rows"]])
    assert np.median(z) < 1.5 and z.max() < 4.0  # residuals consistent with the stated sigmas
    assert max(abs(v) for v in cp["fit"]["translation_m"]) < 0.01  # CSV in the (true) project frame
    assert not cp["unmatched_targets"]
    html = (tmp_path / "out" / "report.html").read_text()
    assert "Fig. 31" in html and "Standard deviation" in html and "redundancy" in html
    assert s["control_points"]["n"] == cp["table"]["n"]
