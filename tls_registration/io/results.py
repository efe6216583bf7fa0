"""Result files of a session: poses.json, registrations.json.

Written deterministically (fixed key order, repr floats), so the same input gives byte-identical files.

poses.json = {"frame": "project", "scans": [{"id", "index", "stamp_ns", "status", "reason",
"T_project_scan": 4x4, "covariance": 6x6 (x, y, z, rotation about X, Y, Z; m, rad; parent-frame
perturbation, see core/transforms.py)}]}
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _clean(x):
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (np.floating, float)):
        f = float(x)
        return f if np.isfinite(f) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: str | Path, obj) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_clean(obj), indent=1, sort_keys=False, allow_nan=False)
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(text + "\n")
    tmp.replace(path)  # atomic: a reader never sees half a file


def read_poses(path: str | Path) -> dict:
    d = json.loads(Path(path).read_text())
    for s in d["scans"]:
        s["T_project_scan"] = None if s["T_project_scan"] is None else np.array(s["T_project_scan"], float)
        s["covariance"] = None if s["covariance"] is None else np.array(s["covariance"], float)
    return d
