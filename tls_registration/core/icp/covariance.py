"""The registration covariance models: the correlation inflation, the surface-bias term with its
incidence factor, the edge term, and the raise along weak directions."""
from __future__ import annotations

import numpy as np

from ..voxels import pack_keys, voxel_indices, voxel_keys
from .config import ICPConfig
from .correspondences import Correspondences
from .planes import Samples


def correlation_inflation(c: Correspondences, cfg: ICPConfig) -> float:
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
    cutting the range noise: ``sigma_n * sqrt(2 I sigma_n / v)`` (see :func:`surface_bias_covariance`);
    0.32 mm for 2 mm noise at 5 cm voxels, 0.26 mm for 3 mm at 0.25 m."""
    return float(noise_m * np.sqrt(2.0 * TRUNCATION_INTEGRAL * noise_m / voxel_size))


def surface_bias_covariance(q: np.ndarray, nt: np.ndarray, J: np.ndarray, w: np.ndarray, Hinv: np.ndarray,
                            cfg: ICPConfig, patches: str = "cells", origin: np.ndarray | None = None) -> np.ndarray:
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
    leaves no trace in the residuals; measured on two_rooms: with the voxel grid shifted at random the
    systematic error of a pair changes sign and its spread over grid offsets is 1.5-3 x the textbook
    sigma, with noise-free scans it vanishes).  sigma_n is the configured scanner noise ``noise_m``
    along the ray, so ``noise_m |cos(incidence)|`` along the normal; with ``origin`` (the source
    scanner in the target frame) each correspondence's offset is scaled by
    :func:`incidence_bias_factor`: both scans' centroids, each at its own incidence (a floor seen at
    grazing incidence has a few times less than a wall faced squarely; without it the model was 5 x too
    wide in z, roll and pitch - bench/icp_error_sources.py - and the registrations' variance
    component of the campaigns' adjustments 0.23-0.74; with it 0.33-0.91 and pair NEES/dof 0.52-1.31,
    bench/adjustment_nees.py).  Without ``origin``: one centroid at normal incidence.

    Patches: the offset is common to the correspondences of one patch and independent between patches.
    The surface's distance to the face changes by a voxel over ``v / sin(beta)`` along the surface
    (beta: angle between its normal and the nearest grid axis), so that is the patch size, never below
    ``correlation_length`` (0.5 m at 5 cm), in octaves of it up to 2^8 x: a levelled floor (beta a few
    hundredths of a degree) is one patch, a wall at 10 deg to the grid axes has 0.5 m patches.  Each of
    the six signed normal directions has its own patches (a wall and the floor in one cell are two).
    Across that direction the offset does not change at all: the surface's level along the grid axis e
    nearest its normal changes only along ``g = (e - (e.n) n) / sin(beta)`` and is constant along
    ``h = n x g`` (on a wall of a levelled scanner: its whole height, the wall's level along e moves by
    height x tilt, a millimetre at most).  So with ``patches="strips"`` (default) a patch is a strip
    of the plane (bins of ``n.q`` of ``correlation_length``), of width L along g and unbounded along h;
    ``"cells"`` cuts it into cubes of edge L as before, which splits one wall strip into
    height / L patches with independent offsets and so undercounts what the walls' offsets do to the
    directions the walls fix (horizontal translation, yaw): on seeds 1 and 2 of two_rooms,
    small_interior, courtyard and corridor (bench/adjustment_nees.py, both patch shapes on the same
    correspondences) the mean pair NEES/dof drops from 1.17-2.67 (cells) to 0.80-1.88 (strips) on the
    rooms and the courtyard, 33.3 / 4.0 -> 19.0 / 2.7 on the corridors.  (Strips with the width
    ``noise_m / sin(beta)`` - the distance over which the level changes by one sigma of noise - were
    worse than ``v / sin(beta)``: 0.97-2.01.)
    Checked with 4, 10 and 40 x ``correlation_length`` for the grid-parallel surfaces (within
    atan(sigma_n / v) of an axis) on two_rooms / small_interior seeds 1 and 2: the pair NEES hardly
    changes between them, while 0.5 m patches for the floor too leave it over-confident (mean pair
    NEES/dof 2.4-4.4 against 1.7-2.4).

    Propagation through the normal equations: the estimate responds to an offset b_s of patch s by
    ``-H^-1 a_s b_s`` with ``a_s = sum_{i in s} w_i J_i``, so ``C_bias = sigma_b^2 H^-1 (sum_s a_s
    a_s^T) H^-1``.  Unlike the residual-based cluster sandwich it needs no residuals, so an offset the
    fit absorbed entirely (the floor's height) still counts.
    """
    if len(q) == 0:
        return np.zeros((6, 6))
    sb = surface_bias_sigma(cfg.noise_m, cfg.voxel_size)
    ax = np.argmax(np.abs(nt), axis=1)
    nax = nt[np.arange(len(nt)), ax]
    sgn = nax > 0
    # coherence length of the offset along the surface: the surface's distance to the voxel face
    # changes by one voxel over v / sin(beta), beta the angle between its normal and the nearest
    # grid axis (a levelled floor: beta ~ 0.03 deg, hundreds of metres: the whole floor is one patch);
    # never below correlation_length; in octaves of it (at most 2^8 x)
    sin_b = np.sqrt(np.maximum(1.0 - nax * nax, 0.0))
    if patches not in ("strips", "cells"):
        raise ValueError(f"unknown bias_patches {patches!r} (strips | cells)")
    strips = patches == "strips"
    ell = cfg.voxel_size / np.maximum(sin_b, 1e-9)
    lev = np.clip(np.floor(np.log2(np.maximum(ell / cfg.correlation_length, 1.0))), 0, 8).astype(np.int64)
    L = cfg.correlation_length * 2.0 ** lev
    if strips:
        # the offset depends only on the surface's level along the grid axis e nearest its normal, and
        # within the surface that level changes only along g = (e - (e.n) n) / sin(beta); along
        # h = n x g it is constant: a patch is a strip of width L along g, as long as the surface is
        # along h (a wall's whole height: the scanner is levelled, so a wall's level along its grid
        # axis changes by height x tilt, a millimetre), one per plane (bins of n.q of
        # correlation_length); a floor (sin(beta) ~ 0, L = 2^8 x correlation_length) stays one patch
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
        cell = np.stack([np.floor(u / L + 0.5), np.floor(dn / cfg.correlation_length), np.zeros(len(q))], axis=1)
        cell = cell.astype(np.int64)
    else:
        cell = np.floor(q / L[:, None]).astype(np.int64)
    key = (pack_keys(cell) * 6 + ax * 2 + sgn) * 9 + lev
    _, inv_ = np.unique(key, return_inverse=True)
    inv_ = inv_.ravel()
    G = int(inv_.max()) + 1
    f = np.ones(len(q)) if origin is None else incidence_bias_factor(q, nt, origin)
    Jw = J * (w * f)[:, None]
    A = np.stack([np.bincount(inv_, weights=Jw[:, c], minlength=G) for c in range(6)], axis=1)
    B = Hinv @ A.T
    return sb * sb * (B @ B.T)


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
    return np.sqrt(c_s ** 3 + c_t ** 3)


def edge_covariance(c: Correspondences, ok: np.ndarray, S: Samples, T: np.ndarray, J: np.ndarray, w: np.ndarray,
                    Hinv: np.ndarray, voxel_size: float) -> np.ndarray:
    """Covariance of the pose from the correspondences whose source and target normals disagree: with an
    angle theta between them the two planes meet within the voxel, and the distance of one centroid
    from the other plane is ambiguous by ``e = (v / 2) sin(theta)`` (v the voxel size) - an error of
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
    # costs up to 50 x more on a busy machine)
    B = Hinv @ np.ascontiguousarray(A.T)
    return B @ B.T


def effective_count(q: np.ndarray, length: float) -> int:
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


#: set by bench/adjustment_nees.py: every result also carries ``covariance_variants`` (study only)
COVARIANCE_DIAGNOSTICS = False


def _sandwich_diagnostics(c: Correspondences, J: np.ndarray, w: np.ndarray, r: np.ndarray, Hinv: np.ndarray,
                          cfg_L: float = 0.5, C_bias: np.ndarray | None = None, extra: dict | None = None) -> dict:
    """Covariance variants for the NEES study (bench/adjustment_nees.py), not used by the pipeline:
    the cluster-robust sandwich H^-1 M H^-1, M = sum over cells of edge L of g g^T with g the sum of the
    score vectors w r J of the cell's correspondences (L = 0: every correspondence its own cluster, the
    heteroscedasticity-consistent estimate).  It allows any correlation of the residuals within a cell
    and any error in the weights; what it cannot see is an error that leaves no trace in the residuals.
    Also the delete-one-patch jackknife (:func:`patch_jackknife_covariance`) and, with the surface-bias
    term ``C_bias``, the 0.5 m cluster sandwich and the jackknife each plus ``C_bias``."""
    gsc = J * (w * r)[:, None]
    q = c.q[c.ok]
    out = {}
    for L in (0.0, 0.1, 0.25, 0.5):
        if L == 0.0:
            G = gsc
        else:
            _, inv_ = np.unique(pack_keys(voxel_indices(q, L)), return_inverse=True)
            G = np.zeros((inv_.max() + 1, 6))
            np.add.at(G, inv_.ravel(), gsc)
        M = G.T @ G
        out[f"cluster_{L:g}"] = Hinv @ M @ Hinv
    H = (J * w[:, None]).T @ J
    out["jackknife"] = patch_jackknife_covariance(q, c.nt[c.ok], J, w, r, H, cfg_L)
    if C_bias is not None:
        for kk in [k for k in out if k.startswith("jackknife")]:
            out[kk + "+bias"] = out[kk] + C_bias
        out["cluster_0.5+bias"] = out["cluster_0.5"] + C_bias
    out.update(extra or {})
    return out


def _patch_index(q: np.ndarray, nt: np.ndarray, length: float) -> np.ndarray:
    """Patch of every correspondence: its cell of edge ``length`` x the signed grid axis nearest its normal."""
    ax = np.argmax(np.abs(nt), axis=1)
    sgn = nt[np.arange(len(nt)), ax] > 0
    key = pack_keys(np.floor(q / length).astype(np.int64)) * 6 + ax * 2 + sgn
    return np.unique(key, return_inverse=True)[1].ravel()


def patch_jackknife_covariance(q: np.ndarray, nt: np.ndarray, J: np.ndarray, w: np.ndarray, r: np.ndarray,
                               H: np.ndarray, length: float) -> np.ndarray:
    """Delete-one-patch jackknife of the weighted least-squares solution (cluster-robust, CR3 type):
    ``sum_s d_s d_s^T`` with ``d_s = (H - H_s)^-1 g_s`` the exact change of the linearised solution when
    patch s (a cell of edge ``length`` x one signed normal direction) is left out, ``H_s = sum_{i in s}
    w_i J_i J_i^T``, ``g_s = sum_{i in s} w_i J_i r_i``.  Unlike the plain cluster sandwich it undoes the
    part of a patch's common offset that the fit absorbed into the pose (the patch's leverage): a curved
    or edged object (a post, a trunk, a box corner, a person) whose centroids sit millimetres off the
    other scan's planes, coherently over the object, moves the pose by d_s.  No residual-free error (the
    voxel-face truncation offset of a surface that alone fixes a direction) can show here; that is
    :func:`surface_bias_covariance`.

    Study only (a variant of :func:`_sandwich_diagnostics`).  Measured (bench/adjustment_nees.py, 8
    campaigns, surface_bias run): the jackknife is within 10 % of the plain 0.5 m cluster sandwich
    on the rooms (pair NEES/dof 4.7-10.3; courtyard 7.9-8.2), and jackknife + the surface-bias term
    gives pair NEES/dof 1.34-3.14 on the rooms and the courtyard against 0.88-2.94 for textbook +
    surface-bias: what the residuals show of the patches' offsets is not the missing part.  Larger
    patches (4 and 16 x correlation_length, 2 m and 8 m in the rooms) came close on one pair
    (two_rooms 0->1, 8 grid shifts, bench/icp_error_sources.py --variants: y sigma 0.13-0.19 mm
    against an observed spread of 0.22-0.24 mm, textbook 0.08) but not on the campaigns (pair NEES/dof
    two_rooms_s1 10.2 / 38.0 mean, small_interior 6.8-11.2): with few patches the jackknife is noisy."""
    if len(q) == 0:
        return np.zeros((6, 6))
    inv_ = _patch_index(q, nt, length)
    G = int(inv_.max()) + 1
    Jw = J * w[:, None]
    Hs = np.zeros((G, 6, 6))
    np.add.at(Hs, inv_, Jw[:, :, None] * J[:, None, :])
    gs = np.zeros((G, 6))
    np.add.at(gs, inv_, Jw * r[:, None])
    Hm = H[None, :, :] - Hs
    e, V = np.linalg.eigh(0.5 * (Hm + np.transpose(Hm, (0, 2, 1))))
    eH, vH = np.linalg.eigh(H)
    emax = max(float(eH.max()), 1e-300)
    e = np.maximum(e, emax * 1e-14)
    d = np.einsum("gij,gj->gi", V, np.einsum("gji,gj->gi", V, gs) / e)
    # on the directions the data determine (leaving out the one patch that fixes a direction, e.g. a
    # corridor's far end wall, would make it undetermined: that patch's d is not an error estimate)
    Vd = vH[:, eH > emax * 1e-10]
    d = (d @ Vd) @ Vd.T
    return d.T @ d
