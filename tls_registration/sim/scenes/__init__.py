"""Simulated scenes: the scene description (:mod:`.model`: primitives, setups, control points, the YAML
form), the constructors a scene is drawn with (:mod:`.primitives`, :mod:`.parts`), the built-in scenes by
family (:mod:`.rooms`, :mod:`.halls`, :mod:`.outdoor`, :mod:`.scaled`), and the registry that names them.

A scene is found by :func:`load_scene`: a built-in name in :data:`BUILDERS` (a plain dict: a new scene is
one more entry below), the stem of a YAML file in this directory (:data:`SCENE_DIR`), or a YAML path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .buildings import long_building
from .halls import corridor, large_hall, loop_block
from .model import BUILDERS, ControlPoint, Primitive, Scene, SetupSpec
from .outdoor import courtyard, courtyard_georef, sparse_outdoor
from .primitives import box, cylinder, disc, ground, sphere, square, wall, wall_with_openings
from .rooms import small_interior, targets, two_rooms
from .scaled import scaled_interior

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
    "courtyard_georef",
    "sparse_outdoor",
    "targets",
    "scaled_interior",
    "loop_block",
    "long_building",
]

#: the stored YAML scenes sit beside the builder modules
SCENE_DIR = Path(__file__).parent

BUILDERS.update(
    {
        "two_rooms": two_rooms,
        "small_interior": small_interior,
        "large_hall": large_hall,
        "corridor": corridor,
        "courtyard": courtyard,
        "courtyard_georef": courtyard_georef,
        "sparse_outdoor": sparse_outdoor,
        "targets": targets,
        "scaled_interior": scaled_interior,
        "loop_block": loop_block,
        "long_building": long_building,
    }
)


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
