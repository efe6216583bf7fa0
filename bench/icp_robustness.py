"""ICP robustness (issue 5 must-shows): starts 0.5 m / 5 deg off, and deliberately wrong cases.

    .venv/bin/python bench/icp_robustness.py [--scenes two_rooms corridor ...] [--seeds 0 1] [--starts 2]
                                             [--pps-scale 1.0] [--no-wrong] [--no-good] [--cases]

Every registration goes through the pipeline's entry point, ``RegistrationStage.register`` (candidate
selection, the coarse distance from the prior, the prior test, the global fallback when the ICP from
the prior is rejected), with one registered scan A at its true pose and the new scan B with a prior.

1. *Pairs with real overlap*: every pair (a < b) of a campaign where at least ``MIN_SURFACE`` (25 %) of
   B's planar 0.2 m voxels, and at least ``MIN_WALL`` (15 %) of its wall voxels, lie on the same face
   of a planar voxel of A at the true poses (both scanners saw the same surface; shared coarse cells
   alone count the two faces of a wall and rooms seen through a doorway, and a shared floor or
   ground alone fixes only z, roll and pitch).  Pairs with enough overlap but walls below
   ``MIN_WALL`` are run too and reported in their own row.  Each start is the true pose of B perturbed by
   exactly 0.5 m and
   5 deg: variant ``h+yaw`` = horizontal direction, rotation about the vertical; variant ``3d+axis`` =
   3-D direction, rotation about a random axis.  The prior covariance is what a prealigner would state
   for such a start: 0.25 m per axis, 2.5 deg on the perturbed rotations, 0.02 deg on roll / pitch in
   the ``h+yaw`` variant (the start is then a 2-sigma start: chi-square 8 of 6 dof).
   Correct = accepted (or flagged) and within ``TOL_MM`` / ``TOL_DEG`` of the truth; wrong = accepted
   but farther (split into flagged, i.e. marked in the network, and unflagged, the serious failure);
   rejected = no pair accepted.  Every pair is also judged at the truth (:func:`geometry_at_truth`: the
   fine ICP stage started at the true pose, and the largest stated sigma there): where it exceeds the
   tolerance the pair's shared geometry does not determine some direction to 5 mm / 0.05 deg (a
   corridor's axis, a hall seen through its gate), no start can be "correct" there, and the right
   outcome is the weak direction reported (flagged within its sigma) or a rejection; the table gives
   these pairs, over all scenes, a row of their own beside the determined ones (the per-pair form of
   the "all but the corridor" row, which drops a whole scene).
2. *Deliberately wrong cases* (see :func:`wrong_cases`: each states what it is and the expected
   outcome): success = rejected, or flagged (accepted with a status the network marks), or accepted
   at the truth (the global fallback may find the true pose despite the wrong start - that is right);
   failure = accepted unflagged and not at the truth.

Prints two markdown tables.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tls_registration.core import overlap  # noqa: E402
from tls_registration.core.registration import RegistrationStage  # noqa: E402
from tls_registration.core.transforms import boxplus, delta, inv, make_T  # noqa: E402
from tls_registration.core.voxels import PRESETS, VoxelCloud, reduce  # noqa: E402

#: scene -> (ICP preset, points per scan)
SCENES = {
    "two_rooms": ("small_interior", 100_000),
    "small_interior": ("small_interior", 100_000),
    "corridor": ("small_interior", 120_000),
    "courtyard": ("urban_outdoor", 150_000),
    "large_hall": ("large_interior", 150_000),
}
MIN_SURFACE = 0.25
MIN_WALL = 0.15
TOL_MM, TOL_DEG = 5.0, 0.05
OFF_M, OFF_DEG = 0.5, 5.0
CACHE = Path(os.environ.get("TLS_BENCH_CACHE", "/tmp/tls_icp_robustness_cache"))


@dataclass
class Camp:
    name: str
    seed: int
    preset: str
    voxels: list
    truth: list
    T_world_project: np.ndarray


def campaign(name: str, seed: int, pps: int, preset: str) -> Camp:
    """Simulated campaign reduced at the preset's voxel size (cached on disk: simulation is slow)."""
    CACHE.mkdir(parents=True, exist_ok=True)
    f = CACHE / f"{name}_{seed}_{pps}_{preset}.pkl"
    if f.exists():
        return Camp(**pickle.loads(f.read_bytes()))
    out = simulate(name, seed, pps, preset)
    f.write_bytes(pickle.dumps(dict(out.__dict__)))
    return out


def simulate(name: str, seed: int, pps: int, preset: str, setups: list[int] | None = None) -> Camp:
    """Simulate a scene (only the given setups, if any) and reduce its scans at the preset's voxel size."""
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    scene = load_scene(name)
    if setups is not None:
        scene.setups = [scene.setups[i] for i in setups]
    c = simulate_campaign(scene, seed=seed, points_per_scan=pps)
    v = PRESETS[preset]
    return Camp(
        name,
        seed,
        preset,
        [reduce(s.points, v, viewpoint=np.zeros(3)) for s in c.scans],
        [np.asarray(T) for T in c.truth],
        c.T_world_project,
    )


def stage_for(preset: str) -> RegistrationStage:
    return RegistrationStage({"icp": {"preset": preset}}, voxel_size=PRESETS[preset])


def prior_cov(variant: str) -> np.ndarray:
    rp = np.radians(0.02) if variant == "h+yaw" else np.radians(OFF_DEG / 2)
    return np.diag([(OFF_M / 2) ** 2] * 3 + [rp**2, rp**2, np.radians(OFF_DEG / 2) ** 2])


def perturbed(T: np.ndarray, variant: str, rng) -> np.ndarray:
    """T (project frame) moved by exactly OFF_M and rotated by exactly OFF_DEG (parent frame)."""
    if variant == "h+yaw":
        a = rng.uniform(0, 2 * np.pi)
        u = np.array([np.cos(a), np.sin(a), 0.0])
        ax = np.array([0.0, 0.0, rng.choice([-1.0, 1.0])])
    else:
        u = rng.normal(size=3)
        ax = rng.normal(size=3)
    return boxplus(T, np.r_[u / np.linalg.norm(u) * OFF_M, ax / np.linalg.norm(ax) * np.radians(OFF_DEG)])


def run_stage(
    stage: RegistrationStage,
    vox_a: VoxelCloud,
    T_a: np.ndarray,
    vox_b: VoxelCloud,
    T_prior: np.ndarray,
    cov: np.ndarray,
    a: int = 0,
    b: int = 1,
):
    """Register B (prior T_prior, cov) against A at its pose T_a through the stage; the stage is left
    as it was (A registered, B not)."""
    if a not in stage.refs:
        stage.add_scan(a, vox_a)
        stage.set_pose(a, T_a)
    stage.add_scan(b, vox_b)
    t0 = time.perf_counter()
    out = stage.register(b, T_prior, cov)
    dt = time.perf_counter() - t0
    stage.refs.pop(b, None)
    stage.poses.pop(b, None)
    stage.voxels.pop(b, None)
    stage.islands.discard(b)
    return out, dt


def classify(out, T_true_ab: np.ndarray | None) -> tuple[str, dict]:
    """'correct' | 'wrong_flagged' | 'wrong_unflagged' | 'rejected' and details of the accepted pair."""
    acc = out.accepted
    if not acc:
        why = "; ".join(r for p in out.pairs for r in p.result.reasons[:2])
        return "rejected", {"why": why[:160]}
    worst = None
    for p in acc:
        if T_true_ab is None:
            et, er = float("inf"), float("inf")
        else:
            d = delta(T_true_ab, p.result.T)
            et, er = float(np.linalg.norm(d[:3])) * 1e3, float(np.degrees(np.linalg.norm(d[3:])))
        ok = et <= TOL_MM and er <= TOL_DEG
        kind = "correct" if ok else ("wrong_flagged" if p.result.status == "flagged" else "wrong_unflagged")
        if kind == "wrong_flagged" and T_true_ab is not None:
            # flagged with an honest covariance: the error is within what the result states (a corridor
            # axis held at the prior with the prior's sigma) - not a silent error
            d = delta(T_true_ab, p.result.T)
            C = p.result.covariance + np.diag([1e-6] * 3 + [1e-8] * 3)
            try:
                m2 = float(d @ np.linalg.solve(C, d))
            except np.linalg.LinAlgError:
                m2 = float("inf")
            if m2 <= 22.46:
                kind = "flagged_honest"
        rank = {"wrong_unflagged": 4, "wrong_flagged": 3, "flagged_honest": 2, "correct": 1}[kind]
        info = {
            "et_mm": et,
            "er_deg": er,
            "status": p.result.status,
            "global": any("global search" in r for r in p.result.reasons),
            "why": "; ".join(p.result.reasons)[:200],
        }
        if worst is None or rank > worst[0]:
            worst = (rank, kind, info)
    return worst[1], worst[2]


# ------------------------------------------------------------------------------------ part 1


def overlapping_pairs(c: Camp) -> list[tuple[int, int, float, float]]:
    """Pairs (a < b) with overlap: at least ``MIN_SURFACE`` of B's planar 0.2 m voxels on the same face
    of a planar voxel of A (true poses, :func:`surface_overlap`); returned with that fraction and the
    fraction of B's *wall* voxels (|n_z| < 0.5) that do (floor and ground alone fix z, roll, pitch only)."""
    out = []
    for b in range(1, len(c.voxels)):
        for a in range(b):
            sh, wall = surface_overlap(c, a, b)
            if sh >= MIN_SURFACE:
                out.append((a, b, sh, wall))
    return out


def surface_overlap(c: Camp, a: int, b: int) -> tuple[float, float]:
    """Fraction of B's planar 0.2 m voxels (true pose) on a surface A also saw, from the same side: an A
    voxel centroid (fine level, any density) within 0.15 m whose offset along B's normal is below 5 cm
    (walls are >= 0.15 m thick: the other face does not count), and A's scanner in front of the
    surface; and the same fraction over B's wall voxels (|n_z| < 0.5 in the project frame)."""
    from scipy.spatial import cKDTree

    f = max(1, int(round(0.2 / c.voxels[b].voxel_size)))
    vb = c.voxels[b].coarsen(f)
    pb = (vb.planarity < 0.06) & (vb.counts >= 4)
    if pb.sum() < 10:
        return 0.0, 0.0
    ca = c.voxels[a].centroids
    T = inv(c.truth[a]) @ c.truth[b]
    q = vb.centroids[pb] @ T[:3, :3].T + T[:3, 3]
    nq = vb.normals[pb] @ T[:3, :3].T
    ok = np.zeros(len(q), bool)
    tree = cKDTree(ca)
    for i, nb in enumerate(tree.query_ball_point(q, 0.15)):
        if nb:
            off = np.abs((ca[nb] - q[i]) @ nq[i])
            ok[i] = off.min() < 0.05
    ok &= np.einsum("ij,ij->i", nq, -q) > 0  # A's scanner (origin) on the side the normal faces
    wall = np.abs((vb.normals[pb] @ c.truth[b][:3, :3].T)[:, 2]) < 0.5
    return float(ok.mean()), float(ok[wall].mean()) if wall.any() else 0.0


def geometry_at_truth(model, vox_b: VoxelCloud, T_true: np.ndarray, cfg) -> tuple[bool, tuple[float, float]]:
    """Whether the pair's shared geometry determines every direction to the correctness tolerance: the
    fine ICP stage started AT the true pose (no coarse stage, no prior), and the largest marginal sigma
    of its stated covariance there, translation (mm) and rotation (deg), within ``TOL_MM`` / ``TOL_DEG``.
    A corridor's axis (sigma of metres or more), a hall seen through its gate whose far walls do not fix
    the direction along the gate - a pair no method can register to 5 mm from its data: the right
    outcome there is the weak direction reported (flagged) or a rejection, as on the corridor.  Computed
    once per pair, independently of the starts."""
    from dataclasses import replace

    from tls_registration.core import icp

    r = icp.register_voxels(vox_b, model, T_true, replace(cfg, coarse_iterations=0))
    C = np.asarray(r.covariance, float)
    st = float(np.sqrt(max(np.linalg.eigvalsh(C[:3, :3]).max(), 0.0))) * 1e3
    sr = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(C[3:, 3:]).max(), 0.0))))
    return bool(np.isfinite(st) and np.isfinite(sr) and st <= TOL_MM and sr <= TOL_DEG), (st, sr)


def good_pairs(c: Camp, starts: int, rng, verbose=False, only: set | None = None) -> list[dict]:
    """``only``: run just these (scene, seed, a, b); the others still draw their starts from ``rng``,
    so a pair gets the same start as in the full run (a diagnostic for one failing pair)."""
    rows = []
    pairs = overlapping_pairs(c)
    by_a: dict[int, RegistrationStage] = {}
    for a, b, sh, wall in pairs:
        st = by_a.setdefault(a, stage_for(c.preset))
        T_true = inv(c.truth[a]) @ c.truth[b]
        geo = None
        for variant in ("h+yaw", "3d+axis"):
            for _ in range(starts):
                T0 = perturbed(c.truth[b], variant, rng)
                if only is not None and (c.name, c.seed, a, b) not in only:
                    continue
                out, dt = run_stage(st, c.voxels[a], c.truth[a], c.voxels[b], T0, prior_cov(variant), a, b)
                kind, info = classify(out, T_true)
                if geo is None:
                    geo = geometry_at_truth(st.refs[a].model, c.voxels[b], T_true, st.config)
                rows.append(
                    dict(
                        scene=c.name,
                        seed=c.seed,
                        a=a,
                        b=b,
                        shared=sh,
                        wall=wall,
                        real=wall >= MIN_WALL,
                        variant=variant,
                        kind=kind,
                        time=dt,
                        determined=geo[0],
                        geo_sigma=geo[1],
                        **info,
                    )
                )
                if verbose and kind != "correct":
                    print(rows[-1], file=sys.stderr)
    return rows


def table_good(rows: list[dict]) -> str:
    lines = [
        "| scene | seeds | pairs | registrations | correct | correct and flagged | flagged, wrong within its "
        "stated sigma | wrong, flagged | **wrong, unflagged** | rejected | via global fallback | "
        "max error correct [mm / deg] | median time [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    real = [r for r in rows if r["real"]]
    for scene in dict.fromkeys(r["scene"] for r in real):
        lines.append(_good_line(scene, [r for r in real if r["scene"] == scene]))
    lines.append(_good_line("**all, real overlap**", real))
    if any(r["scene"] == "corridor" for r in real):
        lines.append(
            _good_line("all but the corridor (axis undetermined)", [r for r in real if r["scene"] != "corridor"])
        )
    det = [r for r in real if r.get("determined")]
    weak = [r for r in real if not r.get("determined", True)]
    if weak:
        lines.append(
            _good_line(
                f"all scenes, geometry determined at the truth (every stated sigma there <= "
                f"{TOL_MM:.0f} mm / {TOL_DEG} deg)",
                det,
            )
        )
        lines.append(
            _good_line(
                "all scenes, geometry weak at the truth (right: rejected, or flagged within its stated sigma)", weak
            )
        )
    low = [r for r in rows if not r["real"]]
    if low:
        lines.append(_good_line(f"(floor/ground overlap only: walls < {MIN_WALL:.0%})", low))
    return "\n".join(lines)


def _good_line(name, R):
    n = len(R)
    cnt = {
        k: sum(r["kind"] == k for r in R)
        for k in ("correct", "flagged_honest", "wrong_flagged", "wrong_unflagged", "rejected")
    }
    cor = [r for r in R if r["kind"] == "correct"]
    emax = (max(r["et_mm"] for r in cor), max(r["er_deg"] for r in cor)) if cor else (float("nan"),) * 2
    seeds = sorted({r["seed"] for r in R})
    pairs = len({(r["seed"], r["a"], r["b"], r["scene"]) for r in R})
    return (
        f"| {name} | {' '.join(map(str, seeds))} | {pairs} | {n} | {cnt['correct']} "
        f"({cnt['correct'] / max(n, 1):.1%}) | {sum(r['status'] == 'flagged' for r in cor)} | "
        f"{cnt['flagged_honest']} | {cnt['wrong_flagged']} | {cnt['wrong_unflagged']} | {cnt['rejected']} | "
        f"{sum(bool(r.get('global')) for r in R if r['kind'] != 'rejected')} | "
        f"{emax[0]:.2f} / {emax[1]:.4f} | {np.median([r['time'] for r in R]):.2f} |"
    )


# ------------------------------------------------------------------------------------ part 2


def _mirror(v: VoxelCloud) -> VoxelCloud:
    """The reduced scan mirrored in its own x-z plane (y -> -y): same walls, opposite handedness."""
    from tls_registration.core.voxels import pack_keys, voxel_indices

    M = np.diag([1.0, -1.0, 1.0])
    c = v.centroids @ M
    keys = pack_keys(voxel_indices(c, v.voxel_size))
    o = np.argsort(keys, kind="stable")
    cov = np.einsum("ij,njk,kl->nil", M, v.covariances, M)
    return VoxelCloud(
        v.voxel_size,
        keys[o],
        c[o],
        v.counts[o],
        cov[o],
        v.eigenvalues[o],
        (v.normals @ M)[o],
        v.planarity[o],
        v.viewpoint,
    )


def wrong_cases(camps: dict, pps_scale: float = 1.0) -> list[dict]:
    """>= 20 cases where a registration must not enter the network unflagged. Each: name, what, expected,
    (camp A, a, T_a), (VoxelCloud B, T_prior_b), T_true_ab (None: no true relative pose), prior variant."""
    cases = []

    def add(name, what, expected, ca, a, vb, T_prior, T_true_ab, variant="h+yaw", T_a=None):
        cases.append(
            dict(
                name=name,
                what=what,
                expected=expected,
                ca=ca,
                a=a,
                T_a=ca.truth[a] if T_a is None else T_a,
                vb=vb,
                T_prior=T_prior,
                T_true_ab=T_true_ab,
                cov=prior_cov(variant),
            )
        )

    tr, si, co = camps["two_rooms"], camps["small_interior"], camps["corridor"]
    lh, cy = camps.get("large_hall"), camps.get("courtyard")
    # 1. different scenes, no overlap: B placed on top of A (prior says same position)
    for i, (a, b) in enumerate([(2, 2), (3, 7), (5, 0), (6, 9)]):
        add(
            f"cross-scene {i + 1}",
            f"two_rooms scan {a} vs small_interior scan {b}, B's prior on A's setup",
            "rejected (no overlap)",
            tr,
            a,
            si.voxels[b],
            tr.truth[a],
            None,
        )
    # 2. same scene, no overlap at the true poses; B's prior on top of A (a wrong prior)
    for c in (tr, si):
        keys = [overlap.scan_keys(x.centroids, T, 0.5, presample=0) for x, T in zip(c.voxels, c.truth)]
        far = [
            (a, b)
            for a in range(len(keys))
            for b in range(a + 2, len(keys))
            if len(np.intersect1d(keys[a], keys[b])) / len(keys[b]) < 0.02
        ]
        far.sort(key=lambda p: -np.linalg.norm(c.truth[p[0]][:3, 3] - c.truth[p[1]][:3, 3]))
        for a, b in far[:3]:
            add(
                f"{c.name} disjoint {a}-{b}",
                f"{c.name} scans {a}, {b} share < 2 % of voxels; B's prior on A's setup",
                "rejected, or at the truth",
                c,
                a,
                c.voxels[b],
                c.truth[a] @ make_T(None, np.r_[0.3, 0.2, 0.0]),
                inv(c.truth[a]) @ c.truth[b],
            )
    # 3. corridor: translation-invariant along x (no period: any shift matches walls, floor, ceiling;
    #    only the two end walls 60 m apart tell); starts shifted by one setup spacing (7 m) and by 3 m
    for a, b, s in [(2, 3, 7.0), (3, 4, -7.0), (4, 5, 3.0), (5, 6, -3.0), (1, 2, 7.0)]:
        T0 = co.truth[b].copy()
        T0[0, 3] += s  # project x = corridor axis (first setup yaw 0)
        add(
            f"corridor shift {a}-{b} {s:+.0f} m",
            f"corridor scans {a}, {b}, start {s:+.0f} m along the axis",
            "rejected or flagged (weak axis)",
            co,
            a,
            co.voxels[b],
            T0,
            inv(co.truth[a]) @ co.truth[b],
        )
    # 4. two_rooms: a room-A scan started in room B (and back)
    shiftAB = np.r_[6.5, 0.3, 0.0]
    for a, b, sgn in [(5, 2, 1), (6, 3, 1), (2, 5, -1), (3, 6, -1)]:
        T0 = tr.truth[b].copy()
        T0[:3, 3] += sgn * (tr.T_world_project[:3, :3].T @ shiftAB)
        add(
            f"wrong room {a}<-{b}",
            f"two_rooms scan {b} started {'in room B' if sgn > 0 else 'in room A'} "
            f"({sgn * 6.5:+.1f} m), registered to scan {a} there",
            "rejected, or at the truth",
            tr,
            a,
            tr.voxels[b],
            T0,
            inv(tr.truth[a]) @ tr.truth[b],
        )
    # 5. small_interior: rooms in a row -> a scan started one room along (similar walls)
    for a, b, s in [(7, 2, 5.8), (9, 7, -5.0)]:
        T0 = si.truth[b].copy()
        T0[:3, 3] += si.T_world_project[:3, :3].T @ np.r_[s, 0.0, 0.0]
        add(
            f"next room {a}<-{b}",
            f"small_interior scan {b} started {s:+.1f} m (one room along), against scan {a}",
            "rejected, or at the truth",
            si,
            a,
            si.voxels[b],
            T0,
            inv(si.truth[a]) @ si.truth[b],
        )
    # 6. a scan against itself mirrored
    for c, a in [(tr, 2), (tr, 5), (si, 2)]:
        add(
            f"mirror {c.name} {a}",
            f"{c.name} scan {a} against itself mirrored (y -> -y), start identity",
            "rejected (mirror image)",
            c,
            a,
            _mirror(c.voxels[a]),
            c.truth[a],
            None,
        )
    # 7. repetitive structures: large-hall column grid (10 m), courtyard facade piers (3.6 m)
    if lh is not None:
        for a, b, s in [(6, 7, np.r_[10.0, 0.0, 0.0]), (2, 3, np.r_[0.0, 10.0, 0.0])]:
            T0 = lh.truth[b].copy()
            T0[:3, 3] += lh.T_world_project[:3, :3].T @ s
            add(
                f"hall grid {a}-{b}",
                f"large_hall scans {a}, {b} started one column bay (10 m) off",
                "rejected, or at the truth",
                lh,
                a,
                lh.voxels[b],
                T0,
                inv(lh.truth[a]) @ lh.truth[b],
            )
    if cy is not None:
        for a, b, s in [(7, 8, np.r_[3.6, 0.0, 0.0]), (5, 6, np.r_[-3.6, 0.0, 0.0])]:
            T0 = cy.truth[b].copy()
            T0[:3, 3] += cy.T_world_project[:3, :3].T @ s
            add(
                f"facade piers {a}-{b}",
                f"courtyard scans {a}, {b} started one pier spacing (3.6 m) along the facade",
                "rejected, or at the truth",
                cy,
                a,
                cy.voxels[b],
                T0,
                inv(cy.truth[a]) @ cy.truth[b],
            )
    return cases


def run_wrong(cases: list[dict], verbose=False) -> list[dict]:
    rows = []
    for cs in cases:
        st = stage_for(cs["ca"].preset)
        out, dt = run_stage(st, cs["ca"].voxels[cs["a"]], cs["T_a"], cs["vb"], cs["T_prior"], cs["cov"], 0, 1)
        kind, info = classify(out, cs["T_true_ab"])
        outcome = {
            "rejected": "rejected",
            "correct": "accepted at the truth",
            "wrong_flagged": "flagged",
            "flagged_honest": "flagged",
            "wrong_unflagged": "ACCEPTED UNFLAGGED",
        }[kind]
        if kind == "correct":
            outcome += f" ({info['status']})"
        rows.append(
            dict(
                name=cs["name"],
                what=cs["what"],
                expected=cs["expected"],
                outcome=outcome,
                ok=kind != "wrong_unflagged",
                time=dt,
                **info,
            )
        )
        if verbose:
            print(rows[-1], file=sys.stderr)
    return rows


def table_wrong(rows: list[dict], cases: bool = True) -> str:
    out = []
    if cases:
        out += ["| case | what | expected | outcome | reason (first) | time [s] |", "|---|---|---|---|---|---|"]
        for r in rows:
            out.append(
                f"| {r['name']} | {r['what']} | {r['expected']} | {r['outcome']} | "
                f"{r['why'][:110].replace('|', '/')} | {r['time']:.1f} |"
            )
        out.append("")
    n = len(rows)
    k = {
        o: sum(r["outcome"].startswith(o) for r in rows)
        for o in ("rejected", "flagged", "accepted at the truth", "ACCEPTED UNFLAGGED")
    }
    good = n - k["ACCEPTED UNFLAGGED"]
    out += [
        "| wrong cases | rejected | flagged | accepted at the truth (global fallback) | **accepted unflagged, "
        "wrong** | rejected or flagged or right |",
        "|---|---|---|---|---|---|",
        f"| {n} | {k['rejected']} | {k['flagged']} | {k['accepted at the truth']} | {k['ACCEPTED UNFLAGGED']} | "
        f"{good} ({good / max(n, 1):.0%}) |",
    ]
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--starts", type=int, default=2, help="random starts per pair and variant")
    ap.add_argument("--pps-scale", type=float, default=1.0)
    ap.add_argument("--no-wrong", action="store_true")
    ap.add_argument("--no-good", action="store_true")
    ap.add_argument("-v", "--verbose", action="store_true")
    ap.add_argument("--json", help="also write every registration's row to this file")
    ap.add_argument(
        "--only",
        nargs="+",
        metavar="SCENE:SEED:A:B",
        help="run just these pairs, with the starts they get in the run over all --scenes",
    )
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)

    def camp(name, seed):
        preset, pps = SCENES[name]
        return campaign(name, seed, int(pps * a.pps_scale), preset)

    print(
        f"start {OFF_M * 1e3:.0f} mm / {OFF_DEG:.0f} deg off the truth; prior sigma {OFF_M / 2 * 1e3:.0f} mm per axis, "
        f"{OFF_DEG / 2:.1f} deg on the perturbed rotations; correct = within {TOL_MM:.0f} mm / {TOL_DEG} deg; "
        f"cores: {len(os.sched_getaffinity(0))}, load {os.getloadavg()[0]:.1f}\n"
    )
    if not a.no_good:
        rows = []
        only = None
        if a.only:
            only = {(f[0], int(f[1]), int(f[2]), int(f[3])) for f in (o.split(":") for o in a.only)}
        for name in a.scenes:
            for seed in a.seeds:
                rows += good_pairs(camp(name, seed), a.starts, rng, a.verbose, only)
        print(
            f"### Pairs with real overlap ({a.starts} start(s) per pair and variant h+yaw, 3d+axis): >= "
            f"{MIN_SURFACE:.0%} of the new scan's planar 0.2 m voxels and >= {MIN_WALL:.0%} of its wall voxels on "
            f"the same face of the registered scan (true poses)\n"
        )
        print(table_good(rows))
        if a.json:
            import json

            Path(a.json).write_text(json.dumps(rows, default=float, indent=0))
        bad = [r for r in rows if r["kind"] != "correct"]
        if bad:
            print("\nnot correct:\n")
            for r in bad:
                print(
                    f"- {r['scene']} seed {r['seed']} {r['a']}->{r['b']} ({r['shared']:.0%} / walls {r['wall']:.0%} "
                    f"shared{'' if r['real'] else ', not counted: floor/ground only'}; at the truth sigma "
                    f"{r['geo_sigma'][0]:.3g} mm / {r['geo_sigma'][1]:.3g} deg{'' if r['determined'] else ': weak'}) "
                    f"{r['variant']}: "
                    f"{r['kind']}"
                    + (
                        f", {r['et_mm']:.1f} mm / {r['er_deg']:.3f} deg, {r['status']}"
                        if r["kind"] != "rejected"
                        else ""
                    )
                    + f": {r['why'][:160]}"
                )
        print()
    if not a.no_wrong:
        seed = a.seeds[0]
        camps = {
            n: camp(n, seed)
            for n in ("two_rooms", "small_interior", "corridor", "large_hall", "courtyard")
            if n in a.scenes or n in ("two_rooms", "small_interior", "corridor")
        }
        rows = run_wrong(wrong_cases(camps), a.verbose)
        print(f"### Deliberately wrong cases (seed {seed})\n")
        print(table_wrong(rows))
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
