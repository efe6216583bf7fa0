"""Determinability of a registration: weakly determined directions from the covariance's shape and
from the support of the matched planes, the covariance raised along them, and the information
spectrum.

From the marginal covariance blocks (Schur complements of H): eigen-decomposition of the 3x3
translation and rotation blocks, rotation sigmas scaled to a metric displacement by the lever arm L
(RMS distance of the matched samples from their centroid).  A direction is weakly determined when its
metric sigma exceeds ``weak_ratio`` x the lower median of the six (on the information shape) and
``weak_min_sigma_m`` (on the correlation-inflated covariance), or when fewer than ``min_support``
matched planes face it."""

from __future__ import annotations

import numpy as np

from .config import ICPConfig
from .correspondences import Correspondences, FinalFit
from .covariance import DataCovariance, raise_along
from .reasons import format_axis, format_length


def determinability(
    C: np.ndarray, lever: float, cfg: ICPConfig, C_shape: np.ndarray | None = None, C_floor: np.ndarray | None = None
):
    """Weak directions: axes and ratios from ``C_shape`` (the information geometry, the textbook
    covariance: the surface-bias term adds a floor to every direction and would hide a weak one),
    sigmas from the stated covariance ``C``; the absolute minimum ``weak_min_sigma_m`` is applied to
    ``C_floor`` (default ``C``): with ``surface_bias`` the correlation-inflated textbook covariance, so
    that what counts as weak is the same whichever model states the covariance (the floor is a sigma
    of the inflated model; a corridor's axis held by its end walls to a small stated sigma is still
    its weak direction by the information shape)."""
    Cs = C if C_shape is None else C_shape
    et, vt = np.linalg.eigh(Cs[:3, :3])
    er, vr = np.linalg.eigh(Cs[3:, 3:])
    st0 = np.sqrt(np.maximum(et, 0))
    sr0 = np.sqrt(np.maximum(er, 0))
    metric0 = np.r_[st0, sr0 * lever]
    ref0 = float(np.sort(metric0)[2])
    if C_shape is None:
        st, sr = st0, sr0
    else:
        st = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vt, C[:3, :3], vt), 0))
        sr = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vr, C[3:, 3:], vr), 0))
    metric = np.r_[st, sr * lever]
    ref = float(np.sort(metric)[2])
    if C_floor is None:
        sf_t, sf_r = st, sr
    else:
        sf_t = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vt, C_floor[:3, :3], vt), 0))
        sf_r = np.sqrt(np.maximum(np.einsum("ji,jk,ki->i", vr, C_floor[3:, 3:], vr), 0))
    weak = []
    for i in range(3):
        for kind, s, sm, sm0, sf, ax in (
            ("translation", st[i], st[i], st0[i], sf_t[i], vt[:, i]),
            ("rotation", sr[i], sr[i] * lever, sr0[i] * lever, sf_r[i] * lever, vr[:, i]),
        ):
            if sm0 > cfg.weak_ratio * ref0 and sf > cfg.weak_min_sigma_m:
                if kind == "translation":
                    txt = (
                        f"translation along {format_axis(ax)} weakly determined: sigma "
                        f"{format_length(s)} vs {format_length(ref)} median"
                    )
                else:
                    txt = (
                        f"rotation about {format_axis(ax)} weakly determined: sigma {np.degrees(s):.4f} deg "
                        f"({format_length(sm)} at {lever:.1f} m) vs {format_length(ref)} median"
                    )
                weak.append(
                    {
                        "axis": (ax if ax[np.argmax(np.abs(ax))] >= 0 else -ax).tolist(),
                        "kind": kind,
                        "sigma": float(s),
                        "sigma_metric_m": float(sm),
                        "reference_m": ref,
                        "text": txt,
                    }
                )
    weak.sort(key=lambda d: -d["sigma_metric_m"])
    return weak


def support(
    c: Correspondences, ok: np.ndarray, C: np.ndarray, cfg: ICPConfig, known: set, C_shape: np.ndarray | None = None
) -> list[dict]:
    """Translation directions of the covariance whose information rests on few planes facing them
    (fewer than ``min_support`` matched samples with ``|n.u| >= 0.5``): one end wall of a corridor
    far away determines the axis with a small sigma, but on a handful of voxels - a weak direction."""
    out = []
    nt = c.nt[ok]
    inl = np.abs(c.z[ok]) <= 3.0 * c.k
    et, vt = np.linalg.eigh((C if C_shape is None else C_shape)[:3, :3])  # axes: as determinability
    for i in (2, 1, 0):
        u = vt[:, i]
        u = u if u[np.argmax(np.abs(u))] >= 0 else -u
        n_sup = int(np.sum(inl & (np.abs(nt @ u) >= 0.5)))
        if n_sup < cfg.min_support and tuple(np.round(u, 6)) not in known:
            s = float(np.sqrt(max(et[i] if C_shape is None else u @ C[:3, :3] @ u, 0.0)))
            out.append(
                {
                    "axis": u.tolist(),
                    "kind": "translation",
                    "sigma": s,
                    "sigma_metric_m": s,
                    "reference_m": float("nan"),
                    "support": n_sup,
                    "text": f"translation along {format_axis(u)} weakly determined: only {n_sup} matched planes "
                    f"face it (minimum {cfg.min_support}); sigma {format_length(s)}",
                }
            )
    return out


def lever_arm(q: np.ndarray) -> float:
    """RMS distance of the matched samples ``q`` from their centroid (m): the arm that turns a rotation
    sigma into a displacement."""
    return float(np.sqrt(np.mean(np.sum((q - q.mean(axis=0)) ** 2, axis=1))))


def weak_directions(cov: DataCovariance, fit: FinalFit, lever: float, cfg: ICPConfig) -> tuple[np.ndarray, list[dict]]:
    """(C, weak directions) of the data's covariance ``cov.C``: the directions from the information
    shape and the support (:func:`determinability`, :func:`support`); with ``surface_bias``, C raised
    along them to the correlation-inflated covariance (:func:`~.covariance.raise_along`) and the same
    directions found again with their sigmas now the raised ones.  Along a weakly determined direction
    the surface-bias model (a bias per plane patch, averaged over the many patches that face a
    direction) does not hold: few patches or a short lever fix it, and their correlated errors are what
    the correlation-inflated sigma bounds."""

    def weak_of(C_):
        w0 = determinability(C_, max(lever, 1e-3), cfg, cov.shape, cov.floor)
        return w0 + support(fit.c, fit.ok, C_, cfg, {tuple(np.round(w_["axis"], 6)) for w_ in w0}, cov.shape)

    C = cov.C
    weak = weak_of(C)
    if cov.floor is not None and weak:
        C = raise_along(C, cov.floor, weak)
        weak = weak_of(C)
    return C, weak


def information_spectrum(C: np.ndarray, lever: float) -> tuple[np.ndarray, float]:
    """(eigenvalues ascending, condition number) of the information matrix scaled to metres: rotations
    as arc at the lever arm, ``(S C S)^-1`` with ``S = diag(1, 1, 1, L, L, L)``."""
    Sd = np.r_[np.ones(3), np.full(3, max(lever, 1e-3))]
    Cs = C * np.outer(Sd, Sd)
    ec = np.linalg.eigvalsh(Cs)
    info_eig = np.sort(1.0 / np.maximum(ec, 1e-300))
    return info_eig, float(info_eig[-1] / max(info_eig[0], 1e-300))
