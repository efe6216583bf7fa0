"""Scenes of rooms: the demo building of two rooms in a yard, rooms in a row with a dead-end side
room, and a room of targets (control points)."""

from __future__ import annotations

from .model import ControlPoint, Primitive, Scene, SetupSpec
from .parts import ceiling, clear_setups, room_chain, room_walls, summary
from .primitives import box, cylinder, disc, ground, sphere, square, wall_with_openings


def two_rooms(people_per_scan: int = 1) -> Scene:
    """Demo scene, following best practice (guide 7.2): a small building with two rooms (6 x 5 m and
    5 x 4 m, ceiling 2.8 m) joined by a doorway, an entrance in the west and an exit in the east, in a
    yard with trees, poles, a car and garden walls.  10 setups: start outdoors (GNSS), the entrance
    doorway, room A, the A-B doorway, room B (one setup 0.9 m from a steel shelf), the exit doorway,
    outdoors east and south.  Four flat retro-reflective targets are control points."""
    P: list[Primitive] = [ground(0.0, -12.0, name="ground")]
    P += _two_rooms_building()
    P += _two_rooms_furniture()
    P += _two_rooms_yard()
    discs, cps = _two_rooms_targets()
    P += discs
    S = _two_rooms_setups()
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
        description=summary(two_rooms),
    )


def _two_rooms_building() -> list[Primitive]:
    """The building's walls (exterior 0.3 m with windows, the doorways west and east; the 0.15 m
    partition with the A-B doorway) and the two ceilings."""
    P: list[Primitive] = []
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
    return P


def _two_rooms_furniture() -> list[Primitive]:
    """Furniture of rooms A and B (a steel shelf in B)."""
    return [
        box((2.2, 3.9, 0.375), (1.6, 0.8, 0.75), 0, -14.0, name="tableA"),
        box((4.8, 4.7, 1.0), (1.2, 0.5, 2.0), 0, -9.0, name="cabinetA"),
        box((1.2, 0.6, 0.4), (2.0, 0.9, 0.8), 0, -20.0, name="sofaA"),
        box((5.3, 1.0, 0.45), (0.6, 0.6, 0.9), 15, -16.0, name="boxA"),
        box((8.0, 0.8, 0.375), (1.4, 0.7, 0.75), 20, -13.0, name="deskB"),
        box((9.5, 3.7, 0.9), (1.0, 0.4, 1.8), 0, -10.0, steel=True, name="steel_shelfB"),
        box((10.6, 0.5, 0.25), (0.6, 0.6, 0.5), 0, -20.0, name="dark_boxB"),
        cylinder(7.2, 3.3, 0.25, 0.0, 1.1, -15.0, name="binB"),
    ]


def _two_rooms_yard() -> list[Primitive]:
    """The yard: trees, steel lamp posts, a car, garden walls, fences and a shed."""
    return [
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


def _two_rooms_targets() -> tuple[list[Primitive], list[ControlPoint]]:
    """Four flat targets on the walls, 1 mm proud of the surface, and their control points."""
    tg = [
        ("T1", (2.9, 4.999, 1.6), (0, -1, 0)),
        ("T2", (0.001, 1.0, 1.7), (1, 0, 0)),
        ("T3", (8.8, 0.001, 1.5), (0, 1, 0)),
        ("T4", (11.149, 3.2, 1.6), (-1, 0, 0)),
    ]
    discs = [disc(c, n, 0.05, 6.0, name=f"target_{k}") for k, c, n in tg]
    cps = [ControlPoint(k, c, 0.002) for k, c, _ in tg]
    return discs, cps


def _two_rooms_setups() -> list[SetupSpec]:
    """The 10 setups, from outdoors (GNSS) through both rooms to outdoors again."""
    return [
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


def small_interior(violate_dead_end: bool = False, people_per_scan: int = 1) -> Scene:
    """Four rooms in a row joined by doorways, plus a dead-end side room off room 1 (north door).
    Best practice: after the dead end the operator returns to an anchor position before moving on;
    ``violate_dead_end=True`` drops that return (the next setup has little overlap)."""
    P, rooms, doors = room_chain(4, seed=11, name="r")
    x0, _, x1, y1 = rooms[1]
    # side room north of room 1: door in room 1's north wall
    P = [p for p in P if not p.name.startswith("r1_n")]
    side = (x0 + 0.5, y1 + 0.15, x0 + 4.0, y1 + 3.65)
    P += wall_with_openings(
        (x0 - 0.15, y1 + 0.075), (x1 + 0.15, y1 + 0.075), [(1.2, 2.1, 0.0, 2.1)], 0.15, 0.0, 2.8, -7.0, "r1_n"
    )
    P += room_walls(*side, {}, 0.15, 2.8, -8.0, "side")
    P = [p for p in P if p.name != "side_s_pier_end" and not p.name.startswith("side_s")]
    P.append(ceiling(side[0] - 0.15, side[1], side[2] + 0.15, side[3] + 0.15, name="side_ceiling"))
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
    P = clear_setups(P, S)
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


def targets(people_per_scan: int = 0) -> Scene:
    """A 10 x 8 m room with six 145 mm sphere targets on poles and eight flat targets (discs and
    squares) on the walls; all target centres are control points (total station, 1.5 mm)."""
    P: list[Primitive] = [ground(0.0, -13.0, name="floor")]
    P += room_walls(0, 0, 10, 8, {"s": [(4.5, 5.5)]}, 0.2, 3.0, -7.0, "room")
    P.append(ceiling(-0.2, -0.2, 10.2, 8.2, 3.0, 0.2))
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
        description=summary(targets),
    )
