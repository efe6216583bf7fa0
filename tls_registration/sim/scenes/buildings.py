"""Large buildings for long campaigns (issue 21): a long building of two parallel corridors joined by cross
corridors every block, with a side room per bay on both outer sides: loops around every block."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .model import Primitive, Scene, SetupSpec
from .parts import ceiling, furniture, room_walls
from .primitives import box, ground

BAY = 6.0  # m along the building per side room
BAYS_PER_BLOCK = 4
CORRIDOR = 2.0  # corridor width
CROSS = 3.0  # cross-corridor width
CORE = 8.0  # depth of the block between the two corridors
ROOM = 5.0  # depth of a side room
T = 0.15  # wall thickness
H = 2.8  # storey height


def _setups_per_block() -> int:
    # per bay 3 on each side (corridor, doorway, room); per block 3 in the cross corridor
    return 6 * BAYS_PER_BLOCK + 3


def _side_rooms(rng, x0: float, n_bays: int, south: bool, name: str) -> tuple[list[Primitive], list, list]:
    """The side rooms of one side, one per bay, each with a door to its corridor; returns primitives,
    room rectangles and door centres (on the wall's centre line)."""
    y_corr = 0.0 if south else CORRIDOR + CORE + CORRIDOR
    y0, y1 = (y_corr - T - ROOM, y_corr - T) if south else (y_corr + T, y_corr + T + ROOM)
    P: list[Primitive] = []
    rooms, doors = [], []
    for k in range(n_bays):
        rx0 = x0 + k * BAY + (T / 2 if k else 0.0)
        rx1 = x0 + (k + 1) * BAY - T / 2
        d = float(rng.uniform(0.6, rx1 - rx0 - 1.6))
        side = "n" if south else "s"
        walls = room_walls(rx0, y0, rx1, y1, {side: [(d, d + 1.0)]}, T, H, float(rng.uniform(-9, -5)), f"{name}{k}")
        if k:  # the west wall is the previous room's east wall
            walls = [w for w in walls if "_w_" not in w.name]
        P += walls
        door = (rx0 + d + 0.5, y1 + T / 2 if south else y0 - T / 2)
        rooms.append((rx0, y0, rx1, y1))
        doors.append(door)
        P += furniture(
            rng, rx0, y0, rx1, y1, int(rng.integers(2, 5)), f"{name}{k}", [door, ((rx0 + rx1) / 2, (y0 + y1) / 2)]
        )
    return P, rooms, doors


def _clear_setups(P: list[Primitive], S: list[SetupSpec], r: float = 0.8) -> list[Primitive]:
    """parts.clear_setups (furniture closer than ``r`` to a tripod axis dropped), each piece tested only
    against the setups within reach of it (a k-d tree of the setups: 1000 setups x 3000 primitives)."""
    tree = cKDTree(np.array([(s.x, s.y) for s in S]))
    out = []
    for p in P:
        if "_furn" in p.name:
            reach = r + 0.5 * float(np.hypot(p.size[0], p.size[1])) + 0.1
            near = tree.query_ball_point(np.asarray(p.center[:2], float), reach)
            if any(p.distance_to(np.array([S[i].x, S[i].y, min(p.center[2], S[i].floor_z + 1.0)])) < r for i in near):
                continue
        out.append(p)
    return out


def long_building(n_setups: int = 1000, seed: int = 11, people_per_scan: int = 1) -> Scene:
    """A long building for ``n_setups`` setups (1000: about 1 km): a south and a north corridor (2 m wide)
    on either side of a row of 8 m deep blocks, 24 m long (four 6 m bays), with 3 m cross corridors between
    the blocks and a side room per bay on both outer sides (a door each, furniture, cabinets along the
    corridors). The crew goes east along the south corridor (corridor, doorway and room setups per bay;
    two setups into each cross corridor), crosses at the east end and comes back west along the north
    corridor, with a setup at every cross corridor's north mouth: a loop around every block, closed against
    setups hundreds of scans older."""
    rng = np.random.default_rng(seed)
    n_blocks = max(1, -(-n_setups // _setups_per_block()))
    block = BAY * BAYS_PER_BLOCK + CROSS  # a cross corridor at the west end of every block and one at the east
    length = n_blocks * block + CROSS
    y_n = CORRIDOR + CORE  # the north corridor's south edge
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    P.append(ceiling(-T, -T - ROOM - T, length + T, y_n + CORRIDOR + T + ROOM + T, H, 0.2))
    P.append(box((-T / 2, y_n / 2 + CORRIDOR / 2, H / 2), (T, y_n + CORRIDOR, H), 0, -7.0, name="west_end"))
    P.append(box((length + T / 2, y_n / 2 + CORRIDOR / 2, H / 2), (T, y_n + CORRIDOR, H), 0, -7.0, name="east_end"))
    south, north = [], []
    for j in range(n_blocks):
        bx0 = j * block + CROSS  # the block's west face (its west cross corridor is [bx0 - CROSS, bx0])
        bx1 = bx0 + BAY * BAYS_PER_BLOCK
        P.append(box(((bx0 + bx1) / 2, CORRIDOR + CORE / 2, H / 2), (bx1 - bx0, CORE, H), 0, -6.0, name=f"core{j}"))
        for side, out in (("s", south), ("n", north)):
            Pr, rooms, doors = _side_rooms(rng, bx0, BAYS_PER_BLOCK, side == "s", f"b{j}{side}")
            P += Pr
            out.append((rooms, doors))
        # the outer walls of the corridors in front of the cross corridors (no rooms there)
        for k in (0, 1):
            cx = bx0 - CROSS / 2 if k == 0 else bx1 + CROSS / 2
            if k == 1 and j < n_blocks - 1:
                continue  # the next block's west cross corridor
            for y in (-T / 2, y_n + CORRIDOR + T / 2):
                P.append(box((cx, y, H / 2), (CROSS, T, H), 0, -7.0, name=f"x{j}{k}_{y:.0f}"))
        for k, xf in enumerate((bx0, bx1)):  # a cabinet and a niche pillar in each cross corridor (texture)
            if k == 1 and j < n_blocks - 1:
                continue  # the next block puts its own
            for side, xc in ((-1, xf - 0.25), (1, xf - CROSS + 0.25)) if k == 0 else ((1, xf + 0.25),):
                y = float(rng.uniform(CORRIDOR + 1.0, y_n - 2.0))
                sz = (0.4, float(rng.uniform(0.8, 1.6)), float(rng.choice([0.9, 1.8])))
                P.append(box((xc, y, sz[2] / 2), sz, 0, float(rng.uniform(-16, -7)), name=f"x{j}{k}{side}_cab"))
        for k in range(int(rng.integers(2, 5))):  # cabinets along the blocks' corridor faces
            x = float(rng.uniform(bx0 + 0.5, bx1 - 1.5))
            y = CORRIDOR + 0.2 if rng.random() < 0.5 else y_n - 0.2
            sz = (float(rng.uniform(0.6, 1.4)), 0.4, float(rng.choice([0.9, 1.8])))
            P.append(box((x, y, sz[2] / 2), sz, 0, float(rng.uniform(-16, -7)), name=f"core{j}_cab{k}"))
    S: list[SetupSpec] = []

    def add(x, y, note=""):
        S.append(SetupSpec(float(x), float(y), float((97 * len(S)) % 360), note=note))

    for j in range(n_blocks):  # east along the south corridor
        cx = j * block + CROSS / 2
        add(cx, CORRIDOR / 2, f"cross corridor {j}, south mouth")
        add(cx, CORRIDOR + 2.5, f"cross corridor {j}, middle")
        rooms, doors = south[j]
        for (x0, y0, x1, y1), (dx, dy) in zip(rooms, doors):
            add((x0 + x1) / 2 + float(rng.uniform(-1.0, 1.0)), CORRIDOR / 2)
            add(dx, dy, "doorway")
            add((x0 + x1) / 2, (y0 + y1) / 2)
    add(length - CROSS / 2, CORRIDOR + CORE / 2, "east cross corridor")
    for j in reversed(range(n_blocks)):  # back west along the north corridor
        rooms, doors = north[j]
        for (x0, y0, x1, y1), (dx, dy) in reversed(list(zip(rooms, doors))):
            add((x0 + x1) / 2 + float(rng.uniform(-1.0, 1.0)), y_n + CORRIDOR / 2)
            add(dx, dy, "doorway")
            add((x0 + x1) / 2, (y0 + y1) / 2)
        add(j * block + CROSS / 2, y_n + CORRIDOR / 2, f"cross corridor {j}, north mouth: loop closure")
    S = S[:n_setups]
    P = _clear_setups(P, S)
    free = [(0.3, 0.3, length - 0.3, CORRIDOR - 0.3), (0.3, y_n + 0.3, length - 0.3, y_n + CORRIDOR - 0.3)]
    free += [(r[0] + 0.3, r[1] + 0.3, r[2] - 0.3, r[3] - 0.3) for rooms, _ in south + north for r in rooms]
    return Scene(
        f"long_building_{n_setups}",
        P,
        S,
        [],
        free_areas=free,
        people_per_scan=people_per_scan,
        flags={"loop": True},
        description="long building: two corridors, cross corridors every 24 m, side rooms; loops around every block",
    )
