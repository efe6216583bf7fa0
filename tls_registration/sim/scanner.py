"""Terrestrial laser scanner model (RIEGL VZ-like): spherical pattern, noise, artefacts.

A scan is a grid of ``rows`` elevations x ``cols`` azimuths in the *scanner frame* (x forward at
azimuth 0, z up of the instrument), ordered column by column (the line-scanning mirror sweeps the
elevations, the head turns in azimuth).  Only rays with a return are kept; ``ring`` (row) and
``column`` attributes and ``Scan.grid_shape`` recover the organised grid.

Per-point attributes: ``reflectance`` (float32, dB), ``deviation`` (float32, pulse-shape deviation:
surfaces 0..8, mixed pixels > 20), ``label`` (uint8 truth: 0 surface, 1 mixed pixel, 2 flying point,
3 moving object, 4 blended echo lying on a surface of its footprint: see ``ScannerConfig``), ``ring`` (uint16),
``column`` (uint32).  Deterministic given the generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.scan import Scan
from .raycast import RayCaster
from .scenes import Primitive, Scene

__all__ = [
    "ScannerConfig",
    "LABEL_SURFACE",
    "LABEL_MIXED",
    "LABEL_FLYING",
    "LABEL_MOVING",
    "LABEL_BLEND",
    "blend_on_surface",
    "scan_grid",
    "simulate_scan",
    "place_people",
    "levelled_rotation",
]

LABEL_SURFACE, LABEL_MIXED, LABEL_FLYING, LABEL_MOVING, LABEL_BLEND = 0, 1, 2, 3, 4


@dataclass
class ScannerConfig:
    """Scanner parameters (angles in degrees, distances in metres).

    points_per_scan: if set, the angular step is derived so that the full grid has about this many
        rays (``angular_step_deg`` is then ignored).
    elev_min_deg / elev_max_deg: vertical window (from horizontal); the lower bound is the tripod
        shadow: nothing is measured below it.
    range_noise_a_m + range_noise_b_ppm * 1e-6 * range: 1-sigma range noise.
    mixed_pixel_prob: probability that a ray at a depth discontinuity (a grid neighbour's range
        differs by more than ``edge_jump_m`` + ``edge_jump_rel`` * range) returns a mixed pixel;
        beyond ``mixed_max_separation_m`` the echoes are separable (multi-target) and no mixed pixel
        forms.
    mixed_truth_k_sigma, mixed_truth_subrays: the *label* of such a blended return (never its
        range): ``LABEL_MIXED`` only if the returned point (noise-free) lies off the surface of every
        primitive that one of ``mixed_truth_subrays`` x ``mixed_truth_subrays`` sub-rays across the
        pixel's cell hits by more than ``mixed_truth_k_sigma`` x the 1-sigma range noise; otherwise
        ``LABEL_BLEND`` (a blend that happens to lie on a surface of its footprint, e.g. at a crease
        seen at grazing incidence: not an error point, though its pulse shape is that of a mix).
    flying_point_rate: fraction of rays that return a spurious range (dust, particles).
    people_per_scan: moving objects per scan (None = the scene's value).
    residual_tilt_deg: (min, max) of the random residual tilt of a levelled setup (truth).
    """

    points_per_scan: int | None = None
    angular_step_deg: float = 0.2
    elev_min_deg: float = -45.0
    elev_max_deg: float = 90.0
    min_range_m: float = 0.5
    max_range_m: float = 400.0
    range_noise_a_m: float = 0.0015
    range_noise_b_ppm: float = 15.0
    angular_noise_deg: float = 0.0005
    reflectance_noise_db: float = 0.3
    reflectance_falloff_db_per_100m: float = 0.5
    mixed_pixel_prob: float = 0.3
    edge_jump_m: float = 0.05
    edge_jump_rel: float = 0.01
    mixed_max_separation_m: float = 5.0
    mixed_truth_k_sigma: float = 3.0
    mixed_truth_subrays: int = 4
    flying_point_rate: float = 1e-4
    people_per_scan: int | None = None
    residual_tilt_deg: tuple[float, float] = (0.01, 0.05)
    scan_duration_s: float = 20.0
    settle_s: float = 3.0

    def grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the scan grid."""
        span = self.elev_max_deg - self.elev_min_deg
        if self.points_per_scan:
            step = math.sqrt(360.0 * span / float(self.points_per_scan))
        else:
            step = self.angular_step_deg
        return max(int(round(span / step)), 1), max(int(round(360.0 / step)), 1)


def scan_grid(cfg: ScannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Nominal elevations (rows,) and azimuths (cols,) of the grid, radians (cell centres)."""
    rows, cols = cfg.grid_shape()
    e0, e1 = math.radians(cfg.elev_min_deg), math.radians(cfg.elev_max_deg)
    el = e0 + (np.arange(rows) + 0.5) * (e1 - e0) / rows
    az = (np.arange(cols) + 0.5) * (2 * math.pi / cols)
    return el, az


def levelled_rotation(yaw_deg: float, tilt_deg: float, tilt_azimuth_deg: float) -> np.ndarray:
    """R_world_scanner = Exp(tilt about the horizontal axis perpendicular to the tilt azimuth) Rz(yaw):
    the scanner's z axis leans by ``tilt_deg`` towards world azimuth ``tilt_azimuth_deg``."""
    from ..core.transforms import exp_so3

    y = math.radians(yaw_deg)
    Rz = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    a = math.radians(tilt_azimuth_deg)
    axis = np.array([-math.sin(a), math.cos(a), 0.0])  # rotating z about this axis leans it towards a
    return exp_so3(axis * math.radians(tilt_deg)) @ Rz


def place_people(scene: Scene, n: int, avoid_xy: np.ndarray, rng: np.random.Generator) -> list[Primitive]:
    """``n`` people (cylinder r 0.2 m, 1.8 m or a 0.45 x 0.3 x 1.75 m box) at random spots of the
    scene's free areas, at least 1.2 m from ``avoid_xy`` (the scanner)."""
    out: list[Primitive] = []
    if not scene.free_areas:
        return out
    areas = np.asarray(scene.free_areas, float)
    w = np.maximum((areas[:, 2] - areas[:, 0]) * (areas[:, 3] - areas[:, 1]), 1e-9)
    for k in range(n):
        for _ in range(50):
            a = areas[rng.choice(len(areas), p=w / w.sum())]
            x, y = rng.uniform(a[0], a[2]), rng.uniform(a[1], a[3])
            if math.hypot(x - avoid_xy[0], y - avoid_xy[1]) > 1.2:
                break
        else:
            continue
        refl = float(rng.uniform(-18, -8))
        if rng.random() < 0.5:
            out.append(
                Primitive(
                    "cylinder",
                    (x, y, 0.0),
                    radius=0.2,
                    height=float(rng.uniform(1.6, 1.9)),
                    reflectance_db=refl,
                    name=f"person{k}",
                )
            )
        else:
            out.append(
                Primitive(
                    "box",
                    (x, y, 0.875),
                    (0.45, 0.3, 1.75),
                    (0, 0, float(rng.uniform(0, 180))),
                    reflectance_db=refl,
                    name=f"person{k}",
                )
            )
    return out


def blend_on_surface(
    caster: RayCaster,
    o: np.ndarray,
    R: np.ndarray,
    el: np.ndarray,
    az: np.ndarray,
    idx: np.ndarray,
    r0: np.ndarray,
    cfg: ScannerConfig,
) -> np.ndarray:
    """For the rays ``idx`` (column-major grid index) whose blended, noise-free range is ``r0``: does
    the returned point lie within ``cfg.mixed_truth_k_sigma`` x sigma_range(r0) of the surface of a
    primitive hit by one of the ``S x S`` sub-rays (``S = cfg.mixed_truth_subrays``) spread evenly
    over the pixel's angular cell?  Such a point is on a surface actually present in its footprint
    (a crease at grazing incidence, where the range varies continuously across the footprint), no
    farther from it than range noise puts a surface point; a true mixed pixel lies in the gap between
    a foreground and a background surface, off both.  Ray casting only: no generator draw."""
    idx = np.asarray(idx)
    out = np.zeros(idx.size, bool)
    if idx.size == 0 or cfg.mixed_truth_k_sigma <= 0:
        return out
    rows, cols = len(el), len(az)
    de = (el[-1] - el[0]) / max(rows - 1, 1) if rows > 1 else math.radians(cfg.elev_max_deg - cfg.elev_min_deg)
    da = 2 * math.pi / cols
    row, col = idx % rows, idx // rows
    S = max(int(cfg.mixed_truth_subrays), 1)
    f = (np.arange(S) + 0.5) / S - 0.5
    e = el[row][:, None, None] + f[None, :, None] * de
    a = az[col][:, None, None] + f[None, None, :] * da
    e, a = np.broadcast_arrays(e, a)
    d = np.stack([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)], axis=-1).reshape(-1, 3)
    hits = caster.cast(o, d @ R.T, cfg.max_range_m)
    # the returned point (noise-free) along the pixel's nominal ray
    c = np.stack([np.cos(az[col]) * np.cos(el[row]), np.sin(az[col]) * np.cos(el[row]), np.sin(el[row])], axis=-1)
    p = o + (r0[:, None] * c) @ R.T
    dist = caster.surface_distance(hits.prim, np.repeat(p, S * S, axis=0)).reshape(idx.size, S * S)
    sigma = cfg.range_noise_a_m + cfg.range_noise_b_ppm * 1e-6 * r0
    return np.isfinite(r0) & (dist.min(axis=1) <= cfg.mixed_truth_k_sigma * sigma)


def simulate_scan(
    scene: Scene,
    T_world_scanner: np.ndarray,
    cfg: ScannerConfig,
    rng: np.random.Generator,
    index: int = 0,
    stamp_ns: int = 0,
    frame_id: str = "riegl_vz_socs",
    caster: RayCaster | None = None,
) -> Scan:
    """One scan from the true pose ``T_world_scanner``; points (float64, m) in the scanner frame.

    ``caster`` may be a prebuilt caster over ``scene.primitives`` (people are added per scan)."""
    R, o = T_world_scanner[:3, :3], T_world_scanner[:3, 3]
    n_people = scene.people_per_scan if cfg.people_per_scan is None else cfg.people_per_scan
    people = place_people(scene, n_people, o[:2], rng)
    n_static = len(scene.primitives)
    if caster is None:
        caster = RayCaster(scene.primitives)
    if people:
        caster = caster.extended(people)
    el, az = scan_grid(cfg)
    rows, cols = len(el), len(az)
    ce, se = np.cos(el), np.sin(el)
    ca, sa = np.cos(az), np.sin(az)
    # column-major: ray k = col * rows + row
    d = np.empty((cols, rows, 3))
    d[:, :, 0] = ca[:, None] * ce[None, :]
    d[:, :, 1] = sa[:, None] * ce[None, :]
    d[:, :, 2] = se[None, :]
    Dw = d.reshape(-1, 3) @ R.T  # world-frame ray directions
    del d
    hits = caster.cast(o, Dw, cfg.max_range_m)
    r_true = hits.range
    n = r_true.size
    label = np.zeros(n, np.uint8)
    label[hits.prim >= n_static] = LABEL_MOVING
    rng_meas = r_true.copy()

    # --- mixed pixels at depth discontinuities of the grid: a grid neighbour on another primitive
    # whose range differs by more than the jump threshold; the pixel takes a range between the
    # foreground and the background
    grid = np.where(np.isfinite(r_true), r_true, np.nan).reshape(cols, rows)
    gid = hits.prim.reshape(cols, rows)
    fg = grid.copy()
    bg = grid.copy()
    thr = cfg.edge_jump_m + cfg.edge_jump_rel * grid
    edge2 = np.zeros(grid.shape, bool)
    for shift, axis in ((1, 0), (-1, 0), (1, 1), (-1, 1)):
        g = np.roll(grid, shift, axis=axis)
        gi = np.roll(gid, shift, axis=axis)
        if axis == 1:  # no wrap across the vertical window
            sl = (slice(None), 0) if shift == 1 else (slice(None), -1)
            g[sl] = np.nan
        with np.errstate(invalid="ignore"):
            sep = np.abs(g - grid)
            jump = (gi != gid) & (sep > thr) & (sep <= cfg.mixed_max_separation_m)
        edge2 |= jump
        fg = np.where(jump, np.fmin(fg, g), fg)
        bg = np.where(jump, np.fmax(bg, g), bg)
    edge = edge2.reshape(-1)
    fg, bg = fg.reshape(-1), bg.reshape(-1)
    mixed = edge & (rng.random(n) < cfg.mixed_pixel_prob)
    mix_idx = np.nonzero(mixed)[0]
    w_mix = rng.uniform(0.1, 0.9, mix_idx.size)  # share of the background in the mixed echo
    rng_meas[mix_idx] = fg[mix_idx] + w_mix * (bg[mix_idx] - fg[mix_idx])
    label[mix_idx] = LABEL_MIXED
    # truth only (no generator draw, no range changed): a blend lying on a surface of its footprint
    on_surf = blend_on_surface(caster, o, R, el, az, mix_idx, rng_meas[mix_idx], cfg)
    label[mix_idx[on_surf]] = LABEL_BLEND
    w_full = np.zeros(n)
    w_full[mix_idx] = w_mix

    # --- flying points: spurious ranges along random rays (in front of any surface)
    fly = np.nonzero(rng.random(n) < cfg.flying_point_rate)[0]
    upper = np.where(np.isfinite(r_true[fly]), r_true[fly] * 0.95, 60.0)
    rng_meas[fly] = rng.uniform(cfg.min_range_m, np.maximum(upper, cfg.min_range_m + 0.1))
    label[fly] = LABEL_FLYING

    # --- kept returns, then noise (range, angles) drawn per return
    keep = np.isfinite(rng_meas) & (rng_meas >= cfg.min_range_m) & (rng_meas <= cfg.max_range_m)
    idx = np.nonzero(keep)[0]
    m = idx.size
    row = (idx % rows).astype(np.uint16)
    col = (idx // rows).astype(np.uint32)
    r0 = rng_meas[idx]
    r = r0 + rng.standard_normal(m) * (cfg.range_noise_a_m + cfg.range_noise_b_ppm * 1e-6 * r0)
    ang = math.radians(cfg.angular_noise_deg)
    a = az[col] + rng.standard_normal(m) * ang
    e = el[row] + rng.standard_normal(m) * ang
    ce_ = np.cos(e)
    pts = np.empty((m, 3))
    pts[:, 0] = r * ce_ * np.cos(a)
    pts[:, 1] = r * ce_ * np.sin(a)
    pts[:, 2] = r * np.sin(e)

    # --- reflectance (dB): surface value + Lambertian incidence term (not for retro-reflectors) -
    # fall-off with range + noise growing with range; pulse deviation: 0..8 on surfaces (higher at
    # grazing incidence), 20..80 for mixed pixels
    prim = hits.prim[idx]
    lab = label[idx]
    surf = np.array([p.reflectance_db for p in caster.primitives] + [-25.0])[prim]  # -1 -> -25 dB
    nrm = hits.normal[idx]
    dw = Dw[idx]
    cos_inc = np.clip(np.abs(nrm[:, 0] * dw[:, 0] + nrm[:, 1] * dw[:, 1] + nrm[:, 2] * dw[:, 2]), 0.05, 1.0)
    inc_term = np.where(surf > 0, 0.0, 10.0 * np.log10(cos_inc))
    refl_noise = rng.standard_normal(m)
    refl = (
        surf
        + inc_term
        - cfg.reflectance_falloff_db_per_100m * r / 100.0
        + cfg.reflectance_noise_db * (1.0 + r / 100.0) * refl_noise
    )
    is_fly, is_mix = lab == LABEL_FLYING, (lab == LABEL_MIXED) | (lab == LABEL_BLEND)
    refl = np.where(is_fly, -25.0 + 3.0 * refl_noise, refl)
    refl = np.where(is_mix, refl - 3.0 - 3.0 * w_full[idx], refl)
    dev = np.clip(rng.gamma(2.0, 1.0, m) + 3.0 * (1.0 - cos_inc), 0.0, 8.0)
    odd = np.nonzero(is_fly | is_mix)[0]
    dev[odd] = rng.uniform(20.0, 80.0, odd.size) * np.where(is_fly[odd], 0.7, 1.0)

    attrs = {
        "reflectance": refl.astype(np.float32),
        "deviation": dev.astype(np.float32),
        "label": lab,
        "ring": row,
        "column": col,
    }
    return Scan(
        index=index, stamp_ns=int(stamp_ns), points=pts, frame_id=frame_id, attributes=attrs, grid_shape=(rows, cols)
    )
