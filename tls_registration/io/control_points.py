"""The control-point file: a ``name,x,y,z[,sigma][,role]`` CSV (m) read into the control points that
core/control_points.py matches targets to, and what the params section ``control_points`` makes of them:
check points (core/control_points.py) or, with a point of role ``control``, the datum of the block
adjustment in the site's CRS (core/control_datum.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.control_datum import ControlDatum
from ..core.control_points import (
    ControlPoint,
    ControlPointCheck,
    ControlPointConfig,
    ControlPointError,
    parse_control_points,
)

__all__ = ["load_control_points", "control_point_check", "control_points_of"]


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


def control_points_of(params: dict, georeference=None) -> ControlPointCheck | ControlDatum | None:
    """What the params section ``control_points`` asks for: None without a ``file``; check points when no
    point has the role ``control``; else the control datum, its points taken from the site's CRS into the
    site's ENU frame by ``georeference`` (core/georeference.py ProjectToCrs of ``site.crs``), which it
    needs; in an ENU project frame they hold it directly, in a first-scan frame through the levelled
    transform they determine (core/control_datum.py)."""
    cfg = ControlPointConfig.from_dict(params.get("control_points"))
    if not cfg.file:
        return None
    points = load_control_points(cfg.file, cfg.default_sigma_m)
    if not any((c.role or cfg.role) == "control" for c in points):
        return ControlPointCheck(points, cfg, str(cfg.file))
    if georeference is None:
        raise ControlPointError(
            f"{cfg.file}: control points of role 'control' are coordinates in the site's CRS: set site.crs "
            "(e.g. 'EPSG:25832') and the site reference (site.lat_deg, lon_deg, h_m)"
        )
    try:
        X = georeference.to_project(np.array([c.X for c in points]))
    except ValueError as e:
        raise ControlPointError(f"{cfg.file}: {e}") from None
    return ControlDatum(points, X, cfg, georeference.points, str(cfg.file), georeference.crs.to_string())
