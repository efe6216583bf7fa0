"""What the pairwise ICP error is made of (issues 5, 6): Monte Carlo over one simulated pair.

    .venv/bin/python bench/icp_error_sources.py [--scene two_rooms] [--pair 5 6] [--draws 8] [--pps 80000] \
        [--modes noise grid] [--no-people] [--no-mixed] [--variants]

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
core/icp/covariance.py:surface_bias_covariance models.  ``--no-people`` / ``--no-mixed`` take the moving objects /
the mixed pixels and flying points out of the scans, ``--variants`` also prints the mean sigmas of the
covariance study variants (bench/_covariance_study.py).

Measured on two_rooms 0->1 (8 draws): with people, mixed pixels and a fixed grid the spread along y is
0.17 mm against 0.08 textbook / 0.10 surface_bias; without both it is 0.08 (the textbook's random part
is right); with the grid shifted (no people, no mixed pixels) 0.24 mm, 3 x the surface_bias sigma,
while z, roll and pitch spread 0.013 mm / 0.2-0.3 mdeg against surface_bias 0.07 mm / 1.7 mdeg: the
model puts its offset on the levelled floor (measured there: -0.01 to -0.06 mm over 4 grid shifts)
and too little on the few y-facing surfaces.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _covariance_study import covariance_variants  # noqa: E402  (bench/, the script's directory)

from tls_registration.core import icp  # noqa: E402
from tls_registration.core.ingest import ScanIngest  # noqa: E402
from tls_registration.core.transforms import delta, inv, make_T  # noqa: E402
from tls_registration.core.voxels import PRESETS  # noqa: E402
from tls_registration.sim.campaign import make_setups  # noqa: E402
from tls_registration.sim.raycast import RayCaster  # noqa: E402
from tls_registration.sim.scanner import ScannerConfig, simulate_scan  # noqa: E402
from tls_registration.sim.scenes import load_scene  # noqa: E402

PRESET = {
    "two_rooms": "small_interior",
    "small_interior": "small_interior",
    "corridor": "small_interior",
    "courtyard": "urban_outdoor",
    "large_hall": "large_interior",
}


def run(
    scene_name: str,
    a: int,
    b: int,
    draws: int,
    pps: int,
    modes=("clean", "noise", "grid", "noise+grid"),
    people: bool = True,
    mixed: bool = True,
    variants: bool = False,
) -> None:
    preset = PRESET[scene_name]
    scene = load_scene(scene_name)
    noisy = ScannerConfig(points_per_scan=pps)
    if not people:
        noisy = replace(noisy, people_per_scan=0)
    if not mixed:
        noisy = replace(noisy, mixed_pixel_prob=0.0, flying_point_rate=0.0)
    clean = replace(noisy, range_noise_a_m=0.0, range_noise_b_ppm=0.0, angular_noise_deg=0.0)
    Tw = [s.T_world_scanner for s in make_setups(scene, 1, noisy)]
    T_true = inv(Tw[a]) @ Tw[b]
    v = PRESETS[preset]
    ing = ScanIngest({"voxel_size": v})
    cfg = icp.ICPConfig.preset(preset, covariance_model="surface_bias")
    caster = RayCaster(scene.primitives)
    rng = np.random.default_rng(7)
    print(
        f"{scene_name} {a}->{b}, preset {preset}, {draws} draws, {pps} points per scan, people "
        f"{'yes' if people else 'no'}, mixed pixels and flying points {'yes' if mixed else 'no'}\n"
    )
    print(
        "| mode | mean t (mm) | sd t (mm) | textbook sigma t | surface_bias sigma t | mean r (mdeg) | sd r (mdeg) "
        "| textbook sigma r | surface_bias sigma r |\n|---|---|---|---|---|---|---|---|---|"
    )
    for mode in modes:
        E, St, Sb, Sv = [], [], [], {}
        for k in range(1 if mode == "clean" else draws):
            seed = 100 + k if "noise" in mode else 100
            oa = rng.uniform(0, v, 3) if "grid" in mode else np.zeros(3)
            ob = rng.uniform(0, v, 3) if "grid" in mode else np.zeros(3)
            scfg = clean if mode == "clean" else noisy
            sa = simulate_scan(scene, Tw[a], scfg, np.random.default_rng([seed, a, 2]), index=a, caster=caster)
            sb = simulate_scan(scene, Tw[b], scfg, np.random.default_rng([seed + 50, b, 2]), index=b, caster=caster)
            sa.points = sa.points + oa  # a shifted grid = the points shifted, the truth shifted back
            sb.points = sb.points + ob
            A, B = ing.process(sa).reduced, ing.process(sb).reduced
            Ta, Tb = make_T(np.eye(3), oa), make_T(np.eye(3), ob)
            model = icp.ReferenceModel.from_voxels(A, sensor_origin=oa, config=cfg)
            res = icp.register_voxels(B, model, Ta @ T_true @ inv(Tb), cfg)
            E.append(delta(T_true, inv(Ta) @ res.T @ Tb))
            St.append(np.sqrt(np.diag(res.covariance_textbook)))
            Sb.append(np.sqrt(np.diag(res.covariance)))
            for kk, V in (covariance_variants(B, model, res, cfg) if variants else {}).items():
                Sv.setdefault(kk, []).append(np.sqrt(np.maximum(np.diag(V), 0)))
        E, St, Sb = np.array(E), np.mean(St, axis=0), np.mean(Sb, axis=0)
        sd = E.std(0, ddof=1) if len(E) > 1 else np.full(6, np.nan)
        f = lambda x: " ".join(f"{y:+.3f}" for y in x)  # noqa: E731
        g = lambda x: " ".join(f"{y:.3f}" for y in x)  # noqa: E731
        print(
            f"| {mode} | {f(E[:, :3].mean(0) * 1e3)} | {g(sd[:3] * 1e3)} | {g(St[:3] * 1e3)} | {g(Sb[:3] * 1e3)} | "
            f"{f(np.degrees(E[:, 3:].mean(0)) * 1e3)} | {g(np.degrees(sd[3:]) * 1e3)} | "
            f"{g(np.degrees(St[3:]) * 1e3)} | "
            f"{g(np.degrees(Sb[3:]) * 1e3)} |",
            flush=True,
        )
        if variants:
            for kk, V in Sv.items():
                V = np.mean(V, axis=0)
                print(f"|   sigma {kk} | | | {g(V[:3] * 1e3)} | | | | {g(np.degrees(V[3:]) * 1e3)} | |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="two_rooms", choices=sorted(PRESET))
    ap.add_argument("--pair", nargs=2, type=int, default=[5, 6])
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--pps", type=int, default=80_000)
    ap.add_argument("--modes", nargs="*", default=["clean", "noise", "grid", "noise+grid"])
    ap.add_argument("--no-people", action="store_true", help="no moving objects in the scans")
    ap.add_argument("--no-mixed", action="store_true", help="no mixed pixels, no flying points")
    ap.add_argument("--variants", action="store_true", help="also the sigmas of the covariance study variants")
    a = ap.parse_args(argv)
    run(a.scene, a.pair[0], a.pair[1], a.draws, a.pps, a.modes, not a.no_people, not a.no_mixed, a.variants)


if __name__ == "__main__":
    main()
