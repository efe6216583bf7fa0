"""No confidently wrong pose in a symmetric scene (issue 23): a plain rectangular hall with no
distinguishing feature repeats under a 180-degree turn about its centre, so the global search's twin of
the true pose fits as well as the truth.  Pairs of setups at random positions and headings, scanned with
the simulator (core sim/scanner.py, RIEGL-like noise), registered

- by the global search without a prior (core/global_search.py ``global_then_icp``), with its ambiguity
  ambiguity and symmetry tests and without them (``ambiguity_score_ratio`` out of reach, ``symmetry_test``
  off: the search as before issue 23);
- by the registration stage from an honest prior (0.25 m / 4 deg) and from a confident prior 2 m off
  (26 mm stated: the issue's carry) - the prior's gate.

Each result against the truth: right (< 5 mm / 0.05 deg), rejected, confidently wrong (error > 5 sigma of
its own stated covariance and > 5 mm / 0.05 deg), or wrong but covered by its covariance.

    .venv/bin/python bench/bench_ambiguity.py [--pairs 12]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tls_registration.core import global_search as gs  # noqa: E402
from tls_registration.core import icp  # noqa: E402
from tls_registration.core import transforms as tf  # noqa: E402
from tls_registration.core.registration import RegistrationStage  # noqa: E402
from tls_registration.core.voxels import reduce  # noqa: E402
from tls_registration.sim.raycast import RayCaster  # noqa: E402
from tls_registration.sim.scanner import ScannerConfig, simulate_scan  # noqa: E402
from tls_registration.sim.scenes import Scene, box, ground, wall  # noqa: E402

VOXEL = 0.05


def plain_hall(lx: float = 16.0, ly: float = 9.0, h: float = 4.0, t: float = 0.2) -> Scene:
    """Four walls (and a ceiling) ``t`` thick, a floor: symmetric under a 180-degree turn about its centre."""
    prims = [
        wall((-t, -t / 2), (lx + t, -t / 2), t, 0.0, h, name="s"),
        wall((-t, ly + t / 2), (lx + t, ly + t / 2), t, 0.0, h, name="n"),
        wall((-t / 2, 0.0), (-t / 2, ly), t, 0.0, h, name="w"),
        wall((lx + t / 2, 0.0), (lx + t / 2, ly), t, 0.0, h, name="e"),
        box((lx / 2, ly / 2, h + t / 2), (lx, ly, t), name="ceiling"),
        ground(0.0),
    ]
    return Scene("plain_hall", prims, [])


def classify(res, T_true) -> str:
    if not res.accepted:
        return "rejected"
    d = tf.delta(T_true, res.T)
    dt, dr = float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))
    if dt < 0.005 and dr < 0.05:
        return "right"
    z = float(np.max(np.abs(d) / np.maximum(res.sigmas, 1e-12)))
    return "confidently wrong" if z > 5 else "wrong, covered"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=12)
    ap.add_argument("--seed", type=int, default=23)
    args = ap.parse_args()
    scene = plain_hall()
    caster = RayCaster(scene.primitives)
    cfg_scan = ScannerConfig(points_per_scan=150_000, people_per_scan=0)
    rng = np.random.default_rng(args.seed)
    cfg = icp.ICPConfig(voxel_size=VOXEL)
    kinds = ["right", "rejected", "confidently wrong", "wrong, covered"]
    rows = {
        k: dict.fromkeys(kinds, 0)
        for k in (
            "global search, no prior, ambiguity test",
            "global search, no prior, without the ambiguity and symmetry tests",
            "stage, honest prior (0.25 m / 4 deg)",
            "stage, prior 2 m off stating 26 mm",
        )
    }
    twins = sym = 0
    t0 = time.perf_counter()
    for k in range(args.pairs):
        T = []
        for _ in range(2):
            p = np.r_[rng.uniform(1.5, 14.5), rng.uniform(1.5, 7.5), 1.5]
            T.append(tf.from_xyz_rpy(p, [0.0, 0.0, np.radians(rng.uniform(0, 360))]))
        V = [
            reduce(simulate_scan(scene, Tk, cfg_scan, rng, caster=caster).points, VOXEL, viewpoint=np.zeros(3))
            for Tk in T
        ]
        model = icp.ReferenceModel.from_voxels(V[0], config=cfg)
        T_true = tf.inv(T[0]) @ T[1]
        r_on = gs.global_then_icp(V[1], model, cfg)
        r_off = gs.global_then_icp(
            V[1], model, cfg, gs.GlobalSearchConfig(ambiguity_score_ratio=1e9, symmetry_test=False)
        )
        rows["global search, no prior, ambiguity test"][classify(r_on, T_true)] += 1
        rows["global search, no prior, without the ambiguity and symmetry tests"][classify(r_off, T_true)] += 1
        twins += int(any(r.startswith("ambiguous: yaw hypothesis") for r in r_on.reasons))
        sym += int(any(r.startswith("ambiguous: its twin") for r in r_on.reasons))
        for name, dp, cov in (
            (
                "stage, honest prior (0.25 m / 4 deg)",
                np.r_[rng.normal(0, 0.12, 2), 0.0, 0.0, 0.0, np.radians(rng.normal(0, 2.0))],
                np.diag([0.25**2] * 3 + [np.radians(0.05) ** 2] * 2 + [np.radians(4.0) ** 2]),
            ),
            (
                "stage, prior 2 m off stating 26 mm",
                np.r_[2.0 * np.cos(k), 2.0 * np.sin(k), 0.0, 0.0, 0.0, np.radians(5.0)],
                np.diag([0.026**2] * 3 + [np.radians(0.05) ** 2] * 2 + [np.radians(1.0) ** 2]),
            ),
        ):
            st = RegistrationStage({}, voxel_size=VOXEL)
            st.add_scan(0, V[0])
            st.register(0, T[0], np.eye(6) * 1e-10)
            st.add_scan(1, V[1])
            out = st.register(1, tf.boxplus(T[1], dp), cov)
            acc = out.accepted
            best = acc[0].result if acc else (out.pairs[-1].result if out.pairs else None)
            if best is None:
                rows[name]["rejected"] += 1
                continue
            for p in acc[1:]:  # count the worst accepted pair
                if classify(p.result, T_true) == "confidently wrong":
                    best = p.result
            rows[name][classify(best, T_true)] += 1
        print(f"pair {k + 1}/{args.pairs} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    print(
        f"Plain hall 16 x 9 x 4 m (four walls, floor, ceiling; symmetric under a 180-degree turn), {args.pairs} "
        f"pairs of setups at random positions and headings, 150k points each, {VOXEL} m voxels, seed {args.seed}; "
        "per pair the registration of the second scan to the first against the truth (right: < 5 mm / 0.05 deg; "
        "confidently wrong: error > 5 sigma of its stated covariance and > 5 mm / 0.05 deg).\n"
    )
    print("| registration | " + " | ".join(kinds) + " |")
    print("|---|" + "---|" * len(kinds))
    for name, c in rows.items():
        print(f"| {name} | " + " | ".join(str(c[k]) for k in kinds) + " |")
    print(
        f"\nThe ambiguity test (a second hypothesis accepted by the ICP at a pose the first's covariance does not "
        f"cover) found the twin in {twins} of {args.pairs} pairs, the symmetry test (the result turned about the "
        f"centre of the target's walls fits without a conflict) in {sym}; {time.perf_counter() - t0:.0f} s in all."
    )


if __name__ == "__main__":
    main()
