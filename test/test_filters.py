"""Ingest filters on a synthetic ray-cast box room (bench/filter_quality.py builds it)."""

import importlib.util
import pathlib

import numpy as np
import pytest

from tls_registration.core import transforms as tf
from tls_registration.core.filters import FILTER_NAMES, FilterConfig, apply_filters, filter_masks
from tls_registration.core.filters.moving_objects import free_space_points as _moving_one
from tls_registration.core.scan import Scan, ScanStatus

_spec = importlib.util.spec_from_file_location(
    "filter_quality", pathlib.Path(__file__).resolve().parents[1] / "bench" / "filter_quality.py"
)
fq = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fq)


@pytest.fixture(scope="module")
def campaign():
    return fq.synthetic_campaign(seed=3, step_deg=0.4)


def _pr(mask, label, cls):
    tp = int((mask & np.isin(label, cls)).sum())
    return tp / max(int(mask.sum()), 1), tp / max(int(np.isin(label, cls).sum()), 1)


def test_report_has_every_filter_and_order(campaign):
    scans, truth = campaign
    s = scans[0]
    out = apply_filters(s, FilterConfig(), [(tf.inv(truth[0]) @ truth[1], scans[1].points)])
    assert set(FILTER_NAMES) <= set(out.filter_report)
    assert len(out) == len(s) - sum(out.filter_report[k] for k in FILTER_NAMES)
    assert out.status == ScanStatus.PENDING and out.grid_shape == s.grid_shape
    assert all(len(v) == len(out) for v in out.attributes.values())


def test_geometric_filters_precision_recall(campaign):
    scans, truth = campaign
    acc, _ = fq.evaluate(scans, truth, FilterConfig())
    for name in ("mixed_pixels", "flying_points", "moving_objects"):
        tp, rem, reach = acc[name]
        assert tp / rem >= 0.85 and tp / reach >= 0.85, (name, tp, rem, reach)


def test_deviation_removes_mixed_pixels():
    rng = np.random.default_rng(0)
    s, _ = fq.synthetic_scan(0, [4.0, 3.0, 1.5], 0.0, [], rng, step_deg=0.5, with_deviation=True)
    masks, _ = filter_masks(s, FilterConfig(mixed_pixels=False, flying_points=False))
    p, r = _pr(masks["deviation"], s.attributes["label"], [fq.MIXED])
    assert p == 1.0 and r == 1.0


def test_reflectance_keeps_dark_and_retroreflective():
    p = np.array([[5.0, 0, 0], [6.0, 0, 0], [7.0, 0, 0], [8.0, 0, 0]])
    refl = np.array([-22.0, -40.0, 3.0, np.nan], dtype=np.float32)
    out = apply_filters(
        Scan(0, 0, p, attributes={"reflectance": refl}), FilterConfig(mixed_pixels=False, flying_points=False)
    )
    assert out.filter_report["reflectance"] == 1
    assert sorted(out.attributes["reflectance"][:3].tolist())[:2] == [-22.0, 3.0]
    out = apply_filters(
        Scan(0, 0, p, attributes={"reflectance": refl}),
        FilterConfig(reflectance_max_db=0.0, mixed_pixels=False, flying_points=False),
    )
    assert out.filter_report["reflectance"] == 2


def test_range_gate_robot_carriage_and_invalid():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(1000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.concatenate([rng.uniform(0.2, 1.7, 300), rng.uniform(2.5, 30, 700)])
    p = d * r[:, None]
    p[:5] = np.nan
    p[5:8] = 0.0
    p[8] = [np.inf, 0, 0]
    cfg = FilterConfig(min_range_m=1.8, max_range_m=25.0, mixed_pixels=False, flying_points=False)
    out = apply_filters(Scan(0, 0, p), cfg)
    rr = np.linalg.norm(out.points, axis=1)
    assert out.filter_report["invalid"] == 9
    assert rr.min() >= 1.8 and rr.max() <= 25.0
    assert out.filter_report["range_gate"] == 300 - 9 + int((r[300:] > 25).sum())


def test_each_filter_can_be_disabled(campaign):
    scans, truth = campaign
    off = {k: False for k in FILTER_NAMES}
    out = apply_filters(scans[0], FilterConfig(**off), [(np.eye(4), scans[1].points)])
    assert len(out) == len(scans[0]) and sum(out.filter_report[k] for k in FILTER_NAMES) == 0


def test_unorganised_scan_is_regridded(campaign):
    scans, _ = campaign
    s = scans[0]
    perm = np.random.default_rng(1).permutation(len(s))
    un = Scan(0, 0, s.points[perm], attributes={"label": s.attributes["label"][perm]})
    masks, _ = filter_masks(un, FilterConfig(moving_objects=False))
    lab = un.attributes["label"]
    p, r = _pr(masks["mixed_pixels"], lab, [fq.MIXED])
    assert p > 0.7 and r > 0.6, (p, r)
    p, r = _pr(masks["flying_points"], lab, [fq.FLYING])
    assert p > 0.8 and r > 0.8, (p, r)


def test_misregistered_neighbour_is_ignored(campaign):
    scans, truth = campaign
    bad = tf.from_xyz_rpy([3.0, -2.0, 0.0], [0, 0, 1.2]) @ tf.inv(truth[0]) @ truth[1]
    masks, extra = filter_masks(scans[0], FilterConfig(moving_max_fraction=0.02), [(bad, scans[1].points)])
    assert extra["moving_neighbours_ignored"] == 1 and masks["moving_objects"].sum() == 0


def test_empty_and_all_removed_fail_with_reason():
    out = apply_filters(Scan(0, 0, np.zeros((0, 3))), FilterConfig())
    assert out.status == ScanStatus.FAILED and "empty" in out.reason
    out = apply_filters(Scan(0, 0, np.array([[0.1, 0, 0], [np.nan, 0, 0]])), FilterConfig())
    assert out.status == ScanStatus.FAILED and "range_gate 1" in out.reason and "invalid 1" in out.reason
    out = apply_filters(Scan(0, 0, np.ones((1, 3))), FilterConfig(), [(np.eye(4), np.zeros((0, 3)))])
    assert len(out) == 1


def test_from_dict_rejects_unknown():
    assert FilterConfig.from_dict({"min_range_m": 1.8}).min_range_m == 1.8
    with pytest.raises(ValueError, match="bogus"):
        FilterConfig.from_dict({"bogus": 1})


def test_cheap_filters_are_fast():
    import time

    n = 4_000_000
    rng = np.random.default_rng(0)
    p = rng.normal(size=(n, 3)) * 10
    s = Scan(
        0,
        0,
        p,
        attributes={
            "reflectance": rng.uniform(-30, 3, n).astype(np.float32),
            "deviation": rng.uniform(0, 12, n).astype(np.float32),
        },
    )
    t = time.perf_counter()
    apply_filters(s, FilterConfig(mixed_pixels=False, flying_points=False))
    assert time.perf_counter() - t < 3.0  # ~0.5 s per 4 M points on 2 cores


# ------------------------------------------------- mixed pixels by geometry, on known geometry


def _rays(el_deg, az_deg):
    """Unit ray directions (rows = elevations, cols = azimuths, 3) of a scanner grid."""
    E, A = np.meshgrid(np.radians(el_deg), np.radians(az_deg), indexing="ij")
    return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1)


def _plane_range(D, n, d):
    """Range along D to the plane n.x = d (inf where the ray runs away from it)."""
    with np.errstate(divide="ignore"):
        t = d / (D @ np.asarray(n, float))
    return np.where(t > 0, t, np.inf)


def _grid_scan(D, R, rng, label=None, noise=(0.0015, 15e-6)):
    """Organised Scan of ranges R (inf = no return) with the scanner's range noise."""
    R = R + rng.standard_normal(R.shape) * (noise[0] + noise[1] * np.where(np.isfinite(R), R, 0))
    ok = np.isfinite(R)
    ring, col = np.nonzero(ok)
    attrs = {"ring": ring.astype(np.uint16), "column": col.astype(np.uint16)}
    if label is not None:
        attrs["label"] = label[ok].astype(np.uint8)
    return Scan(0, 0, D[ok] * R[ok][:, None], attributes=attrs, grid_shape=R.shape)


_MIXED_ONLY = FilterConfig(flying_points=False, moving_objects=False)


def _mix_edge(R, fg, bg, front, rng, axis):
    """Blend both edge pixels (the last of ``front``, the first behind it along ``axis``) with
    probability 0.5 each: a range w * fg + (1 - w) * bg; returns the label image."""
    label = np.zeros(R.shape, np.uint8)
    f = np.moveaxis(front, axis, 0)
    n = f.shape[0]
    last = n - 1 - np.argmax(f[::-1], axis=0)  # last front index along the axis
    for side in (0, 1):
        k = last + side
        other = np.arange(k.size)
        m = (rng.random(k.size) < 0.5) & (k < n) & f.any(axis=0)
        idx = (k[m], other[m]) if axis == 0 else (other[m], k[m])
        w = rng.uniform(0.15, 0.85, m.sum())
        R[idx] = fg[idx] + w * (bg[idx] - fg[idx])
        label[idx] = fq.MIXED
    return label


@pytest.mark.parametrize("case", ["wall behind", "grazing floor behind"])
def test_mixed_pixels_at_a_step_edge_are_flagged(case):
    """Returns on a step edge (either side, also both sides: a run of two) take a range between
    foreground and background; they are found, and nothing else.  Behind the edge: a wall (9 m
    behind a panel at 4 m, a stepped edge), or a floor at grazing incidence whose range grows by
    0.2 - 0.9 m from row to row (seen over the top of a low panel 5 m away)."""
    rng = np.random.default_rng(5)
    if case == "wall behind":
        D = _rays(np.arange(-20, 20, 0.2), np.arange(-20, 20, 0.2))
        bg = _plane_range(D, [1, 0, 0], 9.0)
        fg = _plane_range(D, [1, 0, 0], 4.0)
        cols = np.arange(D.shape[1])[None, :]
        front = cols < (100 + np.arange(D.shape[0]) // 40)[:, None]
        axis = 1
    else:
        D = _rays(np.arange(-14, -2, 0.2), np.arange(-20, 20, 0.2))
        bg = _plane_range(D, [0, 0, -1], 1.5)  # floor 1.5 m below the scanner
        fg = _plane_range(D, [1, 0, 0], 5.0)  # panel x = 5 up to 0.6 m above the floor
        front = fg * D[..., 2] < -0.9
        axis = 0
    R = np.where(front, fg, bg)
    label = _mix_edge(R, fg, bg, front, rng, axis)
    s = _grid_scan(D, R, rng, label)
    masks, _ = filter_masks(s, _MIXED_ONLY)
    p, r = _pr(masks["mixed_pixels"], s.attributes["label"], [fq.MIXED])
    assert (label == fq.MIXED).sum() > 100
    assert p == 1.0 and r >= 0.95, (p, r)


def test_steep_smooth_surfaces_are_not_mixed_pixels():
    """Surfaces whose range changes by far more than the gap from pixel to pixel but smoothly:
    a floor seen at grazing incidence (out to 60 m), a corridor wall seen along its length, and
    the crease where they meet.  No return lies off both continuations: nothing is flagged."""
    rng = np.random.default_rng(6)
    D = _rays(np.arange(-30, -1.4, 0.2), np.arange(1.0, 60.0, 0.2))
    floor = _plane_range(D, [0, 0, -1], 1.5)  # scanner 1.5 m above the floor
    wall = _plane_range(D, [0, 1, 0], 1.2)  # wall 1.2 m to the left
    for R in (floor, wall, np.fmin(floor, wall)):
        s = _grid_scan(D, np.where(R < 300, R, np.inf), rng)
        masks, _ = filter_masks(s, _MIXED_ONLY)
        assert masks["mixed_pixels"].sum() == 0


def test_narrow_grazing_face_is_not_a_mixed_pixel():
    """A door jamb (the end face of a 0.1 m thick wall, seen almost edge-on) gives a two- or
    three-pixel strip between the room behind the door and the wall, ranges strictly between them
    along a row like a run of mixed pixels; along the column it is a smooth surface, so it is
    kept.  A mixed pixel (a blend of the room and the jamb) beside it is still found."""
    rng = np.random.default_rng(7)
    D = _rays(np.arange(-20, 20, 0.2), np.arange(-5, 30, 0.2))
    wall = _plane_range(D, [1, 0, 0], 3.0)  # front face x = 3 where y > 1
    jamb = _plane_range(D, [0, 1, 0], 1.0)  # end face y = 1, 3.0 <= x <= 3.1
    room = _plane_range(D, [1, 0, 0], 10.0)
    xj = jamb * D[..., 0]
    on_jamb = (xj >= 3.0) & (xj <= 3.1)
    R = np.where(wall * D[..., 1] > 1.0, wall, np.where(on_jamb, jamb, room))
    strip = (wall * D[..., 1] <= 1.0) & on_jamb
    assert strip.any(axis=1).all() and strip.sum(axis=1).max() <= 3
    label = np.zeros(R.shape, np.uint8)
    i = 150
    j = int(np.flatnonzero(strip[i]).min()) - 1  # last room pixel before the strip
    R[i, j] = 0.5 * (R[i, j] + R[i, j + 1])
    label[i, j] = fq.MIXED
    s = _grid_scan(D, R, rng, label)
    masks, _ = filter_masks(s, _MIXED_ONLY)
    m = masks["mixed_pixels"]
    assert m[s.attributes["label"] == fq.MIXED].all() and m.sum() == 1, int(m.sum())


def test_mixed_pixels_on_facades_seen_at_grazing_incidence():
    """Courtyard (facades with window recesses, sills and balconies seen at grazing incidence), one
    simulated scan (seed 7, not one of the bench suite's), geometry only.  Precision and recall of
    the mixed-pixel filter against the simulator's labels (label 1 mixed; a blend lying on a surface
    of its footprint, label 4, counts as surface).  Without the keep rules for narrow faces seen
    edge-on (a row neighbour at the same range within range noise, a line continued to within range
    noise by two pixels, a flat run of three, a line continued past one flagged pixel) the
    one-pixel bands of sills and slab edges are removed: precision drops by far more than recall
    gains.  The second-order test (``mixed_quadratic``) with the keep rules at 5 sigma keeps both
    figures at least as good as the first-order rules at 2.5 sigma (93.5 / 90.2 %)."""
    from tls_registration.sim.campaign import make_setups
    from tls_registration.sim.scanner import ScannerConfig, simulate_scan
    from tls_registration.sim.scenes import load_scene

    scene = load_scene("courtyard")
    cfg = ScannerConfig(points_per_scan=300_000)
    setup = make_setups(scene, 6, cfg)[5]
    s = simulate_scan(scene, setup.T_world_scanner, cfg, np.random.default_rng([7, 5, 2]), index=5)
    lab = s.attributes["label"]
    g = Scan(0, 0, s.points, attributes={k: s.attributes[k] for k in ("ring", "column")}, grid_shape=s.grid_shape)

    def pr(**kw):
        m = filter_masks(g, FilterConfig(flying_points=False, moving_objects=False, **kw))[0]["mixed_pixels"]
        tp = int((m & (lab == fq.MIXED)).sum())
        return tp / max(int(m.sum()), 1), tp / int((lab == fq.MIXED).sum())

    p, r = pr()
    assert (lab == fq.MIXED).sum() > 2000
    assert p >= 0.93 and r >= 0.9, (p, r)
    p0, r0 = pr(mixed_skip=False, mixed_flat=False, mixed_row_pair_k=0.0, mixed_continuation_k=0.0)
    assert p - p0 > 0.05 and p - p0 > 2 * (r0 - r), (p, r, p0, r0)
    p1, r1 = pr(mixed_quadratic=False, mixed_continuation_k=2.5)
    assert r >= r1 and p >= p1 - 0.002, (p, r, p1, r1)


def test_mixed_pixel_beside_a_one_pixel_pole_is_found_by_its_second_order_miss():
    """A pole one pixel wide in front of a wall, a blended pixel beside it on every row.  Along a
    row the pole side's three pixels (pole, wall, wall) are no surface: their curvature (about 4 m)
    hides the mixed pixel's miss of the pole's line, so the first-order test alone keeps most of
    them; the second-order continuation of that side (the pole's parabola) misses them by metres."""
    from tls_registration.core.filters.mixed_pixels import mixed_image as _mixed_image

    R = np.full((20, 40), 16.0, dtype=np.float32) + np.linspace(0, 0.2, 40, dtype=np.float32)[None, :]
    R[:, 20] = 12.3
    w = np.random.default_rng(0).uniform(0.2, 0.8, 20)
    R[:, 19] = 12.3 + w * (R[:, 18] + 0.005 - 12.3)
    inner = (slice(2, -2), 19)
    m = _mixed_image(R, FilterConfig())
    assert m[inner].all() and m.sum() == m[:, 19].sum(), int(m.sum())  # nothing but mixed pixels
    m1 = _mixed_image(R, FilterConfig(mixed_quadratic=False))
    assert m1[inner].sum() < m[inner].sum() - 3, (int(m1[inner].sum()), int(m[inner].sum()))


def test_sphere_target_limb_is_kept_by_the_limb_rule():
    """Targets scene, the scan of test_targets_graph (campaign seed 4, 200k rays): the edge pixel of
    a 6-point sphere target at 5 m, 47 mm behind its neighbour on one diagonal whose next pixel is
    mixed, is off that one-pixel side's parabola; the sphere continues it on the row and the column
    (nearer neighbours within the between threshold), so the limb rule keeps it."""
    from tls_registration.core.transforms import inv
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scenes import load_scene

    scene = load_scene("targets")
    scene.setups = scene.setups[:1]
    camp = simulate_campaign(scene, seed=4, points_per_scan=200_000)
    s = camp.scans[0]
    T = inv(np.asarray(camp.setups[0].T_world_scanner))
    g = Scan(0, 0, s.points, attributes={k: s.attributes[k] for k in ("ring", "column")}, grid_shape=s.grid_shape)

    def sphere_points_removed(**kw):
        m = filter_masks(g, FilterConfig(flying_points=False, moving_objects=False, **kw))[0]["mixed_pixels"]
        out = []
        for p in scene.primitives:
            if p.kind == "sphere":
                c = T[:3, :3] @ np.asarray(p.center) + T[:3, 3]
                on = np.abs(np.linalg.norm(s.points - c, axis=1) - p.radius) < 0.01
                out.append((int(on.sum()), int((m & on).sum())))
        return out

    kept, lost = sphere_points_removed(), sphere_points_removed(mixed_limb=False)
    assert len(kept) == 6 and all(n >= 6 for n, _ in kept)
    assert sum(k for _, k in kept) < sum(k for _, k in lost), (kept, lost)
    assert all(n - k >= 5 for n, k in kept), kept  # every sphere keeps at least 5 points


# ------------------------------------------------------- flying points, on known geometry

_FLYING_ONLY = FilterConfig(mixed_pixels=False, moving_objects=False)
#: the rule before (8 neighbours, judged against >= 3 returns): the witness that a case is hard
_FLYING_3X3 = FilterConfig(mixed_pixels=False, moving_objects=False, flying_radius=1, flying_min_directions=3)


def _fly(R, rng, keep_clear, lo=0.4, hi=0.85):
    """Flying points on a sparse lattice (7 steps apart, half of its nodes), none within 3 steps
    of ``keep_clear`` or of the image border, at lo..hi of their range; returns the label image."""
    from scipy.ndimage import binary_dilation

    label = np.zeros(R.shape, np.uint8)
    ii, jj = np.meshgrid(np.arange(R.shape[0]), np.arange(R.shape[1]), indexing="ij")
    m = (ii % 7 == 3) & (jj % 7 == 3) & (rng.random(R.shape) < 0.5) & np.isfinite(R)
    m &= ~binary_dilation(keep_clear, iterations=3)
    m &= (ii >= 3) & (jj >= 3) & (ii < R.shape[0] - 3) & (jj < R.shape[1] - 3)
    R[m] *= rng.uniform(lo, hi, int(m.sum()))
    label[m] = fq.FLYING
    return label


def test_mixed_pixel_beside_a_gated_object_is_not_a_flying_point():
    """A scanner in a doorway: the jamb face 0.4 m ahead is nearer than the minimum range (0.5 m),
    so it gives no return; the wall pixels on its edges blend it with the wall 1.5 m away (mixed
    pixels, kept where their range is >= 0.5 m).  Each is in front of every return it has (the
    foreground is missing), but not enclosed by returns: not a flying point.  Flying points on the
    wall are all found."""
    rng = np.random.default_rng(11)
    D = _rays(np.arange(-20, 20, 0.2), np.arange(-20, 20, 0.2))
    wall = _plane_range(D, [1, 0, 0], 1.5)
    jamb = _plane_range(D, [1, 0, 0], 0.4)  # 5 - 12 deg to the left
    az = np.degrees(np.arctan2(D[..., 1], D[..., 0]))
    gated = (az >= 5.0) & (az <= 12.0)
    R = np.where(gated, np.inf, wall)
    label = _fly(R, rng, keep_clear=gated)
    # the wall pixels beside the jamb: half of them a blend of jamb and wall
    edge = ~gated & (np.roll(gated, 1, axis=1) | np.roll(gated, -1, axis=1))
    mixed = edge & (rng.random(R.shape) < 0.5)
    w = rng.uniform(0.1, 0.9, R.shape)
    R = np.where(mixed, jamb + w * (wall - jamb), R)
    mixed &= R >= 0.5
    R[R < 0.5] = np.inf  # below the minimum range: no return
    label[mixed] = fq.MIXED
    s = _grid_scan(D, R, rng, label)
    lab = s.attributes["label"]
    assert (lab == fq.MIXED).sum() > 100 and (lab == fq.FLYING).sum() > 200
    old, _ = filter_masks(s, _FLYING_3X3)
    assert old["flying_points"][lab == fq.MIXED].sum() > 50  # the case the 3 x 3 rule got wrong
    masks, _ = filter_masks(s, _FLYING_ONLY)
    p, r = _pr(masks["flying_points"], lab, [fq.FLYING])
    assert p == 1.0 and r == 1.0, (p, r)


def test_mixed_pixels_pushed_back_beside_an_edge_are_not_flying_points():
    """A step edge (a panel at 4 m before a wall at 9 m) with both edge pixels blended, crossed:
    the panel's last row pushed towards the wall, the wall's first row pulled towards the panel.
    A pulled pixel can be in front of all 8 neighbours (pushed row above, wall below), but not of
    the panel one row further: no flying point.  Flying points elsewhere are found."""
    rng = np.random.default_rng(12)
    D = _rays(np.arange(-20, 20, 0.2), np.arange(-20, 20, 0.2))
    panel = _plane_range(D, [1, 0, 0], 4.0)
    wall = _plane_range(D, [1, 0, 0], 9.0)
    front = D[..., 2] > 0.0  # the panel above the scanner's horizon
    R = np.where(front, panel, wall)
    i_panel = int(np.argmax(front[:, 0]))  # its first row; the wall's last: i_panel - 1
    rows = np.arange(R.shape[0])[:, None]
    label = _fly(R, rng, keep_clear=np.broadcast_to(np.abs(rows - i_panel) < 2, R.shape))
    cols = np.arange(R.shape[1])
    for i, lo, hi in ((i_panel, 0.6, 0.9), (i_panel - 1, 0.05, 0.3)):  # panel row pushed, wall row pulled
        m = cols[rng.random(cols.size) < 0.7]
        w = rng.uniform(lo, hi, m.size)
        R[i, m] = panel[i, m] + w * (wall[i, m] - panel[i, m])
        label[i, m] = fq.MIXED
    s = _grid_scan(D, R, rng, label)
    lab = s.attributes["label"]
    old, _ = filter_masks(s, _FLYING_3X3)
    assert old["flying_points"][lab == fq.MIXED].sum() > 5  # the case the 3 x 3 rule got wrong
    masks, _ = filter_masks(s, _FLYING_ONLY)
    p, r = _pr(masks["flying_points"], lab, [fq.FLYING])
    assert (lab == fq.FLYING).sum() > 200 and p == 1.0 and r == 1.0, (p, r)


def test_flying_points_beside_each_other_or_a_dropout_are_found():
    """Two flying points side by side (the nearer hides the other from a one-pass test), and a
    flying point beside a missing return (a dropout): all found; the wall keeps every point."""
    rng = np.random.default_rng(13)
    D = _rays(np.arange(-20, 20, 0.2), np.arange(-20, 20, 0.2))
    R = _plane_range(D, [1, 0, 0], 6.0)
    label = np.zeros(R.shape, np.uint8)
    for k, (i, j) in enumerate([(20 + 12 * a, 20 + 15 * b) for a in range(15) for b in range(12)]):
        di, dj = [(0, 1), (1, 0), (1, 1), (1, -1)][k % 4]
        if k % 3 == 2:
            R[i + di, j + dj] = np.inf  # a dropout beside it
        else:
            R[i + di, j + dj] *= rng.uniform(0.6, 0.9)  # a second flying point beside it
            label[i + di, j + dj] = fq.FLYING
        R[i, j] *= rng.uniform(0.3, 0.5)
        label[i, j] = fq.FLYING
    s = _grid_scan(D, R, rng, label)
    masks, _ = filter_masks(s, _FLYING_ONLY)
    p, r = _pr(masks["flying_points"], s.attributes["label"], [fq.FLYING])
    assert p == 1.0 and r == 1.0, (p, r)


def _dirs(az_deg, el_deg):
    a, e = np.radians(az_deg), np.radians(el_deg)
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1)


def test_moving_depth_edge_same_at_the_azimuth_seam():
    """The other scan sees a near surface (2.4 m) on one side of a vertical depth edge and a far one
    (6 m) on the other; points of this scan on the near surface just at the edge are not in its free
    space (the 3x3 window reaches the near returns). The answer must not depend on where the edge
    falls: at heading 180 deg the edge is the other scan's azimuth seam (atan2 = +-180 deg)."""
    cfg = FilterConfig()
    step = 0.37  # not a divisor of 360: the seam bin is partial
    az = np.arange(-60.0, 60.0, step) + 0.011
    el = np.arange(-10.0, 10.0, step)
    A, E = (g.ravel() for g in np.meshgrid(az, el))
    rng_other = np.where(A > 0.0, 2.4, 6.0)  # edge at relative azimuth 0
    el_this = np.arange(-5.0, 5.0, 0.3)
    # this scan (same origin): points at 2.42 m a bit past the edge (within a bin: the edge of the near surface seen
    # along another beam), and far from it
    rel_near = np.full(el_this.shape, -0.08)
    for heading in (0.0, 37.0, 90.0, 180.0, 270.0):
        other = _dirs(A + heading, E) * rng_other[:, None]
        this = _dirs(rel_near + heading, el_this) * 2.42
        free = np.concatenate([_dirs(np.full(el_this.shape, -20.0) + heading, el_this) * 3.0])
        f = _moving_one(np.vstack([this, free]), np.eye(4), other, cfg, np.random.default_rng(0))
        assert not f[: len(this)].any(), (heading, int(f[: len(this)].sum()))
        assert f[len(this) :].all(), heading  # 3 m in front of the 6 m surface: free space


def test_moving_beam_without_return_is_free_space():
    """A person's head against the sky: the other scan's beams in that direction came back with
    nothing (open sky over a 2 m wall), which is free space along the whole beam (``moving_no_return``);
    directions the other scan never measured (below its lowest return's elevation, the tripod shadow,
    above its highest, or an azimuth sector outside its window) stay unknown."""
    step = 0.3
    az = np.arange(-90.0, 90.0, step) + 0.01  # the other scan measured azimuths -90..90 only
    el = np.arange(-40.0, 60.0, step) + 0.01
    A, E = (g.ravel() for g in np.meshgrid(az, el))
    # a wall 8 m away in x, 2 m high, the scanner at 1.5 m: a return where the beam meets the wall or
    # the ground below it, nothing above (sky); one dropout inside the wall
    d = _dirs(A, E)
    t_wall = 8.0 / np.maximum(d[:, 0], 1e-9)
    z_wall = 1.5 + t_wall * d[:, 2]
    high = (A > 60.0) & (A < 85.0)  # a tower there: the band of elevations measured reaches 45 deg
    t = np.where((d[:, 0] > 0) & (z_wall <= np.where(high, 20.0, 2.0)) & (z_wall >= 0.0), t_wall, np.inf)
    t = np.where(d[:, 2] < 0, np.minimum(t, -1.5 / d[:, 2]), t)
    drop = np.argmin(np.abs(A - 10.0) + np.abs(E - 1.0))
    t[drop] = np.inf
    other = d[np.isfinite(t)] * t[np.isfinite(t), None]
    head = _dirs(np.array([0.0, 3.0, -3.0]), np.array([15.0, 15.0, 16.0])) * 4.0  # sky behind
    dropout = _dirs(np.array([10.0]), np.array([1.0])) * 5.0  # wall at 8 m beyond, one missing return
    unseen_az = _dirs(np.array([150.0]), np.array([10.0])) * 4.0  # azimuth never measured
    shadow = _dirs(np.array([20.0]), np.array([-55.0])) * 1.6  # below its window
    pts = np.vstack([head, dropout, unseen_az, shadow])
    f = _moving_one(pts, np.eye(4), other, FilterConfig(), np.random.default_rng(0))
    assert f[:3].all() and f[3]  # the dropout point is in front of the wall returns around it
    assert not f[4] and not f[5]
    g = _moving_one(pts, np.eye(4), other, FilterConfig(moving_no_return=False), np.random.default_rng(0))
    assert not g[:3].any() and g[3] and not g[4:].any()


def test_free_space_suspects_are_mixed_pixels_unless_part_of_a_body():
    """A free-space point whose pixel is a mixed-pixel suspect goes to the mixed pixels when its
    8-connected patch of free-space pixels holds suspects only (an edge of the static scene); a
    suspect in a patch with a non-suspect pixel (a person's curved flank beside its body) stays a
    moving object."""
    from tls_registration.core.filters.moving_objects import free_space_mixed as _free_space_mixed

    sus = np.zeros((6, 8), dtype=bool)
    cell_of = lambda r, c: r * 8 + c  # noqa: E731
    # patch A: a vertical edge of two suspects (rows 0-1, col 1), nothing else free there
    # patch B: a body at cols 5-6 (non-suspect) with a suspect flank at col 4
    sus[0, 1] = sus[1, 1] = True
    sus[2, 4] = sus[3, 4] = True
    pts = [(0, 1), (1, 1), (2, 4), (3, 4), (2, 5), (3, 5), (2, 6)]
    cell = np.array([cell_of(r, c) for r, c in pts] + [-1])
    sel = np.arange(len(cell))
    got = _free_space_mixed(sel, cell, sus)
    assert got.tolist() == [True, True, False, False, False, False, False, False]
