"""Priors beyond the prealignment filter: manual priors from a JSON file, and what the block adjustment
needs of a prior beyond its pose (its values on /tls/network/status) with the way back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core import prealignment


def load_priors(path: str | Path | None) -> list[dict]:
    """Manual prealignment JSON: {"scans": [{"index" or "stamp_ns", "T_project_scan", "sigma_xyz_m": [3],
    "sigma_rpy_deg": [3]}]}."""
    if not path:
        return []
    d = json.loads(Path(path).read_text())
    out = []
    for e in d.get("scans", []):
        if "index" not in e and "stamp_ns" not in e:
            raise ValueError(f"{path}: a prior needs 'index' or 'stamp_ns': {e}")
        T = np.asarray(e["T_project_scan"], float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"{path}: T_project_scan must be a finite 4x4 matrix")
        out.append(
            {
                "index": e.get("index"),
                "stamp_ns": e.get("stamp_ns"),
                "T": T,
                "sigma_xyz_m": list(e.get("sigma_xyz_m", [0.1, 0.1, 0.1])),
                "sigma_rpy_deg": list(e.get("sigma_rpy_deg", [1.0, 1.0, 5.0])),
            }
        )
    return out


def prior_values(prior) -> dict:
    """What the block adjustment needs of a prior beyond its pose (the key/values of the prealignment
    node's status record on /tls/network/status, next to the Odometry on /tls/prealignment): the project
    frame and, if the filter used one, the setup's averaged GNSS fix (ENU of the site reference, m) with
    its 3x3 covariance (m^2, row-major)."""
    v = {"project_frame": getattr(prior, "frame", "first_scan")}
    if getattr(prior, "roll_pitch_measured", None) is not None:
        v["roll_pitch_measured"] = "true" if prior.roll_pitch_measured else "false"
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
