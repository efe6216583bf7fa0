"""Scenes of halls and corridors: a large hall with a column grid, a featureless corridor, and a ring
corridor around a block (a loop campaign)."""

from __future__ import annotations

import numpy as np

from .model import Primitive, Scene, SetupSpec
from .parts import ceiling, room_walls, summary
from .primitives import box, ground


def large_hall(people_per_scan: int = 2) -> Scene:
    """A 40 x 25 m hall, 8 m high, column grid 10 m (steel HEB columns at the inner grid, concrete
    along the walls), machinery and racks; 10 setups about 10 m apart."""
    L, W, H = 40.0, 25.0, 8.0
    P: list[Primitive] = [ground(0.0, -14.0, name="floor")]
    P += room_walls(
        0, 0, L, W, {"s": [(18.0, 22.0)]}, 0.3, H, -7.0, "hall", {"n": [(a, a + 3.0) for a in (4.0, 14.0, 24.0, 34.0)]}
    )
    P.append(ceiling(-0.3, -0.3, L + 0.3, W + 0.3, H, 0.3, -8.0, "roof"))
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
        description=summary(large_hall),
    )


def corridor(length: float = 60.0, spacing: float = 7.0, people_per_scan: int = 0) -> Scene:
    """A featureless corridor (2 m wide, 2.6 m high, closed ends): registration is weak along its axis.
    Setups every ``spacing`` m on the centre line."""
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    P += room_walls(0, 0, length, 2.0, {}, 0.2, 2.6, -6.0, "corr")
    P.append(ceiling(-0.2, -0.2, length + 0.2, 2.2, 2.6, 0.2, -6.0))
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


def loop_block(n_setups: int = 24, seed: int = 9, people_per_scan: int = 1) -> Scene:
    """A loop campaign: a 3 m wide corridor ringing a 34 x 24 m core block (outer 40 x 30 m), with
    niches, doors and cabinets for texture; setups evenly spaced around the ring return to the start
    (loop closure between the last and the first setup)."""
    rng = np.random.default_rng(seed)
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    P += room_walls(0, 0, 40, 30, {}, 0.25, 3.0, -7.0, "outer")
    P += [box((20, 15, 1.5), (34, 24, 3.0), 0, -6.0, name="core")]
    P.append(ceiling(-0.25, -0.25, 40.25, 30.25, 3.0, 0.2))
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
