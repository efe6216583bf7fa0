"""Scaled interiors: a chain of rooms as long as the number of setups asked for (scale tests)."""

from __future__ import annotations

from .model import Scene, SetupSpec
from .parts import clear_setups, room_chain


def scaled_interior(n_setups: int = 50, seed: int = 7, long_jump_every: int = 0, people_per_scan: int = 1) -> Scene:
    """A long chain of rooms for ``n_setups`` setups (one per room centre and one per doorway).
    ``long_jump_every`` > 0 skips a doorway setup every that many rooms (a too-long jump)."""
    n_rooms = max(1, n_setups // 2 + 1)
    P, rooms, doors = room_chain(n_rooms, seed, "c")
    S: list[SetupSpec] = []
    for k, r in enumerate(rooms):
        S.append(SetupSpec((r[0] + r[2]) / 2 + 0.3 * ((k % 3) - 1), (r[1] + r[3]) / 2, (97 * k) % 360))
        if k < len(doors) and not (long_jump_every and k % long_jump_every == long_jump_every - 1):
            S.append(SetupSpec(doors[k][0], doors[k][1], (97 * k + 45) % 360, note=f"doorway {k}-{k + 1}"))
    S = S[:n_setups]
    P = clear_setups(P, S)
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
