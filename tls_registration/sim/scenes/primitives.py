"""Constructors of primitives in the terms a scene is drawn in: boxes, walls (with doors and windows),
cylinders, spheres, flat targets and the ground. See :mod:`.model` for the fields per kind."""

from __future__ import annotations

import math

import numpy as np

from .model import Primitive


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
