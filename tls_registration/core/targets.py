"""Retro-reflective targets in a scan: centre (scan frame) with a 3x3 covariance (guide 6.3, Fig. 31).

A target is what the scanner sees of a retro-reflector: returns much brighter than any natural surface
(guide 3.3: walls -5..-10 dB, retro-reflective targets > 0 dB) on a small flat disc / square or on a
sphere of a known size. :func:`extract_targets` works on the filtered full-resolution scan (before voxel
reduction; mixed pixels at a sphere's silhouette are darker and carry a high pulse deviation, so the
reflectance and deviation filters have removed them; bright points removed only by the geometric
mixed-pixel test still count, ``exempt_geometry_mixed``: a sphere's limb pixels look like mixed pixels
to a range-only test, see core/ingest.py):

1. bright points: ``reflectance >= min_reflectance_db`` (0 dB);
2. clusters: single linkage of the bright points within ``link_m`` (0.15 m: targets are further apart,
   and the size test rejects anything larger that merges);
3. per cluster, the tests in this order (the first that fails is the reason of the rejection):
   * at least ``min_points`` points (5);
   * a plane through the points (PCA): if its RMS is at most ``max_rms_m`` (5 mm, a few range-noise
     sigmas) the cluster is a *flat target*; its in-plane radius (largest distance of a point from the
     centroid) must lie in ``flat_radius_m`` (0.01 .. 0.12 m); centre = the centroid;
   * otherwise a *sphere*: a free sphere fit (algebraic, then Gauss-Newton) whose radius must lie within
     ``sphere_radius_tol_m`` (15 mm; a cap seen from one side fixes its radius poorly) of one of the
     known ``sphere_radii_m`` (0.0725 m = 145 mm spheres); then the fit with that radius fixed, whose
     RMS must be at most ``max_rms_m``, with the centre behind the surface (seen from the scanner).

Covariance of the centre (scan frame, m^2):
* flat: ``C_points / n`` (the standard error of the mean of the cluster: in the plane the sampling of the
  target's area, conservative for a regular scan grid; along the normal the range noise);
* sphere: ``s^2 (J^T J)^-1`` of the fixed-radius fit, ``s`` = its residual RMS (at least the floor);
* both plus ``sigma_floor_m^2`` I (0.5 mm: what the models leave out - footprint, calibration).

ROS-free (numpy / scipy).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .config import NON_NEGATIVE, POSITIVE, load_section

__all__ = ["TargetConfig", "Target", "extract_targets", "KIND_FLAT", "KIND_SPHERE", "KIND_NAMES"]

KIND_FLAT, KIND_SPHERE = 1, 2
KIND_NAMES = {KIND_FLAT: "flat", KIND_SPHERE: "sphere"}


@dataclass
class TargetConfig:
    """Parameters of :func:`extract_targets` (ROS parameters ``targets.*``); see the module docstring."""

    enabled: bool = True
    min_reflectance_db: float = 0.0
    link_m: float = field(default=0.15, metadata=POSITIVE)
    min_points: int = field(default=5, metadata={"min": 3})
    max_rms_m: float = field(default=0.005, metadata=POSITIVE)
    flat_radius_m: tuple[float, float] = field(default=(0.01, 0.12), metadata={**NON_NEGATIVE, "increasing": True})
    sphere_radii_m: tuple[float, ...] = field(default=(0.0725,), metadata=POSITIVE)
    sphere_radius_tol_m: float = field(default=0.015, metadata=NON_NEGATIVE)
    sigma_floor_m: float = field(default=0.0005, metadata=NON_NEGATIVE)
    exempt_geometry_mixed: bool = True  # bright points removed only by the geometric mixed-pixel
    # test still count (core/ingest.py: _target_candidates)

    @classmethod
    def from_dict(cls, d: dict | None) -> TargetConfig:
        return load_section(cls, d, "targets")


@dataclass
class Target:
    """One extracted target, scan frame (metres)."""

    centre: np.ndarray  # (3,)
    covariance: np.ndarray  # (3, 3) m^2
    kind: int  # KIND_FLAT | KIND_SPHERE
    n_points: int
    radius: float  # flat: in-plane radius of the points; sphere: the (known) radius used
    rms: float  # fit RMS (plane or sphere), m
    normal: np.ndarray = field(default_factory=lambda: np.zeros(3))  # flat: towards the scanner

    @property
    def kind_name(self) -> str:
        return KIND_NAMES.get(self.kind, "?")

    @property
    def sigma_m(self) -> float:
        """3D standard deviation of the centre, sqrt(trace C)."""
        return float(np.sqrt(np.trace(self.covariance)))


def extract_targets(
    points: np.ndarray, reflectance: np.ndarray | None, cfg: TargetConfig | None = None
) -> tuple[list[Target], list[dict]]:
    """Targets of one scan and the bright clusters rejected, each with its reason:
    ``(targets, [{'centroid', 'n_points', 'reason'}])``. Without reflectance there are no targets."""
    cfg = cfg or TargetConfig()
    if reflectance is None or not cfg.enabled or len(points) == 0:
        return [], []
    pts = np.asarray(points, float)
    refl = np.asarray(reflectance, float)
    with np.errstate(invalid="ignore"):
        bright = (refl >= cfg.min_reflectance_db) & np.isfinite(pts).all(axis=1)
    P = pts[bright]
    if len(P) == 0:
        return [], []
    labels = _clusters(P, cfg.link_m)
    targets, rejected = [], []
    order = np.argsort(labels, kind="stable")
    splits = np.flatnonzero(np.diff(labels[order])) + 1
    for idx in np.split(order, splits):
        C = P[idx]
        t, why = _classify(C, cfg)
        if t is None:
            rejected.append({"centroid": C.mean(axis=0), "n_points": int(len(C)), "reason": why})
        else:
            targets.append(t)
    targets.sort(key=lambda t: (float(np.arctan2(t.centre[1], t.centre[0])), float(t.centre[2])))
    return targets, rejected


def _clusters(P: np.ndarray, link: float) -> np.ndarray:
    if len(P) == 1:
        return np.zeros(1, int)
    pairs = cKDTree(P).query_pairs(link, output_type="ndarray")
    n = len(P)
    g = (
        sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        if len(pairs)
        else sp.coo_matrix((n, n))
    )
    return connected_components(g, directed=False)[1]


def _classify(C: np.ndarray, cfg: TargetConfig) -> tuple[Target | None, str]:
    n = len(C)
    if n < cfg.min_points:
        return None, f"too few points: {n} < min_points {cfg.min_points}"
    m = C.mean(axis=0)
    Q = C - m
    cov_pts = Q.T @ Q / n
    evals, evecs = np.linalg.eigh(cov_pts)
    normal = evecs[:, 0]
    if normal @ m > 0:  # towards the scanner (origin of the scan frame)
        normal = -normal
    plane_rms = float(np.sqrt(max(evals[0], 0.0)))
    floor = cfg.sigma_floor_m**2 * np.eye(3)
    if plane_rms <= cfg.max_rms_m:
        inplane = Q - np.outer(Q @ normal, normal)
        r = float(np.sqrt((inplane**2).sum(axis=1).max()))
        lo, hi = cfg.flat_radius_m
        if not lo <= r <= hi:
            return None, (
                f"flat but wrong size: in-plane radius {1000 * r:.0f} mm outside "
                f"[{1000 * lo:.0f}, {1000 * hi:.0f}] mm (targets.flat_radius_m)"
            )
        return Target(m, cov_pts / n + floor, KIND_FLAT, n, r, plane_rms, normal), ""
    if not cfg.sphere_radii_m:
        return (
            None,
            f"not planar: plane RMS {1000 * plane_rms:.1f} mm > {1000 * cfg.max_rms_m:.1f} mm and no sphere radii",
        )
    if n < 6:
        return None, f"not planar (plane RMS {1000 * plane_rms:.1f} mm) and too few points for a sphere fit ({n} < 6)"
    c_free, r_free, _ = _sphere_fit_free(C)
    radii = np.asarray(cfg.sphere_radii_m)
    if not np.isfinite(r_free):
        return None, f"not planar (plane RMS {1000 * plane_rms:.1f} mm) and no sphere fits"
    r0 = float(radii[np.argmin(np.abs(radii - r_free))])
    if abs(r_free - r0) > cfg.sphere_radius_tol_m:
        return None, (
            f"not planar (plane RMS {1000 * plane_rms:.1f} mm) and not a sphere target: fitted radius "
            f"{1000 * r_free:.0f} mm, known {[round(1000 * float(x), 1) for x in radii]} mm "
            f"+- {1000 * cfg.sphere_radius_tol_m:.0f} mm"
        )
    # fixed radius, started behind the visible cap (away from the scanner)
    u = m / max(np.linalg.norm(m), 1e-9)
    c, rms, JtJ = _sphere_fit_fixed(C, r0, m + u * r0 * 0.6)
    if c is None:
        return None, "sphere fit with the known radius did not converge"
    if rms > cfg.max_rms_m:
        return (
            None,
            f"not spherical: RMS {1000 * rms:.1f} mm > {1000 * cfg.max_rms_m:.1f} mm with radius {1000 * r0:.1f} mm",
        )
    if np.linalg.norm(c) <= np.linalg.norm(m):
        return None, "sphere centre in front of the surface (concave): not a sphere target"
    s2 = max(rms**2 * n / max(n - 3, 1), cfg.sigma_floor_m**2)
    try:
        cov = s2 * np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        return None, "sphere centre not determined (degenerate cap)"
    return Target(c, cov + floor, KIND_SPHERE, n, r0, rms, -u), ""


def _sphere_fit_free(C: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Algebraic fit |x|^2 = 2 a.x + b, refined by Gauss-Newton on |x - a| - r."""
    A = np.c_[2 * C, np.ones(len(C))]
    y = (C**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    a = sol[:3]
    r2 = sol[3] + a @ a
    if not r2 > 0:
        return a, float("nan"), float("nan")
    r = float(np.sqrt(r2))
    for _ in range(20):
        d = C - a
        dist = np.linalg.norm(d, axis=1)
        res = dist - r
        J = np.c_[-d / dist[:, None], -np.ones(len(C))]
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        a, r = a + step[:3], r + step[3]
        if np.abs(step).max() < 1e-9:
            break
    rms = float(np.sqrt(np.mean((np.linalg.norm(C - a, axis=1) - r) ** 2)))
    return a, float(abs(r)), rms


def _sphere_fit_fixed(C: np.ndarray, r: float, a0: np.ndarray):
    a = a0.copy()
    JtJ = None
    for _ in range(30):
        d = C - a
        dist = np.linalg.norm(d, axis=1)
        if np.any(dist < 1e-9):
            return None, float("inf"), None
        res = dist - r
        J = -d / dist[:, None]
        JtJ = J.T @ J
        try:
            step = np.linalg.solve(JtJ, -J.T @ res)
        except np.linalg.LinAlgError:
            return None, float("inf"), None
        a = a + step
        if np.abs(step).max() < 1e-10:
            break
    d = C - a
    dist = np.linalg.norm(d, axis=1)
    J = -d / dist[:, None]
    return a, float(np.sqrt(np.mean((dist - r) ** 2))), J.T @ J
