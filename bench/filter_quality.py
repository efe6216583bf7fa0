"""Precision / recall of the ingest filters on simulated scans with known mixed pixels, flying points
and moving objects.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/filter_quality.py [--source sim|synthetic]
        [--scene two_rooms --seed 0] [--suite [--neighbours 4]]

Labels (per point, ``attributes['label']`` uint8): 0 surface, 1 mixed pixel, 2 flying point,
3 moving object, 4 blended echo lying on a surface of its footprint (simulator only: a blend whose
noise-free point is within 3 sigma of range noise of a surface that one of 4 x 4 sub-rays of its
pixel hits; not an error point, so removing it counts against precision like a surface point).

Moving objects with free-space evidence (``--source sim``): a moving-object point counts as
detectable when the ray from one of the neighbour scans given to the filter, cast in the TRUE
geometry of that scan (static scene + that scan's people) at the TRUE poses, towards the point
(inside that scanner's elevation window and maximum range) passes it by more than the noise
margin (3 x the sum of both scans' 1-sigma range noise) before it hits anything, or hits nothing at
all (a beam without return).  Independent of the filter's own free-space model.  The issue defines a
moving object by exactly this evidence, so the 90 % is judged on the detectable points; the recall
over all labelled moving points is printed beside it.  Filter -> class: ``deviation`` + ``mixed_pixels`` -> 1,
``flying_points`` -> 2,
``moving_objects`` -> 3.  Precision of a filter = labelled points among the points it removed;
recall = points of its class it removed / points of its class that reached it... no: of all points
of its class in the scan (an earlier filter taking them counts as a miss for this one, reported
separately in the "removed by any filter" column).

``--suite`` runs the fixed list ``SUITE`` of simulated (scene, seed) campaigns, one table each, then
a summary row per chain and filter: the minimum precision and recall over the runs where the filter
is judged (as in the single-run verdict), over all of them and over those held out from the choice
of that filter's parameters (``CHOSEN_ON``), with a verdict for each.

``--source sim`` uses the team's simulator (``tls_registration.sim.campaign.simulate_campaign``);
``--source synthetic`` (and the fallback when the simulator is not importable) uses the box-room
ray caster below, which the unit tests share.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from tls_registration.core import transforms as tf  # noqa: E402
from tls_registration.core.filters import FILTER_NAMES, FilterConfig, filter_masks  # noqa: E402
from tls_registration.core.scan import Scan  # noqa: E402

SURFACE, MIXED, FLYING, MOVING, BLEND = 0, 1, 2, 3, 4

# ----------------------------------------------------------------------------- synthetic box room

ROOM = (np.array([0.0, 0.0, 0.0]), np.array([20.0, 12.0, 4.0]))
PILLARS = [
    (np.array([6.0, 4.0, 0.0]), np.array([7.0, 5.0, 4.0])),
    (np.array([14.0, 2.0, 0.0]), np.array([15.5, 2.6, 2.5])),
    (np.array([3.0, 8.5, 0.0]), np.array([4.5, 9.5, 1.0])),
]


def _hit_box_inside(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    return t.min(axis=1)


def _hit_box_outside(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    tn = np.nanmax(np.minimum(t1, t2), axis=1)
    tf_ = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tn <= tf_) & (tn > 1e-6)
    return np.where(hit, tn, np.inf)


def _hit_cylinder(o, d, c, radius, height):
    ox, oy = o[0] - c[0], o[1] - c[1]
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (ox * d[:, 0] + oy * d[:, 1])
    cc = ox * ox + oy * oy - radius * radius
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    z = o[2] + t * d[:, 2]
    ok = (disc > 0) & (t > 1e-6) & (z >= c[2]) & (z <= c[2] + height)
    return np.where(ok, t, np.inf)


def raycast(origin_world, yaw, people, step_deg=0.3, el_min=-60.0, el_max=80.0):
    """Range image (rows, cols), person mask, directions and object ids from a levelled scanner."""
    az = np.radians(np.arange(0.0, 360.0, step_deg))
    el = np.radians(np.arange(el_min, el_max, step_deg))
    E, A = np.meshgrid(el, az, indexing="ij")
    d_s = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    Rz = tf.from_xyz_rpy([0, 0, 0], [0, 0, yaw])[:3, :3]
    d_w = d_s @ Rz.T
    t = _hit_box_inside(origin_world, d_w, *ROOM)
    obj = np.zeros(t.shape, dtype=np.int64)
    for k, (lo, hi) in enumerate(PILLARS):
        tk = _hit_box_outside(origin_world, d_w, lo, hi)
        obj[tk < t] = k + 1
        t = np.minimum(t, tk)
    hit_person = np.zeros(t.shape, dtype=bool)
    for k, c in enumerate(people):
        tp = _hit_cylinder(origin_world, d_w, np.asarray(c, float), 0.25, 1.75)
        hit_person |= tp < t
        obj[tp < t] = 100 + k
        t = np.minimum(t, tp)
    return (t.reshape(E.shape), hit_person.reshape(E.shape), d_s.reshape(E.shape + (3,)), obj.reshape(E.shape))


def synthetic_scan(
    index,
    origin_world,
    yaw,
    people,
    rng,
    step_deg=0.3,
    noise_m=0.003,
    mixed_prob=0.6,
    flying_frac=0.003,
    with_deviation=False,
):
    """A labelled organised Scan and its true pose T_world_scan."""
    Rimg, person, D, obj = raycast(np.asarray(origin_world, float), yaw, people, step_deg)
    rows, cols = Rimg.shape
    label = np.where(person, MOVING, SURFACE).astype(np.uint8)
    r = Rimg + rng.normal(0.0, noise_m, Rimg.shape)
    # mixed pixels at depth edges (an occlusion: neighbours on different objects with a range jump):
    # a pixel of the pair takes a range between its own surface and the neighbour's
    for axis in (0, 1):
        nb = np.roll(Rimg, -1, axis=axis)
        jump = (np.abs(nb - Rimg) > 0.3) & (np.roll(obj, -1, axis=axis) != obj)
        if axis == 0:
            jump[-1, :] = False
        else:
            jump[:, -1] = False
        cand = np.argwhere(jump & (rng.random(Rimg.shape) < mixed_prob))
        for i, j in cand:
            i2, j2 = (i + 1, j) if axis == 0 else (i, (j + 1) % cols)
            # mix the pixel of the pair that is still clean
            pi, pj, qi, qj = (i, j, i2, j2) if rng.random() < 0.5 else (i2, j2, i, j)
            if label[pi, pj] != SURFACE or label[qi, qj] == MIXED:
                continue
            w = rng.uniform(0.15, 0.85)
            r[pi, pj] = w * Rimg[pi, pj] + (1 - w) * Rimg[qi, qj]
            label[pi, pj] = MIXED
    fly = (rng.random(Rimg.shape) < flying_frac) & (label == SURFACE) & (Rimg > 2.0)
    r[fly] = Rimg[fly] * rng.uniform(0.3, 0.85, fly.sum())
    label[fly] = FLYING
    ring, column = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    pts = (D * r[..., None]).reshape(-1, 3)
    refl = rng.uniform(-12.0, -3.0, rows * cols).astype(np.float32)
    # a black wall (x = 20) stays above the careful -25 dB floor; retro targets above 0 dB
    pw = tf.apply(tf.from_xyz_rpy(origin_world, [0, 0, yaw]), pts)
    refl[pw[:, 0] > 19.9] = rng.uniform(-22.0, -18.0, int((pw[:, 0] > 19.9).sum()))
    refl[(pw[:, 1] < 0.1) & (np.abs(pw[:, 0] - 10) < 0.3) & (np.abs(pw[:, 2] - 2) < 0.3)] = 3.0
    attrs = {
        "reflectance": refl,
        "ring": ring.reshape(-1).astype(np.uint16),
        "column": column.reshape(-1).astype(np.uint16),
        "label": label.reshape(-1),
    }
    if with_deviation:
        dev = rng.uniform(0, 4, rows * cols).astype(np.float32)
        m = label.reshape(-1) == MIXED
        dev[m] = rng.uniform(15, 40, int(m.sum()))
        attrs["deviation"] = dev
    scan = Scan(index=index, stamp_ns=index * 10**9, points=pts, attributes=attrs, grid_shape=(rows, cols))
    return scan, tf.from_xyz_rpy(origin_world, [0, 0, yaw])


def synthetic_campaign(seed=0, step_deg=0.3):
    """Two overlapping scans of the box room; a different walking person in each."""
    rng = np.random.default_rng(seed)
    a, Ta = synthetic_scan(0, [4.0, 3.0, 1.5], 0.0, people=[[10.0, 3.5, 0.0]], rng=rng, step_deg=step_deg)
    b, Tb = synthetic_scan(1, [15.0, 9.0, 1.5], 0.7, people=[[9.0, 9.0, 0.0]], rng=rng, step_deg=step_deg)
    return [a, b], [Ta, Tb]


# ------------------------------------------------------------------------------------- evaluation

CLASSES = {
    "deviation": (MIXED, FLYING),
    "mixed_pixels": (MIXED,),
    "flying_points": (FLYING,),
    "moving_objects": (MOVING,),
}
CLASS_NAMES = {
    "deviation": "mixed pixel + flying point",
    "mixed_pixels": "mixed pixel",
    "flying_points": "flying point",
    "moving_objects": "moving object",
}


def evaluate(scans, truth, config=None, strip=(), neighbours=None, evidence=None):
    """Accumulated counts over all scans.

    Returns {filter: [tp, removed, class points reaching the filter]} and
    {label: [removed by any filter, total]}.  ``strip``: attributes to drop first (a scanner
    without them).  Every other registered scan is a neighbour for the moving-object filter, with
    the true relative pose (``neighbours``: only that many, the nearest by true position).
    ``evidence(i, others)``: mask over scan i's points, the moving points with free-space evidence in
    the scans ``others`` (see the module docstring); the counts go to ``acc['moving_detectable']``
    = [removed by the moving-object filter, reaching it]."""
    cfg = config or FilterConfig()
    acc = {name: [0, 0, 0] for name in FILTER_NAMES}
    # per filter: removed points that are error points of any class (a mixed pixel an earlier filter
    # missed and this one took is no good data lost, though not of this filter's class)
    acc["error_removed"] = {name: 0 for name in FILTER_NAMES}
    any_removed = {c: [0, 0] for c in (MIXED, FLYING, MOVING)}
    if evidence is not None:
        acc["moving_detectable"] = [0, 0, 0]
    for i, s in enumerate(scans):
        if strip:
            s = Scan(
                index=s.index,
                stamp_ns=s.stamp_ns,
                points=s.points,
                frame_id=s.frame_id,
                attributes={k: v for k, v in s.attributes.items() if k not in strip},
                grid_shape=s.grid_shape,
            )
        label = np.asarray(s.attributes["label"])
        others = [j for j in range(len(scans)) if j != i]
        if neighbours is not None:
            others = sorted(others, key=lambda j: float(np.linalg.norm(truth[j][:3, 3] - truth[i][:3, 3])))
            others = sorted(others[:neighbours])
        nbs = [(tf.inv(truth[i]) @ truth[j], scans[j].points) for j in others]
        masks, _ = filter_masks(s, cfg, nbs)
        alive = np.ones(len(label), dtype=bool)
        det = evidence(i, others) if evidence is not None else None
        for name in FILTER_NAMES:
            m = masks[name]
            a = acc[name]
            if det is not None and name == "moving_objects":
                d = acc["moving_detectable"]
                d[0] += int((m & det).sum())
                d[1] += int((alive & det).sum())
                d[2] += int(det.sum())
            cls = np.isin(label, CLASSES.get(name, ()))
            acc["error_removed"][name] += int((m & np.isin(label, (MIXED, FLYING, MOVING))).sum())
            a[0] += int((m & cls).sum())
            a[1] += int(m.sum())
            a[2] += int((alive & cls).sum())
            alive &= ~m
        for c in any_removed:
            any_removed[c][0] += int((~alive & (label == c)).sum())
            any_removed[c][1] += int((label == c).sum())
    return acc, any_removed


def _pct(a, b):
    return f"{100.0 * a / b:.1f}%" if b else "n/a"


def table(rows) -> str:
    """rows: [(chain name, acc, any_removed)] -> markdown."""
    out = [
        "| chain | filter | class | removed | precision | recall | class removed by the chain | "
        "removed that are error points of any class (not judged) |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for chain, acc, any_removed in rows:
        for name in FILTER_NAMES:
            tp, rem, reach = acc[name]
            err = _pct(acc["error_removed"][name], rem) if "error_removed" in acc else "-"
            if name not in CLASSES:
                out.append(f"| {chain} | {name} | - | {rem} | - | - | - | {err} |")
                continue
            cls = CLASSES[name]
            tot = [sum(any_removed[c][k] for c in cls) for k in (0, 1)]
            out.append(
                f"| {chain} | {name} | {CLASS_NAMES[name]} | {rem} | {_pct(tp, rem)} | "
                f"{_pct(tp, reach)} | {_pct(*tot)} | {err} |"
            )
            if name == "moving_objects" and "moving_detectable" in acc:
                d = acc["moving_detectable"]
                out.append(
                    f"| {chain} | {name} | {DETECTABLE} ({_pct(d[2], tot[1])} of the class) | "
                    f"{rem} | {_pct(tp, rem)} | {_pct(d[0], d[1])} | - | {err} |"
                )
    return "\n".join(out)


DETECTABLE = "moving object with free-space evidence"
EVIDENCE_NOTE = (
    "moving objects: judged on the points with free-space evidence = the ray of one of the neighbour "
    "scans given to the filter, cast in that scan's TRUE geometry (static scene + its own people) from "
    "its TRUE pose towards the point (inside its elevation window and range), passes the point by more "
    "than 3 x (sum of both scans' 1-sigma range noise) before any hit, or hits nothing; the issue "
    "defines a moving object by this evidence. Recall over all labelled moving points is shown too. "
    "Mixed pixels: label 1 only if the noise-free point lies > 3 sigma of range noise off every "
    "surface hit by 4 x 4 sub-rays of its pixel; blends on a surface (label 4) count as surface points."
)


def _pr_judged(name, acc):
    """(precision, recall) of a filter; moving objects: recall over the points with free-space
    evidence when known (the issue's definition of a moving object)."""
    tp, rem, reach = acc[name]
    p = tp / rem if rem else 0.0
    if name == "moving_objects" and "moving_detectable" in acc:
        d = acc["moving_detectable"]
        return p, (d[0] / d[1] if d[1] else 1.0)
    return p, tp / reach


def verdict(rows) -> tuple[bool, list[str]]:
    """Target: precision and recall >= 90% for every artefact filter that removed something of its
    class in a chain where it is the first to see that class."""
    bad = []
    for chain, acc, _ in rows:
        for name in CLASSES:
            tp, rem, reach = acc[name]
            if rem == 0 and name == "deviation":
                continue  # no deviation field in this chain
            if reach < 10:
                continue  # class already removed upstream in this chain (e.g. flying by deviation)
            p, r = _pr_judged(name, acc)
            if p < 0.9 or r < 0.9:
                what = (
                    " (over the points with free-space evidence)"
                    if "moving_detectable" in acc and name == "moving_objects"
                    else ""
                )
                bad.append(f"{chain}/{name}: precision {100 * p:.1f}%, recall{what} {100 * r:.1f}%")
    return not bad, bad


def load_sim(seed, scene="two_rooms", points_per_scan=300_000, with_evidence=False):
    from tls_registration.sim.campaign import simulate_campaign  # noqa: WPS433

    camp = simulate_campaign(scene, seed=seed, points_per_scan=points_per_scan)
    out = list(camp.scans), [np.asarray(T) for T in camp.truth]
    return (*out, free_space_evidence(camp, points_per_scan)) if with_evidence else out


def free_space_evidence(camp, points_per_scan):
    """``evidence(i, others)`` for :func:`evaluate` from the campaign's TRUE poses and geometry (see
    the module docstring): scan i's moving points that the ray of one of the scans ``others``
    passes by more than the noise margin, or that such a ray crosses without any return."""
    from tls_registration.sim.raycast import RayCaster  # noqa: WPS433
    from tls_registration.sim.scanner import ScannerConfig, place_people  # noqa: WPS433

    cfg = ScannerConfig(points_per_scan=points_per_scan)
    scene = camp.scene
    base = RayCaster(scene.primitives)
    n_people = scene.people_per_scan if cfg.people_per_scan is None else cfg.people_per_scan
    casters, poses = [], []
    for j, st in enumerate(camp.setups):
        T = np.asarray(st.T_world_scanner)
        # the people of scan j, exactly as simulate_campaign placed them (first use of its generator)
        people = place_people(scene, n_people, T[:3, 3][:2], np.random.default_rng([camp.seed, j, 2]))
        casters.append(base.extended(people) if people else base)
        poses.append(T)

    def sigma(r):
        return cfg.range_noise_a_m + cfg.range_noise_b_ppm * 1e-6 * r

    e0, e1 = np.radians(cfg.elev_min_deg), np.radians(cfg.elev_max_deg)

    def evidence(i, others):
        s = camp.scans[i]
        mv = np.flatnonzero(np.asarray(s.attributes["label"]) == MOVING)
        out = np.zeros(len(s), dtype=bool)
        if mv.size == 0:
            return out
        p_s = np.asarray(s.points[mv], float)
        r_i = np.linalg.norm(p_s, axis=1)
        p_w = tf.apply(poses[i], p_s)
        free = np.zeros(mv.size, dtype=bool)
        for j in others:
            Tj = poses[j]
            v = p_w - Tj[:3, 3]
            L = np.linalg.norm(v, axis=1)
            u = v / L[:, None]
            el = np.arcsin(np.clip(u @ Tj[:3, 2], -1.0, 1.0))  # elevation in scanner j's frame
            ok = (el >= e0) & (el <= e1) & (L >= cfg.min_range_m) & (L <= cfg.max_range_m) & ~free
            if not ok.any():
                continue
            k = np.flatnonzero(ok)
            hit = casters[j].cast(Tj[:3, 3], u[k], cfg.max_range_m).range
            free[k] |= hit > L[k] + 3.0 * (sigma(L[k]) + sigma(r_i[k]))  # inf: no return at all
        out[mv[free]] = True
        return out

    return evidence


#: the held-out suite: (scene, seed) of simulated campaigns
SUITE = [
    ("two_rooms", 0),
    ("two_rooms", 1),
    ("small_interior", 0),
    ("small_interior", 1),
    ("courtyard", 0),
    ("courtyard", 1),
    ("interior_50", 0),
]
#: the runs each filter's parameters were chosen on (the others of SUITE are held out for it);
#: None: not recorded, every run counts as held out
#: moving_objects: no parameter changed; the azimuth-seam fix of the range image was found on
#: interior_50 0 and the free-space evidence of the misses measured on two_rooms 1; the beams without
#: return (moving_no_return) found from two_rooms 1's misses, its skyline rule from a false-removal
#: failure of a first version on small_interior 0
CHOSEN_ON = {
    "deviation": None,
    "moving_objects": {("interior_50", 0), ("two_rooms", 1), ("small_interior", 0)},
    "mixed_pixels": {("two_rooms", 1), ("small_interior", 0), ("courtyard", 0)},
    "flying_points": {("two_rooms", 1), ("small_interior", 0), ("courtyard", 1)},
}


def _judged(name, acc):
    """(precision, recall) when the filter is judged in this chain (as :func:`verdict`), else None."""
    tp, rem, reach = acc[name]
    if (rem == 0 and name == "deviation") or reach < 10:
        return None
    return _pr_judged(name, acc)


def summary(results) -> tuple[bool, str]:
    """results: [((scene, seed), rows)] -> (target met on every run, markdown summary)."""
    out = [
        "| chain | filter | class | runs judged | min precision | min recall | worst run | "
        "held out: min precision | held out: min recall | verdict (all runs) |",
        "|---|---|---|---:|---:|---:|---|---:|---:|---|",
    ]
    ok_all = True
    chains = [c for c, _, _ in results[0][1]]
    for k, chain in enumerate(chains):
        for name in CLASSES:
            got, held, idle = [], [], 0
            for run, rows in results:
                acc = rows[k][1]
                pr = _judged(name, acc)
                if pr is None:
                    idle += acc[name][1] - acc[name][0]
                    continue
                got.append((min(pr), pr, run))
                if CHOSEN_ON.get(name) is None or run not in CHOSEN_ON[name]:
                    held.append(pr)
            if not got:
                why = (
                    "no deviation field"
                    if name == "deviation" and not any(rows[k][1][name][1] for _, rows in results)
                    else "class removed upstream"
                )
                out.append(
                    f"| {chain} | {name} | {CLASS_NAMES[name]} | 0 | - | - | - | - | - | "
                    f"not judged ({why}{'; ' + str(idle) + ' other points removed' if idle else ''}) |"
                )
                continue
            worst = min(got)[2]
            p = min(g[1][0] for g in got)
            r = min(g[1][1] for g in got)
            hp = f"{100 * min(h[0] for h in held):.1f}%" if held else "-"
            hr = f"{100 * min(h[1] for h in held):.1f}%" if held else "-"
            ok = p >= 0.9 and r >= 0.9
            ok_all &= ok
            note = f"; not judged in {len(results) - len(got)} runs" if len(got) < len(results) else ""
            det = name == "moving_objects" and all("moving_detectable" in rows[k][1] for _, rows in results)
            cname = DETECTABLE if det else CLASS_NAMES[name]
            out.append(
                f"| {chain} | {name} | {cname} | {len(got)} | {100 * p:.1f}% | {100 * r:.1f}% | "
                f"{worst[0]} {worst[1]} | {hp} | {hr} | {'met' if ok else 'NOT met'}{note} |"
            )
            if det:
                # recall over every labelled moving point, for information (not judged)
                allr = [
                    (rows[k][1][name][0] / rows[k][1][name][2], run)
                    for run, rows in results
                    if rows[k][1][name][2] >= 10
                ]
                held_r = [a for a, run in allr if CHOSEN_ON.get(name) is None or run not in CHOSEN_ON[name]]
                share = min(rows[k][1]["moving_detectable"][2] / max(rows[k][2][MOVING][1], 1) for _, rows in results)
                w = min(allr)
                out.append(
                    f"| {chain} | {name} | {CLASS_NAMES[name]}, all labelled (min share with evidence "
                    f"{100 * share:.1f}%) | {len(allr)} | - | {100 * w[0]:.1f}% | {w[1][0]} {w[1][1]} | - | "
                    f"{100 * min(held_r):.1f}% | not judged (points without free-space evidence) |"
                    if held_r
                    else f"| {chain} | {name} | all labelled | - | - | - | - | - | - | - |"
                )
    return ok_all, "\n".join(out)


def run_suite(args) -> int:
    results, t_all = [], time.perf_counter()
    print(
        f"suite: {len(SUITE)} simulated campaigns, {args.points} grid rays per scan, default FilterConfig; "
        f"moving-object neighbours: the {args.neighbours} nearest scans\n"
    )
    print(EVIDENCE_NOTE + "\n")
    for scene, seed in SUITE:
        t0 = time.perf_counter()
        scans, truth, ev = load_sim(seed, scene, args.points, with_evidence=True)
        rows = [
            ("default", *evaluate(scans, truth, FilterConfig(), neighbours=args.neighbours, evidence=ev)),
            (
                "geometry only",
                *evaluate(
                    scans,
                    truth,
                    FilterConfig(),
                    strip=("deviation", "reflectance"),
                    neighbours=args.neighbours,
                    evidence=ev,
                ),
            ),
        ]
        held = [n for n in ("mixed_pixels", "flying_points", "moving_objects") if (scene, seed) not in CHOSEN_ON[n]]
        print(
            f"### {scene} seed {seed}: {len(scans)} scans, {sum(len(s) for s in scans)} points, "
            f"{time.perf_counter() - t0:.0f} s; held out for: {', '.join(held) or 'none'}\n"
        )
        print(table(rows))
        ok, bad = verdict(rows)
        print(f"\ntarget precision and recall >= 90%: {'met' if ok else 'NOT met: ' + '; '.join(bad)}\n", flush=True)
        results.append(((scene, seed), rows))
    ok, text = summary(results)
    print(f"### summary over {len(SUITE)} runs ({time.perf_counter() - t_all:.0f} s)\n")
    print(
        "parameters chosen on: "
        + "; ".join(
            f"{n}: {', '.join(f'{a} {b}' for a, b in sorted(v)) if v else 'not recorded'}" for n, v in CHOSEN_ON.items()
        )
        + "\n"
    )
    print(text)
    print(f"\ntarget precision and recall >= 90% on every run: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--source", choices=("auto", "sim", "synthetic"), default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene", default="two_rooms")
    ap.add_argument("--points", type=int, default=300_000, help="grid rays per simulated scan")
    ap.add_argument("--suite", action="store_true", help="run the fixed list SUITE of (scene, seed) and a summary")
    ap.add_argument(
        "--neighbours",
        type=int,
        default=None,
        help="moving-object neighbours: the N nearest scans (default: all; --suite: 4)",
    )
    args = ap.parse_args(argv)
    if args.suite:
        args.neighbours = args.neighbours or 4
        return run_suite(args)
    source = args.source
    scans = truth = ev = None
    if source in ("auto", "sim"):
        try:
            scans, truth, ev = load_sim(args.seed, args.scene, args.points, with_evidence=True)
            source = "sim"
        except ImportError as exc:
            if args.source == "sim":
                raise
            print(f"simulator not available ({exc}); using the synthetic box room")
    if scans is None:
        scans, truth = synthetic_campaign(args.seed)
        source = "synthetic"
    t0 = time.perf_counter()
    rows = [
        ("default", *evaluate(scans, truth, FilterConfig(), neighbours=args.neighbours, evidence=ev)),
        (
            "geometry only",
            *evaluate(
                scans,
                truth,
                FilterConfig(),
                strip=("deviation", "reflectance"),
                neighbours=args.neighbours,
                evidence=ev,
            ),
        ),
    ]
    dt = time.perf_counter() - t0
    npts = sum(len(s) for s in scans)
    print(f"source: {source}, {len(scans)} scans, {npts} points, both chains {dt:.1f} s, default FilterConfig\n")
    print(
        "recall = removed of its class / points of its class reaching the filter (chain order: "
        + " -> ".join(FILTER_NAMES)
        + ")\n"
    )
    if ev is not None:
        print(EVIDENCE_NOTE + "\n")
    print(table(rows))
    ok, bad = verdict(rows)
    print(f"\ntarget precision and recall >= 90%: {'met' if ok else 'NOT met: ' + '; '.join(bad)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
