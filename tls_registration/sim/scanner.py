"""Laser scanner model: scan pattern, noise, artefacts (the default: a RIEGL VZ-like TLS).

A scan is a grid of ``rows`` elevations x ``cols`` azimuths in the *scanner frame* (x forward at
azimuth 0, z up of the instrument), ordered column by column (the line-scanning mirror sweeps the
elevations, the head turns in azimuth).  Patterns (``ScannerConfig.pattern``): ``sphere`` (the full
turn of the head over the elevation window), ``half_sphere`` (an azimuth window centred on x forward,
``azimuth_span_deg``: a scanner that sees the front only) and ``multibeam`` (a spinning multi-beam lidar:
one row per beam at the beam's fixed elevation, ``beam_elevations_deg``).  Named and random scanner
profiles: ``sim/scanner_profiles.py``.  Only rays with a return are kept; ``ring`` (row) and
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
    "PATTERNS",
    "range_sigma",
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
    "true_range_sigma",
]

LABEL_SURFACE, LABEL_MIXED, LABEL_FLYING, LABEL_MOVING, LABEL_BLEND = 0, 1, 2, 3, 4


@dataclass
class ScannerConfig:
    """Scanner parameters (angles in degrees, distances in metres).

    points_per_scan: if set, the angular step is derived so that the full grid has about this many
        rays (``angular_step_deg`` is then ignored).
    elev_min_deg / elev_max_deg: vertical window (from horizontal); the lower bound is the tripod
        shadow: nothing is measured below it.
    range_noise_a_m + range_noise_b_ppm * 1e-6 * range: 1-sigma range noise (along the ray) at normal
        incidence; ``range_noise_incidence`` = c scales it at incidence angle alpha (between the ray and
        the surface normal) by ``1 + c (1 / cos(alpha) - 1)`` (c = 1: the 1/cos law of the elongated
        footprint, Soudarissanane et al. 2011; 1/cos capped at 1/cos(80 deg)): see :func:`range_sigma`.
    pattern: ``sphere`` | ``half_sphere`` | ``multibeam`` (module docstring); ``azimuth_span_deg``: the
        azimuth window of ``half_sphere`` (centred on azimuth 0); ``beam_elevations_deg``: the beams of
        ``multibeam`` (degrees from horizontal; the elevation window is then ignored and the angular step
        is the azimuth step).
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
    range_noise_incidence: float = 0.0
    pattern: str = "sphere"
    azimuth_span_deg: float = 360.0
    beam_elevations_deg: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.pattern not in PATTERNS:
            raise ValueError(f"scanner pattern {self.pattern!r}: one of {', '.join(PATTERNS)}")
        if self.pattern == "multibeam" and not self.beam_elevations_deg:
            raise ValueError("scanner pattern 'multibeam' needs beam_elevations_deg")
        if not 0.0 < self.azimuth_span_deg <= 360.0:
            raise ValueError(f"azimuth_span_deg {self.azimuth_span_deg}: in (0, 360]")

    @property
    def az_span_deg(self) -> float:
        """The azimuth window actually swept (360 but for ``half_sphere``)."""
        return self.azimuth_span_deg if self.pattern == "half_sphere" else 360.0

    def grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the scan grid."""
        if self.pattern == "multibeam":
            rows = len(self.beam_elevations_deg)
            if self.points_per_scan:
                return rows, max(int(round(self.points_per_scan / rows)), 1)
            return rows, max(int(round(360.0 / self.angular_step_deg)), 1)
        span = self.elev_max_deg - self.elev_min_deg
        az_span = self.az_span_deg
        if self.points_per_scan:
            step = math.sqrt(az_span * span / float(self.points_per_scan))
        else:
            step = self.angular_step_deg
        return max(int(round(span / step)), 1), max(int(round(az_span / step)), 1)

    def angular_steps_deg(self) -> tuple[float, float]:
        """(vertical, horizontal) grid step, degrees (vertical: the mean beam spacing of ``multibeam``)."""
        rows, cols = self.grid_shape()
        if self.pattern == "multibeam":
            b = sorted(self.beam_elevations_deg)
            dv = (b[-1] - b[0]) / max(len(b) - 1, 1)
        else:
            dv = (self.elev_max_deg - self.elev_min_deg) / rows
        return dv, self.az_span_deg / cols


PATTERNS = ("sphere", "half_sphere", "multibeam")
#: 1/cos(incidence) is capped here (80 deg): beyond, the footprint model breaks down (and few returns)
_MAX_INCIDENCE_FACTOR = 1.0 / math.cos(math.radians(80.0))


def range_sigma(cfg: ScannerConfig, r, cos_inc=None):
    """1-sigma range noise (m, along the ray) of returns at range ``r`` and incidence cosine ``cos_inc``
    (None: normal incidence): ``(a + b r) (1 + c (min(1 / cos, 1 / cos 80deg) - 1))``, the model the
    simulator draws from (the truth a noise estimate is compared with)."""
    s = cfg.range_noise_a_m + cfg.range_noise_b_ppm * 1e-6 * np.asarray(r, float)
    if cfg.range_noise_incidence and cos_inc is not None:
        inv_cos = np.minimum(1.0 / np.maximum(np.abs(np.asarray(cos_inc, float)), 1e-9), _MAX_INCIDENCE_FACTOR)
        s = s * (1.0 + cfg.range_noise_incidence * (inv_cos - 1.0))
    return s


def scan_grid(cfg: ScannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Nominal elevations (rows,) and azimuths (cols,) of the grid, radians (cell centres)."""
    rows, cols = cfg.grid_shape()
    if cfg.pattern == "multibeam":
        el = np.radians(np.sort(np.asarray(cfg.beam_elevations_deg, float)))
    else:
        e0, e1 = math.radians(cfg.elev_min_deg), math.radians(cfg.elev_max_deg)
        el = e0 + (np.arange(rows) + 0.5) * (e1 - e0) / rows
    if cfg.pattern == "half_sphere":
        w = math.radians(cfg.azimuth_span_deg)
        az = -0.5 * w + (np.arange(cols) + 0.5) * (w / cols)
    else:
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
    da = 2 * math.pi / cols if cfg.pattern != "half_sphere" else math.radians(cfg.azimuth_span_deg) / cols
    row, col = idx % rows, idx // rows
    S = max(int(cfg.mixed_truth_subrays), 1)
    f = (np.arange(S) + 0.5) / S - 0.5
    if cfg.pattern == "multibeam":  # a beam's footprint: about the azimuth step in both directions
        de = da
    e = el[row][:, None, None] + f[None, :, None] * de
    a = az[col][:, None, None] + f[None, None, :] * da
    e, a = np.broadcast_arrays(e, a)
    d = np.stack([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)], axis=-1).reshape(-1, 3)
    hits = caster.cast(o, d @ R.T, cfg.max_range_m)
    # the returned point (noise-free) along the pixel's nominal ray
    c = np.stack([np.cos(az[col]) * np.cos(el[row]), np.sin(az[col]) * np.cos(el[row]), np.sin(el[row])], axis=-1)
    p = o + (r0[:, None] * c) @ R.T
    dist = caster.surface_distance(hits.prim, np.repeat(p, S * S, axis=0)).reshape(idx.size, S * S)
    sigma = range_sigma(cfg, r0)  # at normal incidence: the narrower band (a blend counts as mixed sooner)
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

    ``caster`` may be a prebuilt caster over ``scene.primitives`` (people are added per scan).

    The steps, drawing from ``rng`` in this order: people placed; the grid's rays cast; mixed pixels at
    the grid's depth discontinuities; flying points; the kept returns with their range and angle noise;
    reflectance and pulse deviation."""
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
    Dw = _ray_directions(el, az, R)
    hits = caster.cast(o, Dw, cfg.max_range_m)
    r_true = hits.range
    n = r_true.size
    label = np.zeros(n, np.uint8)
    label[hits.prim >= n_static] = LABEL_MOVING
    rng_meas = r_true.copy()
    edge, fg, bg = _depth_edges(r_true, hits.prim, rows, cols, cfg)
    w_full = _mix_pixels(edge, fg, bg, rng_meas, label, caster, o, R, el, az, cfg, rng)
    _add_flying_points(r_true, rng_meas, label, cfg, rng)
    idx, row, col, r, cos_inc, pts = _measure_returns(rng_meas, hits, Dw, el, az, rows, cfg, rng)
    lab = label[idx]
    refl, dev = _reflectance_and_deviation(caster, hits.prim[idx], lab, r, cos_inc, w_full[idx], cfg, rng)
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


def _ray_directions(el: np.ndarray, az: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The world-frame directions of the grid's rays, column-major: ray k = col * rows + row."""
    rows, cols = len(el), len(az)
    ce, se = np.cos(el), np.sin(el)
    ca, sa = np.cos(az), np.sin(az)
    d = np.empty((cols, rows, 3))
    d[:, :, 0] = ca[:, None] * ce[None, :]
    d[:, :, 1] = sa[:, None] * ce[None, :]
    d[:, :, 2] = se[None, :]
    return d.reshape(-1, 3) @ R.T


def _depth_edges(r_true: np.ndarray, prim: np.ndarray, rows: int, cols: int, cfg: ScannerConfig):
    """The grid's depth discontinuities: a ray whose grid neighbour lies on another primitive at a range
    differing by more than the jump threshold (``edge_jump_m + edge_jump_rel r``) and at most
    ``mixed_max_separation_m``. Neighbours along the azimuth (wrapping round the full turn, not across a
    half sphere's window) and along the elevation (not across the vertical window; the separate beams of
    a multi-beam lidar do not share a footprint, so no mixing across rings). Returns per ray: on an edge,
    and the nearest (foreground) and farthest (background) range among it and its jumping neighbours."""
    grid = np.where(np.isfinite(r_true), r_true, np.nan).reshape(cols, rows)
    gid = prim.reshape(cols, rows)
    fg = grid.copy()
    bg = grid.copy()
    thr = cfg.edge_jump_m + cfg.edge_jump_rel * grid
    edge2 = np.zeros(grid.shape, bool)
    shifts = ((1, 0), (-1, 0)) if cfg.pattern == "multibeam" else ((1, 0), (-1, 0), (1, 1), (-1, 1))
    for shift, axis in shifts:
        g = np.roll(grid, shift, axis=axis)
        gi = np.roll(gid, shift, axis=axis)
        if axis == 1:  # no wrap across the vertical window
            sl = (slice(None), 0) if shift == 1 else (slice(None), -1)
            g[sl] = np.nan
        elif cfg.pattern == "half_sphere":  # nor across the azimuth window
            g[0 if shift == 1 else -1, :] = np.nan
        with np.errstate(invalid="ignore"):
            sep = np.abs(g - grid)
            jump = (gi != gid) & (sep > thr) & (sep <= cfg.mixed_max_separation_m)
        edge2 |= jump
        fg = np.where(jump, np.fmin(fg, g), fg)
        bg = np.where(jump, np.fmax(bg, g), bg)
    return edge2.reshape(-1), fg.reshape(-1), bg.reshape(-1)


def _mix_pixels(edge, fg, bg, rng_meas, label, caster, o, R, el, az, cfg: ScannerConfig, rng) -> np.ndarray:
    """Mixed pixels: an edge ray becomes one with ``mixed_pixel_prob``, its range fg + w (bg - fg) with the
    background's share w uniform in 0.1..0.9 (``rng_meas`` and ``label`` changed in place); a blend that
    lies on a surface of its footprint is labelled so (truth only: no draw, no range changed). Returns w
    per ray (0 where not mixed)."""
    n = rng_meas.size
    mixed = edge & (rng.random(n) < cfg.mixed_pixel_prob)
    mix_idx = np.nonzero(mixed)[0]
    w_mix = rng.uniform(0.1, 0.9, mix_idx.size)  # share of the background in the mixed echo
    rng_meas[mix_idx] = fg[mix_idx] + w_mix * (bg[mix_idx] - fg[mix_idx])
    label[mix_idx] = LABEL_MIXED
    on_surf = blend_on_surface(caster, o, R, el, az, mix_idx, rng_meas[mix_idx], cfg)
    label[mix_idx[on_surf]] = LABEL_BLEND
    w_full = np.zeros(n)
    w_full[mix_idx] = w_mix
    return w_full


def _add_flying_points(r_true, rng_meas, label, cfg: ScannerConfig, rng) -> None:
    """Flying points: with ``flying_point_rate`` a ray takes a spurious range, uniform from the minimum
    range to in front of its surface (to 60 m without one); ``rng_meas`` and ``label`` changed in place."""
    fly = np.nonzero(rng.random(rng_meas.size) < cfg.flying_point_rate)[0]
    upper = np.where(np.isfinite(r_true[fly]), r_true[fly] * 0.95, 60.0)
    rng_meas[fly] = rng.uniform(cfg.min_range_m, np.maximum(upper, cfg.min_range_m + 0.1))
    label[fly] = LABEL_FLYING


def _measure_returns(rng_meas, hits, Dw, el, az, rows: int, cfg: ScannerConfig, rng):
    """The kept returns (a finite range within the scanner's limits) with their noise drawn per return:
    range noise :func:`range_sigma` at the range and incidence, angular noise ``angular_noise_deg`` on
    azimuth and elevation. Returns the rays' indices, ring and column, the noisy range, the incidence
    cosine (clipped to 0.05) and the points in the scanner frame."""
    keep = np.isfinite(rng_meas) & (rng_meas >= cfg.min_range_m) & (rng_meas <= cfg.max_range_m)
    idx = np.nonzero(keep)[0]
    m = idx.size
    row = (idx % rows).astype(np.uint16)
    col = (idx // rows).astype(np.uint32)
    r0 = rng_meas[idx]
    nrm = hits.normal[idx]
    dw = Dw[idx]
    cos_inc = np.clip(np.abs(nrm[:, 0] * dw[:, 0] + nrm[:, 1] * dw[:, 1] + nrm[:, 2] * dw[:, 2]), 0.05, 1.0)
    r = r0 + rng.standard_normal(m) * range_sigma(cfg, r0, cos_inc)
    ang = math.radians(cfg.angular_noise_deg)
    a = az[col] + rng.standard_normal(m) * ang
    e = el[row] + rng.standard_normal(m) * ang
    ce_ = np.cos(e)
    pts = np.empty((m, 3))
    pts[:, 0] = r * ce_ * np.cos(a)
    pts[:, 1] = r * ce_ * np.sin(a)
    pts[:, 2] = r * np.sin(e)
    return idx, row, col, r, cos_inc, pts


def _reflectance_and_deviation(caster, prim, lab, r, cos_inc, w_mix, cfg: ScannerConfig, rng):
    """Reflectance (dB): the surface's value + a Lambertian incidence term (not for retro-reflectors) -
    a fall-off with range + noise growing with range (flying points about -25 dB, mixed pixels lower by
    their background share). Pulse deviation: 0..8 on surfaces (higher at grazing incidence), 20..80 for
    mixed pixels (0.7 of that for flying points)."""
    m = r.size
    surf = np.array([p.reflectance_db for p in caster.primitives] + [-25.0])[prim]  # -1 -> -25 dB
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
    refl = np.where(is_mix, refl - 3.0 - 3.0 * w_mix, refl)
    dev = np.clip(rng.gamma(2.0, 1.0, m) + 3.0 * (1.0 - cos_inc), 0.0, 8.0)
    odd = np.nonzero(is_fly | is_mix)[0]
    dev[odd] = rng.uniform(20.0, 80.0, odd.size) * np.where(is_fly[odd], 0.7, 1.0)
    return refl, dev


def true_range_sigma(
    scan: Scan, cfg: ScannerConfig, scene: Scene, T_world_scanner: np.ndarray, caster: RayCaster | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The truth of a simulated scan's noise: per point, the 1-sigma range noise the simulator drew it
    with (:func:`range_sigma` at its range and the incidence of its nominal ray on the static scene) and
    the incidence cosine.  Recomputed by casting the points' nominal rays (``ring`` / ``column``) again:
    no generator draw, so the scan is unchanged; points off the static scene (people, flying points) get
    the cosine of what their ray hits behind them (the caller masks them by ``label``)."""
    el, az = scan_grid(cfg)
    row = scan.attributes["ring"].astype(np.int64)
    col = scan.attributes["column"].astype(np.int64)
    e, a = el[row], az[col]
    d = np.stack([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)], axis=-1)
    R, o = T_world_scanner[:3, :3], T_world_scanner[:3, 3]
    Dw = d @ R.T
    hits = (caster or RayCaster(scene.primitives)).cast(o, Dw, cfg.max_range_m)
    cos_inc = np.clip(np.abs(np.sum(hits.normal * Dw, axis=1)), 0.05, 1.0)
    cos_inc = np.where(hits.prim >= 0, cos_inc, 1.0)
    r = np.linalg.norm(scan.points, axis=1)
    return range_sigma(cfg, r, cos_inc), cos_inc
