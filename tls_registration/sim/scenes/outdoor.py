"""Outdoor scenes: an urban courtyard between facades, and open ground with trees and poles."""

from __future__ import annotations

import math

import numpy as np

from .model import ControlPoint, Primitive, Scene, SetupSpec
from .parts import summary
from .primitives import box, cylinder, ground, sphere, wall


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
        description=summary(courtyard),
    )


#: sphere targets (145 mm) on poles of the georeferenced courtyard: 5-7 m from the setups along the walk
GEOREF_TARGETS = [
    (7.8, -27.0, 1.5),
    (12.3, -17.0, 1.4),
    (7.8, -6.0, 1.6),
    (12.5, 2.5, 1.5),
    (23.0, 3.0, 1.5),
    (32.0, 12.0, 1.5),
    (23.0, 15.0, 1.4),
    (13.0, 21.0, 1.5),
    (4.0, 11.0, 1.6),
    (31.5, 21.0, 1.6),
]


def courtyard_georef(people_per_scan: int = 2) -> Scene:
    """The courtyard with ten 145 mm sphere targets on poles along the walk, each surveyed as a control
    point (2 mm): the georeferenced campaign of issue 19 (control points in a projected CRS; the scene's
    world frame is the ENU frame of its site reference, sim/georeferenced.py)."""
    sc = courtyard(people_per_scan)
    for k, (x, y, z) in enumerate(GEOREF_TARGETS):
        sc.primitives.append(sphere((x, y, z), 0.0725, 3.0, f"sphere{k}"))
        sc.primitives.append(cylinder(x, y, 0.012, 0.0, z - 0.0725, -10.0, name=f"sphere{k}_pole"))
        sc.control_points.append(ControlPoint(f"GCP{k}", (x, y, z), 0.002))
    sc.name = "courtyard_georef"
    sc.description = summary(courtyard_georef)
    return sc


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
        description=summary(sparse_outdoor),
    )
