"""The merged map of the registered scans (``/tls/map``), kept up to date incrementally.

The map is the registered scans' reduced points (voxel centroids, scan frame) placed at their adjusted
poses and re-reduced at the map voxel size: per map voxel the centroid and the number of points in it.
Rebuilding it after every scan transforms and re-reduces every scan so far (O(scans)); here each scan's
contribution (voxel keys, coordinate sums and counts in the project frame) is kept, and after an
adjustment only what changed is redone:

* a newly registered scan is added at its adjusted pose, in the same update (the map never lags behind
  the registered scans);
* a scan no longer registered (failed, its registrations removed) is taken out;
* a scan whose adjusted pose moved, since its points were placed, by more than ``move_fraction`` of the
  map voxel at any of its points (bound ``|dt| + angle x its largest range``) is taken out and placed again;
  a smaller move leaves its points where they are (at most that far from where a rebuild would put them:
  0.1 x 0.1 m = 10 mm by default, a tenth of the map's own resolution).

With every contribution placed at its current pose the map equals a rebuild from scratch (same voxels,
same counts; centroids to rounding): :meth:`MergedMap.rebuilt` gives that rebuild, for tests.

Per scan the pose it was placed at is kept, and its contribution (``keep_contributions``, the default),
or not: that is a second copy of every scan's points in memory, O(scans); without it, taking a scan out
recomputes its contribution from its points at that pose, which gives the same keys, sums and counts bit
for bit (the same arithmetic on the same numbers) - as long as a scan's points are not replaced once it
is placed (true offline, where each scan's reduced points are written once to the per-scan file cache;
the block_adjuster node, which may receive a scan's cloud again, keeps the contributions).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import NON_NEGATIVE, POSITIVE
from .scan import PLACED
from .transforms import apply
from .voxels import pack_keys, voxel_indices

__all__ = ["MapConfig", "MergedMap"]


@dataclass
class MapConfig:
    """The map's top-level parameters: ``map_voxel_size`` (m; None: twice the reduction voxel, see
    :meth:`at_voxel`) and ``map_move_fraction`` (a scan is placed again when it moved by more than this
    fraction of the map voxel)."""

    map_voxel_size: float | None = field(default=None, metadata=POSITIVE)
    map_move_fraction: float = field(default=0.1, metadata=NON_NEGATIVE)

    def at_voxel(self, voxel_size: float) -> MapConfig:
        """The map voxel left None filled in from the reduction voxel."""
        return MapConfig(
            self.map_voxel_size if self.map_voxel_size is not None else 2 * voxel_size, self.map_move_fraction
        )


def _contribution(T: np.ndarray, centroids: np.ndarray, voxel_size: float):
    """Keys (sorted, unique), coordinate sums (project frame) and counts of one scan's points."""
    q = apply(np.asarray(T, float), np.asarray(centroids, float))
    keys, inv = np.unique(pack_keys(voxel_indices(q, voxel_size)), return_inverse=True)
    inv = inv.ravel()
    sums = np.stack([np.bincount(inv, q[:, k], len(keys)) for k in range(3)], axis=1)
    return keys, sums, np.bincount(inv, minlength=len(keys)).astype(np.int64)


def _moved(T_old: np.ndarray, T_new: np.ndarray, r_max: float) -> float:
    """Upper bound on how far any point within ``r_max`` of the scanner moves from T_old to T_new."""
    dR = np.asarray(T_new)[:3, :3] @ np.asarray(T_old)[:3, :3].T
    ang = float(np.arccos(np.clip(0.5 * (np.trace(dR) - 1.0), -1.0, 1.0)))
    return float(np.linalg.norm(np.asarray(T_new)[:3, 3] - np.asarray(T_old)[:3, 3])) + ang * r_max


class MergedMap:
    """Incremental merged map; :meth:`update` after every adjustment, then :attr:`centroids` / :attr:`counts`."""

    def __init__(self, voxel_size: float, move_fraction: float = 0.1, keep_contributions: bool = True):
        self.voxel_size = float(voxel_size)
        self.tol_m = float(move_fraction) * self.voxel_size
        self.keep_contributions = bool(keep_contributions)
        self.keys = np.empty(0, np.int64)
        self.sums = np.empty((0, 3))
        self.n = np.empty(0, np.int64)
        self._placed: dict[int, tuple] = {}  # scan -> (T placed at, r_max, its contribution or None)
        self.last_update = {"added": 0, "removed": 0, "replaced": 0}

    @staticmethod
    def registered(state, centroids: dict) -> dict[int, np.ndarray]:
        """The scans the map shows: registered or flagged, with a pose and reduced points."""
        return {
            s.index: s.T
            for s in state.scans
            if s.T is not None
            and s.status in PLACED
            and s.index in centroids
            and getattr(s, "placed_by", "") != "prior"  # a pose from a prior only would blur the map
        }

    def update(self, state, centroids: dict) -> None:
        want = self.registered(state, centroids)
        gone = [i for i in self._placed if i not in want]
        moved = [
            i
            for i, T in want.items()
            if i in self._placed and _moved(self._placed[i][0], T, self._placed[i][1]) > self.tol_m
        ]
        new = [i for i in want if i not in self._placed]
        # one merge per update, not one per scan: a merge touches the whole map's arrays (a copy,
        # O(map)), the contributions only O(their points x log map)
        for i in sorted(gone + moved):
            self._take_out(i, centroids[i])
        parts = [self._place(i, want[i], centroids[i]) for i in sorted(moved + new)]
        self._merge([p for p in parts if len(p[0])])
        if len(self.n) and not (self.n > 0).all():
            keep = self.n > 0
            self.keys, self.sums, self.n = self.keys[keep], self.sums[keep], self.n[keep]
        self.last_update = {"added": len(new), "removed": len(gone), "replaced": len(moved)}

    def _take_out(self, i: int, pts: np.ndarray) -> None:
        """Scan ``i``'s contribution (its points ``pts`` at the pose it was placed at) out of the map."""
        T, _, kept = self._placed.pop(i)
        if kept is not None:
            k, s, c = kept
        elif len(pts) == 0:
            return
        else:
            k, s, c = _contribution(T, np.asarray(pts, float), self.voxel_size)
        if len(k) == 0:
            return
        j = np.searchsorted(self.keys, k)
        self.sums[j] -= s
        self.n[j] -= c
        self.sums[j[self.n[j] == 0]] = 0.0  # an emptied voxel keeps no rounding residue

    def _place(self, i: int, T: np.ndarray, pts: np.ndarray) -> tuple:
        """Scan ``i``'s contribution at ``T`` (the pose remembered, for taking it out again)."""
        pts = np.asarray(pts, float)
        if len(pts) == 0:
            k, s, c, r_max = np.empty(0, np.int64), np.empty((0, 3)), np.empty(0, np.int64), 0.0
        else:
            k, s, c = _contribution(T, pts, self.voxel_size)
            r_max = float(np.sqrt(np.max(np.einsum("ij,ij->i", pts, pts))))
        self._placed[i] = (np.asarray(T, float).copy(), r_max, (k, s, c) if self.keep_contributions else None)
        return k, s, c

    def _merge(self, parts: list) -> None:
        """Add contributions (keys sorted and unique within each) to the sorted map arrays."""
        if not parts:
            return
        if len(parts) == 1:
            k, s, c = parts[0]
        else:
            k, inv = np.unique(np.concatenate([p[0] for p in parts]), return_inverse=True)
            inv = inv.ravel()
            S = np.concatenate([p[1] for p in parts])
            s = np.stack([np.bincount(inv, S[:, d], len(k)) for d in range(3)], axis=1)
            c = np.bincount(inv, np.concatenate([p[2] for p in parts]), len(k)).astype(np.int64)
        j = np.searchsorted(self.keys, k)
        hit = j < len(self.keys)
        hit[hit] = self.keys[j[hit]] == k[hit]
        self.sums[j[hit]] += s[hit]
        self.n[j[hit]] += c[hit]
        miss = ~hit
        if miss.any():
            pos = j[miss]
            self.keys = np.insert(self.keys, pos, k[miss])
            self.sums = np.insert(self.sums, pos, s[miss], axis=0)
            self.n = np.insert(self.n, pos, c[miss])

    @property
    def centroids(self) -> np.ndarray:
        return self.sums / self.n[:, None] if len(self.n) else np.zeros((0, 3))

    @property
    def counts(self) -> np.ndarray:
        return self.n

    @property
    def scans(self) -> list[int]:
        return sorted(self._placed)

    def placed_pose(self, i: int) -> np.ndarray:
        return self._placed[i][0]

    @classmethod
    def rebuilt(cls, state, centroids: dict, voxel_size: float) -> MergedMap:
        """The map built from scratch at the current poses (what :meth:`update` approximates)."""
        m = cls(voxel_size, move_fraction=0.0)
        m.update(state, centroids)
        return m
