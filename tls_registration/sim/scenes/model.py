"""The scene description: geometric primitives, their surface properties, the campaign of setups planned
in them, and the YAML form of it all.

All coordinates are metres in the site's world frame (east-north-up, z up, ground at z = 0 unless a
scene says otherwise).  A :class:`Scene` is pure data (YAML round-trip via :meth:`Scene.to_yaml` /
:meth:`Scene.from_yaml`); the ray caster (:mod:`tls_registration.sim.raycast`) compiles it.

Primitive kinds (field use per kind):

=========  ===========================================================================================
box        solid cuboid; ``center`` (x, y, z), ``size`` full extents in its local axes, ``rpy_deg``
           orientation (local -> world, R = Rz(yaw) Ry(pitch) Rx(roll)).  Walls are thin boxes;
           doorways and windows are gaps between wall boxes.
cylinder   vertical solid cylinder (column, trunk, pole, person); ``center`` = (x, y, z_bottom),
           ``radius``, ``height``; both caps closed.
sphere     solid sphere (retro-reflective sphere target, boulder); ``center``, ``radius``.
disc       flat circular target; ``center``, ``normal``, ``radius`` (double-sided, zero thickness).
square     flat square target; ``center``, ``normal``, ``radius`` = half side length.
plane      horizontal ground at z = ``center[2]``, seen from above only; ``radius`` > 0 bounds it to a
           disc around ``center`` (0 = infinite).
=========  ===========================================================================================

Reflectance is in dB (guide 3.3: walls -5..-10 dB, dark surfaces about -20 dB, retro-reflective
targets > 0 dB).  ``steel`` marks primitives that disturb a compass within about 1.5 m.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

KINDS = ("box", "cylinder", "sphere", "disc", "square", "plane")

#: the scene builders by name (a YAML scene may name one: ``{generator: scaled_interior, params: {...}}``);
#: the package (``tls_registration.sim.scenes``) fills it with its builder modules' scenes
BUILDERS: dict[str, Callable[..., Scene]] = {}


@dataclass
class Primitive:
    """One solid or surface; see the module docstring for the meaning of the fields per kind."""

    kind: str
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    size: tuple[float, float, float] = (1.0, 1.0, 1.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    height: float = 0.0
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    reflectance_db: float = -8.0
    steel: bool = False
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown primitive kind {self.kind!r} (one of {KINDS})")
        self.center = tuple(float(v) for v in self.center)
        self.size = tuple(float(v) for v in self.size)
        self.rpy_deg = tuple(float(v) for v in self.rpy_deg)
        n = np.asarray(self.normal, float)
        self.normal = tuple(float(v) for v in n / max(np.linalg.norm(n), 1e-12))
        self.radius, self.height = float(self.radius), float(self.height)
        self.reflectance_db, self.steel = float(self.reflectance_db), bool(self.steel)

    def rotation(self) -> np.ndarray:
        """Local -> world rotation of a box (identity for other kinds)."""
        r, p, y = np.radians(self.rpy_deg)
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        return np.array(
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ]
        )

    def distance_to(self, p: np.ndarray) -> float:
        """Euclidean distance (m) from world point ``p`` to this primitive's surface/solid (0 inside)."""
        p = np.asarray(p, float)
        c = np.asarray(self.center)
        if self.kind == "box":
            q = self.rotation().T @ (p - c)
            h = np.asarray(self.size) / 2
            return float(np.linalg.norm(q - np.clip(q, -h, h)))
        if self.kind == "cylinder":
            dr = max(math.hypot(p[0] - c[0], p[1] - c[1]) - self.radius, 0.0)
            dz = max(c[2] - p[2], p[2] - (c[2] + self.height), 0.0)
            return math.hypot(dr, dz)
        if self.kind == "sphere":
            return max(float(np.linalg.norm(p - c)) - self.radius, 0.0)
        if self.kind in ("disc", "square"):
            return max(float(np.linalg.norm(p - c)) - self.radius, 0.0)
        return abs(p[2] - c[2])

    def to_dict(self) -> dict[str, Any]:
        """Compact dict: only the fields that differ from their defaults."""
        default = Primitive(self.kind)
        out: dict[str, Any] = {"kind": self.kind}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "kind" and v != getattr(default, f.name):
                out[f.name] = [round(x, 6) for x in v] if isinstance(v, tuple) else v
        return out


@dataclass
class SetupSpec:
    """A planned setup: tripod position (x, y) on a floor at ``floor_z``, instrument ``height`` above it
    (m), heading ``yaw_deg`` (deg, counter-clockwise from world x = east).  ``tilt_deg`` > 0 makes it
    an unlevelled setup tilted by that angle towards ``tilt_azimuth_deg``; 0 = levelled (the scanner
    model then adds a small residual tilt).  ``sky_open``/``rtk`` override the scene's flags."""

    x: float
    y: float
    yaw_deg: float = 0.0
    height: float = 1.5
    floor_z: float = 0.0
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0
    sky_open: bool | None = None
    rtk: bool | None = None
    note: str = ""

    def __post_init__(self) -> None:
        for k in ("x", "y", "yaw_deg", "height", "floor_z", "tilt_deg", "tilt_azimuth_deg"):
            setattr(self, k, float(getattr(self, k)))

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.floor_z + self.height])

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        base = asdict(SetupSpec(0.0, 0.0))
        return {k: v for k, v in d.items() if k in ("x", "y") or v != base[k]}


@dataclass
class ControlPoint:
    """A surveyed point (target centre), world frame, with its total-station sigma (m, per axis)."""

    name: str
    xyz: tuple[float, float, float]
    sigma_m: float = 0.002


@dataclass
class Scene:
    """Geometry plus the campaign planned in it.

    free_areas: rectangles (xmin, ymin, xmax, ymax) where people may walk (moving objects).
    flags: best-practice notes/violations of the campaign, e.g. ``{"dead_end": True}``.
    site: optional overrides of :class:`~tls_registration.core.sensors.SiteReference` fields.
    """

    name: str
    primitives: list[Primitive]
    setups: list[SetupSpec]
    control_points: list[ControlPoint] = field(default_factory=list)
    sky_open: bool = False
    rtk: bool = False
    free_areas: list[tuple[float, float, float, float]] = field(default_factory=list)
    people_per_scan: int = 0
    flags: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    site: dict[str, float] = field(default_factory=dict)

    # ---- YAML
    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "sky_open": self.sky_open,
            "rtk": self.rtk,
            "people_per_scan": self.people_per_scan,
            "flags": dict(self.flags),
            "site": dict(self.site),
            "free_areas": [[round(float(v), 6) for v in a] for a in self.free_areas],
            "setups": [s.to_dict() for s in self.setups],
            "control_points": [
                {"name": c.name, "xyz": [round(float(v), 6) for v in c.xyz], "sigma_m": c.sigma_m}
                for c in self.control_points
            ],
            "primitives": [p.to_dict() for p in self.primitives],
        }

    def to_yaml(self, path: str | Path | None = None) -> str:
        """The scene as YAML text; also written to ``path`` if given."""
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=120)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Scene:
        if "generator" in d:  # {generator: scaled_interior, params: {n_setups: 50}}
            return BUILDERS[d["generator"]](**(d.get("params") or {}))
        return cls(
            name=d.get("name", "scene"),
            primitives=[
                Primitive(**{k: tuple(v) if isinstance(v, list) else v for k, v in p.items()})
                for p in d.get("primitives", [])
            ],
            setups=[SetupSpec(**s) for s in d.get("setups", [])],
            control_points=[
                ControlPoint(c["name"], tuple(c["xyz"]), float(c.get("sigma_m", 0.002)))
                for c in d.get("control_points", [])
            ],
            sky_open=bool(d.get("sky_open", False)),
            rtk=bool(d.get("rtk", False)),
            free_areas=[tuple(a) for a in d.get("free_areas", [])],
            people_per_scan=int(d.get("people_per_scan", 0)),
            flags=dict(d.get("flags") or {}),
            description=d.get("description", ""),
            site=dict(d.get("site") or {}),
        )

    @classmethod
    def from_yaml(cls, source: str | Path) -> Scene:
        """Load from a YAML file path or YAML text."""
        text = Path(source).read_text() if is_path(source) else str(source)
        return cls.from_dict(yaml.safe_load(text))

    # ---- queries
    def steel(self) -> list[Primitive]:
        return [p for p in self.primitives if p.steel]

    def mag_disturbance(self, p: np.ndarray, radius_m: float = 1.5) -> np.ndarray:
        """Extra magnetic field (world frame, tesla) at ``p`` from steel within ``radius_m``.

        Model: each steel primitive closer than ``radius_m`` adds 8 uT * (0.5 m / d)^2 (d >= 0.25 m),
        pointing from its nearest surface point towards ``p`` and 30 deg downwards; zero beyond.
        """
        out = np.zeros(3)
        for prim in self.steel():
            d = prim.distance_to(p)
            if d >= radius_m:
                continue
            c = np.asarray(prim.center, float)
            h = np.asarray(p, float)[:2] - c[:2]
            h = h / max(np.linalg.norm(h), 1e-9)
            direction = np.array(
                [h[0] * math.cos(math.radians(30)), h[1] * math.cos(math.radians(30)), -math.sin(math.radians(30))]
            )
            out += 8e-6 * (0.5 / max(d, 0.25)) ** 2 * direction
        return out


def is_path(source: str | Path) -> bool:
    if isinstance(source, Path):
        return True
    return "\n" not in source and (source.endswith((".yaml", ".yml")) or Path(source).exists())
