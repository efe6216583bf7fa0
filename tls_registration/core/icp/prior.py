"""The prior pose as an observation: its information matrix, restricted to the directions the data
do not determine."""
from __future__ import annotations

import numpy as np

from .config import ICPConfig


def prior_on(dirs: list, Pinv: np.ndarray) -> np.ndarray:
    """The prior's information restricted to the translation directions the data do not determine."""
    out = np.zeros((6, 6))
    for u in dirs:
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
