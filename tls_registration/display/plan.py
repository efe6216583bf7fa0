"""Plan-view geometry of the field display: directions in words, error ellipses, the decimated map and
the arrows of weak registration directions.

The plan is the project frame seen from above: +x to the right, +y up. Nothing here keeps state.
"""

from __future__ import annotations

import math

import numpy as np

from .network import RegView, translation_axis


def plan_direction(dx: float, dy: float) -> str:
    """8-way direction on the plan (+y up, +x right) in words."""
    names = ["right", "up-right", "up", "up-left", "left", "down-left", "down", "down-right"]
    k = int(round(math.atan2(dy, dx) / (math.pi / 4))) % 8
    return names[k]


def plan_axis(dx: float, dy: float) -> str:
    """An undirected plan axis in words: 'left-right', 'up-down', 'up-right to down-left', ..."""
    k = int(round(math.atan2(dy, dx) / (math.pi / 4))) % 4
    return ["left-right", "up-right to down-left", "up-down", "up-left to down-right"][k]


def ellipse(C2: np.ndarray) -> list[float] | None:
    """1-sigma error ellipse of a 2x2 covariance (m^2): [semi-major m, semi-minor m, angle rad]."""
    C2 = np.asarray(C2, float)
    if C2.shape != (2, 2) or not np.all(np.isfinite(C2)) or np.max(np.abs(C2)) > 1e6:
        return None
    w, v = np.linalg.eigh(0.5 * (C2 + C2.T))
    w = np.maximum(w, 0.0)
    if w[1] <= 0:
        return None
    return [float(math.sqrt(w[1])), float(math.sqrt(w[0])), float(math.atan2(v[1, 1], v[0, 1]))]


def decimate_plan(xyz: np.ndarray, max_points: int = 50_000) -> dict:
    """Plan view of a point cloud: one cell per occupied square of a grid whose size is chosen so that
    at most ``max_points`` cells remain. Returns integer cell coordinates (compact JSON) with the
    number of points stacked in the cell (0-255), so the page can shade walls darker than floor/ceiling."""
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
    if len(xyz) == 0:
        return {
            "n": 0,
            "res": 0.05,
            "x0": 0.0,
            "y0": 0.0,
            "xy": [],
            "z": [],
            "zmin": 0.0,
            "zmax": 0.0,
            "source_points": 0,
            "bbox": None,
        }
    lo = xyz[:, :2].min(axis=0)
    span = float(np.max(xyz[:, :2].max(axis=0) - lo)) + 1e-9
    res = max(0.02, span / 2000.0)
    while True:
        ij = np.floor((xyz[:, :2] - lo) / res).astype(np.int64)
        key = ij[:, 0] * 1_000_003 + ij[:, 1]
        order = np.lexsort((xyz[:, 2], key))  # per cell, the highest z last
        k_sorted = key[order]
        last = np.r_[k_sorted[1:] != k_sorted[:-1], True]
        if last.sum() <= max_points:
            break
        res *= 1.25 * math.sqrt(last.sum() / max_points)
    sel = order[last]
    first = np.r_[True, k_sorted[1:] != k_sorted[:-1]]
    cells = ij[sel]
    # how many map points stack in a cell (the map is voxel-reduced, so: how much of the height is
    # occupied): walls and furniture dark, floor and ceiling light
    pos_first = np.flatnonzero(first)
    count = np.diff(np.r_[pos_first, len(k_sorted)])
    zmin, zmax = 0.0, 12.0
    zq = np.clip(np.round(255 * (np.clip(count - 2, 0, zmax) / zmax)), 0, 255).astype(int)
    return {
        "n": int(len(sel)),
        "res": float(res),
        "x0": float(lo[0]),
        "y0": float(lo[1]),
        "xy": cells.reshape(-1).tolist(),
        "z": zq.tolist(),
        "zmin": zmin,
        "zmax": zmax,
        "source_points": int(len(xyz)),
        # where most of the map is (a few returns through windows and doors reach far out)
        "bbox": [float(v) for v in np.r_[np.percentile(xyz[:, :2], 1, axis=0), np.percentile(xyz[:, :2], 99, axis=0)]],
    }


def weak_arrows(g: RegView, pos: dict, poses: dict) -> list[dict]:
    """Weak translation directions of a flagged registration, as plan arrows at the edge's middle.
    The ICP axis is in scan A's frame; it is rotated into the project frame with A's adjusted pose
    (``poses``: scan id -> (stamp, T, C)); ``pos``: scan id -> (x, y, source) on the plan."""
    out = []
    pa = poses.get(g.a)
    R = pa[1][:3, :3] if pa is not None else np.eye(3)
    for k in sorted(x for x in g.icp if x.startswith("weak_direction_")):
        text = str(g.icp[k])
        axis = translation_axis(text)
        if axis is None:
            continue
        ax = R @ axis
        h = float(np.hypot(ax[0], ax[1]))
        if h < 0.3:  # mostly vertical: not drawable on a plan, the warning says it
            continue
        mx = 0.5 * (pos[g.a][0] + pos[g.b][0])
        my = 0.5 * (pos[g.a][1] + pos[g.b][1])
        out.append(
            {
                "x": round(mx, 3),
                "y": round(my, 3),
                "dx": round(ax[0] / h, 3),
                "dy": round(ax[1] / h, 3),
                "a": g.a,
                "b": g.b,
                "t": text[:200],
            }
        )
    return out
