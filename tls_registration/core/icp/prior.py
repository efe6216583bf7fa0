"""The prior pose as an observation: its information matrix, restricted to the directions the data
do not determine, and the covariance of a solution with it there.

Along a translation direction u that fewer than ``min_support_solve`` matched planes face, the data
give no information; with a prior covariance P the prior enters there, in the solver (the observation
``delta(T, T_prior) ~ N(0, P)``) and in the covariance: ``C = (C_data^-1 + P_u)^-1`` with
``P_u = sum_u (u^T P^-1 u) u u^T`` the prior's information on those directions."""

from __future__ import annotations

import numpy as np

from .config import ICPConfig
from .covariance import DataCovariance
from .reasons import format_axis, format_length


def prior_on(dirs: list, Pinv: np.ndarray) -> np.ndarray:
    """The prior's information restricted to the directions the data do not determine: translations
    (3-vectors u) and rotation axes (6-vectors ``(0, 0, 0, u)``)."""
    out = np.zeros((6, 6))
    for u in dirs:
        if len(u) == 6:
            out += float(u @ Pinv @ u) * np.outer(u, u)
        else:
            out[:3, :3] += float(u @ Pinv[:3, :3] @ u) * np.outer(u, u)
    return out


def prior_information(prior_cov: np.ndarray | None) -> np.ndarray | None:
    """Inverse of the prior covariance (unknown / non-finite components carry no information)."""
    if prior_cov is None:
        return None
    P = np.asarray(prior_cov, float)
    bad = ~np.isfinite(np.diag(P))
    P = np.where(np.isfinite(P), P, 0.0)
    P[bad, :] = 0.0
    P[:, bad] = 0.0
    P[bad, bad] = 1e30
    e, V = np.linalg.eigh(0.5 * (P + P.T))
    info = np.where(e > 1e-30, 1.0 / np.maximum(e, 1e-300), 0.0)
    info = np.where(e > 1e20, 0.0, info)
    return (V * info) @ V.T


def prior_of(cfg: ICPConfig, prior_cov: np.ndarray | None, T_init: np.ndarray, T_prior: np.ndarray | None):
    """(the prior's mean, its information or None, the solver's prior observation or None)."""
    T_pr = T_init if T_prior is None else np.asarray(T_prior, float)
    Pinv = prior_information(prior_cov) if cfg.prior_in_solution else None
    return T_pr, Pinv, (None if Pinv is None else (T_pr, Pinv))


def covariance_with_prior(
    C_data: np.ndarray, cov: DataCovariance, H: np.ndarray, dirs: list, Pinv: np.ndarray | None, cfg: ICPConfig
) -> tuple[np.ndarray, list[str]]:
    """The covariance with the prior as an observation along the directions ``dirs`` the data do not
    determine, and a note for every translation direction where the prior carries most of the
    information (its sigma below 0.7 of the data's).  ``C_data``: the data's covariance (after the raise
    along weak directions); without a prior information ``Pinv`` or such directions, ``C_data`` itself.

    ``inflation``: the prior joins the normal equations at the data's weight, ``C = f s0^2 (H + f s0^2
    P_u)^-1 + C_edge``; ``surface_bias``: ``C = (C_data^-1 + P_u)^-1`` (inverses by eigen-decomposition,
    eigenvalues floored at 1e-14 of the largest)."""
    if Pinv is None or not dirs:
        return C_data, []
    if cfg.covariance_model == "inflation":
        sig2 = cov.inflation * cov.s0sq
        Hp = H + sig2 * prior_on(dirs, Pinv)
        e2, v2 = np.linalg.eigh(0.5 * (Hp + Hp.T))
        C = sig2 * (v2 / np.maximum(e2, max(e2.max(), 1e-300) * 1e-14)) @ v2.T + cov.C_edge
    else:
        ed, vd = np.linalg.eigh(C_data)
        info = (vd / np.maximum(ed, max(ed.max(), 1e-300) * 1e-14)) @ vd.T
        Hp = info + prior_on(dirs, Pinv)
        e2, v2 = np.linalg.eigh(0.5 * (Hp + Hp.T))
        C = (v2 / np.maximum(e2, max(e2.max(), 1e-300) * 1e-14)) @ v2.T
    C = 0.5 * (C + C.T)
    return C, prior_notes(C_data, C)


def prior_notes(C_data: np.ndarray, C: np.ndarray) -> list[str]:
    """The translation directions (eigenvectors of the data's translation block, largest first), and the
    least determined rotation axis, where the covariance with the prior ``C`` is below 0.7 of the data's
    sigma: the prior is kept there."""
    notes = []
    ep, vp = np.linalg.eigh(C_data[:3, :3])
    for i in (2, 1, 0):
        u = vp[:, i]
        s_d = float(np.sqrt(max(ep[i], 0.0)))
        s_c = float(np.sqrt(max(u @ C[:3, :3] @ u, 0.0)))
        if s_c < 0.7 * s_d:
            notes.append(
                f"translation along {format_axis(u)} not determined by the scan data (sigma from the data "
                f"{format_length(s_d)}): the prior is kept there, sigma {format_length(s_c)} with the prior"
            )
    # a rotation axis the data do not see (informative_arms: a heading from a floor alone)
    er, vr = np.linalg.eigh(C_data[3:, 3:])
    u = vr[:, 2]
    s_d = float(np.sqrt(max(er[2], 0.0)))
    s_c = float(np.sqrt(max(u @ C[3:, 3:] @ u, 0.0)))
    if s_c < 0.7 * s_d:
        data = "> 90 deg (undetermined)" if s_d > np.pi / 2 else f"{np.degrees(s_d):.2f} deg"
        notes.append(
            f"rotation about {format_axis(u)} not determined by the scan data (sigma from the data {data}): "
            f"the prior is kept there, sigma {np.degrees(s_c):.2f} deg with the prior"
        )
    return notes
