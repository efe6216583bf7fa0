"""Building parts shared by the scene builders: rooms (four walls with doors and windows), ceilings,
random furniture, a chain of rooms, and the one-line summary of a builder's docstring."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .model import Primitive, SetupSpec
from .primitives import box, cylinder, ground, wall_with_openings


def room_walls(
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


def ceiling(x0, y0, x1, y1, h: float = 2.8, t: float = 0.2, refl: float = -6.0, name: str = "ceiling"):
    return box(((x0 + x1) / 2, (y0 + y1) / 2, h + t / 2), (x1 - x0, y1 - y0, t), refl=refl, name=name)


def furniture(rng: np.random.Generator, x0, y0, x1, y1, n: int, name: str, keep_clear=()) -> list[Primitive]:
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


def clear_setups(P: list[Primitive], S: list[SetupSpec], r: float = 0.8) -> list[Primitive]:
    """Drop furniture (names containing ``_furn``) closer than ``r`` to a setup's tripod axis."""

    def near(p: Primitive) -> bool:
        return any(p.distance_to(np.array([s.x, s.y, min(p.center[2], s.floor_z + 1.0)])) < r for s in S)

    return [p for p in P if "_furn" not in p.name or not near(p)]


def room_chain(n_rooms: int, seed: int, name: str, depth: float = 5.0) -> tuple[list[Primitive], list, list]:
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
        walls = room_walls(x0, y0, x1, y1, sides, t, 2.8, refl, f"{name}{k}", win)
        if k > 0:  # the west wall is the previous room's east wall
            walls = [w_ for w_ in walls if "_w_" not in w_.name]
        P += walls
        P.append(ceiling(x0 - t, y0 - t, x1 + t, y1 + t, name=f"{name}{k}_ceiling"))
        clear = [((x0 + x1) / 2, (y0 + y1) / 2)] + [(dx, dy_) for dx, dy_ in doors[-2:]]
        P += furniture(rng, x0, y0, x1, y1, int(rng.integers(2, 5)), f"{name}{k}", clear)
        if rng.random() < 0.4:
            P.append(
                cylinder(
                    float(rng.uniform(x0 + 0.4, x1 - 0.4)), y1 - 0.3, 0.2, 0.0, 2.8, -8.0, name=f"{name}{k}_column"
                )
            )
    return P, rooms, doors


def summary(fn: Callable) -> str:
    """First paragraph of a builder's docstring, on one line."""
    return " ".join((fn.__doc__ or "").split("\n\n")[0].split())
