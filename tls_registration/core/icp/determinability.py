"""Determinability of a registration: weakly determined directions from the covariance's shape and
from the support of the matched planes."""
from __future__ import annotations

import numpy as np

from .config import ICPConfig
from .correspondences import Correspondences


def format_axis(a: np.ndarray) -> str:
    a = a if a[np.argmax(np.abs(a))] >= 0 else -a
    return "(" + ", ".join(f"{x:.2f}" for x in a + 0.0) + ")"


def determinability(C: np.ndarray, lever: float, cfg: ICPConfig, C_shape: np.ndarray | None = None,
                    C_floor: np.ndarray | None = None):
    """Weak directions: axes and ratios from ``C_shape`` (the information geometry, the textbook
    covariance: the surface-bias term adds a floor to every direction and would hide a weak one),
    sigmas from the stated covariance ``C``; the absolute minimum ``weak_min_sigma_m`` is applied to
    ``C_floor`` (default ``C``): with ``surface_bias`` the correlation-inflated textbook covariance, so
    that what counts as weak is the same whichever model states the covariance (the floor was set on
    the inflated sigmas; a corridor's axis held by its end walls to 0.3 mm stated is still its weak
    direction, 2.5 x the median by the information shape)."""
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
        for kind, s, sm, sm0, sf, ax in (("translation", st[i], st[i], st0[i], sf_t[i], vt[:, i]),
                                         ("rotation", sr[i], sr[i] * lever, sr0[i] * lever, sf_r[i] * lever,
                                          vr[:, i])):
            if sm0 > cfg.weak_ratio * ref0 and sf > cfg.weak_min_sigma_m:
                if kind == "translation":
                    txt = (f"translation along {format_axis(ax)} weakly determined: sigma "
                           f"{format_length(s)} vs {format_length(ref)} median")
                else:
                    txt = (f"rotation about {format_axis(ax)} weakly determined: sigma "
                           f"{np.degrees(s):.4f} deg ({format_length(sm)} at {lever:.1f} m) vs {format_length(ref)} median")
                weak.append({"axis": (ax if ax[np.argmax(np.abs(ax))] >= 0 else -ax).tolist(), "kind": kind,
                             "sigma": float(s), "sigma_metric_m": float(sm), "reference_m": ref, "text": txt})
    weak.sort(key=lambda d: -d["sigma_metric_m"])
    return weak


def support(c: Correspondences, ok: np.ndarray, C: np.ndarray, cfg: ICPConfig, known: set,
            C_shape: np.ndarray | None = None) -> list[dict]:
    """Translation directions of the covariance whose information rests on few planes facing them
    (fewer than ``min_support`` matched samples with ``|n.u| >= 0.5``): one end wall of a corridor
    far away determines the axis with a small sigma, but on a handful of voxels - a weak direction."""
    out = []
    nt = c.nt[ok]
    inl = np.abs(c.z[ok]) <= 3.0 * c.k
    et, vt = np.linalg.eigh((C if C_shape is None else C_shape)[:3, :3])   # axes: as determinability
    for i in (2, 1, 0):
        u = vt[:, i]
        u = u if u[np.argmax(np.abs(u))] >= 0 else -u
        n_sup = int(np.sum(inl & (np.abs(nt @ u) >= 0.5)))
        if n_sup < cfg.min_support and tuple(np.round(u, 6)) not in known:
            s = float(np.sqrt(max(et[i] if C_shape is None else u @ C[:3, :3] @ u, 0.0)))
            out.append({"axis": u.tolist(), "kind": "translation", "sigma": s, "sigma_metric_m": s,
                        "reference_m": float("nan"), "support": n_sup,
                        "text": f"translation along {format_axis(u)} weakly determined: only {n_sup} matched planes "
                                f"face it (minimum {cfg.min_support}); sigma {format_length(s)}"})
    return out


def format_length(x: float) -> str:
    if x >= 1.0:
        return f"{x:.2f} m" if x < 1e3 else "> 1 km (undetermined)"
    if x >= 0.01:
        return f"{x * 1e3:.0f} mm"
    return f"{x * 1e3:.2f} mm"
