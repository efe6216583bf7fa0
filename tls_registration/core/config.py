"""Parameters: one dataclass per section of the params file (io/params.py reads and writes the file).

Every section is a dataclass read by :func:`load_section`: a key that is no field of it, a value of the
wrong type or out of its range is a :class:`ConfigError` naming the parameter (``section.key``), the
value and what is allowed. core/settings.py reads a whole params dict that way.
"""

from __future__ import annotations

import array
import dataclasses
import difflib
import functools
import numbers
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .sensors import SiteReference
from .voxels import PRESETS


class ConfigError(ValueError):
    """A parameter file or value that cannot be used; the message names it."""


# ------------------------------------------------------------------------------- the generic loader


def qualified(section: str, key) -> str:
    """The parameter's name as written in a params file: ``section.key`` (``key`` at the top level)."""
    return f"{section}.{key}" if section else str(key)


def section_dict(d, section: str, error: type[ConfigError] = ConfigError) -> dict:
    """A copy of the mapping ``d`` of a params section (None: empty); anything else is an ``error``."""
    if d is None:
        return {}
    if not isinstance(d, Mapping):
        raise error(f"{section or 'the parameters'} must be a mapping of settings, got {d!r}")
    return dict(d)


def check_keys(d: Mapping, valid, section: str, error: type[ConfigError] = ConfigError) -> None:
    """Every key of ``d`` must be one of ``valid``; else ``error`` names each unknown key (with the
    nearest valid one when it looks like a misspelling) and lists the valid keys."""
    valid = list(valid)
    unknown = [k for k in d if k not in valid]
    if not unknown:
        return
    names = [str(k) for k in valid]
    parts = []
    for k in unknown:
        near = difflib.get_close_matches(str(k), names, n=1, cutoff=0.6)
        parts.append(qualified(section, k) + (f" (did you mean {qualified(section, near[0])}?)" if near else ""))
    where = f"of {section}" if section else "at the top level"
    raise error(
        f"unknown setting{'s' if len(parts) > 1 else ''} {', '.join(parts)}; "
        f"the valid keys {where} are: {', '.join(sorted(names))}"
    )


def check_choice(name: str, value, choices, error: type[ConfigError] = ConfigError) -> None:
    """``value`` must be one of ``choices``."""
    if not any(type(value) is type(c) and value == c for c in choices):
        raise error(f"{name} = {value!r}: must be one of {', '.join(str(c) for c in choices)}")


def load_section(
    cls,
    d,
    section: str,
    *,
    base=None,
    rules: Mapping | None = None,
    extra_keys=(),
    error: type[ConfigError] = ConfigError,
):
    """An instance of the dataclass ``cls`` from the mapping ``d``, the params section ``section``
    ('' for the top level); the keys not in ``d`` keep the defaults of ``cls`` (or of ``base``, an
    instance of ``cls``).

    Every key must be a field of ``cls``; every value must have the field's type: ``bool`` (true or
    false, not 0/1), ``int`` (not a bool), ``float`` (an int is taken as a float, a string is not),
    ``str``, ``X | None``, ``Literal[...]``, ``tuple[X, ...]`` / ``tuple[X, Y]`` / ``list[X]`` (a
    YAML list, checked element by element), or a dataclass (a nested section, read the same way). The
    field's metadata, with ``rules`` (field name -> the same keys) added to it, give the range:

    * ``min`` / ``max``: bounds, inclusive unless ``exclusive_min`` / ``exclusive_max`` is true;
    * ``choices``: the values allowed;
    * ``increasing``: the elements of a list strictly increasing;
    * ``type``: the type to check in place of the annotation (for a bare ``tuple`` annotation).

    Anything else is an ``error`` (a :class:`ConfigError`) naming ``section.key``, the value and
    what is allowed. ``extra_keys``: keys the caller has taken out of ``d`` (``icp.preset``), listed
    among the valid ones.
    """
    d = section_dict(d, section, error)
    flds = {f.name: f for f in dataclasses.fields(cls) if f.init}
    check_keys(d, [*flds, *extra_keys], section, error)
    hints = _type_hints(cls)
    values = {}
    for k, v in d.items():
        if k not in flds:
            raise error(f"{qualified(section, k)}: handled by the caller, not a field of {cls.__name__}")
        meta = {**flds[k].metadata, **((rules or {}).get(k) or {})}
        values[k] = parse_value(qualified(section, k), v, meta.get("type", hints[k]), meta, error)
    if base is not None:
        return dataclasses.replace(base, **values)
    try:
        return cls(**values)
    except TypeError as e:  # a field without a default that the section does not give
        raise error(f"{section}: {e}") from None


@functools.cache
def _type_hints(cls) -> dict:
    return typing.get_type_hints(cls)


def parse_value(name: str, v, tp, meta: Mapping, error: type[ConfigError] = ConfigError):
    """The value ``v`` of the parameter ``name`` checked against the type ``tp`` and the range in
    ``meta`` (see :func:`load_section`); ints for floats become floats, lists become tuples for a tuple."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"{name}: a union of several types is not a parameter type: {tp}")
        return parse_value(name, v, inner[0], meta, error)
    if origin is typing.Literal:
        check_choice(name, v, args, error)
        return v
    if dataclasses.is_dataclass(tp):
        return load_section(tp, v, name, error=error)
    if origin in (tuple, list) or tp in (tuple, list):
        return _parse_sequence(name, v, tp, meta, error)
    out = _parse_scalar(name, v, tp, error)
    check_range(name, out, meta, error)
    return out


def _describe(tp) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args if a is not type(None))
    if origin in (tuple, list) or tp in (tuple, list):
        if not args:
            return "a list"
        if origin is tuple and args[-1] is not Ellipsis:
            kinds = {_describe(a) for a in args}
            return f"a list of {len(args)} " + (_plural(kinds.pop()) if len(kinds) == 1 else "values")
        return "a list of " + _plural(_describe(args[0]))
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(tp, str(tp))


def _plural(kind: str) -> str:
    return {"true or false": "booleans", "an integer": "integers", "a number": "numbers", "a string": "strings"}.get(
        kind, kind
    )


def _parse_scalar(name: str, v, tp, error):
    if tp is bool:
        ok = isinstance(v, (bool, np.bool_))
        out = bool(v) if ok else None
    elif tp is int:
        ok = isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))
        out = int(v) if ok else None
    elif tp is float:
        ok = isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
        out = float(v) if ok else None
    elif tp is str:
        ok = isinstance(v, str)
        out = v
    else:
        raise TypeError(f"{name}: {tp} is not a parameter type")
    if not ok:
        raise error(f"{name} = {v!r}: must be {_describe(tp)}")
    return out


def _parse_sequence(name: str, v, tp, meta, error):
    origin, args = typing.get_origin(tp) or tp, typing.get_args(tp)
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (list, tuple, array.array, np.ndarray)):
        raise error(f"{name} = {v!r}: must be {_describe(tp)}")
    items = list(v)
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(items) != len(args):
            raise error(f"{name} = {v!r}: must be {_describe(tp)}")
        kinds = args
    else:
        kinds = [args[0] if args else typing.Any] * len(items)
    out = [
        x if k is typing.Any else parse_value(f"{name}[{i}]", x, k, meta, error)
        for i, (x, k) in enumerate(zip(items, kinds))
    ]
    if meta.get("increasing") and any(b <= a for a, b in zip(out, out[1:])):
        raise error(f"{name} = {v!r}: must be increasing (each value larger than the one before)")
    return tuple(out) if origin is tuple else out


def check_range(name: str, v, meta: Mapping, error: type[ConfigError] = ConfigError) -> None:
    """The range of ``meta`` (``choices``, ``min`` / ``max`` with ``exclusive_min`` / ``exclusive_max``)."""
    if "choices" in meta:
        check_choice(name, v, meta["choices"], error)
    lo, hi = meta.get("min"), meta.get("max")
    if lo is None and hi is None:
        return
    xlo, xhi = bool(meta.get("exclusive_min")), bool(meta.get("exclusive_max"))
    ok = (lo is None or (v > lo if xlo else v >= lo)) and (hi is None or (v < hi if xhi else v <= hi))
    if ok:
        return
    if lo is not None and hi is not None:
        what = f"in {'(' if xlo else '['}{lo}, {hi}{')' if xhi else ']'}"
    elif lo is not None:
        what = f"{'>' if xlo else '>='} {lo}"
    else:
        what = f"{'<' if xhi else '<='} {hi}"
    raise error(f"{name} = {v!r}: must be {what}")


def load_keys(cls, params, error: type[ConfigError] = ConfigError):
    """The top-level keys that are fields of the dataclass ``cls``, read by :func:`load_section`; the
    other top-level keys belong to other groups (core/settings.py checks that each belongs to one)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return load_section(cls, {k: v for k, v in section_dict(params, "", error).items() if k in names}, "", error=error)


#: the range metadata of a length, a time or a factor that must be positive (or at least zero)
POSITIVE = {"min": 0, "exclusive_min": True}
NON_NEGATIVE = {"min": 0}
#: a probability or a significance level
PROBABILITY = {"min": 0, "max": 1, "exclusive_min": True, "exclusive_max": True}
FRACTION = {"min": 0, "max": 1}


# ------------------------------------------------------------------------------- ROS parameter names


def nest(flat: dict) -> dict:
    """{'icp.max_iterations': 30} -> {'icp': {'max_iterations': 30}} (ROS parameter names to nested)."""
    out: dict = {}
    for k, v in flat.items():
        cur = out
        parts = k.split(".")
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = v
    return out


# ------------------------------------------------------------------------------- the reduction voxel


#: the scene preset that picks the voxel from each project's first scan (core/voxels/choice.py)
AUTO_PRESET = "auto"
SCENE_PRESETS = (AUTO_PRESET, *PRESETS)


@dataclass
class SceneConfig:
    """The reduction voxel (top-level keys): ``voxel_size`` (m, > 0; absent: the scene preset's; 0 is
    refused: a zero voxel is a typo, not a request for the preset), else
    the ``scene_preset``: ``auto`` (the default: the guide's Table 2 row of the first scan's extent,
    coarsened until a voxel holds a plane at the scan's measured point spacing and noise;
    core/voxels/choice.py) or a Table 2 row (``small_interior`` 5 cm, ``large_interior`` 10 cm,
    ``urban_outdoor`` 25 cm, ``outer_urban`` 50 cm), which is kept as named."""

    scene_preset: str = field(default=AUTO_PRESET, metadata={"choices": SCENE_PRESETS})
    voxel_size: float | None = field(default=None, metadata=POSITIVE)

    @property
    def auto(self) -> bool:
        """The voxel is chosen from the project's first scan (no ``voxel_size``, ``scene_preset: auto``)."""
        return not self.voxel_size and self.scene_preset == AUTO_PRESET

    @property
    def voxel(self) -> float:
        """The reduction voxel; under :attr:`auto` the provisional one until the first scan decides (the
        finest Table 2 voxel: the ingest and the registration stage replace it, core/ingest.py)."""
        if self.voxel_size:
            return self.voxel_size
        return PRESETS["small_interior" if self.auto else self.scene_preset]


def voxel_size_of(params: dict) -> float:
    """The reduction voxel size: explicit ``voxel_size``, else the ``scene_preset`` (Table 2; ``auto``:
    the provisional voxel, :attr:`SceneConfig.voxel`). The one place that decides it: the ingest, the ICP
    (core/registration/config.py) and the map follow it."""
    return load_keys(SceneConfig, params).voxel


def site_reference_of(params: dict) -> SiteReference | None:
    """The :class:`~tls_registration.core.sensors.SiteReference` of the params section ``site`` (lat_deg,
    lon_deg, h_m, mag_total_T, mag_dip_deg, mag_declination_deg, sea_level_pa), or None without one: the ENU
    origin of ``prealignment.project_frame: enu | auto`` and the site's geomagnetic field and gravity."""
    d = section_dict(params, "").get("site")
    if d is None or (isinstance(d, Mapping) and not d):
        return None
    return load_section(SiteReference, d, "site")
