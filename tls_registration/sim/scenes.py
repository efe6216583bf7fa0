"""Simulated scenes: geometric primitives, their surface properties, and a campaign of setups.

All coordinates are metres in the site's world frame (east-north-up, z up, ground at z = 0 unless a
scene says otherwise).  A :class:`Scene` is pure data (YAML round-trip via :meth:`Scene.to_yaml` /
:meth:`Scene.from_yaml`); the ray caster (:mod:`.raycast`) compiles it.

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

__all__ = [
    "Primitive",
    "SetupSpec",
    "ControlPoint",
    "Scene",
    "box",
    "wall",
    "wall_with_openings",
    "cylinder",
    "sphere",
    "disc",
    "square",
    "ground",
    "load_scene",
    "list_scenes",
    "SCENE_DIR",
    "BUILDERS",
    "two_rooms",
    "small_interior",
    "large_hall",
    "corridor",
    "courtyard",
    "sparse_outdoor",
    "targets",
    "scaled_interior",
    "loop_block",
]

SCENE_DIR = Path(__file__).with_name("scenes")
KINDS = ("box", "cylinder", "sphere", "disc", "square", "plane")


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


# ----------------------------------------------------------------------------- primitive helpers
def box(
    center, size, yaw_deg: float = 0.0, refl: float = -8.0, steel: bool = False, name: str = "", rpy_deg=None
) -> Primitive:
    return Primitive(
        "box",
        tuple(center),
        tuple(size),
        tuple(rpy_deg or (0.0, 0.0, yaw_deg)),
        reflectance_db=refl,
        steel=steel,
        name=name,
    )


def wall(
    p0,
    p1,
    thickness: float = 0.15,
    z0: float = 0.0,
    z1: float = 2.8,
    refl: float = -7.0,
    name: str = "",
    steel: bool = False,
) -> Primitive:
    """A wall box whose centre line runs from ``p0`` to ``p1`` (x, y), ``thickness`` across it."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    mid = (p0 + p1) / 2
    return box(
        (mid[0], mid[1], (z0 + z1) / 2),
        (length, thickness, z1 - z0),
        math.degrees(math.atan2(d[1], d[0])),
        refl,
        steel,
        name,
    )


def wall_with_openings(
    p0, p1, openings=(), thickness: float = 0.15, z0: float = 0.0, z1: float = 2.8, refl: float = -7.0, name: str = ""
) -> list[Primitive]:
    """A wall from ``p0`` to ``p1`` with openings ``(s_start, s_end, z_bottom, z_top)``, ``s`` the
    distance along the wall from ``p0`` (doors: z_bottom = z0; windows: a sill).  Returns the wall boxes:
    full-height piers between openings, plus the parts below and above each opening."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = float(np.linalg.norm(p1 - p0))
    u = (p1 - p0) / length
    at = lambda s: p0 + u * s  # noqa: E731
    out: list[Primitive] = []
    s = 0.0
    for k, (a, b, zb, zt) in enumerate(sorted(openings)):
        if a - s > 1e-3:
            out.append(wall(at(s), at(a), thickness, z0, z1, refl, f"{name}_pier{k}"))
        if zb - z0 > 1e-3:
            out.append(wall(at(a), at(b), thickness, z0, zb, refl, f"{name}_sill{k}"))
        if z1 - zt > 1e-3:
            out.append(wall(at(a), at(b), thickness, zt, z1, refl, f"{name}_lintel{k}"))
        s = b
    if length - s > 1e-3:
        out.append(wall(at(s), at(length), thickness, z0, z1, refl, f"{name}_pier_end"))
    return out


def cylinder(
    x: float, y: float, radius: float, z0: float, z1: float, refl: float = -9.0, steel: bool = False, name: str = ""
) -> Primitive:
    return Primitive("cylinder", (x, y, z0), radius=radius, height=z1 - z0, reflectance_db=refl, steel=steel, name=name)


def sphere(center, radius: float, refl: float = 3.0, name: str = "") -> Primitive:
    return Primitive("sphere", tuple(center), radius=radius, reflectance_db=refl, name=name)


def disc(center, normal, radius: float = 0.05, refl: float = 5.0, name: str = "") -> Primitive:
    return Primitive("disc", tuple(center), normal=tuple(normal), radius=radius, reflectance_db=refl, name=name)


def square(center, normal, half_side: float = 0.075, refl: float = 5.0, name: str = "") -> Primitive:
    return Primitive("square", tuple(center), normal=tuple(normal), radius=half_side, reflectance_db=refl, name=name)


def ground(z: float = 0.0, refl: float = -12.0, extent: float = 0.0, xy=(0.0, 0.0), name: str = "ground"):
    return Primitive("plane", (xy[0], xy[1], z), radius=extent, reflectance_db=refl, name=name)


# ----------------------------------------------------------------------------- scene & campaign data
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
        text = Path(source).read_text() if _is_path(source) else str(source)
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


def _is_path(source: str | Path) -> bool:
    if isinstance(source, Path):
        return True
    return "\n" not in source and (source.endswith((".yaml", ".yml")) or Path(source).exists())


# ----------------------------------------------------------------------------- builder helpers
def _room_walls(
    x0,
    y0,
    x1,
    y1,
    doors: dict[str, list[tuple[float, float]]] | None = None,
    t: float = 0.15,
    h: float = 2.8,
    refl: float = -7.0,
    name: str = "room",
    windows: dict[str, list[tuple[float, float]]] | None = None,
) -> list[Primitive]:
    """Four walls around the interior rectangle [x0, x1] x [y0, y1] (centre lines offset by t/2 so
    the interior is exact); doors/windows per side 's', 'n', 'w', 'e' as (start, end) measured from
    the side's lower-left corner along +x (s, n) or +y (w, e).  Doors are 2.1 m high; windows span
    0.9..2.1 m."""
    doors, windows = doors or {}, windows or {}
    out: list[Primitive] = []
    sides = {
        "s": ((x0 - t, y0 - t / 2), (x1 + t, y0 - t / 2), t),
        "n": ((x0 - t, y1 + t / 2), (x1 + t, y1 + t / 2), t),
        "w": ((x0 - t / 2, y0), (x0 - t / 2, y1), 0.0),
        "e": ((x1 + t / 2, y0), (x1 + t / 2, y1), 0.0),
    }
    for side, (a, b, off) in sides.items():
        ops = [(s0 + off, s1 + off, 0.0, 2.1) for s0, s1 in doors.get(side, [])]
        ops += [(s0 + off, s1 + off, 0.9, 2.1) for s0, s1 in windows.get(side, [])]
        out += wall_with_openings(a, b, ops, t, 0.0, h, refl, f"{name}_{side}")
    return out


def _ceiling(x0, y0, x1, y1, h: float = 2.8, t: float = 0.2, refl: float = -6.0, name: str = "ceiling"):
    return box(((x0 + x1) / 2, (y0 + y1) / 2, h + t / 2), (x1 - x0, y1 - y0, t), refl=refl, name=name)


def _furniture(rng: np.random.Generator, x0, y0, x1, y1, n: int, name: str, keep_clear=()) -> list[Primitive]:
    """``n`` random furniture boxes inside a room, kept 0.9 m away from points in ``keep_clear``."""
    out: list[Primitive] = []
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        sx, sy = rng.uniform(0.4, 1.8), rng.uniform(0.4, 1.0)
        sz = float(rng.choice([0.45, 0.75, 0.9, 1.2, 1.9]))
        hd = math.hypot(sx, sy) / 2 + 0.05  # any rotation stays inside the room
        if x1 - x0 < 2 * hd or y1 - y0 < 2 * hd:
            continue
        cx, cy = rng.uniform(x0 + hd, x1 - hd), rng.uniform(y0 + hd, y1 - hd)
        if any(math.hypot(cx - px, cy - py) < 0.9 + max(sx, sy) / 2 for px, py in keep_clear):
            continue
        out.append(
            box(
                (cx, cy, sz / 2),
                (sx, sy, sz),
                float(rng.uniform(-30, 30)),
                float(rng.uniform(-20, -5)),
                name=f"{name}_furn{len(out)}",
            )
        )
    return out


def _clear_setups(P: list[Primitive], S: list[SetupSpec], r: float = 0.8) -> list[Primitive]:
    """Drop furniture (names containing ``_furn``) closer than ``r`` to a setup's tripod axis."""

    def near(p: Primitive) -> bool:
        return any(p.distance_to(np.array([s.x, s.y, min(p.center[2], s.floor_z + 1.0)])) < r for s in S)

    return [p for p in P if "_furn" not in p.name or not near(p)]


# ----------------------------------------------------------------------------- the library
def _doc(fn: Callable) -> str:
    """First paragraph of a builder's docstring, on one line."""
    return " ".join((fn.__doc__ or "").split("\n\n")[0].split())


def two_rooms(people_per_scan: int = 1) -> Scene:
    """Demo scene, following best practice (guide 7.2): a small building with two rooms (6 x 5 m and
    5 x 4 m, ceiling 2.8 m) joined by a doorway, an entrance in the west and an exit in the east, in a
    yard with trees, poles, a car and garden walls.  10 setups: start outdoors (GNSS), the entrance
    doorway, room A, the A-B doorway, room B (one setup 0.9 m from a steel shelf), the exit doorway,
    outdoors east and south.  Four flat retro-reflective targets are control points."""
    P: list[Primitive] = [ground(0.0, -12.0, name="ground")]
    t_out, t_in, h = 0.3, 0.15, 2.8
    # exterior walls (room A interior x 0..6, y 0..5; room B interior x 6.15..11.15, y 0..4)
    P += wall_with_openings(
        (-t_out, -t_out / 2),
        (11.15 + t_out, -t_out / 2),
        [(1.8, 3.3, 0.9, 2.1), (8.3, 9.8, 0.9, 2.1)],
        t_out,
        0.0,
        3.0,
        -7.0,
        "south",
    )
    P += wall_with_openings(
        (-t_out, 5 + t_out / 2), (6.15, 5 + t_out / 2), [(3.3, 4.5, 0.9, 2.1)], t_out, 0.0, 3.0, -7.0, "northA"
    )
    P += wall_with_openings((6.0, 4 + t_out / 2), (11.15 + t_out, 4 + t_out / 2), [], t_out, 0.0, 3.0, -7.0, "northB")
    P += wall_with_openings((-t_out / 2, 0.0), (-t_out / 2, 5.0), [(2.0, 3.0, 0.0, 2.1)], t_out, 0.0, 3.0, -7.0, "west")
    P += wall_with_openings(
        (11.15 + t_out / 2, 0.0), (11.15 + t_out / 2, 4.0), [(1.5, 2.5, 0.0, 2.1)], t_out, 0.0, 3.0, -7.0, "east"
    )
    P += wall_with_openings((6.075, 0.0), (6.075, 5.0), [(1.5, 2.5, 0.0, 2.1)], t_in, 0.0, h, -6.0, "partition")
    P.append(box((2.925, 2.5, 2.9), (6.45, 5.6, 0.2), refl=-6.0, name="ceilingA"))
    P.append(box((8.725, 2.0, 2.9), (5.45, 4.6, 0.2), refl=-6.0, name="ceilingB"))
    # furniture
    P += [
        box((2.2, 3.9, 0.375), (1.6, 0.8, 0.75), 0, -14.0, name="tableA"),
        box((4.8, 4.7, 1.0), (1.2, 0.5, 2.0), 0, -9.0, name="cabinetA"),
        box((1.2, 0.6, 0.4), (2.0, 0.9, 0.8), 0, -20.0, name="sofaA"),
        box((5.3, 1.0, 0.45), (0.6, 0.6, 0.9), 15, -16.0, name="boxA"),
        box((8.0, 0.8, 0.375), (1.4, 0.7, 0.75), 20, -13.0, name="deskB"),
        box((9.5, 3.7, 0.9), (1.0, 0.4, 1.8), 0, -10.0, steel=True, name="steel_shelfB"),
        box((10.6, 0.5, 0.25), (0.6, 0.6, 0.5), 0, -20.0, name="dark_boxB"),
        cylinder(7.2, 3.3, 0.25, 0.0, 1.1, -15.0, name="binB"),
    ]
    # yard
    P += [
        cylinder(-6, 6, 0.3, 0, 5, -11, name="tree1"),
        cylinder(-8, -3, 0.25, 0, 4, -11, name="tree2"),
        cylinder(15, 7, 0.35, 0, 6, -11, name="tree3"),
        cylinder(16, -3, 0.2, 0, 4, -11, name="tree4"),
        cylinder(-3, -4, 0.06, 0, 3.5, -5, steel=True, name="lamp1"),
        cylinder(13, -4, 0.06, 0, 3.5, -5, steel=True, name="lamp2"),
        box((-5, 10, 0.75), (4.5, 1.8, 1.5), 10, -18.0, steel=True, name="car"),
        box((5, -9, 0.6), (32, 0.3, 1.2), 0, -9.0, name="garden_wall_s"),
        box((5, 13, 1.25), (32, 0.3, 2.5), 0, -9.0, name="fence_n"),
        box((-11, 2, 1.25), (0.3, 22, 2.5), 0, -9.0, name="fence_w"),
        box((20, 6, 1.2), (3, 4, 2.4), 0, -10.0, name="shed"),
    ]
    # flat targets (control points) on walls, 1 mm proud of the surface
    tg = [
        ("T1", (2.9, 4.999, 1.6), (0, -1, 0)),
        ("T2", (0.001, 1.0, 1.7), (1, 0, 0)),
        ("T3", (8.8, 0.001, 1.5), (0, 1, 0)),
        ("T4", (11.149, 3.2, 1.6), (-1, 0, 0)),
    ]
    P += [disc(c, n, 0.05, 6.0, name=f"target_{k}") for k, c, n in tg]
    cps = [ControlPoint(k, c, 0.002) for k, c, _ in tg]
    S = [
        SetupSpec(-3.0, 2.5, 15, sky_open=True, rtk=True, note="outdoors, entrance side (GNSS)"),
        SetupSpec(-0.15, 2.5, 100, note="entrance doorway"),
        SetupSpec(1.8, 2.0, 200),
        SetupSpec(4.2, 3.0, 310),
        SetupSpec(6.075, 2.0, 45, note="doorway A-B"),
        SetupSpec(8.0, 2.4, 170),
        SetupSpec(9.6, 2.6, 260, note="0.9 m from steel shelf"),
        SetupSpec(11.3, 2.0, 330, note="exit doorway"),
        SetupSpec(14.0, 2.0, 80, sky_open=True, rtk=True, note="outdoors east"),
        SetupSpec(13.5, -2.0, 140, sky_open=True, rtk=True, note="outdoors south-east corner"),
    ]
    free = [(0.4, 0.4, 5.6, 4.6), (6.5, 0.4, 10.8, 3.6), (-10, -8, 19, -1.5), (-10, 6, 19, 12)]
    return Scene(
        "two_rooms",
        P,
        S,
        cps,
        sky_open=False,
        rtk=False,
        free_areas=free,
        people_per_scan=people_per_scan,
        description=_doc(two_rooms),
    )


def _room_chain(n_rooms: int, seed: int, name: str, depth: float = 5.0) -> tuple[list[Primitive], list, list]:
    """Rooms in a row along +x, joined by doorways (alternating y); returns primitives, room rectangles
    and doorway centres."""
    rng = np.random.default_rng(seed)
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    rooms, doors = [], []
    x = 0.0
    t = 0.15
    for _ in range(n_rooms):
        w = float(rng.uniform(4.0, 7.0))
        rooms.append((x, 0.0, x + w, depth))
        x += w + t
    for k, (x0, y0, x1, y1) in enumerate(rooms):
        dy = 1.0 if k % 2 == 0 else depth - 2.0
        d_east = [(dy, dy + 1.0)] if k < n_rooms - 1 else []
        if d_east:
            doors.append((x1 + t / 2, dy + 0.5))
        refl = float(rng.uniform(-9.0, -5.0))
        a = float(rng.uniform(0.5, (x1 - x0) - 2.0))
        win = {"s": [(a, a + 1.2)]} if rng.random() < 0.5 else {}
        sides = {"e": d_east} if d_east else {}
        walls = _room_walls(x0, y0, x1, y1, sides, t, 2.8, refl, f"{name}{k}", win)
        if k > 0:  # the west wall is the previous room's east wall
            walls = [w_ for w_ in walls if "_w_" not in w_.name]
        P += walls
        P.append(_ceiling(x0 - t, y0 - t, x1 + t, y1 + t, name=f"{name}{k}_ceiling"))
        clear = [((x0 + x1) / 2, (y0 + y1) / 2)] + [(dx, dy_) for dx, dy_ in doors[-2:]]
        P += _furniture(rng, x0, y0, x1, y1, int(rng.integers(2, 5)), f"{name}{k}", clear)
        if rng.random() < 0.4:
            P.append(
                cylinder(
                    float(rng.uniform(x0 + 0.4, x1 - 0.4)), y1 - 0.3, 0.2, 0.0, 2.8, -8.0, name=f"{name}{k}_column"
                )
            )
    return P, rooms, doors


def small_interior(violate_dead_end: bool = False, people_per_scan: int = 1) -> Scene:
    """Four rooms in a row joined by doorways, plus a dead-end side room off room 1 (north door).
    Best practice: after the dead end the operator returns to an anchor position before moving on;
    ``violate_dead_end=True`` drops that return (the next setup has little overlap)."""
    P, rooms, doors = _room_chain(4, seed=11, name="r")
    x0, _, x1, y1 = rooms[1]
    # side room north of room 1: door in room 1's north wall
    P = [p for p in P if not p.name.startswith("r1_n")]
    side = (x0 + 0.5, y1 + 0.15, x0 + 4.0, y1 + 3.65)
    P += wall_with_openings(
        (x0 - 0.15, y1 + 0.075), (x1 + 0.15, y1 + 0.075), [(1.2, 2.1, 0.0, 2.1)], 0.15, 0.0, 2.8, -7.0, "r1_n"
    )
    P += _room_walls(*side, {}, 0.15, 2.8, -8.0, "side")
    P = [p for p in P if p.name != "side_s_pier_end" and not p.name.startswith("side_s")]
    P.append(_ceiling(side[0] - 0.15, side[1], side[2] + 0.15, side[3] + 0.15, name="side_ceiling"))
    P.append(box((side[0] + 2.5, side[3] - 0.5, 0.45), (1.2, 0.6, 0.9), 0, -15.0, name="side_crate"))
    dx0 = x0 + 1.2 - 0.15 + 0.45
    S = [
        SetupSpec((rooms[0][0] + rooms[0][2]) / 2, 2.5, 30),
        SetupSpec(doors[0][0], doors[0][1], 120, note="doorway 0-1"),
        SetupSpec((x0 + x1) / 2, 2.5, 250),
        SetupSpec(dx0, y1 + 0.075, 10, note="side door"),
        SetupSpec(side[0] + 1.5, side[1] + 2.0, 200, note="dead end"),
    ]
    if not violate_dead_end:
        S.append(SetupSpec(dx0 + 0.3, y1 - 1.0, 300, note="anchor: back at a known position"))
    for k in range(1, 3):
        S.append(SetupSpec(doors[k][0], doors[k][1], 60.0 * k, note=f"doorway {k}-{k + 1}"))
        r = rooms[k + 1]
        S.append(SetupSpec((r[0] + r[2]) / 2, 2.5, 150.0 + 70 * k))
    free = [(r[0] + 0.3, r[1] + 0.3, r[2] - 0.3, r[3] - 0.3) for r in rooms]
    P = _clear_setups(P, S)
    return Scene(
        "small_interior",
        P,
        S,
        [],
        free_areas=free,
        people_per_scan=people_per_scan,
        flags={"dead_end": True, "anchor_return": not violate_dead_end},
        description="rooms in a row with a dead-end side room",
    )


def large_hall(people_per_scan: int = 2) -> Scene:
    """A 40 x 25 m hall, 8 m high, column grid 10 m (steel HEB columns at the inner grid, concrete
    along the walls), machinery and racks; 10 setups about 10 m apart."""
    L, W, H = 40.0, 25.0, 8.0
    P: list[Primitive] = [ground(0.0, -14.0, name="floor")]
    P += _room_walls(
        0, 0, L, W, {"s": [(18.0, 22.0)]}, 0.3, H, -7.0, "hall", {"n": [(a, a + 3.0) for a in (4.0, 14.0, 24.0, 34.0)]}
    )
    P.append(_ceiling(-0.3, -0.3, L + 0.3, W + 0.3, H, 0.3, -8.0, "roof"))
    for gx in np.arange(0, L + 1, 10.0):
        for gy in (0.0, 12.5, 25.0):
            inner = 0 < gx < L and 0 < gy < W
            cx, cy = min(max(gx, 0.25), L - 0.25), min(max(gy, 0.25), W - 0.25)
            P.append(
                box(
                    (cx, cy, H / 2),
                    (0.3, 0.3, H),
                    0,
                    -10.0 if inner else -6.0,
                    steel=inner,
                    name=f"col_{int(gx)}_{int(gy * 10)}",
                )
            )
    for k, (x, y, yaw) in enumerate([(11.0, 6.5, 0.0), (29.0, 6.5, 5.0), (21.0, 8.0, 10.0), (32.0, 14.0, 0.0)]):
        P.append(box((x, y, 1.5), (3.0, 1.5, 3.0), yaw, -16.0, name=f"machine{k}"))
    P += [box((5 + 8 * k, 22.5, 2.5), (6.0, 1.0, 5.0), 0, -12.0, steel=True, name=f"rack{k}") for k in range(4)]
    P += [
        box((35, 5, 0.6), (2.4, 1.2, 1.2), 0, -20.0, name="pallets"),
        box((4, 8, 1.0), (2, 2, 2), 30, -9, name="crate"),
    ]
    S = [
        SetupSpec(20.0, -4.0, 90, sky_open=True, rtk=True, note="outdoors at the gate"),
        SetupSpec(20.0, 0.0, 10, note="gate"),
    ]
    S += [
        SetupSpec(x, y, (37 * i) % 360)
        for i, (x, y) in enumerate([(25, 3.5), (34, 9), (35, 18), (26, 17), (16, 17), (7, 18), (5, 9), (12, 3.5)])
    ]
    return Scene(
        "large_hall",
        P,
        S,
        [],
        free_areas=[(1, 1, L - 1, 20)],
        people_per_scan=people_per_scan,
        description=_doc(large_hall),
    )


def corridor(length: float = 60.0, spacing: float = 7.0, people_per_scan: int = 0) -> Scene:
    """A featureless corridor (2 m wide, 2.6 m high, closed ends): registration is weak along its axis.
    Setups every ``spacing`` m on the centre line."""
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    P += _room_walls(0, 0, length, 2.0, {}, 0.2, 2.6, -6.0, "corr")
    P.append(_ceiling(-0.2, -0.2, length + 0.2, 2.2, 2.6, 0.2, -6.0))
    xs = np.arange(2.0, length - 1.0, spacing)
    S = [SetupSpec(float(x), 1.0, (53 * i) % 360) for i, x in enumerate(xs)]
    return Scene(
        "corridor",
        P,
        S,
        [],
        free_areas=[(0.5, 0.4, length - 0.5, 1.6)],
        people_per_scan=people_per_scan,
        flags={"degenerate_axis": "x"},
        description="featureless 60 m corridor",
    )


def _facade(
    p0, p1, height: float, n_floors: int, n_win: int, name: str, rng: np.random.Generator, balconies: bool = False
) -> list[Primitive]:
    """A facade from p0 to p1 (its outside on the left when walking p0 -> p1): a back wall with the
    glass, full-height piers and floor bands 0.25 m proud of it (window recesses), optional balconies."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    L = float(np.linalg.norm(p1 - p0))
    u = (p1 - p0) / L
    nrm = np.array([-u[1], u[0]])  # outward
    yaw = math.degrees(math.atan2(u[1], u[0]))
    out = [wall(p0 - nrm * 0.2, p1 - nrm * 0.2, 0.4, 0.0, height, -16.0, f"{name}_glass")]
    fh = height / n_floors
    pitch = L / n_win
    pier = 0.35 * pitch
    for k in range(n_win + 1):
        s = min(max(k * pitch, pier / 2), L - pier / 2)
        c = p0 + u * s + nrm * 0.125
        out.append(box((c[0], c[1], height / 2), (pier, 0.25, height), yaw, -7.0, name=f"{name}_pier{k}"))
    for f in range(n_floors + 1):
        zc = min(max(f * fh, 0.45), height - 0.45)
        c = (p0 + p1) / 2 + nrm * 0.125
        band = 0.9 if f in (0, n_floors) else 0.8
        out.append(box((c[0], c[1], zc), (L, 0.25, band), yaw, -8.0, name=f"{name}_band{f}"))
    if balconies:
        for f in range(1, n_floors):
            for k in range(0, n_win, 2):
                if rng.random() < 0.6:
                    c = p0 + u * ((k + 0.5) * pitch) + nrm * (0.25 + 0.6)
                    z = f * fh + 0.4
                    out.append(
                        box((c[0], c[1], z - 0.075), (pitch * 0.7, 1.2, 0.15), yaw, -9.0, name=f"{name}_balc{f}_{k}")
                    )
                    c2 = p0 + u * ((k + 0.5) * pitch) + nrm * (0.25 + 1.175)
                    out.append(
                        box(
                            (c2[0], c2[1], z + 0.5),
                            (pitch * 0.7, 0.05, 1.0),
                            yaw,
                            -12.0,
                            steel=True,
                            name=f"{name}_rail{f}_{k}",
                        )
                    )
    return out


def courtyard(people_per_scan: int = 2) -> Scene:
    """An urban courtyard (36 x 24 m) enclosed by four facades (12-15 m, window recesses, balconies)
    with a street leaving it to the south; open sky, setups about 10 m apart."""
    rng = np.random.default_rng(5)
    P: list[Primitive] = [ground(0.0, -13.0, name="pavement")]
    P += _facade((36, 24), (0, 24), 15.0, 5, 10, "north", rng, balconies=True)  # outside faces -y (court)
    P += _facade((0, 24), (0, 0), 12.0, 4, 7, "west", rng)
    P += _facade((36, 0), (36, 24), 12.0, 4, 7, "east", rng, balconies=True)
    P += _facade((14, 0), (36, 0), 12.0, 4, 6, "south_e", rng)  # street gap x 6..14
    P += _facade((0, 0), (6, 0), 12.0, 4, 2, "south_w", rng)
    # street south of the gap: facades along x = 6 and x = 14, y -40..0
    P += _facade((6, 0), (6, -40), 12.0, 4, 10, "street_w", rng)
    P += _facade((14, -40), (14, 0), 12.0, 4, 10, "street_e", rng)
    P += [cylinder(10 + 8 * k, 12, 0.25, 0, 6, -11, name=f"tree{k}") for k in range(3)]
    P += [cylinder(7, -10 - 12 * k, 0.07, 0, 5, -5, steel=True, name=f"lamp{k}") for k in range(3)]
    P += [
        box((30, 4, 0.75), (4.5, 1.8, 1.5), 90, -18.0, steel=True, name="car"),
        box((4, 20, 0.5), (2, 0.6, 1.0), 0, -10, name="bench"),
        box((20, 20, 0.4), (6, 3, 0.8), 0, -9, name="planter"),
    ]
    S = [
        SetupSpec(10, -32, 0),
        SetupSpec(10, -22, 45),
        SetupSpec(10, -12, 100),
        SetupSpec(10, -2, 150),
        SetupSpec(8, 6, 200),
        SetupSpec(18, 6, 250),
        SetupSpec(28, 8, 300),
        SetupSpec(28, 18, 350),
        SetupSpec(18, 18, 30),
        SetupSpec(8, 17, 70),
    ]
    return Scene(
        "courtyard",
        P,
        S,
        [],
        sky_open=True,
        rtk=True,
        free_areas=[(2, 2, 34, 22), (7, -38, 13, -1)],
        people_per_scan=people_per_scan,
        description=_doc(courtyard),
    )


def sparse_outdoor(n_trees: int = 30, seed: int = 3, people_per_scan: int = 0) -> Scene:
    """Open ground (80 x 60 m) with scattered tree trunks, poles, boulders and a bench; open sky,
    setups about 10 m apart along a path."""
    rng = np.random.default_rng(seed)
    P: list[Primitive] = [ground(0.0, -12.0, name="grass")]
    path = [(x, 5.0 * math.sin(x / 15.0)) for x in np.arange(-40.0, 41.0, 10.0)]
    for k in range(n_trees):
        x, y = rng.uniform(-45, 45), rng.uniform(-30, 30)
        if min(math.hypot(x - px, y - py) for px, py in path) < 2.0:
            continue
        P.append(cylinder(x, y, float(rng.uniform(0.12, 0.4)), 0.0, float(rng.uniform(3, 7)), -11.0, name=f"tree{k}"))
    for k in range(8):
        x, y = rng.uniform(-45, 45), rng.uniform(-30, 30)
        P.append(cylinder(x, y, 0.05, 0.0, 2.5, -6.0, steel=True, name=f"pole{k}"))
    for k in range(5):
        x, y = rng.uniform(-45, 45), rng.uniform(-30, 30)
        r = float(rng.uniform(0.4, 1.0))
        P.append(Primitive("sphere", (x, y, 0.3 * r), radius=r, reflectance_db=-10.0, name=f"boulder{k}"))
    P.append(box((3.0, 9.0, 0.45), (1.8, 0.5, 0.9), 20, -11.0, name="bench"))
    S = [SetupSpec(x, y, (71 * i) % 360) for i, (x, y) in enumerate(path)]
    return Scene(
        "sparse_outdoor",
        P,
        S,
        [],
        sky_open=True,
        rtk=True,
        free_areas=[(-45, -30, 45, 30)],
        people_per_scan=people_per_scan,
        description=_doc(sparse_outdoor),
    )


def targets(people_per_scan: int = 0) -> Scene:
    """A 10 x 8 m room with six 145 mm sphere targets on poles and eight flat targets (discs and
    squares) on the walls; all target centres are control points (total station, 1.5 mm)."""
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    P += _room_walls(0, 0, 10, 8, {"s": [(4.5, 5.5)]}, 0.2, 3.0, -7.0, "room")
    P.append(_ceiling(-0.2, -0.2, 10.2, 8.2, 3.0, 0.2))
    P += [
        box((8.5, 6.5, 0.45), (1.5, 1.0, 0.9), 0, -14.0, name="table"),
        box((1.2, 6.8, 1.0), (1.4, 0.5, 2.0), 0, -9.0, name="cabinet"),
    ]
    cps: list[ControlPoint] = []
    for k, (x, y, z) in enumerate([(2, 2, 1.3), (8, 2, 1.6), (5, 4, 1.9), (2, 5.5, 1.5), (8, 4.5, 1.2), (5, 7, 1.7)]):
        P.append(sphere((x, y, z), 0.0725, 3.0, f"sphere{k}"))
        P.append(cylinder(x, y, 0.012, 0.0, z - 0.0725, -10.0, name=f"sphere{k}_pole"))
        cps.append(ControlPoint(f"S{k}", (x, y, z), 0.0015))
    walls = [
        ((3.0, 7.999, 1.6), (0, -1, 0)),
        ((7.0, 7.999, 2.2), (0, -1, 0)),
        ((0.001, 2.0, 1.8), (1, 0, 0)),
        ((0.001, 6.0, 1.2), (1, 0, 0)),
        ((9.999, 1.5, 1.5), (-1, 0, 0)),
        ((9.999, 5.0, 2.0), (-1, 0, 0)),
        ((2.0, 0.001, 2.1), (0, 1, 0)),
        ((8.0, 0.001, 1.4), (0, 1, 0)),
    ]
    for k, (c, n) in enumerate(walls):
        P.append(disc(c, n, 0.05, 6.0, f"flat{k}") if k % 2 == 0 else square(c, n, 0.075, 6.0, f"flat{k}"))
        cps.append(ControlPoint(f"F{k}", c, 0.0015))
    S = [
        SetupSpec(3.0, 3.0, 20),
        SetupSpec(7.0, 3.0, 110),
        SetupSpec(7.0, 6.0, 200),
        SetupSpec(3.0, 6.3, 290),
        SetupSpec(5.0, 1.2, 0, tilt_deg=3.0, tilt_azimuth_deg=40.0, note="unlevelled (3 deg)"),
    ]
    return Scene(
        "targets",
        P,
        S,
        cps,
        free_areas=[(0.5, 0.5, 9.5, 7.5)],
        people_per_scan=people_per_scan,
        description=_doc(targets),
    )


def scaled_interior(n_setups: int = 50, seed: int = 7, long_jump_every: int = 0, people_per_scan: int = 1) -> Scene:
    """A long chain of rooms for ``n_setups`` setups (one per room centre and one per doorway).
    ``long_jump_every`` > 0 skips a doorway setup every that many rooms (a too-long jump)."""
    n_rooms = max(1, n_setups // 2 + 1)
    P, rooms, doors = _room_chain(n_rooms, seed, "c")
    S: list[SetupSpec] = []
    for k, r in enumerate(rooms):
        S.append(SetupSpec((r[0] + r[2]) / 2 + 0.3 * ((k % 3) - 1), (r[1] + r[3]) / 2, (97 * k) % 360))
        if k < len(doors) and not (long_jump_every and k % long_jump_every == long_jump_every - 1):
            S.append(SetupSpec(doors[k][0], doors[k][1], (97 * k + 45) % 360, note=f"doorway {k}-{k + 1}"))
    S = S[:n_setups]
    P = _clear_setups(P, S)
    free = [(r[0] + 0.3, r[1] + 0.3, r[2] - 0.3, r[3] - 0.3) for r in rooms]
    return Scene(
        f"scaled_interior_{n_setups}",
        P,
        S,
        [],
        free_areas=free,
        people_per_scan=people_per_scan,
        flags={"long_jumps": bool(long_jump_every)},
        description="long chain of rooms",
    )


def loop_block(n_setups: int = 24, seed: int = 9, people_per_scan: int = 1) -> Scene:
    """A loop campaign: a 3 m wide corridor ringing a 34 x 24 m core block (outer 40 x 30 m), with
    niches, doors and cabinets for texture; setups evenly spaced around the ring return to the start
    (loop closure between the last and the first setup)."""
    rng = np.random.default_rng(seed)
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    P += _room_walls(0, 0, 40, 30, {}, 0.25, 3.0, -7.0, "outer")
    P += [box((20, 15, 1.5), (34, 24, 3.0), 0, -6.0, name="core")]
    P.append(_ceiling(-0.25, -0.25, 40.25, 30.25, 3.0, 0.2))
    for k in range(40):  # texture along the outer wall and the core
        side = int(rng.integers(4))
        s = float(rng.uniform(2, 38 if side < 2 else 28))
        sz = (float(rng.uniform(0.4, 1.5)), float(rng.uniform(0.3, 0.6)), float(rng.choice([0.9, 1.8, 2.2])))
        xy = {0: (s, 0.35), 1: (s, 29.65), 2: (0.35, s), 3: (39.65, s)}[side]
        P.append(
            box((xy[0], xy[1], sz[2] / 2), sz, 0 if side < 2 else 90, float(rng.uniform(-18, -6)), name=f"item{k}")
        )
    # ring centre line: rectangle (1.5,1.5)-(38.5,28.5)
    per = 2 * (37 + 27)
    S = []
    for i in range(n_setups):
        s = per * i / n_setups
        if s < 37:
            x, y = 1.5 + s, 1.5
        elif s < 64:
            x, y = 38.5, 1.5 + s - 37
        elif s < 101:
            x, y = 38.5 - (s - 64), 28.5
        else:
            x, y = 1.5, 28.5 - (s - 101)
        S.append(SetupSpec(x, y, (113 * i) % 360))
    S.append(SetupSpec(S[0].x + 1.0, S[0].y + 0.3, 200.0, note="loop closure: back at the start"))
    free = [(0.5, 0.5, 39.5, 2.5), (0.5, 27.5, 39.5, 29.5), (0.5, 0.5, 2.5, 29.5), (37.5, 0.5, 39.5, 29.5)]
    return Scene(
        "loop_block",
        P,
        S,
        [],
        free_areas=free,
        people_per_scan=people_per_scan,
        flags={"loop": True},
        description="ring corridor around a block, returning to the start",
    )


BUILDERS: dict[str, Callable[..., Scene]] = {
    "two_rooms": two_rooms,
    "small_interior": small_interior,
    "large_hall": large_hall,
    "corridor": corridor,
    "courtyard": courtyard,
    "sparse_outdoor": sparse_outdoor,
    "targets": targets,
    "scaled_interior": scaled_interior,
    "loop_block": loop_block,
}


def list_scenes() -> list[str]:
    """Built-in builder names plus the YAML files in ``sim/scenes/``."""
    names = set(BUILDERS)
    if SCENE_DIR.is_dir():
        names |= {p.stem for p in SCENE_DIR.glob("*.yaml")}
    return sorted(names)


def load_scene(name_or_path: str | Path | Scene, **params: Any) -> Scene:
    """A scene by built-in name (``params`` go to its builder, e.g. ``load_scene('scaled_interior',
    n_setups=200)``), by the stem of a YAML file in ``sim/scenes/``, or from a YAML path."""
    if isinstance(name_or_path, Scene):
        return name_or_path
    key = str(name_or_path)
    if key in BUILDERS:
        return BUILDERS[key](**params)
    f = SCENE_DIR / f"{key}.yaml"
    if f.exists():
        return Scene.from_yaml(f)
    if Path(key).exists():
        return Scene.from_yaml(Path(key))
    raise KeyError(f"unknown scene {key!r}; built-ins: {list_scenes()}")
