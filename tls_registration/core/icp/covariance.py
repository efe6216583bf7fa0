"""The registration covariance models: the correlation inflation, the surface-bias term with its
incidence factor, the edge term, and the raise along weak directions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import parallel
from ..voxels import pack_keys, voxel_keys
from .config import ICPConfig
from .correspondences import Correspondences, FinalFit
from .planes import Samples


def correlation_inflation(c: Correspondences, cfg: ICPConfig) -> float:
    """The correlation factor ``n / n_eff`` (at least 1) of the inliers of ``c``: n inliers over n_eff
    cells of edge ``correlation_length`` holding one (:func:`effective_count`); 1 for 6 or fewer."""
    ok = c.ok
    inl = ok & (np.abs(c.z) <= 3.0 * c.k)
    n = int(inl.sum())
    if n <= 6:
        return 1.0
    return max(n / max(effective_count(c.q[inl], cfg.correlation_length), 1), 1.0)


#: I = int_0^inf (phi(u) / Phi(u))^2 du (phi, Phi: standard normal density and distribution), see
#: :func:`surface_bias_covariance`
TRUNCATION_INTEGRAL = 0.32035


def surface_bias_sigma(noise_m: float, voxel_size: float) -> float:
    """RMS offset along the normal of a voxel centroid from its surface, caused by the voxel faces
    cutting the range noise: ``sigma_n * sqrt(2 I sigma_n / v)`` (see :func:`surface_bias_covariance`)."""
    return float(noise_m * np.sqrt(2.0 * TRUNCATION_INTEGRAL * noise_m / voxel_size))


def surface_bias_covariance(
    q: np.ndarray,
    nt: np.ndarray,
    J: np.ndarray,
    w: np.ndarray,
    Hinv: np.ndarray,
    cfg: ICPConfig,
    patches: str = "cells",
    origin: np.ndarray | None = None,
    spreads: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """The part of the registration covariance that the residuals cannot show: a systematic offset of
    the voxel centroids along their surface normal, common to the correspondences of one surface patch.

    Physical model.  The voxel grid cuts each surface; where a surface runs (nearly) parallel to a voxel
    face at a distance delta, the range noise (sigma_n along the normal) moves the points with
    noise < -delta into the neighbouring voxel, which then often holds too few points to be a plane of
    its own: the centroid of the points kept is the mean of a truncated normal, ``sigma_n phi(u) /
    Phi(u)`` (u = delta / sigma_n) off the surface.  The surface's distance to the nearest face is
    uniform in [0, v/2] (the grid is placed by the scanner's position, not by the scene), so the mean
    square offset is ``(2 / v) int_0^(v/2) sigma_n^2 (phi / Phi)^2 d delta = 2 I sigma_n^3 / v`` with
    ``I = int_0^inf (phi / Phi)^2 du = 0.320`` (:data:`TRUNCATION_INTEGRAL`).  Floors and ceilings are
    always parallel to the z faces (the scanner is levelled), so the offset is coherent over large
    patches: it does not average out over the many voxels, and the fit absorbs it into the pose (it
    leaves no trace in the residuals; with the voxel grid shifted the systematic error of a pair changes
    sign, with noise-free scans it vanishes).  sigma_n is the configured scanner noise ``noise_m``
    along the ray, so ``noise_m |cos(incidence)|`` along the normal; with ``origin`` (the source
    scanner in the target frame) each correspondence's offset is scaled by
    :func:`incidence_bias_factor`: both scans' centroids, each at its own incidence (a floor seen at
    grazing incidence has a smaller offset than a wall faced squarely).  Without ``origin``: one
    centroid at normal incidence.

    The noise along the normal measured by the voxels themselves (``spreads``: the source sample's and
    the target plane's thickness ``sqrt(lambda_min)`` per correspondence): each centroid's offset is then
    ``sqrt(2 I / v) t^(3/2)`` with t its voxel's thickness, so the correspondence's RMS offset is
    ``sqrt(2 I / v) sqrt(t_s^3 + t_t^3)``, taken where it exceeds the model's from ``noise_m`` (the larger
    of the two: a thickness is the noise where it matters - a wall seen at grazing incidence by a scanner
    whose noise grows there, a sparse or coarse voxel on a rough facade - and never below the scan's noise,
    which keeps the floor ``noise.floor_m`` the model was validated at).

    Patches (:func:`surface_bias_patches`): the offset is common to the correspondences of one patch
    and independent between patches.

    Propagation through the normal equations: the estimate responds to an offset b_s of patch s by
    ``-H^-1 a_s b_s`` with ``a_s = sum_{i in s} f_i w_i J_i`` (f_i the incidence factor), so ``C_bias =
    sigma_b^2 H^-1 (sum_s a_s a_s^T) H^-1``.  Unlike a residual-based cluster sandwich it needs no
    residuals, so an offset the fit absorbed entirely (the floor's height) still counts.
    """
    if len(q) == 0:
        return np.zeros((6, 6))
    sb = surface_bias_sigma(cfg.noise_m, cfg.voxel_size)
    inv_ = surface_bias_patches(q, nt, cfg, patches)
    G = int(inv_.max()) + 1
    f = np.ones(len(q)) if origin is None else incidence_bias_factor(q, nt, origin)
    if spreads is not None and cfg.noise_m > 0:
        t_s, t_t = (np.abs(np.asarray(x, float)) for x in spreads)
        f = np.maximum(f, np.sqrt(t_s**3 + t_t**3) / cfg.noise_m**1.5)
    Jw = J * (w * f)[:, None]
    A = np.stack([np.bincount(inv_, weights=Jw[:, c], minlength=G) for c in range(6)], axis=1)
    B = Hinv @ A.T
    return sb * sb * (B @ B.T)


def surface_bias_patches(q: np.ndarray, nt: np.ndarray, cfg: ICPConfig, patches: str = "cells") -> np.ndarray:
    """The surface-bias patch (0 .. n_patches - 1) of every correspondence (target-frame position ``q``,
    normal ``nt``).

    The surface's distance to the voxel face changes by a voxel over ``v / sin(beta)`` along the surface
    (beta: angle between its normal and the nearest grid axis), so that is the patch size L, never below
    ``correlation_length``, in octaves of it up to 2^8 x: a levelled floor (beta ~ 0) is one patch, a
    wall at a clear angle to the grid axes has patches of ``correlation_length``.  Each of the six signed
    normal directions has its own patches (a wall and the floor in one cell are two).  Across that
    direction the offset does not change at all: the surface's level along the grid axis e nearest its
    normal changes only along ``g = (e - (e.n) n) / sin(beta)`` and is constant along ``h = n x g`` (on a
    wall of a levelled scanner: its whole height, the wall's level along e moves by height x tilt).  So
    with ``patches="strips"`` a patch is a strip of the plane (bins of ``n.q`` of ``correlation_length``),
    of width L along g and unbounded along h; ``"cells"`` cuts space into cubes of edge L, which splits
    one wall strip into height / L patches with independent offsets."""
    ax = np.argmax(np.abs(nt), axis=1)
    nax = nt[np.arange(len(nt)), ax]
    sgn = nax > 0
    # coherence length of the offset along the surface: the surface's distance to the voxel face
    # changes by one voxel over v / sin(beta), beta the angle between its normal and the nearest
    # grid axis (a levelled floor: beta near 0, hundreds of metres: the whole floor is one patch);
    # never below correlation_length; in octaves of it (at most 2^8 x)
    sin_b = np.sqrt(np.maximum(1.0 - nax * nax, 0.0))
    if patches not in ("strips", "cells"):
        raise ValueError(f"unknown bias_patches {patches!r} (strips | cells)")
    ell = cfg.voxel_size / np.maximum(sin_b, 1e-9)
    lev = np.clip(np.floor(np.log2(np.maximum(ell / cfg.correlation_length, 1.0))), 0, 8).astype(np.int64)
    L = cfg.correlation_length * 2.0**lev
    if patches == "strips":
        cell = _strip_cells(q, nt, ax, nax, L, cfg.correlation_length)
    else:
        cell = np.floor(q / L[:, None]).astype(np.int64)
    key = (pack_keys(cell) * 6 + ax * 2 + sgn) * 9 + lev
    _, inv_ = np.unique(key, return_inverse=True)
    return inv_.ravel()


def _strip_cells(
    q: np.ndarray, nt: np.ndarray, ax: np.ndarray, nax: np.ndarray, L: np.ndarray, length: float
) -> np.ndarray:
    """(n, 3) integer cells of the strips: the bin of width L along ``g`` (the direction in the plane
    along which its level along the nearest grid axis e changes), the bin of ``n.q`` of ``length``
    (one per plane), 0.  The offset depends only on the surface's level along e, and within the surface
    that level changes only along g = (e - (e.n) n) / sin(beta); along h = n x g it is constant: a patch
    is as long as the surface is along h.  A floor (sin(beta) ~ 0, L = 2^8 x correlation_length) stays
    one patch."""
    e = np.zeros_like(nt)
    e[np.arange(len(nt)), ax] = 1.0
    gr = e - nax[:, None] * nt
    gn = np.linalg.norm(gr, axis=1)
    flat = gn < 1e-9
    gr[flat] = np.where(ax[flat, None] == 0, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    gr = gr - np.einsum("ij,ij->i", gr, nt)[:, None] * nt
    g = gr / np.linalg.norm(gr, axis=1)[:, None]
    u = np.einsum("ij,ij->i", q, g)
    dn = np.einsum("ij,ij->i", q, nt)
    # (bins centred on the scanner: a floor around it, L = 2^8 x correlation_length, is one patch
    # and not four quadrants)
    cell = np.stack([np.floor(u / L + 0.5), np.floor(dn / length), np.zeros(len(q))], axis=1)
    return cell.astype(np.int64)


def incidence_bias_factor(q: np.ndarray, nt: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Per correspondence, the surface-bias offset's RMS relative to :func:`surface_bias_sigma` (one
    centroid at normal incidence): ``sqrt(c_s^3 + c_t^3)``, c = |cos| of the angle between a scanner's
    ray and the normal - the source scanner at ``origin``, the target's at 0 (``q``, ``nt`` and ``origin``
    in the target frame).  The range noise lies along the ray, so along the normal it is
    ``noise_m c`` and the offset ``~ sigma_n^(3/2)``; both the source centroid and the target plane
    (through the target's centroids) are offset, each by its own grid: the variances add."""
    r_s = q - np.asarray(origin, float)[None, :]
    c_s = np.abs(np.einsum("ij,ij->i", r_s, nt)) / np.maximum(np.linalg.norm(r_s, axis=1), 1e-12)
    c_t = np.abs(np.einsum("ij,ij->i", q, nt)) / np.maximum(np.linalg.norm(q, axis=1), 1e-12)
    return np.sqrt(c_s**3 + c_t**3)


def edge_covariance(
    c: Correspondences,
    ok: np.ndarray,
    S: Samples,
    T: np.ndarray,
    J: np.ndarray,
    w: np.ndarray,
    Hinv: np.ndarray,
    voxel_size: float,
) -> np.ndarray:
    """Covariance of the pose from the correspondences whose source and target normals disagree: with an
    angle theta between them the two planes meet within the voxel, and the distance of one centroid to
    the other plane is ambiguous by ``e = (v / 2) sin(theta)`` (v the voxel size) - an error of
    each such correspondence on its own, not of the range noise, so it does not shrink with the point
    count.  The residuals show the part ``1 - h_i`` of it (h_i the correspondence's leverage, ``w_i
    J_i H^-1 J_i^T``), which s0^2 already holds; the part the fit absorbed is propagated through the
    normal equations: ``H^-1 (sum_i w_i^2 h_i e_i^2 J_i J_i^T) H^-1`` (``Hinv``: on the determined
    directions).  Nil where many planes fix a direction (h_i ~ 0); large along a direction that only a
    couple of edge voxels face (h_i ~ 1/2)."""
    if not ok.any():
        return np.zeros((6, 6))
    ns = S.n[ok] @ T[:3, :3].T
    cos = np.clip(np.einsum("ij,ij->i", ns, c.nt[ok]), -1.0, 1.0)
    e = 0.5 * voxel_size * np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    # only the part of each error the fit absorbed (leverage h_i = w_i J_i H^-1 J_i^T): the rest is in
    # the residuals and so already in s0^2 (where many planes share a direction h_i ~ 0)
    h = np.clip(np.einsum("ij,jk,ik->i", J, Hinv, J) * w, 0.0, 1.0)
    A = J * (w * e * np.sqrt(h))[:, None]
    # (A.T as a contiguous copy: the same product; OpenBLAS's threaded kernel for the transposed operand
    # can cost many times more on a busy machine)
    B = Hinv @ np.ascontiguousarray(A.T)
    return B @ B.T


#: the cluster sandwich replaces the textbook covariance where its translation variance exceeds the
#: textbook's by more than this factor: the residuals are clearly correlated within the patches
#: (a real scanner's per-beam or per-sweep offsets); for independent residuals the ratio scatters about 1
CLUSTER_RATIO = 2.0


def cluster_covariance(q: np.ndarray, J: np.ndarray, w: np.ndarray, r: np.ndarray, Hinv: np.ndarray, length: float):
    """The residual-based cluster sandwich ``H^-1 (sum_s g_s g_s^T) H^-1 G / (G - 1)``, ``g_s = sum_{i in s}
    w_i r_i J_i`` over the cells s (edge ``length``) of the correspondences ``q``: the covariance of the
    pose when the residuals within a cell are correlated in any way and independent between cells (for
    independent residuals it estimates ``s0^2 H^-1``). None with fewer than 10 cells."""
    if len(q) == 0:
        return None
    _, inv_ = np.unique(pack_keys(np.floor(q / length).astype(np.int64)), return_inverse=True)
    inv_ = inv_.ravel()
    G = int(inv_.max()) + 1
    if G < 10:
        return None
    Jw = J * (w * r)[:, None]
    A = np.stack([np.bincount(inv_, weights=Jw[:, c], minlength=G) for c in range(6)], axis=1)
    B = Hinv @ A.T
    return (B @ B.T) * (G / (G - 1.0))


def effective_count(q: np.ndarray, length: float) -> int:
    """The effective number of observations of ``q``: the cells of edge ``length`` holding a point
    (residuals within a cell are taken as one correlated observation)."""
    if len(q) == 0:
        return 0
    return int(len(voxel_keys(q, length)))


def raise_along(C: np.ndarray, C_floor: np.ndarray, weak: list[dict]) -> np.ndarray:
    """``C`` with its variance along each weak direction (``axis`` of kind translation or rotation, a
    6-vector e zero in the other block) raised to ``C_floor``'s where it is smaller: the rank-one update
    ``C + a (C e)(C e)^T`` with ``a = (e^T C_floor e - e^T C e) / (e^T C e)^2``, which leaves the other
    parameters' distribution given e's functional unchanged (the information along e is lowered)."""
    C = np.array(C, float)
    for wd in weak:
        e = np.zeros(6)
        ax = np.asarray(wd["axis"], float)
        if wd["kind"] == "translation":
            e[:3] = ax
        else:
            e[3:] = ax
        Ce = C @ e
        s, t = float(e @ Ce), float(e @ C_floor @ e)
        if s > 0 and t > s:
            C = C + ((t - s) / (s * s)) * np.outer(Ce, Ce)
    return 0.5 * (C + C.T)


@dataclass
class DataCovariance:
    """The covariance of a solution from the scan data alone (no prior), with its parts."""

    C: np.ndarray  # the model's covariance + C_edge (symmetric), before the raise along weak directions
    C_text: np.ndarray  # textbook s0^2 H^-1
    C_edge: np.ndarray  # the edge term (:func:`edge_covariance`)
    C_bias: np.ndarray | None  # the surface-bias term (``surface_bias`` only)
    s0sq: float  # a-posteriori variance of unit weight
    f_corr: float  # correlation factor n / n_eff
    inflation: float  # reported: f_corr, or the trace ratio tr(C_t) / tr(C_t textbook)
    Hinv: np.ndarray  # H^-1, eigenvalues floored (an undetermined direction: a huge variance)
    Hinv_d: np.ndarray  # H^-1 on the directions the data determine
    shape: np.ndarray | None  # the information shape weak directions are found on (``surface_bias``: C_text)
    floor: np.ndarray | None  # the correlation-inflated covariance f C_text + C_edge (``surface_bias``)


def data_covariance(
    fit: FinalFit,
    S: Samples,
    T: np.ndarray,
    cfg: ICPConfig,
    voxel_size: float,
    target_spreads: np.ndarray | None = None,
) -> DataCovariance:
    """The covariance of the solution ``T`` from the final fit, by ``cfg.covariance_model`` (see the
    package docstring), with the edge term of the target's ``voxel_size`` added. ``target_spreads``: the
    thickness of the target planes (indexed by the correspondences' ``j``): with the samples' own, the
    surface-bias term takes the noise along the normal the voxels show (:func:`surface_bias_covariance`)."""
    r, w = fit.r, fit.w
    s0sq = float(np.sum(w * r * r) / max(float(w.sum()) - 6.0, 1.0))
    # the correlation factor n / n_eff (cells of correlation_length holding a correspondence): the
    # ``inflation`` model's, and what the weak-direction floor takes
    f_corr = max(float(fit.inl.sum()) / max(effective_count(fit.q_matched, cfg.correlation_length), 1), 1.0)
    Hinv, Hinv_d = normal_inverses(fit.H)
    C_text = s0sq * Hinv
    # C_edge on the second core while this one makes the model's covariance
    edge_job = parallel.submit(edge_covariance, fit.c, fit.ok, S, T, fit.J, w, Hinv_d, voxel_size)
    spreads = None
    if target_spreads is not None and S.spread is not None and fit.c.j is not None:
        ok = fit.ok
        spreads = (S.spread[ok], np.asarray(target_spreads)[fit.c.j[ok]])
    C, C_bias, inflation = model_covariance(fit, C_text, f_corr, Hinv_d, T, cfg, spreads)
    C_edge = edge_job.result()
    C = C + C_edge
    C = 0.5 * (C + C.T)
    sb = cfg.covariance_model == "surface_bias"
    return DataCovariance(
        C,
        C_text,
        C_edge,
        C_bias,
        s0sq,
        f_corr,
        inflation,
        Hinv,
        Hinv_d,
        C_text if sb else None,
        f_corr * C_text + C_edge if sb else None,
    )


def normal_inverses(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H^-1`` by eigen-decomposition with the eigenvalues floored at 1e-14 of the largest (safe for a
    singular H: an undetermined direction gets a huge variance), and ``H^-1`` on the determined
    directions only (eigenvalues above 1e-10 of the largest): the surface-bias and edge terms are
    propagated there (an undetermined direction keeps its huge textbook variance; squaring its
    1/eigenvalue in a sandwich would only make rounding noise)."""
    eH, vH = np.linalg.eigh(H)
    eH_floor = max(eH.max(), 1e-300) * 1e-14
    Hinv = (vH / np.maximum(eH, eH_floor)) @ vH.T
    det = eH > max(eH.max(), 1e-300) * 1e-10
    Hinv_d = (vH[:, det] / eH[det]) @ vH[:, det].T
    return Hinv, Hinv_d


def model_covariance(
    fit: FinalFit,
    C_text: np.ndarray,
    f_corr: float,
    Hinv_d: np.ndarray,
    T: np.ndarray,
    cfg: ICPConfig,
    spreads: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray | None, float]:
    """(C, C_bias, reported inflation) of ``cfg.covariance_model`` before the edge term:
    ``surface_bias`` ``C_text + C_bias`` (the incidence taken from the source scanner at ``T``'s
    translation), reported as the factor by which it widens the textbook translation variance;
    ``inflation`` ``f_corr C_text``."""
    if cfg.covariance_model == "surface_bias":
        c, ok = fit.c, fit.ok
        C_bias = surface_bias_covariance(
            c.q[ok], c.nt[ok], fit.J, fit.w, Hinv_d, cfg, patches=cfg.bias_patches, origin=T[:3, 3], spreads=spreads
        )
        # residuals correlated within patches (a real scanner's per-beam, per-sweep offsets: more than
        # the range noise the textbook assumes independent): their cluster sandwich in place of s0^2 H^-1
        C_cl = cluster_covariance(c.q[ok], fit.J, fit.w, fit.r, Hinv_d, cfg.correlation_length)
        C_base = C_text
        if C_cl is not None and np.trace(C_cl[:3, :3]) > CLUSTER_RATIO * np.trace(C_text[:3, :3]):
            C_base = C_cl
        C = C_base + C_bias
        return C, C_bias, float(np.trace(C[:3, :3]) / max(np.trace(C_text[:3, :3]), 1e-300))
    if cfg.covariance_model == "inflation":
        return f_corr * C_text, None, f_corr
    raise ValueError(f"unknown covariance_model {cfg.covariance_model!r} (inflation | surface_bias)")
