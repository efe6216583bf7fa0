"""The params file (ROS 2 params-file format, YAML): reading it into the nested parameter dict the
configuration sections are loaded from (core/config.py, core/settings.py), and writing a nested dict or
the effective :class:`~tls_registration.core.settings.Settings` back as such a file.

A params file looks like::

    /**:
      ros__parameters:
        scene_preset: small_interior
        icp: {...}

``/**`` applies to every node; a section named after a node (``scan_ingest:``) adds to it for that
node only. Nested keys become dotted ROS parameter names (``filters.min_range_m``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import yaml

from ..core.config import ConfigError
from ..core.settings import Settings

__all__ = ["load_params", "params_file_text", "settings_file_text"]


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
    # every top-level entry is a node section (what rcl itself requires of a --params-file: a plain
    # ``scene_preset: auto`` at the top would be ignored here and stop every node of `run`)
    for key, sec in doc.items():
        if not isinstance(sec, dict) or "ros__parameters" not in sec:
            raise ConfigError(
                f"{path}: not a ROS 2 params file: top-level key {key!r} is no node section with "
                "'ros__parameters'; put the parameters in a '/**:' section's 'ros__parameters:' mapping "
                "(as in config/small_interior.yaml)"
            )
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


def params_file_text(params: Mapping, header: str = "") -> str:
    """A nested parameter dict as a params file for every node (``/**``) that :func:`load_params`
    reads back to the same dict. A ROS parameter cannot be null: a None value is written as a comment
    (the key left out: its default). Floats are written with a decimal point (ROS types are strict)."""
    lines = [f"# {h}".rstrip() for h in header.splitlines()]
    lines += ["/**:", "  ros__parameters:"]
    _write_mapping(lines, params, 4)
    return "\n".join(lines) + "\n"


def _write_mapping(lines: list, d: Mapping, indent: int) -> None:
    pad = " " * indent
    for k, v in d.items():
        if isinstance(v, Mapping):
            lines.append(f"{pad}{k}:")
            _write_mapping(lines, v, indent + 2)
        elif v is None:
            lines.append(f"{pad}# {k}: (none)")
        else:
            lines.append(f"{pad}{k}: {_yaml_scalar(v)}")


def _yaml_scalar(v) -> str:
    if isinstance(v, (tuple, list)):
        v = list(v)
    text = yaml.safe_dump(v, default_flow_style=True, width=10_000)
    return text.removesuffix("\n").removesuffix("\n...").strip()


def settings_file_text(settings: Settings, source: str = "") -> str:
    """The effective configuration as a params file for every node (``/**``)."""
    header = (
        "The effective configuration of tls_registration"
        + (f" for {source}" if source else "")
        + ", every default written out\n(tls-registration config --dump). A ROS parameter cannot be "
        "null: a setting that is None\n(no limit) is a comment."
    )
    return params_file_text(settings.to_params(), header)
