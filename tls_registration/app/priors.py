"""Priors beyond the prealignment filter: manual priors from a JSON file, and what the block adjustment
needs of a prior beyond its pose (its values on /tls/network/status) with the way back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core import prealignment

#: how far R^T R of a prior's rotation may be from the identity (max abs element)
ORTHONORMAL_TOL = 1e-6


class PriorsError(ValueError):
    """A manual priors file that cannot be used: one line naming the file, the entry and the field."""


def _entry(path, k: int, e) -> dict:
    where = f"{path}: scans[{k}]"
    if not isinstance(e, dict):
        raise PriorsError(f"{where}: must be an object with 'index' or 'stamp_ns' and 'T_project_scan', got {e!r:.80}")
    unknown = set(e) - {"index", "stamp_ns", "T_project_scan", "sigma_xyz_m", "sigma_rpy_deg"}
    if unknown:
        raise PriorsError(
            f"{where}: unknown key(s) {sorted(unknown)} "
            "(valid: index, stamp_ns, T_project_scan, sigma_xyz_m, sigma_rpy_deg)"
        )
    if "index" not in e and "stamp_ns" not in e:
        raise PriorsError(f"{where}: a prior needs 'index' (scan number >= 0) or 'stamp_ns'")
    for key in ("index", "stamp_ns"):
        v = e.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
            raise PriorsError(f"{where}: {key} must be an integer >= 0, got {v!r}")
    if "T_project_scan" not in e:
        raise PriorsError(f"{where}: missing T_project_scan (a 4x4 matrix, rows)")
    try:
        T = np.asarray(e["T_project_scan"], float)
    except (TypeError, ValueError):
        raise PriorsError(f"{where}: T_project_scan must be a 4x4 matrix of numbers") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise PriorsError(f"{where}: T_project_scan must be a finite 4x4 matrix, got shape {T.shape}")
    err = float(np.max(np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3))))
    if err > ORTHONORMAL_TOL or np.linalg.det(T[:3, :3]) < 0:
        raise PriorsError(
            f"{where}: T_project_scan's rotation is not orthonormal "
            f"(max |R^T R - I| = {err:.3g} > {ORTHONORMAL_TOL:g}, "
            f"det {np.linalg.det(T[:3, :3]):.6g}): a rigid transform is needed"
        )
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise PriorsError(f"{where}: T_project_scan's last row must be 0 0 0 1, got {T[3].tolist()}")
    out = {"index": e.get("index"), "stamp_ns": e.get("stamp_ns"), "T": T}
    for key, default in (("sigma_xyz_m", [0.1, 0.1, 0.1]), ("sigma_rpy_deg", [1.0, 1.0, 5.0])):
        try:
            sig = np.asarray(e.get(key, default), float)
        except (TypeError, ValueError):
            sig = np.zeros(0)
        if sig.shape != (3,) or not np.all(np.isfinite(sig)) or np.any(sig <= 0):
            raise PriorsError(f"{where}: {key} must be 3 finite numbers > 0, got {e.get(key)!r}")
        out[key] = sig.tolist()
    return out


def load_priors(path: str | Path | None) -> list[dict]:
    """Manual prealignment JSON: {"scans": [{"index" or "stamp_ns", "T_project_scan", "sigma_xyz_m": [3],
    "sigma_rpy_deg": [3]}]}. Every entry is checked (shape, a rigid T within :data:`ORTHONORMAL_TOL`,
    finite values, sigmas > 0, no unknown key, no scan twice); a bad one raises :class:`PriorsError`
    naming the file, the entry and the field. Whether the scan exists is known only at the end of the
    bag: :func:`unused_priors`."""
    if not path:
        return []
    p = Path(path)
    if not p.is_file():
        raise PriorsError(f"priors file not found: {p}")
    try:
        d = json.loads(p.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise PriorsError(f"{p}: not JSON ({e})") from None
    if not isinstance(d, dict) or not isinstance(d.get("scans"), list):
        raise PriorsError(
            f'{p}: the top level must be an object {{"scans": [...]}}, got {type(d).__name__}'
            + ("" if not isinstance(d, dict) else f" with keys {sorted(d)}")
        )
    out = [_entry(p, k, e) for k, e in enumerate(d["scans"])]
    seen = set()
    for k, e in enumerate(out):
        key = ("index", e["index"]) if e["index"] is not None else ("stamp_ns", e["stamp_ns"])
        if key in seen:
            raise PriorsError(f"{p}: scans[{k}]: a second prior for {key[0]} {key[1]}")
        seen.add(key)
    return out


def unused_priors(priors: list[dict], scans: list[tuple[int, int]]) -> list[str]:
    """The manual priors that matched no scan of the bag (``scans``: (index, stamp_ns)), one line each."""
    idx = {i for i, _ in scans}
    stamps = {s for _, s in scans}
    out = []
    for m in priors:
        if m["index"] is not None and m["index"] not in idx:
            out.append(
                f"manual prior for scan index {m['index']} unused: the bag has no such scan (0..{len(scans) - 1})"
            )
        elif m["index"] is None and int(m["stamp_ns"]) not in stamps:
            out.append(f"manual prior for stamp_ns {m['stamp_ns']} unused: no scan has that stamp")
    return out


def prior_values(prior) -> dict:
    """What the block adjustment needs of a prior beyond its pose (the key/values of the prealignment
    node's status record on /tls/network/status, next to the Odometry on /tls/prealignment): the project
    frame and, if the filter used one, the setup's averaged GNSS fix (ENU of the site reference, m) with
    its 3x3 covariance (m^2, row-major)."""
    v = {"project_frame": getattr(prior, "frame", "first_scan")}
    if getattr(prior, "roll_pitch_measured", None) is not None:
        v["roll_pitch_measured"] = "true" if prior.roll_pitch_measured else "false"
    if getattr(prior, "absolute", False):
        v["prior_absolute"] = "true"  # a manual prior: its error against the plan's frame (Prior.absolute)
    g, C = getattr(prior, "gnss_enu", None), getattr(prior, "gnss_cov", None)
    if g is not None and C is not None:
        v["gnss_enu_m"] = " ".join(f"{x:.6f}" for x in np.asarray(g, float).ravel())
        v["gnss_cov_m2"] = " ".join(f"{x:.9e}" for x in np.asarray(C, float).ravel())
    return v


def prior_from_values(T: np.ndarray, C: np.ndarray, values: dict | None):
    """The inverse of :func:`prior_values` with the Odometry's pose: an object with ``T_project_scan``,
    ``covariance``, ``frame``, ``gnss_enu``, ``gnss_cov`` (what :meth:`Session.add_datum` and
    :meth:`Session.add_outcome` read)."""
    v = values or {}
    out = prealignment.Prior(
        index=-1,
        stamp_ns=0,
        T_project_scan=np.asarray(T, float),
        covariance=np.asarray(C, float),
        frame=v.get("project_frame", "first_scan"),
        roll_pitch_measured={"true": True, "false": False}.get(v.get("roll_pitch_measured")),
        absolute=v.get("prior_absolute") == "true",
    )
    try:
        if "gnss_enu_m" in v and "gnss_cov_m2" in v:
            g = np.array([float(x) for x in v["gnss_enu_m"].split()])
            Cg = np.array([float(x) for x in v["gnss_cov_m2"].split()])
            if g.shape == (3,) and Cg.shape == (9,):
                out.gnss_enu, out.gnss_cov = g, Cg.reshape(3, 3)
    except ValueError:
        pass
    return out
