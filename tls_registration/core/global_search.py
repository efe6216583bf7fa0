"""Global registration without a start (the guide's 5.5, voxel-based automatic registration): the
fallback of the ICP when the prior is missing or the ICP from the prior was rejected.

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

:func:`global_then_icp` verifies the best few hypotheses with the fine ICP (coarse-to-fine from
each hypothesis, no prior) and returns the first one the ICP accepts - its failure tests (overlap,
RMS, free space) are what rejects a wrong hypothesis or a pair that does not overlap - and that also
passes the *reverse* free-space test (the target's planes must not lie where the source scanner saw
through).  Without a prior the reverse test matters: a room matched onto an identical room elsewhere
(rooms in a row, repeated storeys) fits its walls, and the forward test alone often passes, but the
target scanner's view through the doorways then crosses the source's walls: many of the target's planes
lie in the source's free space, where the right match has next to none.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import fft as sfft
from scipy.ndimage import gaussian_filter, minimum_filter
from scipy.spatial.transform import Rotation

from . import icp
from .config import NON_NEGATIVE, POSITIVE, load_section
from .overlap import freespace_violations
from .transforms import delta, make_T
from .voxels import VoxelCloud

__all__ = [
    "GlobalSearchConfig",
    "Hypothesis",
    "distinct_poses",
    "global_register",
    "global_hypotheses",
    "global_then_icp",
]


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
    peaks the prior allows matter."""
    cfg = (
        config
        if isinstance(config, GlobalSearchConfig)
        else GlobalSearchConfig.from_dict(config if isinstance(config, dict) else None)
    )
    cs, ns = _cloud_of(source)
    ct, nt = _cloud_of(target)
    Rls, Rlt = _level_rotation(T_level_source), _level_rotation(T_level_target)
    if not roll_pitch_known:
        if T_level_source is None:
            Rls = _estimate_level(ns)
        if T_level_target is None:
            Rlt = _estimate_level(nt)
    if len(cs) == 0 or len(ct) == 0:
        return []
    # grid: padded target + source extent, at most max_grid cells per side
    cell = max(cfg.cell_m, 2.0 * float(source.voxel_size))  # never finer than two voxels
    ft0 = _features(ct, nt, Rlt, cfg, cell / 3.0)
    fs0 = _features(cs, ns, Rls, cfg, cell / 3.0)
    if len(ft0.walls) < 10 or len(fs0.walls) < 10:
        return []
    t_lo, t_hi = ft0.walls.min(axis=0), ft0.walls.max(axis=0)
    r_s = float(np.linalg.norm(fs0.walls, axis=1).max())  # rotated source stays in this disc
    ext = (t_hi - t_lo) + 2 * r_s
    if ext.max() / cell + 4 > cfg.max_grid:
        cell = float(ext.max() / (cfg.max_grid - 4))
        ft0 = _features(ct, nt, Rlt, cfg, cell / 3.0)
        fs0 = _features(cs, ns, Rls, cfg, cell / 3.0)
    nt_cells = np.ceil((t_hi - t_lo) / cell).astype(int) + 2
    ns_cells = int(np.ceil(2 * r_s / cell)) + 2
    shape = tuple(int(sfft.next_fast_len(int(a) + ns_cells, real=True)) for a in nt_cells)
    # target channels: a wall within border_deg of a sector border goes into both sectors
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
    ss0 = np.degrees(fs0.az)
    s_origin = np.array([-r_s, -r_s])
    sep = max(1, int(round(cfg.min_peak_sep_m / cell)))
    raw = []
    yaws = np.arange(0.0, 360.0, cfg.yaw_step_deg)
    allowed = None
    if window is not None:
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
        base = t_lo - s_origin
        allowed = (
            (np.abs(base[0] + cell * li - t0[0]) <= radius + cell)[:, None]
            & (np.abs(base[1] + cell * lj - t0[1]) <= radius + cell)[None, :]
        ).ravel()
        if not allowed.any():
            return []
    for yaw in yaws:
        a = np.radians(yaw)
        R2 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        xy = fs0.walls @ R2.T
        sec = _sector(ss0 + yaw)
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


def global_register(
    source: VoxelCloud, target, config=None, roll_pitch_known: bool = True, T_level_source=None, T_level_target=None
) -> list[np.ndarray]:
    """Candidate ``T_target_source`` (4x4, best first) for a levelled pair with no start.

    source: the new scan reduced to voxels (its own frame).  target: the registered scan, a
    :class:`~tls_registration.core.icp.ReferenceModel` or a VoxelCloud (its own frame).  config: a
    :class:`GlobalSearchConfig` or dict.  roll_pitch_known: the frames are levelled, or
    ``T_level_*`` (4x4 or 3x3 rotation, levelled <- scan) level them; False: level each scan from its
    horizontal surfaces.
    """
    return [h.T for h in global_hypotheses(source, target, config, roll_pitch_known, T_level_source, T_level_target)]


def freespace_image(vc: VoxelCloud) -> np.ndarray:
    """Nearest return per 0.5 deg direction bin of a scan seen from its own origin (3x3 minimum), as
    the ICP's target model keeps it."""
    b, r = icp.spherical_bins(vc.centroids)
    img = np.full(icp.AZ_BINS * icp.EL_BINS, np.inf)
    np.minimum.at(img, b, r)
    return minimum_filter(img.reshape(icp.AZ_BINS, icp.EL_BINS), size=3, mode=("wrap", "nearest")).ravel()


def reverse_freespace_fraction(
    source: VoxelCloud, target_model: icp.ReferenceModel, T: np.ndarray, margin_m: float, img: np.ndarray | None = None
) -> float:
    """Fraction of the target's planes that lie where the SOURCE scanner saw through (closer to the
    source origin than its nearest return in that direction by more than ``margin_m``).  The ICP
    tests the source against the target's free space; without a prior the converse matters as much:
    a room matched onto an identical room elsewhere fits its walls, but the target scanner's view
    through the doorways then crosses the source's walls."""
    img = freespace_image(source) if img is None else img
    q = target_model.fine.centroids
    if len(q) == 0:
        return 0.0
    R, t = T[:3, :3], T[:3, 3]
    p = (q - t) @ R  # target points in the source frame
    b, _ = icp.spherical_bins(p)
    bad, seen = freespace_violations(p, target_model.fine.normals @ R, img[b], margin_m)
    return float(bad) / max(seen, 1)


def global_then_icp(
    source: VoxelCloud,
    target_model: icp.ReferenceModel,
    cfg: icp.ICPConfig | None = None,
    search_config=None,
    roll_pitch_known: bool = True,
    T_level_source=None,
    T_level_target=None,
    n_verify: int | None = None,
    prior=None,
    window_sigmas: float = 3.0,
) -> icp.RegistrationResult:
    """Global search, then the fine ICP from the best ``n_verify`` hypotheses; the first accepted
    result (best score first), else the best rejected one (most correspondences).  The result's
    reasons say that it comes from the global search, which hypothesis and its score.

    ``prior`` = (T_prior, prior_cov) (``T_target_source`` and its covariance in the target's axes):
    the search is restricted to the prior's ``window_sigmas`` confidence region (yaw and plan
    position, see :func:`global_hypotheses`) and every hypothesis is verified with the prior - its
    test (chi-square on the distance from the prior) rejects a result the prior rules out, and along
    a direction the data do not determine the prior is kept (flagged, not rejected).  What this
    serves: an ICP from a determined prior that slid into a wrong basin (the coarse stage's wide
    search in rooms in a row), where the search without the prior ranks the repeated structure's
    peaks first.  Unlike the search without a prior, a result with weakly determined directions is
    accepted (flagged): on a corridor the hypotheses along the axis may then stop 0.25-0.4 m off
    with a few mm of stated sigma (docs/BENCHMARKS.md, icp_robustness)."""
    t0 = time.perf_counter()
    cfg = cfg or icp.ICPConfig(voxel_size=target_model.voxel_size)
    gcfg = (
        search_config if isinstance(search_config, GlobalSearchConfig) else GlobalSearchConfig.from_dict(search_config)
    )
    window = None
    if prior is not None:
        P = np.where(np.isfinite(prior[1]), prior[1], 1e12)
        s_xy = float(np.sqrt(max(np.linalg.eigvalsh(P[:2, :2]).max(), 0.0)))
        s_yaw = float(np.degrees(np.sqrt(max(P[5, 5], 0.0))))
        window = (prior[0], window_sigmas * s_yaw + 0.5 * gcfg.yaw_step_deg, window_sigmas * s_xy)
    hyps = global_hypotheses(
        source, target_model, gcfg, roll_pitch_known, T_level_source, T_level_target, window=window
    )
    what = "the prior's confidence region" if prior is not None else "no usable prior"
    if not hyps:
        return icp.RegistrationResult(
            np.eye(4),
            np.eye(6) * 1e6,
            False,
            "rejected",
            [f"global search ({what}): too few wall features"],
            time_s=time.perf_counter() - t0,
        )
    n = min(len(hyps), n_verify or gcfg.n_verify)
    icfg = replace(cfg, coarse_max_distance=max(cfg.coarse_max_distance, gcfg.icp_coarse_distance_m))
    best_rej = None
    img: list = []
    for k, h in enumerate(hyps[:n]):
        res = _verify(source, target_model, cfg, icfg, h, k, n, what, prior, img)
        if res.accepted:
            _ambiguity(source, target_model, cfg, icfg, gcfg, hyps[:n], k, res, what, prior, img)
            res.time_s = time.perf_counter() - t0
            return res
        if best_rej is None or res.n_correspondences > best_rej.n_correspondences:
            best_rej = res
    best_rej.time_s = time.perf_counter() - t0
    return best_rej


def _verify(
    source: VoxelCloud,
    target_model: icp.ReferenceModel,
    cfg: icp.ICPConfig,
    icfg: icp.ICPConfig,
    h: Hypothesis,
    k: int,
    n: int,
    what: str,
    prior,
    img: list,
) -> icp.RegistrationResult:
    """The fine ICP from hypothesis ``h`` (number ``k`` of ``n``) with the tests a result of the search
    must pass beyond the ICP's own: without a prior every direction determined, and the reverse
    free-space test.  ``img``: the source's free-space image, computed on the first use and kept there."""
    if prior is None:
        res = icp.register_voxels(source, target_model, h.T, icfg, prior_cov=None)
    else:
        res = icp.register_voxels(source, target_model, h.T, icfg, prior_cov=prior[1], T_prior=prior[0])
    note = (
        f"from the global search ({what}): yaw hypothesis {k + 1} of {n}, score "
        f"{h.score:.0f} (yaw {h.yaw_deg:.1f} deg in the levelled frames)"
    )
    res.reasons = [note] + list(res.reasons)
    if res.accepted and res.weak_directions and prior is None:
        # without a prior nothing holds a weakly determined direction: such a hypothesis cannot be
        # told from its neighbours along that direction (repeated trees, a corridor)
        res.accepted, res.status = False, "rejected"
        res.reasons.append(
            "rejected: a registration found without a prior must determine every direction "
            f"({len(res.weak_directions)} weakly determined)"
        )
    if res.accepted:
        if not img:
            img.append(freespace_image(source))
        fs = reverse_freespace_fraction(source, target_model, res.T, cfg.freespace_margin_m, img[0])
        if fs > cfg.max_freespace_fraction:
            res.accepted, res.status = False, "rejected"
            res.reasons.append(
                f"reverse free-space conflict: {fs:.0%} of the target planes lie in space the "
                f"source scanner saw through (more than {cfg.freespace_margin_m:.2f} m before "
                f"its nearest return; limit {cfg.max_freespace_fraction:.0%})"
            )
    return res


def distinct_poses(r1: icp.RegistrationResult, r2: icp.RegistrationResult, cfg: icp.ICPConfig) -> tuple[bool, str]:
    """Whether two accepted results are different poses, not one pose found twice: their difference is
    beyond the chi-square gate ``prior_chi2`` of their summed covariances (the stated uncertainty does not
    cover both) and more than two voxels or 0.5 deg.  (distinct, 'X m and Y deg apart')."""
    d = delta(r1.T, r2.T)
    C = r1.covariance + r2.covariance
    try:
        chi2 = float(d @ np.linalg.solve(C, d))
    except np.linalg.LinAlgError:
        chi2 = float(d @ np.linalg.pinv(C) @ d)
    dt, dr = float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))
    far = dt > 2 * cfg.voxel_size or dr > 0.5
    return bool(far and chi2 > cfg.prior_chi2), f"{dt:.2f} m and {dr:.1f} deg apart (chi-square {chi2:.3g})"


def _ambiguity(
    source: VoxelCloud,
    target_model: icp.ReferenceModel,
    cfg: icp.ICPConfig,
    icfg: icp.ICPConfig,
    gcfg: GlobalSearchConfig,
    hyps: list,
    k_acc: int,
    res: icp.RegistrationResult,
    what: str,
    prior,
    img: list,
) -> None:
    """The ambiguity test on the accepted result ``res`` of hypothesis ``k_acc``: the later hypotheses
    that score near it (at least ``ambiguity_score_ratio`` of its score) are verified too; one the ICP
    also accepts, at a pose ``res``'s covariance does not cover (:func:`distinct_poses`) and with nearly
    its overlap (``ambiguity_overlap_ratio``), means the scene repeats (a hall symmetric under a
    180-degree turn, rooms in a row): the data cannot tell the two apart, and ``res`` is rejected with
    both poses in its reason rather than kept with a sub-millimetre sigma for one of them."""
    s_acc = hyps[k_acc].score
    for k in range(k_acc + 1, len(hyps)):
        h = hyps[k]
        if h.score < gcfg.ambiguity_score_ratio * s_acc:
            break  # ranked by score: the rest score lower still
        d = delta(res.T, h.T)
        if np.linalg.norm(d[:3]) <= gcfg.nms_dist_m and np.degrees(np.linalg.norm(d[3:])) <= gcfg.nms_yaw_deg:
            continue  # a start near the accepted pose: it converges there
        r2 = _verify(source, target_model, cfg, icfg, h, k, len(hyps), what, prior, img)
        if not r2.accepted or r2.overlap_fraction < gcfg.ambiguity_overlap_ratio * res.overlap_fraction:
            continue
        distinct, apart = distinct_poses(res, r2, cfg)
        if distinct:
            res.accepted, res.status = False, "rejected"
            res.reasons.append(
                f"ambiguous: yaw hypothesis {k + 1} (score {h.score:.0f} against {s_acc:.0f}) fits as well, "
                f"{apart} (overlap {r2.overlap_fraction:.0%} against {res.overlap_fraction:.0%}, RMS "
                f"{r2.rms_m * 1e3:.2f} against {res.rms_m * 1e3:.2f} mm): a symmetric or repeated scene, the "
                "data cannot tell the two apart"
            )
            return
