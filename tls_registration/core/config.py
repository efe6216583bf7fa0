"""Parameters: one YAML file (ROS 2 params-file format) serves the nodes and the offline command.

A params file looks like::

    /**:
      ros__parameters:
        scene_preset: small_interior
        voxel_size: 0.05
        filters: {min_range_m: 0.5, ...}
        icp: {...}
        prealignment: {...}
        adjustment: {...}

``/**`` applies to every node; a section named after a node (``scan_ingest:``) adds to it for that
node only. Nested keys become dotted ROS parameter names (``filters.min_range_m``).
"""
from __future__ import annotations

from pathlib import Path

import yaml

from .voxels import PRESETS

SECTIONS = ("filters", "targets", "icp", "prealignment", "adjustment", "network", "control_points", "site")


class ConfigError(ValueError):
    """A parameter file or value that cannot be used; the message names it."""


def load_params(path: str | Path | None, node: str | None = None) -> dict:
    """Nested parameter dict from a params file (``/**`` merged with the ``node`` section)."""
    if path is None:
        return {}
    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"cannot read parameter file {path}: {e}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: top level must be a mapping of node names")
    out: dict = {}
    for key in ("/**", node, f"/{node}" if node else None):
        if key and key in doc:
            sec = doc[key]
            if not isinstance(sec, dict) or "ros__parameters" not in sec:
                raise ConfigError(f"{path}: section {key!r} needs a 'ros__parameters' mapping")
            _merge(out, sec["ros__parameters"] or {})
    return out


def _merge(a: dict, b: dict) -> None:
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(a.get(k), dict):
            _merge(a[k], v)
        else:
            a[k] = v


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


def site_reference_of(params: dict):
    """The :class:`~tls_registration.core.sensors.SiteReference` of the params section ``site`` (lat_deg,
    lon_deg, h_m, mag_total_T, mag_dip_deg, mag_declination_deg, sea_level_pa), or None without one: the ENU
    origin of ``prealignment.project_frame: enu | auto`` and the site's geomagnetic field and gravity."""
    from dataclasses import fields
    from .sensors import SiteReference
    d = params.get("site")
    if not d:
        return None
    if not isinstance(d, dict):
        raise ConfigError("site must be a mapping (lat_deg, lon_deg, h_m, ...)")
    names = {f.name for f in fields(SiteReference)}
    unknown = set(d) - names
    if unknown:
        raise ConfigError(f"unknown site settings: {sorted(unknown)}; known: {sorted(names)}")
    try:
        return SiteReference(**{k: float(v) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise ConfigError(f"site: {e}") from None


def voxel_size_of(params: dict) -> float:
    """The reduction voxel size: explicit ``voxel_size``, else the ``scene_preset`` (Table 2)."""
    if "voxel_size" in params and params["voxel_size"] not in (None, 0, 0.0):
        v = float(params["voxel_size"])
        if not v > 0:
            raise ConfigError(f"voxel_size must be positive, got {v}")
        return v
    preset = params.get("scene_preset", "small_interior")
    if preset not in PRESETS:
        raise ConfigError(f"unknown scene_preset {preset!r}; known: {', '.join(PRESETS)}")
    return PRESETS[preset]
