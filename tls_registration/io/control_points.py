"""The control-point file: a ``name,x,y,z[,sigma]`` CSV (m) read into the control points that
core/control_points.py matches targets to, and the check built from the params section ``control_points``."""

from __future__ import annotations

from pathlib import Path

from ..core.control_points import (
    ControlPoint,
    ControlPointCheck,
    ControlPointConfig,
    ControlPointError,
    parse_control_points,
)

__all__ = ["load_control_points", "control_point_check"]


def load_control_points(path: str | Path, default_sigma: float = 0.002) -> list[ControlPoint]:
    """Read ``name,x,y,z[,sigma]``; raises :class:`ControlPointError` for anything it cannot use."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ControlPointError(f"cannot read control points {p}: {e}") from None
    return parse_control_points(text, str(p), default_sigma)


def control_point_check(params: dict) -> ControlPointCheck | None:
    """The check points of the params section ``control_points`` (None without a ``file``)."""
    cfg = ControlPointConfig.from_dict(params.get("control_points"))
    if not cfg.file:
        return None
    return ControlPointCheck(load_control_points(cfg.file, cfg.default_sigma_m), cfg, str(cfg.file))
