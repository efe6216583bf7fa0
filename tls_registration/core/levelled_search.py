"""The hypotheses of the global registration (core/global_search.py): a levelled 4-DOF search for
``T_target_source`` without a start, ranked by the correlation score.

Method (levelled 4-DOF search: yaw + 3 translations)
----------------------------------------------------
TLS setups are levelled: roll and pitch come from the inclinometer (the scan frames are levelled
within ~0.05 deg, or the caller passes the levelling rotations ``T_level_*``).  So only the yaw and
the translation are unknown.

1. *Features.*  Both scans, levelled, are split by the direction of their voxel normals: *walls*
   (vertical surfaces, ``|n_z| <= 0.5``) and *floors* (horizontal surfaces, ``|n_z| >= 0.85``).  The
   walls are projected onto a horizontal 2-D grid of ``cell_m`` cells (binary occupancy: a wall
   seen from both setups occupies the same cells however tall it is and however densely each scanner
   sampled it); the target's grid is smoothed by a Gaussian of ``blur_cells`` so that a yaw between
   two grid yaws and the cell quantisation still correlate.
2. *Yaw x translation.*  For every yaw of a ``yaw_step_deg`` grid the source walls are rotated, gridded
   and cross-correlated with the target's grid by FFT (``scipy.fft.rfft2``; the target's transform is
   computed once and reused for every yaw; both grids are zero-padded to target + source extent so
   the correlation does not wrap).  The best ``peaks_per_yaw`` peaks (at least ``min_peak_sep_m``
   apart) of each yaw are kept with a sub-cell (parabolic) refinement.
3. *Height.*  For every kept hypothesis the height offset is the peak of the 1-D correlation of the
   floors' heights (0.05 m bins), restricted to the source floor voxels that fall onto target floor
   cells in plan.
4. *Ranking.*  Hypotheses are ranked by the correlation score (the number of source wall cells that
   land on target walls); near-duplicates (within ``nms_yaw_deg`` and ``nms_dist_m`` of a better one)
   are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sfft
from scipy.ndimage import gaussian_filter
from scipy.spatial.transform import Rotation

from . import icp
from .config import NON_NEGATIVE, POSITIVE, load_section
from .transforms import make_T
from .voxels import VoxelCloud

__all__ = ["GlobalSearchConfig", "Hypothesis", "global_hypotheses"]


@dataclass
class GlobalSearchConfig:
    """Settings of :func:`global_register` (all lengths in metres).

    cell_m: plan grid cell of the wall occupancy (at least two voxels; grown so the padded grid has at most
        ``max_grid`` cells per side).  yaw_step_deg: yaw grid.  blur_cells: Gaussian sigma (cells) of
        the target grid.  max_range_m: features farther than this from their scanner are ignored.
    peaks_per_yaw, min_peak_sep_m: translation peaks kept per yaw.  n_hypotheses: returned.
    nms_yaw_deg, nms_dist_m: duplicate suppression.  z_bin_m, max_dz_m: height correlation.
    n_verify: hypotheses verified with the ICP in :func:`global_then_icp`.
    icp_coarse_distance_m: the ICP's first correspondence distance from a hypothesis (>= the
        hypothesis error: half a yaw step at the range of the scan plus a cell).
    ambiguity_score_ratio, ambiguity_overlap_ratio: the ambiguity test of :func:`global_then_icp`: after
        an accepted hypothesis the others among the ``n_verify`` scoring at least ``ambiguity_score_ratio``
        of its score are verified too; one that the ICP accepts at a pose its covariance does not cover,
        with at least ``ambiguity_overlap_ratio`` of the accepted one's overlap, makes the result ambiguous
        (the overlap fraction is no measure of which fits better: in a plain hall the 180-degree twin of a
        pair can match more of the source than the true pose, the source's dense near field landing on the
        target's).
    symmetry_test: the symmetry test of :func:`global_then_icp` on an accepted result without a prior (its
        twins under turns about the centre of the target's walls, verified by the ICP; one that fits without
        a conflict makes the result ambiguous).  Off only to show what it prevents (bench/bench_ambiguity.py).
    """

    cell_m: float = field(default=0.2, metadata=POSITIVE)
    max_grid: int = field(default=512, metadata={"min": 8})
    yaw_step_deg: float = field(default=2.5, metadata=POSITIVE)
    blur_cells: float = field(default=0.8, metadata=NON_NEGATIVE)
    max_range_m: float = field(default=60.0, metadata=POSITIVE)
    border_deg: float = field(default=12.0, metadata=NON_NEGATIVE)
    peaks_per_yaw: int = field(default=2, metadata={"min": 1})
    min_peak_sep_m: float = field(default=1.0, metadata=NON_NEGATIVE)
    n_hypotheses: int = field(default=8, metadata={"min": 1})
    nms_yaw_deg: float = field(default=6.0, metadata=NON_NEGATIVE)
    nms_dist_m: float = field(default=1.0, metadata=NON_NEGATIVE)
    z_bin_m: float = field(default=0.05, metadata=POSITIVE)
    max_dz_m: float = field(default=5.0, metadata=NON_NEGATIVE)
    n_verify: int = field(default=6, metadata={"min": 1})
    icp_coarse_distance_m: float = field(default=1.5, metadata=POSITIVE)
    ambiguity_score_ratio: float = field(default=0.6, metadata=NON_NEGATIVE)
    ambiguity_overlap_ratio: float = field(default=0.25, metadata=NON_NEGATIVE)
    symmetry_test: bool = True

    @classmethod
    def from_dict(cls, d: dict | None) -> GlobalSearchConfig:
        return load_section(cls, d, "network.global_search_params")


@dataclass
class Hypothesis:
    """One candidate ``T_target_source`` with the yaw (deg, in the levelled frames) and its score."""

    T: np.ndarray
    yaw_deg: float
    score: float
    translation: np.ndarray


# ------------------------------------------------------------------------------------ features


def _cloud_of(target) -> tuple[np.ndarray, np.ndarray]:
    """Centroids and normals of a ReferenceModel (its planes) or a VoxelCloud (its planar voxels)."""
    if isinstance(target, icp.ReferenceModel):
        return target.fine.centroids, target.fine.normals
    # the same planes the ICP uses (sparse far voxels borrow the normal of a planar ancestor), so
    # source and target features are alike
    c, n, _ = icp.voxel_planes(target, 4, 0.04, True)
    return c, n


def _level_rotation(T_level) -> np.ndarray:
    if T_level is None:
        return np.eye(3)
    T_level = np.asarray(T_level, float)
    return T_level[:3, :3] if T_level.shape == (4, 4) else T_level


def _estimate_level(n: np.ndarray) -> np.ndarray:
    """Rotation levelling a scan from its near-horizontal surfaces (used when roll/pitch are unknown):
    the mean of the normals within 20 deg of the frame's z axis (sign-aligned) becomes +z."""
    nz = n[:, 2]
    m = np.abs(nz) >= np.cos(np.radians(20.0))
    if m.sum() < 20:
        return np.eye(3)
    up = (n[m] * np.sign(nz[m])[:, None]).mean(axis=0)
    up /= np.linalg.norm(up)
    ax = np.cross(up, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(ax), float(up[2])
    if s < 1e-12:
        return np.eye(3)
    return Rotation.from_rotvec(ax / s * np.arctan2(s, c)).as_matrix()


@dataclass
class _Features:
    walls: np.ndarray  # (n, 2) plan positions of wall samples (levelled frame)
    az: np.ndarray  # (n,) azimuth (rad) of their normals (towards the scanner)
    floors: np.ndarray  # (m, 3) floor samples (levelled frame)


def _features(c: np.ndarray, n: np.ndarray, R_level: np.ndarray, cfg: GlobalSearchConfig, dedupe_m: float) -> _Features:
    p = c @ R_level.T
    nl = n @ R_level.T
    near = np.linalg.norm(p, axis=1) <= cfg.max_range_m
    p, nl = p[near], nl[near]
    az = np.abs(nl[:, 2])
    wm = az <= 0.5
    w = p[wm, :2]
    wa = np.arctan2(nl[wm, 1], nl[wm, 0])
    f = p[az >= 0.85]
    # one sample per dedupe cell in plan and normal sector: the grid is binary anyway, and fewer
    # samples rotate faster
    if len(w):
        k = np.floor(w / dedupe_m).astype(np.int64)
        sec = np.floor((np.degrees(wa) % 360.0) / 30.0).astype(np.int64)
        _, first = np.unique((k[:, 0] * 1_000_003 + k[:, 1]) * 16 + sec, return_index=True)
        w, wa = w[first], wa[first]
    return _Features(np.ascontiguousarray(w), wa, np.ascontiguousarray(f))


_SECTORS = 4  # signed normal-azimuth channels, centred on 0, 90, 180, 270 deg


def _sector(az_deg: np.ndarray) -> np.ndarray:
    return (np.floor(((az_deg + 180.0 / _SECTORS) % 360.0) / (360.0 / _SECTORS))).astype(np.int64) % _SECTORS


def _grid(xy: np.ndarray, origin: np.ndarray, cell: float, shape: tuple[int, int]) -> np.ndarray:
    g = np.zeros(shape, np.float32)
    if len(xy):
        ij = np.floor((xy - origin) / cell).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] < shape[1])
        g[ij[ok, 0], ij[ok, 1]] = 1.0
    return g


def _subcell(C: np.ndarray, i: int, j: int) -> tuple[float, float]:
    """Parabolic sub-cell offset of a correlation peak (circular neighbours)."""
    n0, n1 = C.shape

    def off(a, b, c):
        den = a - 2 * b + c
        return 0.0 if abs(den) < 1e-12 else float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))

    return (off(C[(i - 1) % n0, j], C[i, j], C[(i + 1) % n0, j]), off(C[i, (j - 1) % n1], C[i, j], C[i, (j + 1) % n1]))


def _height(
    src_f: np.ndarray, tgt_f: np.ndarray, R2: np.ndarray, t2: np.ndarray, cell: float, cfg: GlobalSearchConfig
) -> float:
    """Height offset (target - source) from the 1-D correlation of the floors' heights, using the
    source floor samples that land on target floor cells in plan."""
    if len(src_f) < 10 or len(tgt_f) < 10:
        return 0.0
    xy = src_f[:, :2] @ R2.T + t2
    tk = np.floor(tgt_f[:, :2] / cell).astype(np.int64)
    sk = np.floor(xy / cell).astype(np.int64)
    tset = np.unique(tk[:, 0] * 1_000_003 + tk[:, 1])
    skk = sk[:, 0] * 1_000_003 + sk[:, 1]
    pos = np.clip(np.searchsorted(tset, skk), 0, len(tset) - 1)
    m = tset[pos] == skk
    zs = src_f[m, 2] if m.sum() >= 10 else src_f[:, 2]
    zt = tgt_f[:, 2]
    b = cfg.z_bin_m
    lo = min(zs.min(), zt.min()) - cfg.max_dz_m
    nb = int(np.ceil((max(zs.max(), zt.max()) + cfg.max_dz_m - lo) / b)) + 1
    hs = np.bincount(((zs - lo) / b).astype(np.int64), minlength=nb)[:nb].astype(float)
    ht = np.bincount(((zt - lo) / b).astype(np.int64), minlength=nb)[:nb].astype(float)
    hs, ht = np.sqrt(hs), np.sqrt(ht)  # a big floor must not outvote the ceiling entirely
    L = sfft.next_fast_len(2 * nb)
    cc = sfft.irfft(sfft.rfft(ht, L) * np.conj(sfft.rfft(hs, L)), L)
    kmax = int(round(cfg.max_dz_m / b))
    lags = np.r_[np.arange(0, kmax + 1), np.arange(-kmax, 0)]
    vals = cc[lags % L]
    k = int(np.argmax(vals))
    return float(lags[k] * b)


# ------------------------------------------------------------------------------------ search


def global_hypotheses(
    source: VoxelCloud,
    target,
    config: GlobalSearchConfig | dict | None = None,
    roll_pitch_known: bool = True,
    T_level_source=None,
    T_level_target=None,
    window=None,
) -> list[Hypothesis]:
    """The ranked hypotheses (with yaw and score) behind :func:`global_register`.

    ``window`` = (T_prior, yaw_half_deg, radius_m): search only the prior's confidence region - the
    yaws within ``yaw_half_deg`` of the prior's (in the levelled frames) and the plan translations
    within ``radius_m`` of its (a box of that half-width).  A scene with repeated structure (rooms in
    a row, a column grid) has its best correlation peaks elsewhere; near a determined prior only the
    peaks the prior allows matter.

    Steps: the levelled wall and floor features on one grid (:func:`_levelled_features`), the target's
    spectra per normal-azimuth sector (:func:`_target_spectra`), the yaws and lags the window allows
    (:func:`_window_search`), the peaks of each yaw (:func:`_yaw_peaks`), then ranking with the height
    (:func:`_ranked`)."""
    cfg = (
        config
        if isinstance(config, GlobalSearchConfig)
        else GlobalSearchConfig.from_dict(config if isinstance(config, dict) else None)
    )
    feats = _levelled_features(source, target, cfg, roll_pitch_known, T_level_source, T_level_target)
    if feats is None:
        return []
    ft0, fs0, Rls, Rlt, cell, t_lo, t_hi, r_s = feats
    nt_cells = np.ceil((t_hi - t_lo) / cell).astype(int) + 2
    ns_cells = int(np.ceil(2 * r_s / cell)) + 2
    shape = tuple(int(sfft.next_fast_len(int(a) + ns_cells, real=True)) for a in nt_cells)
    FT = _target_spectra(ft0, t_lo, cell, shape, cfg)
    s_origin = np.array([-r_s, -r_s])
    yaws = np.arange(0.0, 360.0, cfg.yaw_step_deg)
    allowed = None
    if window is not None:
        yaws, allowed = _window_search(window, Rls, Rlt, t_lo - s_origin, cell, shape, cfg)
        if not allowed.any():
            return []
    raw = []
    for yaw in yaws:
        raw += _yaw_peaks(float(yaw), fs0, FT, t_lo, s_origin, cell, shape, allowed, cfg)
    return _ranked(raw, fs0, ft0, Rls, Rlt, cell, cfg)


def _levelled_features(
    source: VoxelCloud, target, cfg: GlobalSearchConfig, roll_pitch_known, T_level_source, T_level_target
):
    """(target features, source features, levelling rotations of source and target, grid cell, the target
    walls' plan bounds, the source walls' radius), or None when a scan is empty or has too few walls.  The
    cell is ``cell_m``, never finer than two voxels, and coarser when the padded target + source extent
    would exceed ``max_grid`` cells per side (the features are then made again at that cell; the bounds and
    radius stay those of the first features, which size the grid)."""
    cs, ns = _cloud_of(source)
    ct, nt = _cloud_of(target)
    Rls, Rlt = _level_rotation(T_level_source), _level_rotation(T_level_target)
    if not roll_pitch_known:
        if T_level_source is None:
            Rls = _estimate_level(ns)
        if T_level_target is None:
            Rlt = _estimate_level(nt)
    if len(cs) == 0 or len(ct) == 0:
        return None
    # grid: padded target + source extent, at most max_grid cells per side
    cell = max(cfg.cell_m, 2.0 * float(source.voxel_size))  # never finer than two voxels
    ft0 = _features(ct, nt, Rlt, cfg, cell / 3.0)
    fs0 = _features(cs, ns, Rls, cfg, cell / 3.0)
    if len(ft0.walls) < 10 or len(fs0.walls) < 10:
        return None
    t_lo, t_hi = ft0.walls.min(axis=0), ft0.walls.max(axis=0)
    r_s = float(np.linalg.norm(fs0.walls, axis=1).max())  # rotated source stays in this disc
    ext = (t_hi - t_lo) + 2 * r_s
    if ext.max() / cell + 4 > cfg.max_grid:
        cell = float(ext.max() / (cfg.max_grid - 4))
        ft0 = _features(ct, nt, Rlt, cfg, cell / 3.0)
        fs0 = _features(cs, ns, Rls, cfg, cell / 3.0)
    return ft0, fs0, Rls, Rlt, cell, t_lo, t_hi, r_s


def _target_spectra(ft0: _Features, t_lo: np.ndarray, cell: float, shape, cfg: GlobalSearchConfig) -> list:
    """The target's wall grid per normal-azimuth sector, blurred by ``blur_cells``, as its 2-D real FFT
    (computed once, reused for every yaw).  A wall within ``border_deg`` of a sector border goes into both."""
    azt = np.degrees(ft0.az)
    st_main = _sector(azt)
    st_lo, st_hi = _sector(azt - cfg.border_deg), _sector(azt + cfg.border_deg)
    FT = []
    for ch in range(_SECTORS):
        m = (st_main == ch) | (st_lo == ch) | (st_hi == ch)
        T = _grid(ft0.walls[m], t_lo, cell, shape)
        if cfg.blur_cells > 0:
            T = gaussian_filter(T, cfg.blur_cells, mode="constant")
        FT.append(sfft.rfft2(T, workers=-1))
    return FT


def _window_search(window, Rls, Rlt, base: np.ndarray, cell: float, shape, cfg: GlobalSearchConfig):
    """(yaws, allowed lags) of the prior's window: the yaw grid around the prior's yaw in the levelled frames
    (``yaw_half_deg`` each side), and a mask over the flattened correlation of the signed lags whose plan
    translation ``base + cell * lag`` lies within ``radius_m`` (+ one cell) of the prior's."""
    # the prior in the levelled frames: R_lt_ls = Rlt R Rls^T, t_lt = Rlt t
    T_pr, yaw_half, radius = window
    M = Rlt @ np.asarray(T_pr, float)[:3, :3] @ Rls.T
    yaw0 = float(np.degrees(np.arctan2(M[1, 0], M[0, 0])))
    t0 = (Rlt @ np.asarray(T_pr, float)[:3, 3])[:2]
    n_half = int(np.ceil(min(yaw_half, 180.0) / cfg.yaw_step_deg))
    yaws = (yaw0 + cfg.yaw_step_deg * np.arange(-n_half, n_half + 1)) % 360.0
    # the signed lags whose translation lies within the window (t2 = t_lo - s_origin + cell lag)
    li = np.arange(shape[0])
    li = np.where(li <= shape[0] // 2, li, li - shape[0])
    lj = np.arange(shape[1])
    lj = np.where(lj <= shape[1] // 2, lj, lj - shape[1])
    allowed = (
        (np.abs(base[0] + cell * li - t0[0]) <= radius + cell)[:, None]
        & (np.abs(base[1] + cell * lj - t0[1]) <= radius + cell)[None, :]
    ).ravel()
    return yaws, allowed


def _yaw_peaks(yaw: float, fs0: _Features, FT: list, t_lo, s_origin, cell: float, shape, allowed, cfg) -> list:
    """The best ``peaks_per_yaw`` correlation peaks (at least ``min_peak_sep_m`` apart, within ``allowed``)
    of the source walls rotated by ``yaw``: [(score, yaw, R2, plan translation with sub-cell refinement)]."""
    sep = max(1, int(round(cfg.min_peak_sep_m / cell)))
    a = np.radians(yaw)
    R2 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    xy = fs0.walls @ R2.T
    sec = _sector(np.degrees(fs0.az) + yaw)
    acc = None
    for ch in range(_SECTORS):
        S = _grid(xy[sec == ch], s_origin, cell, shape)
        P = FT[ch] * np.conj(sfft.rfft2(S, workers=-1))
        acc = P if acc is None else acc + P
    C = sfft.irfft2(acc, s=shape, workers=-1)
    flat = C.ravel() if allowed is None else np.where(allowed, C.ravel(), -np.inf)
    top = np.argpartition(flat, -64)[-64:]
    top = top[np.argsort(flat[top])[::-1]]
    kept: list[tuple[int, int]] = []
    raw = []
    for idx in top:
        i, j = divmod(int(idx), shape[1])
        if any(
            min(abs(i - p) % shape[0], -abs(i - p) % shape[0]) <= sep
            and min(abs(j - q) % shape[1], -abs(j - q) % shape[1]) <= sep
            for p, q in kept
        ):
            continue
        if not np.isfinite(flat[idx]):
            break
        kept.append((i, j))
        di, dj = _subcell(C, i, j)
        # circular lag -> signed lag
        li = i if i <= shape[0] // 2 else i - shape[0]
        lj = j if j <= shape[1] // 2 else j - shape[1]
        t2 = t_lo - s_origin + cell * np.array([li + di, lj + dj])
        raw.append((float(flat[idx]), float(yaw), R2, t2))
        if len(kept) >= cfg.peaks_per_yaw:
            break
    return raw


def _ranked(
    raw: list, fs0: _Features, ft0: _Features, Rls, Rlt, cell: float, cfg: GlobalSearchConfig
) -> list[Hypothesis]:
    """The peaks of all yaws best first, near-duplicates (``nms_yaw_deg``, ``nms_dist_m``) dropped, each
    with its height offset and as ``T_target_source`` (the levelling rotations of both scans undone);
    at most ``n_hypotheses``."""
    raw.sort(key=lambda h: -h[0])
    out: list[Hypothesis] = []
    for score, yaw, R2, t2 in raw:
        dup = False
        for h in out:
            dy = abs((yaw - h.yaw_deg + 180.0) % 360.0 - 180.0)
            if dy <= cfg.nms_yaw_deg and np.linalg.norm(t2 - h.translation[:2]) <= cfg.nms_dist_m:
                dup = True
                break
        if dup:
            continue
        dz = _height(fs0.floors, ft0.floors, R2, t2, cell, cfg)
        Rl = np.eye(3)
        Rl[:2, :2] = R2
        t = np.r_[t2, dz]
        # levelled target <- levelled source, then the levelling rotations of both scans
        T_lt_ls = make_T(Rl, t)
        T_ts = make_T(Rlt.T) @ T_lt_ls @ make_T(Rls)
        out.append(Hypothesis(T_ts, yaw, score, t))
        if len(out) >= cfg.n_hypotheses:
            break
    return out
