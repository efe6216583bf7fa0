"""Tests of core/icp.py on small ray-cast scenes (boxes), built here so they run without the simulator.

The scene helpers (``room_scene``, ``corridor_scene``, ``scan``) are also used by bench/bench_icp.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from tls_registration.core import transforms as tf
from tls_registration.core.icp import ICPConfig, ReferenceModel, register

# ------------------------------------------------------------------------------------------------
# scenes: a room is an inner box (the ray leaves it through a wall) plus solid axis-aligned boxes


def room_scene(kind: str = "a"):
    """(room_min, room_max, boxes) in world coordinates (m)."""
    if kind == "a":
        room = (np.array([0.0, 0.0, 0.0]), np.array([6.0, 5.0, 3.0]))
        boxes = [((0.5, 0.4, 0.0), (1.7, 1.2, 0.9)),      # table
                 ((4.6, 0.0, 0.0), (6.0, 0.6, 2.1)),      # cupboard on a wall
                 ((2.6, 3.9, 0.0), (3.4, 5.0, 1.2)),      # sideboard
                 ((4.2, 3.0, 0.0), (4.7, 3.5, 0.5)),      # box on the floor
                 ((0.0, 2.2, 1.0), (0.3, 3.3, 2.6))]      # recess / shelf
    elif kind == "b":   # a different room: other size, other furniture
        room = (np.array([0.0, 0.0, 0.0]), np.array([4.2, 7.5, 2.7]))
        boxes = [((1.0, 5.5, 0.0), (3.2, 6.5, 0.8)),
                 ((0.0, 0.0, 0.0), (0.5, 2.5, 1.9)),
                 ((3.3, 3.0, 0.0), (4.2, 3.6, 2.7))]
    else:
        raise ValueError(kind)
    return room[0], room[1], [(np.array(a, float), np.array(b, float)) for a, b in boxes]


def corridor_scene(length: float = 30.0, niches: bool = False):
    """A 2 m x 2.5 m corridor along x; with ``niches``, door recesses every 5 m (repetitive)."""
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([length, 2.0, 2.5])
    boxes = []
    if niches:
        # pilasters every 5 m on both walls: a repetitive pattern
        for x in np.arange(2.5, length - 1.0, 5.0):
            boxes.append((np.array([x, 0.0, 0.0]), np.array([x + 0.4, 0.25, 2.5])))
            boxes.append((np.array([x + 1.0, 1.75, 0.0]), np.array([x + 1.4, 2.0, 2.5])))
    return lo, hi, boxes


def _spherical_dirs(n_az: int, n_el: int, el_min_deg: float = -60.0, el_max_deg: float = 90.0, rng=None):
    az = (np.arange(n_az) + 0.5) / n_az * 2 * np.pi
    el = np.radians(el_min_deg + (np.arange(n_el) + 0.5) / n_el * (el_max_deg - el_min_deg))
    A, E = np.meshgrid(az, el, indexing="ij")
    A, E = A.ravel(), E.ravel()
    ce = np.cos(E)
    return np.stack([ce * np.cos(A), ce * np.sin(A), np.sin(E)], axis=1)


def scan(scene, T_world_scan: np.ndarray, n_points: int = 60_000, noise_m: float = 0.0015,
         ppm: float = 15.0, seed: int = 0) -> np.ndarray:
    """Ray-cast ``scene`` from the pose ``T_world_scan``; points in the scan frame, with range noise
    ``noise_m + ppm * range`` (1 sigma)."""
    lo, hi, boxes = scene
    rng = np.random.default_rng(seed)
    n_el = int(np.sqrt(n_points / 2.4))
    n_az = int(n_points / n_el)
    d_s = _spherical_dirs(n_az, n_el)
    R, o = T_world_scan[:3, :3], T_world_scan[:3, 3]
    d = d_s @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        # exit of the room box
        t_hi = np.where(d > 0, (hi - o) * inv, np.where(d < 0, (lo - o) * inv, np.inf))
        t = t_hi.min(axis=1)
        for bl, bh in boxes:
            t1 = (bl - o) * inv
            t2 = (bh - o) * inv
            tn = np.nanmax(np.minimum(t1, t2), axis=1)
            tx = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (tx >= tn) & (tn > 1e-6)
            t = np.where(hit & (tn < t), tn, t)
    good = np.isfinite(t) & (t > 0.3)
    t = t[good]
    t = t + rng.normal(size=len(t)) * (noise_m + ppm * 1e-6 * t)
    return d_s[good] * t[:, None]


def pose(x, y, z, yaw_deg, roll_deg=0.0, pitch_deg=0.0):
    return tf.from_xyz_rpy([x, y, z], np.radians([roll_deg, pitch_deg, yaw_deg]))


def errors(T_est, T_true):
    d = tf.delta(T_true, T_est)
    return float(np.linalg.norm(d[:3])), float(np.degrees(np.linalg.norm(d[3:])))


@pytest.fixture(scope="module")
def room_pair():
    sc = room_scene("a")
    Ta = pose(2.0, 2.0, 1.5, 10.0, 0.3, -0.2)
    Tb = pose(4.0, 2.8, 1.4, 75.0, -0.2, 0.4)
    A = scan(sc, Ta, 120_000, seed=1)
    B = scan(sc, Tb, 120_000, seed=2)
    T_true = tf.inv(Ta) @ Tb
    return A, B, T_true


def perturb(T, dt_m, drot_deg, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=3)
    a = rng.normal(size=3)
    d = np.r_[u / np.linalg.norm(u) * dt_m, a / np.linalg.norm(a) * np.radians(drot_deg)]
    return tf.boxplus(T, d)


# ------------------------------------------------------------------------------------------------


def test_room_good_start_accuracy(room_pair):
    A, B, T_true = room_pair
    cfg = ICPConfig()
    ref = ReferenceModel.build(A, config=cfg)
    res = register(B, ref, perturb(T_true, 0.05, 1.0), cfg)
    et, er = errors(res.T, T_true)
    print(res.summary(), f"err {et*1e3:.3f} mm {er:.5f} deg")
    assert res.accepted and res.status == "accepted", res.reasons
    assert et <= 0.001 and er <= 0.005
