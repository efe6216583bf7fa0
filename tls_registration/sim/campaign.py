"""A simulated acquisition campaign: setups along a timeline, their scans, sensors and ground truth.

Frames: ``world`` = the site's east-north-up frame (scene coordinates, metres).  ``project`` = the
first setup levelled: origin at the first scanner origin, z along world z, x along the first
scanner's heading, i.e. ``T_world_project = [Rz(yaw0) | p0]``.  ``truth[i]`` is ``T_project_scan``.

Timeline (integer ns): the first setup arrives at ``T0_NS``; each setup settles ``settle_s`` (3 s),
scans ``scan_duration_s`` (20 s; the scan's stamp is its start = ``Setup.t_start_ns``), then the
operator carries the scanner 10-20 s (longer for walks over 15 m, at 1.2 m/s) to the next setup.
Everything is deterministic for a given seed (each setup uses its own generator ``[seed, i]``).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.scan import Scan
from ..core.sensors import SensorLog, SiteReference
from ..core.transforms import inv, make_T, rpy_of
from .raycast import RayCaster
from .scanner import ScannerConfig, levelled_rotation, simulate_scan
from .scenes import Scene, load_scene
from .setups import Setup

__all__ = ["Campaign", "simulate_campaign", "make_setups", "project_frame", "T0_NS"]

T0_NS = 1_700_000_000_000_000_000
FRAME_ID = "riegl_vz_socs"


@dataclass
class Campaign:
    """Result of :func:`simulate_campaign` (see the module docstring for frames and times)."""

    scene_name: str
    setups: list[Setup]
    scans: list[Scan]
    truth: list[np.ndarray]  # T_project_scan, 4x4
    T_world_project: np.ndarray
    sensors: SensorLog
    site: SiteReference
    control_points: list[dict[str, Any]] = field(default_factory=list)  # name, xyz_project, sigma_m
    seed: int = 0
    scene: Scene | None = None

    def first(self, n: int) -> Campaign:
        """The campaign cut to its first ``n`` setups (scans, setups and truth; the sensor log is kept
        whole): a short bag for a test."""
        return replace(self, setups=self.setups[:n], scans=self.scans[:n], truth=self.truth[:n])

    def write_control_points_csv(
        self, path: str | Path, seed: int | None = None, crs: str | None = None, roles: dict | None = None
    ) -> Path:
        """Control points as a total station delivers them: ``name,x,y,z,sigma`` (m, project frame), each
        coordinate perturbed by N(0, sigma) (deterministic: seed defaults to the campaign's). ``crs``
        ('EPSG:nnnn', projected): the coordinates in that CRS instead (the world frame is the ENU frame of
        the site reference, taken into the CRS by pyproj, core/georeference.py), the perturbation in
        east/north/up. ``roles``: name -> 'control' / 'check', written as a ``role`` column."""
        rng = np.random.default_rng([self.seed if seed is None else seed, 7919])
        X = np.array([cp["xyz_project"] for cp in self.control_points], float).reshape(-1, 3)
        X = X + rng.standard_normal(X.shape) * np.array([cp["sigma_m"] for cp in self.control_points])[:, None]
        if crs:
            from ..core.georeference import ProjectToCrs, crs_of

            geo = ProjectToCrs(crs_of(crs), (self.site.lat_deg, self.site.lon_deg, self.site.h_m))
            X = geo.points(X @ self.T_world_project[:3, :3].T + self.T_world_project[:3, 3])
        path = Path(path)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["name", "x", "y", "z", "sigma"] + (["role"] if roles else []))
            for cp, xyz in zip(self.control_points, X):
                role = [roles.get(cp["name"], "control")] if roles else []
                w.writerow([cp["name"], *(f"{v:.4f}" for v in xyz), f"{cp['sigma_m']:.4f}", *role])
        return path


def project_frame(T_world_scanner0: np.ndarray) -> np.ndarray:
    """``T_world_project`` from the first setup's true pose: its origin, world z, its heading."""
    yaw = float(rpy_of(T_world_scanner0)[2])
    c, s = math.cos(yaw), math.sin(yaw)
    return make_T(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), T_world_scanner0[:3, 3].copy())


def make_setups(scene: Scene, seed: int, scanner: ScannerConfig | None = None) -> list[Setup]:
    """True setups (pose incl. residual or unlevelled tilt, times, sky/RTK/steel flags) of a scene."""
    cfg = scanner or ScannerConfig()
    out: list[Setup] = []
    t = T0_NS
    prev = None
    for i, s in enumerate(scene.setups):
        rng = np.random.default_rng([seed, i, 1])
        if s.tilt_deg > 0:
            tilt, tilt_az = s.tilt_deg, s.tilt_azimuth_deg
        else:
            tilt, tilt_az = float(rng.uniform(*cfg.residual_tilt_deg)), float(rng.uniform(0, 360))
        R = levelled_rotation(s.yaw_deg, tilt, tilt_az)
        p = s.position
        if prev is not None:
            walk = float(np.linalg.norm(p[:2] - prev[:2]))
            t += int((rng.uniform(10.0, 20.0) + max(0.0, walk - 15.0) / 1.2) * 1e9)
        t_start = t + int(cfg.settle_s * 1e9)
        t_end = t_start + int(cfg.scan_duration_s * 1e9)
        sky = scene.sky_open if s.sky_open is None else s.sky_open
        rtk = (scene.rtk if s.rtk is None else s.rtk) and sky
        dist = scene.mag_disturbance(p)
        out.append(
            Setup(
                T_world_scanner=make_T(R, p),
                t_start_ns=t_start,
                t_end_ns=t_end,
                sky_open=bool(sky),
                mag_disturbance_T=tuple(float(v) for v in dist),
                rtk=bool(rtk),
            )
        )
        t = t_end
        prev = p
    return out


def _site(scene: Scene) -> SiteReference:
    site = SiteReference()
    for k, v in scene.site.items():
        if hasattr(site, k):
            setattr(site, k, float(v))
    return site


def _sensors(setups: list[Setup], site: SiteReference, config: dict | None, seed: int) -> SensorLog:
    try:
        from .sensors import simulate_sensors
    except ImportError:
        return SensorLog()
    return simulate_sensors(setups, site, config, np.random.default_rng([seed, 424242]))


def simulate_campaign(
    scene: Scene | str = "two_rooms",
    seed: int = 0,
    points_per_scan: int | None = None,
    scanner: ScannerConfig | None = None,
    sensor_config: dict | None = None,
) -> Campaign:
    """Simulate every setup of ``scene`` (a :class:`Scene` or a name/path for :func:`load_scene`).

    ``points_per_scan`` overrides ``scanner.points_per_scan`` (grid size, not the number of returns).
    """
    scene = load_scene(scene)
    if not scene.setups:
        raise ValueError(f"scene {scene.name!r} has no setups")
    cfg = replace(scanner or ScannerConfig())
    if points_per_scan is not None:
        cfg.points_per_scan = int(points_per_scan)
    setups = make_setups(scene, seed, cfg)
    site = _site(scene)
    T_world_project = project_frame(setups[0].T_world_scanner)
    T_project_world = inv(T_world_project)
    caster = RayCaster(scene.primitives)
    scans, truth = [], []
    for i, st in enumerate(setups):
        rng = np.random.default_rng([seed, i, 2])
        scans.append(
            simulate_scan(
                scene, st.T_world_scanner, cfg, rng, index=i, stamp_ns=st.t_start_ns, frame_id=FRAME_ID, caster=caster
            )
        )
        truth.append(T_project_world @ st.T_world_scanner)
    cps = [
        {
            "name": c.name,
            "xyz_project": (T_project_world[:3, :3] @ np.asarray(c.xyz) + T_project_world[:3, 3]),
            "sigma_m": c.sigma_m,
        }
        for c in scene.control_points
    ]
    return Campaign(
        scene.name,
        setups,
        scans,
        truth,
        T_world_project,
        _sensors(setups, site, sensor_config, seed),
        site,
        cps,
        seed,
        scene,
    )
