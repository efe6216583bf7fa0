"""What the pairwise ICP error is made of (issues 5, 6): Monte Carlo over one simulated pair.

    .venv/bin/python bench/icp_error_sources.py [--scene two_rooms] [--pair 5 6] [--draws 8] [--pps 80000]

The pair's true setups are fixed (seed 1 of the scene); the scans are simulated again K times with
people, mixed pixels and flying points as in the campaigns, and registered from the truth with the
scene's preset, in four modes:

* ``clean``: no range / angle noise (one draw) - the error of the method itself;
* ``noise``: new noise each draw, the voxel grid fixed (the scanner frame's) - the mean is the
  systematic error of this pair as the pipeline sees it, the spread its random error;
* ``grid``: the same noise, the voxel grids of both scans shifted at random each draw;
* ``noise+grid``: both.

For each mode: mean and standard deviation of the error (translation mm, rotation mdeg) next to the
textbook sigma ``s0^2 H^-1`` and the ``surface_bias`` model's sigma.  A mean far outside its standard
error with ``noise`` that vanishes with ``grid`` is the voxel-face truncation offset that
core/icp.py:surface_bias_covariance models.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tls_registration.core import icp  # noqa: E402
from tls_registration.core.ingest import ScanIngest  # noqa: E402
from tls_registration.core.transforms import delta, inv, make_T  # noqa: E402
from tls_registration.sim.campaign import make_setups  # noqa: E402
from tls_registration.sim.raycast import RayCaster  # noqa: E402
from tls_registration.sim.scanner import ScannerConfig, simulate_scan  # noqa: E402
from tls_registration.sim.scenes import load_scene  # noqa: E402

PRESET = {"two_rooms": "small_interior", "small_interior": "small_interior", "corridor": "small_interior",
          "courtyard": "urban_outdoor", "large_hall": "large_interior"}


def run(scene_name: str, a: int, b: int, draws: int, pps: int) -> None:
    preset = PRESET[scene_name]
    scene = load_scene(scene_name)
    noisy = ScannerConfig(points_per_scan=pps)
    clean = replace(noisy, range_noise_a_m=0.0, range_noise_b_ppm=0.0, angular_noise_deg=0.0)
    Tw = [s.T_world_scanner for s in make_setups(scene, 1, noisy)]
    T_true = inv(Tw[a]) @ Tw[b]
    v = icp.PRESETS[preset]
    ing = ScanIngest({"voxel_size": v})
    cfg = icp.ICPConfig.preset(preset, covariance_model="surface_bias")
    caster = RayCaster(scene.primitives)
    rng = np.random.default_rng(7)
    print(f"{scene_name} {a}->{b}, preset {preset}, {draws} draws, {pps} points per scan\n")
    print("| mode | mean t (mm) | sd t (mm) | textbook sigma t | surface_bias sigma t | mean r (mdeg) | sd r (mdeg) "
          "| textbook sigma r | surface_bias sigma r |\n|---|---|---|---|---|---|---|---|---|")
    for mode in ("clean", "noise", "grid", "noise+grid"):
        E, St, Sb = [], [], []
        for k in range(1 if mode == "clean" else draws):
            seed = 100 + k if "noise" in mode else 100
            oa = rng.uniform(0, v, 3) if "grid" in mode else np.zeros(3)
            ob = rng.uniform(0, v, 3) if "grid" in mode else np.zeros(3)
            scfg = clean if mode == "clean" else noisy
            sa = simulate_scan(scene, Tw[a], scfg, np.random.default_rng([seed, a, 2]), index=a, caster=caster)
            sb = simulate_scan(scene, Tw[b], scfg, np.random.default_rng([seed + 50, b, 2]), index=b, caster=caster)
            sa.points = sa.points + oa        # a shifted grid = the points shifted, the truth shifted back
            sb.points = sb.points + ob
            A, B = ing.process(sa).reduced, ing.process(sb).reduced
            Ta, Tb = make_T(np.eye(3), oa), make_T(np.eye(3), ob)
            res = icp.register_voxels(B, icp.ReferenceModel.from_voxels(A, sensor_origin=oa, config=cfg),
                                      Ta @ T_true @ inv(Tb), cfg)
            E.append(delta(T_true, inv(Ta) @ res.T @ Tb))
            St.append(np.sqrt(np.diag(res.covariance_textbook)))
            Sb.append(np.sqrt(np.diag(res.covariance)))
        E, St, Sb = np.array(E), np.mean(St, axis=0), np.mean(Sb, axis=0)
        sd = E.std(0, ddof=1) if len(E) > 1 else np.full(6, np.nan)
        f = lambda x: " ".join(f"{y:+.3f}" for y in x)  # noqa: E731
        g = lambda x: " ".join(f"{y:.3f}" for y in x)  # noqa: E731
        print(f"| {mode} | {f(E[:, :3].mean(0) * 1e3)} | {g(sd[:3] * 1e3)} | {g(St[:3] * 1e3)} | {g(Sb[:3] * 1e3)} | "
              f"{f(np.degrees(E[:, 3:].mean(0)) * 1e3)} | {g(np.degrees(sd[3:]) * 1e3)} | {g(np.degrees(St[3:]) * 1e3)} | "
              f"{g(np.degrees(Sb[3:]) * 1e3)} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="two_rooms", choices=sorted(PRESET))
    ap.add_argument("--pair", nargs=2, type=int, default=[5, 6])
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--pps", type=int, default=80_000)
    a = ap.parse_args(argv)
    run(a.scene, a.pair[0], a.pair[1], a.draws, a.pps)


if __name__ == "__main__":
    main()
