"""Covariance variants of an ICP result for the NEES study (bench/adjustment_nees.py, bench/icp_error_sources.py);
not used by the pipeline.

The ICP states one covariance (core/icp/covariance.py).  The study compares it with other models on the
same correspondences: :func:`covariance_variants` rebuilds a result's final fit from the ICP's public
pieces - the source samples as :func:`~tls_registration.core.icp.register_voxels` draws them (the fine
samples are the first draw of ``default_rng(cfg.seed)``), the final correspondences at the result's pose
within its last search distance, the data's covariance - checks that it is the same fit (the textbook
covariance equal to the result's, bit for bit) and computes:

* ``inflation``: ``f s0^2 H^-1 + C_edge`` (the correlation-inflated model);
* ``surface_bias_cells``, ``surface_bias_strips``: ``s0^2 H^-1 + C_edge + C_bias`` with either patch shape;
* ``cluster_L`` (L = 0, 0.1, 0.25, 0.5 m): the cluster-robust sandwich ``H^-1 M H^-1``, ``M = sum_cells g g^T``
  with g the sum of the score vectors ``w r J`` of a cell of edge L (L = 0: every correspondence its own
  cluster, the heteroscedasticity-consistent estimate).  It allows any correlation of the residuals within a
  cell and any error in the weights; it cannot see an error that leaves no trace in the residuals;
* ``jackknife``: the delete-one-patch jackknife (:func:`patch_jackknife_covariance`);
* with the result's own surface-bias term: ``cluster_0.5+bias`` and ``jackknife+bias``.

Findings: docs/BENCHMARKS.md.
"""

from __future__ import annotations

import numpy as np

from tls_registration.core import icp
from tls_registration.core.voxels import VoxelCloud, pack_keys, voxel_indices


def covariance_variants(
    vcs: VoxelCloud, target: icp.ReferenceModel, res: icp.RegistrationResult, config: icp.ICPConfig | None = None
) -> dict:
    """The covariance variants (name -> 6x6) of ``res``, the result of ``register_voxels(vcs, target, ...,
    config)``; {} for a result rejected before its covariance was made.  Raises ``RuntimeError`` when the
    rebuilt fit is not the result's."""
    if res.covariance_textbook is None:
        return {}
    cfg = config or icp.ICPConfig()
    rng = np.random.default_rng(cfg.seed)
    try:
        S = icp.source_samples(vcs, cfg.min_source_points, cfg.max_source_planarity, cfg.max_samples, rng, True)
    finally:
        vcs.drop_coarser()  # (as register_voxels leaves the cloud)
    fit = icp.final_fit(S, target.fine, res.T, res.correspondence_distance_m, cfg)
    cov = icp.data_covariance(fit, S, res.T, cfg, target.voxel_size)
    if not np.array_equal(cov.C_text, res.covariance_textbook):
        raise RuntimeError("the rebuilt final fit differs from the result's (textbook covariance)")
    c, ok = fit.c, fit.ok
    extra = {"inflation": cov.f_corr * cov.C_text + cov.C_edge}
    for pt in ("cells", "strips"):
        extra["surface_bias_" + pt] = (
            cov.C_text
            + cov.C_edge
            + icp.surface_bias_covariance(
                c.q[ok], c.nt[ok], fit.J, fit.w, cov.Hinv_d, cfg, patches=pt, origin=res.T[:3, 3]
            )
        )
    return sandwich_variants(fit, cov.Hinv, cfg.correlation_length, cov.C_bias, extra)


def sandwich_variants(
    fit, Hinv: np.ndarray, length: float = 0.5, C_bias: np.ndarray | None = None, extra: dict | None = None
) -> dict:
    """The cluster sandwiches, the jackknife on patches of edge ``length`` and, with the surface-bias
    term ``C_bias``, the 0.5 m cluster sandwich and the jackknife each plus ``C_bias``; then ``extra``."""
    J, w, r = fit.J, fit.w, fit.r
    gsc = J * (w * r)[:, None]
    q = fit.c.q[fit.ok]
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
    out["jackknife"] = patch_jackknife_covariance(q, fit.c.nt[fit.ok], J, w, r, H, length)
    if C_bias is not None:
        for kk in [k for k in out if k.startswith("jackknife")]:
            out[kk + "+bias"] = out[kk] + C_bias
        out["cluster_0.5+bias"] = out["cluster_0.5"] + C_bias
    out.update(extra or {})
    return out


def patch_index(q: np.ndarray, nt: np.ndarray, length: float) -> np.ndarray:
    """Patch of every correspondence: its cell of edge ``length`` x the signed grid axis nearest its normal."""
    ax = np.argmax(np.abs(nt), axis=1)
    sgn = nt[np.arange(len(nt)), ax] > 0
    key = pack_keys(np.floor(q / length).astype(np.int64)) * 6 + ax * 2 + sgn
    return np.unique(key, return_inverse=True)[1].ravel()


def patch_jackknife_covariance(
    q: np.ndarray, nt: np.ndarray, J: np.ndarray, w: np.ndarray, r: np.ndarray, H: np.ndarray, length: float
) -> np.ndarray:
    """Delete-one-patch jackknife of the weighted least-squares solution (cluster-robust, CR3 type):
    ``sum_s d_s d_s^T`` with ``d_s = (H - H_s)^-1 g_s`` the exact change of the linearised solution when
    patch s (a cell of edge ``length`` x one signed normal direction) is left out, ``H_s = sum_{i in s}
    w_i J_i J_i^T``, ``g_s = sum_{i in s} w_i J_i r_i``.  Unlike the plain cluster sandwich it undoes the
    part of a patch's common offset that the fit absorbed into the pose (the patch's leverage): a curved
    or edged object (a post, a trunk, a box corner, a person) whose centroids sit millimetres off the
    other scan's planes, coherently over the object, moves the pose by d_s.  No residual-free error (the
    voxel-face truncation offset of a surface that alone fixes a direction) can show here; that is
    :func:`~tls_registration.core.icp.surface_bias_covariance`.  With few patches the jackknife is noisy."""
    if len(q) == 0:
        return np.zeros((6, 6))
    inv_ = patch_index(q, nt, length)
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
