"""Georeferencing: the project frame (local east-north-up at the site reference) -> a coordinate reference
system given by its EPSG code, through pyproj (PROJ), no hand-written map projection.

Model. The project frame of an ENU run is the topocentric frame at the site reference (WGS84 latitude,
longitude, ellipsoidal height; REP 103 axes x east, y north, z up). A point's project coordinates go

    ENU --(PROJ topocentric, inverse)--> ECEF (EPSG:4978) --(pyproj Transformer)--> the target CRS

exactly, point by point (``points``). A projected CRS is not a rigid copy of the ENU frame: its grid north
turns by the meridian convergence and its distances are scaled by the point scale factor (UTM 0.9996 on the
central meridian), a compound CRS adds a height system (geoid). Formats that carry one rigid pose per scan
(E57 pose, PTX header, CloudCompare matrix) therefore get ``rigid_at``: the pose of the scan in the CRS that
is exact at the scan's origin, with the rotation of the local Jacobian of the mapping (its polar
decomposition: the convergence and the deflection of the height system's vertical), the scale left out.
``rigid_error`` states what that costs for given points (the distance between the rigid and the exact
transform); a merged LAS/LAZ and the pose CSV use the exact transform.

A run whose project frame is the levelled first scan (no GNSS fix at the first scan) reaches the ENU frame
through the levelled transform its control points determine (core/site_frame.py, ``T_enu_project``):
``ENU = T_enu_project project`` first, the rest as above (``with_site_transform``).

The target CRS must be projected (or compound with a projected horizontal part): coordinates in metres,
east/north axis order (pyproj ``always_xy``). WGS84 height vs a national height system: the datum
transformation is PROJ's (grids where PROJ has them installed, else its ballpark, stated in ``description``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from pyproj import CRS, Transformer

__all__ = ["GeoreferenceError", "ProjectToCrs", "crs_of", "crs_poses"]


class GeoreferenceError(ValueError):
    """A CRS that cannot be used for a project frame (unknown, geographic, or no site reference)."""


def crs_of(code: str | int) -> CRS:
    """The CRS of 'EPSG:nnnn' (or nnnn); refuses geographic and geocentric CRSs (a registered point
    cloud needs metric east/north/up coordinates)."""
    try:
        crs = CRS.from_user_input(f"EPSG:{code}" if isinstance(code, int) or str(code).isdigit() else code)
    except Exception as e:
        raise GeoreferenceError(f"unknown CRS {code!r}: {e}") from None
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    if not horizontal.is_projected:
        raise GeoreferenceError(
            f"{crs.to_string()} ({crs.name}) is not a projected CRS: give a projected one "
            "(UTM, a national grid), metres east/north"
        )
    return crs


@dataclass
class ProjectToCrs:
    """The transformation project frame (ENU at ``ref_llh``) -> ``crs``."""

    crs: CRS
    ref_llh: tuple[float, float, float]  # WGS84 lat, lon (deg), ellipsoidal height (m)
    # project -> ENU (4x4): None for an ENU project frame; the control points' levelled transform for a
    # first-scan project frame (core/site_frame.py)
    T_enu_project: np.ndarray | None = field(default=None, compare=False)

    def with_site_transform(self, T_enu_project: np.ndarray) -> ProjectToCrs:
        """The same transformation for a project frame that is ``T_enu_project`` away from the ENU frame."""
        return replace(self, T_enu_project=np.asarray(T_enu_project, float))

    @property
    def R_enu_project(self) -> np.ndarray:
        return np.eye(3) if self.T_enu_project is None else self.T_enu_project[:3, :3]

    def _to_enu(self, p: np.ndarray) -> np.ndarray:
        T = self.T_enu_project
        return p if T is None else p @ T[:3, :3].T + T[:3, 3]

    def __post_init__(self):
        lat, lon, h = (float(v) for v in self.ref_llh)
        self._enu_to_ecef = Transformer.from_pipeline(
            f"+proj=pipeline +step +inv +proj=topocentric +ellps=WGS84 +lat_0={lat!r} +lon_0={lon!r} +h_0={h!r}"
        )
        self._ecef_to_crs = Transformer.from_crs(CRS.from_epsg(4978), self.crs, always_xy=True)

    @property
    def description(self) -> str:
        lat, lon, h = self.ref_llh
        pre = ""
        if self.T_enu_project is not None:
            T = self.T_enu_project
            k = float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))
            pre = (
                "project frame = the levelled first scan; ENU = Rz(kappa) project + t with the control points' "
                f"levelled transform (block adjustment) t = [{T[0, 3]:.4f}, {T[1, 3]:.4f}, {T[2, 3]:.4f}] m, kappa "
                f"{k:.6f} deg; "
            )
        return pre + (
            f"{'ENU' if pre else 'project'} frame = local east-north-up (topocentric) at WGS84 lat {lat:.9f} deg, "
            f"lon {lon:.9f} deg, "
            f"h {h:.4f} m (ellipsoidal) -> ECEF (EPSG:4978) -> {self.crs.to_string()} ({self.crs.name}) by "
            f"pyproj/PROJ: {self._ecef_to_crs.description}"
        )

    def points(self, p_project: np.ndarray) -> np.ndarray:
        """Exact transform of (N, 3) project coordinates into the CRS (easting, northing, height)."""
        p = self._to_enu(np.asarray(p_project, float).reshape(-1, 3))
        x, y, z = self._enu_to_ecef.transform(p[:, 0], p[:, 1], p[:, 2])
        e, n, u = self._ecef_to_crs.transform(x, y, z)
        out = np.column_stack([e, n, u])
        if not np.all(np.isfinite(out)):
            raise GeoreferenceError(f"{self.crs.to_string()}: points outside the CRS's area of use")
        return out

    def to_project(self, X_crs: np.ndarray) -> np.ndarray:
        """The exact inverse of :meth:`points`: (N, 3) CRS coordinates (easting, northing, height) into the
        project frame (CRS -> ECEF -> ENU, PROJ both ways): control points given in the CRS."""
        X = np.asarray(X_crs, float).reshape(-1, 3)
        x, y, z = self._ecef_to_crs.transform(X[:, 0], X[:, 1], X[:, 2], direction="INVERSE")
        e, n, u = self._enu_to_ecef.transform(x, y, z, direction="INVERSE")
        out = np.column_stack([e, n, u])
        if not np.all(np.isfinite(out)):
            raise GeoreferenceError(f"{self.crs.to_string()}: coordinates outside the CRS's area of use")
        T = self.T_enu_project
        return out if T is None else (out - T[:3, 3]) @ T[:3, :3]

    def jacobian(self, p_project, step: float = 1.0) -> np.ndarray:
        """d(CRS)/d(project) at a point (central differences over +-``step`` m: the mapping is smooth on
        that scale, its second derivative ~1e-7/m)."""
        p = np.asarray(p_project, float).reshape(3)
        d = np.eye(3) * step
        plus = self.points(p + d)
        minus = self.points(p - d)
        return (plus - minus).T / (2 * step)

    def scale_and_rotation(self, p_project) -> tuple[float, np.ndarray]:
        """(mean scale factor, rotation) of the local Jacobian at a point (polar decomposition J = R S)."""
        J = self.jacobian(p_project)
        U, s, Vt = np.linalg.svd(J)
        R = U @ Vt
        if np.linalg.det(R) < 0:  # a left-handed CRS axis order would land here; always_xy keeps it right-handed
            raise GeoreferenceError(f"{self.crs.to_string()}: axes not right-handed east/north/up")
        return float(np.mean(s)), R

    def rigid_at(self, T_project_scan: np.ndarray) -> np.ndarray:
        """T_crs_scan: the scan's pose in the CRS, exact at the scan origin, rotation of the local Jacobian
        there (no scale: see the module's docstring)."""
        T = np.asarray(T_project_scan, float)
        _, R = self.scale_and_rotation(T[:3, 3])
        out = np.eye(4)
        out[:3, :3] = R @ T[:3, :3]
        out[:3, 3] = self.points(T[:3, 3])[0]
        return out

    def rigid_error(self, T_project_scan: np.ndarray, points_scan: np.ndarray) -> float:
        """Largest distance (m) between the rigid pose of :meth:`rigid_at` and the exact transform over these
        scanner-frame points (the scale factor's and curvature's effect at the scan's range)."""
        T = np.asarray(T_project_scan, float)
        Tc = self.rigid_at(T)
        p = np.asarray(points_scan, float).reshape(-1, 3)
        exact = self.points(p @ T[:3, :3].T + T[:3, 3])
        rigid = p @ Tc[:3, :3].T + Tc[:3, 3]
        return float(np.max(np.linalg.norm(exact - rigid, axis=1), initial=0.0))


def crs_poses(geo: ProjectToCrs, scans: list[tuple[str, np.ndarray]], covariances: dict | None = None) -> dict:
    """poses.json's ``crs`` block: the CRS, the transformation, and for each (scan id, T_project_scan) its
    origin in the CRS (exact) with the rigid pose there and the point scale factor. ``covariances``: scan id
    -> 6x6 covariance of the pose in the ENU frame (perturbation (dt, dphi); for a first-scan project frame
    with the site transform's share, core/site_frame.py), given in the CRS's axes as ``covariance`` with
    the position sigmas (m): rotated by the Jacobian's rotation at the scan (meridian convergence), the
    position scaled by the point scale factor."""
    out = []
    for sid, T in scans:
        k, R = geo.scale_and_rotation(T[:3, 3])
        Tc = geo.rigid_at(T)
        row = {"id": sid, "position": Tc[:3, 3], "T_crs_scan": Tc, "scale_factor": k}
        C = None if covariances is None else covariances.get(sid)
        if C is not None:
            Re = R @ geo.R_enu_project.T  # ENU axes -> CRS axes at the scan
            J = np.zeros((6, 6))
            J[:3, :3], J[3:, 3:] = k * Re, Re
            Cc = J @ np.asarray(C, float) @ J.T
            row["covariance"] = 0.5 * (Cc + Cc.T)
            row["sigma_position_m"] = np.sqrt(np.maximum(np.diag(Cc)[:3], 0.0))
        out.append(row)
    return {
        "code": geo.crs.to_string(),
        "name": geo.crs.name,
        "transformation": geo.description,
        "pose_method": "origin exact; rotation of the local Jacobian (meridian convergence), scale not in the pose",
        "covariance_method": "6x6 of the block adjustment in the ENU frame (for a first-scan project frame: through "
        "the control points' levelled transform, its uncertainty included), rotated into the CRS's axes at the scan "
        "(position scaled by the scale factor); dt (m) and dphi (rad)",
        "scans": out,
    }
