"""Vectorised numpy ray caster over scene primitives (all rays from one origin, world frame, metres).

Speed comes from culling, not from brute force:

* rays are binned by world azimuth/elevation (1 deg bins) once per chunk;
* each primitive gets a conservative azimuth/elevation window as seen from the origin (its oriented
  bounding prism: convex footprint hull x [zmin, zmax]); only rays in those bins are tested;
* primitives are visited front to back (by their minimum distance); a ray whose best hit is already
  nearer than a primitive's minimum distance is not tested against it (occlusion culling);
* the exact tests are the slab method for (rotated) boxes, quadratics for vertical cylinders and
  spheres, and a plane test for discs, squares and the ground.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .scenes import Primitive

__all__ = ["RayHits", "RayCaster"]

_BIN_DEG = 1.0
_NA = int(round(360 / _BIN_DEG))
_NE = int(round(180 / _BIN_DEG))
_EPS = 1e-6


@dataclass
class RayHits:
    """Nearest hit per ray: ``range`` (m, inf where nothing within max range), ``prim`` (index into the
    caster's primitive list, -1 = no hit), ``normal`` ((N, 3) world frame, unit, facing the origin;
    zeros where no hit)."""

    range: np.ndarray
    prim: np.ndarray
    normal: np.ndarray


def _hull2d(pts: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of 2D points, monotone chain."""
    p = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in pts})
    if len(p) <= 2:
        return np.array(p)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for q in p:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    for q in reversed(p):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.array(lower[:-1] + upper[:-1])


class _Compiled:
    """Per-primitive precomputed data: bounding prism (footprint hull, z range) and test parameters."""

    def __init__(self, prim: Primitive) -> None:
        self.kind = prim.kind
        self.c = np.asarray(prim.center, float)
        self.r = prim.radius
        self.n = np.asarray(prim.normal, float)
        if prim.kind == "box":
            self.R = prim.rotation()
            self.h = np.asarray(prim.size, float) / 2
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * self.h
            world = corners @ self.R.T + self.c
            self.axis_aligned = bool(np.allclose(self.R, np.eye(3)))
        elif prim.kind == "cylinder":
            r, c = self.r, self.c
            world = np.array(
                [
                    [c[0] + sx * r, c[1] + sy * r, c[2] + sz * prim.height]
                    for sx in (-1, 1)
                    for sy in (-1, 1)
                    for sz in (0, 1)
                ]
            )
            self.z0, self.z1 = c[2], c[2] + prim.height
        elif prim.kind == "sphere" or prim.kind in ("disc", "square"):
            r, c = self.r * (1.5 if prim.kind == "square" else 1.0), self.c
            world = np.array(
                [[c[0] + sx * r, c[1] + sy * r, c[2] + sz * r] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
            )
            if prim.kind == "square":
                ref = np.array([0.0, 0.0, 1.0]) if abs(self.n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
                self.u = np.cross(ref, self.n)
                self.u /= np.linalg.norm(self.u)
                self.v = np.cross(self.n, self.u)
        else:  # plane
            world = None
        if world is not None:
            self.hull = _hull2d(world[:, :2])
            self.zmin, self.zmax = float(world[:, 2].min()), float(world[:, 2].max())
            self.corners = world

    # ---- culling window
    def window(self, o: np.ndarray) -> tuple[float, float, float, float, float] | None:
        """(az_lo, az_hi, el_lo, el_hi, dmin) in radians / metres as seen from ``o``; az_lo > az_hi
        is not used (the window may exceed pi and is wrapped by the caller). None = whole sphere below."""
        if self.kind == "plane":
            if o[2] <= self.c[2]:
                return None
            return (-math.pi, math.pi, -math.pi / 2, 0.0, o[2] - self.c[2])
        q = self.hull - o[:2]
        inside, hmin = _inside_and_dist(q)
        hmax = float(np.sqrt((q**2).sum(1)).max())
        if inside:
            az_lo, az_hi = -math.pi, math.pi
        else:
            ang = np.arctan2(q[:, 1], q[:, 0])
            ref = ang[0]
            rel = (ang - ref + math.pi) % (2 * math.pi) - math.pi
            az_lo, az_hi = ref + float(rel.min()), ref + float(rel.max())
        dz_hi, dz_lo = self.zmax - o[2], self.zmin - o[2]
        el_hi = math.atan2(dz_hi, hmin if dz_hi > 0 else hmax)
        el_lo = math.atan2(dz_lo, hmin if dz_lo < 0 else hmax)
        dmin = math.hypot(hmin, max(dz_lo, -dz_hi, 0.0))
        return az_lo, az_hi, el_lo, el_hi, dmin

    # ---- exact intersection; D: (M, 3) unit directions; returns t (M,), inf = miss
    def intersect(self, o: np.ndarray, D: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return getattr(self, "_" + self.kind)(o, D)

    def _box(self, o, D):
        ol = self.R.T @ (o - self.c)
        Dl = D if self.axis_aligned else D @ self.R
        tmin = np.full(D.shape[0], -np.inf)
        tmax = np.full(D.shape[0], np.inf)
        for k in range(3):
            inv = 1.0 / Dl[:, k]
            t1 = (-self.h[k] - ol[k]) * inv
            t2 = (self.h[k] - ol[k]) * inv
            np.fmax(tmin, np.fmin(t1, t2), out=tmin)
            np.fmin(tmax, np.fmax(t1, t2), out=tmax)
        return np.where((tmax >= tmin) & (tmin > _EPS), tmin, np.inf)

    def _cylinder(self, o, D):
        ox, oy = o[0] - self.c[0], o[1] - self.c[1]
        dx, dy, dz = D[:, 0], D[:, 1], D[:, 2]
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy
        cc = ox * ox + oy * oy - self.r * self.r
        disc = b * b - a * cc
        t = (-b - np.sqrt(disc)) / a
        z = o[2] + t * dz
        t = np.where((disc >= 0) & (t > _EPS) & (z >= self.z0) & (z <= self.z1), t, np.inf)
        for zc, ok in ((self.z1, o[2] > self.z1), (self.z0, o[2] < self.z0)):
            if ok:
                tc = (zc - o[2]) / dz
                px, py = ox + tc * dx, oy + tc * dy
                hit = (tc > _EPS) & (px * px + py * py <= self.r * self.r)
                t = np.where(hit & (tc < t), tc, t)
        return t

    def _sphere(self, o, D):
        oc = o - self.c
        b = D @ oc
        disc = b * b - (oc @ oc - self.r * self.r)
        t = -b - np.sqrt(disc)
        return np.where((disc >= 0) & (t > _EPS), t, np.inf)

    def _planar(self, o, D):
        denom = D @ self.n
        t = ((self.c - o) @ self.n) / denom
        p = o - self.c + t[:, None] * D
        return t, p

    def _disc(self, o, D):
        t, p = self._planar(o, D)
        return np.where((t > _EPS) & ((p * p).sum(1) <= self.r * self.r), t, np.inf)

    def _square(self, o, D):
        t, p = self._planar(o, D)
        ok = (t > _EPS) & (np.abs(p @ self.u) <= self.r) & (np.abs(p @ self.v) <= self.r)
        return np.where(ok, t, np.inf)

    def _plane(self, o, D):
        t = (self.c[2] - o[2]) / D[:, 2]
        ok = t > _EPS
        if self.r > 0:
            px, py = o[0] + t * D[:, 0] - self.c[0], o[1] + t * D[:, 1] - self.c[1]
            ok &= px * px + py * py <= self.r * self.r
        return np.where(ok, t, np.inf)

    # ---- normals at hit points P (M, 3), world frame (not yet oriented)
    def normals(self, P: np.ndarray) -> np.ndarray:
        if self.kind == "box":
            q = np.abs((P - self.c) @ self.R / self.h)
            k = np.where((q[:, 0] >= q[:, 1]) & (q[:, 0] >= q[:, 2]), 0, np.where(q[:, 1] >= q[:, 2], 1, 2))
            n = self.R.T[k]  # local axis k in world = column k of R
            s = np.sign(((P - self.c) * n).sum(1))
            return n * s[:, None]
        if self.kind == "cylinder":
            n = np.zeros_like(P)
            n[:, 0], n[:, 1] = P[:, 0] - self.c[0], P[:, 1] - self.c[1]
            rad = np.hypot(n[:, 0], n[:, 1])
            cap_top = np.abs(P[:, 2] - self.z1) < 1e-7
            cap_bot = np.abs(P[:, 2] - self.z0) < 1e-7
            n /= np.maximum(rad, 1e-12)[:, None]
            side = ~(cap_top | cap_bot) | (np.abs(rad - self.r) < 1e-7)
            n[~side] = 0.0
            n[~side & cap_top, 2] = 1.0
            n[~side & cap_bot, 2] = -1.0
            return n
        if self.kind == "sphere":
            return (P - self.c) / self.r
        if self.kind == "plane":
            return np.tile([0.0, 0.0, 1.0], (len(P), 1))
        return np.tile(self.n, (len(P), 1))

    # ---- distance (m) from points P (M, 3) to the primitive's *surface* (inside a solid: to the
    # nearest face), for labelling only
    def surface_distance(self, P: np.ndarray) -> np.ndarray:
        P = np.asarray(P, float)
        if self.kind == "box":
            q = (P - self.c) @ self.R
            a = np.abs(q) - self.h
            out = np.linalg.norm(np.maximum(a, 0.0), axis=1)
            inside = (a <= 0).all(axis=1)
            return np.where(inside, -a.max(axis=1), out)
        if self.kind == "cylinder":
            dr = np.hypot(P[:, 0] - self.c[0], P[:, 1] - self.c[1]) - self.r
            dz = np.maximum(self.z0 - P[:, 2], P[:, 2] - self.z1)
            out = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
            return np.where((dr <= 0) & (dz <= 0), -np.maximum(dr, dz), out)
        if self.kind == "sphere":
            return np.abs(np.linalg.norm(P - self.c, axis=1) - self.r)
        d = P - self.c
        if self.kind == "disc":
            h = d @ self.n
            rad = np.linalg.norm(d - h[:, None] * self.n, axis=1)
            return np.hypot(h, np.maximum(rad - self.r, 0.0))
        if self.kind == "square":
            h = d @ self.n
            eu = np.maximum(np.abs(d @ self.u) - self.r, 0.0)
            ev = np.maximum(np.abs(d @ self.v) - self.r, 0.0)
            return np.sqrt(h * h + eu * eu + ev * ev)
        h = np.abs(d[:, 2])  # plane
        if self.r > 0:
            return np.hypot(h, np.maximum(np.hypot(d[:, 0], d[:, 1]) - self.r, 0.0))
        return h


def _inside_and_dist(q: np.ndarray) -> tuple[bool, float]:
    """Is the origin inside the convex CCW polygon ``q`` (vertices relative to the origin), and the
    distance from the origin to it (0 if inside)."""
    n = len(q)
    if n < 3:
        return False, float(np.sqrt((q**2).sum(1)).min())
    a, b = q, np.roll(q, -1, axis=0)
    e = b - a
    cross = e[:, 0] * (-a[:, 1]) - e[:, 1] * (-a[:, 0])
    if (cross >= -1e-12).all():
        return True, 0.0
    t = np.clip(-(a * e).sum(1) / np.maximum((e * e).sum(1), 1e-18), 0.0, 1.0)
    d = a + t[:, None] * e
    return False, float(np.sqrt((d**2).sum(1)).min())


class RayCaster:
    """Nearest-hit ray caster over a list of primitives.

    ``cast(origin, dirs)``: one origin (3,), unit directions (N, 3), both world frame.  Rays are
    processed in chunks of ``chunk`` rays to bound memory.
    """

    def __init__(self, primitives: Sequence[Primitive], chunk: int = 262144) -> None:
        self.primitives = list(primitives)
        self._c = [_Compiled(p) for p in self.primitives]
        self.chunk = int(chunk)
        self._pack()

    def _pack(self) -> None:
        """Stack the bounding prisms (hulls padded to 8 vertices) for vectorised culling windows."""
        finite = [i for i, c in enumerate(self._c) if c.kind != "plane"]
        self._fin = np.array(finite, np.int64)
        self._planes = [i for i, c in enumerate(self._c) if c.kind == "plane"]
        H = np.zeros((len(finite), 8, 2))
        for k, i in enumerate(finite):
            h = self._c[i].hull
            H[k, : len(h)] = h
            H[k, len(h) :] = h[-1]
        self._H = H
        self._z = np.array([[self._c[i].zmin, self._c[i].zmax] for i in finite]).reshape(-1, 2)

    def extended(self, primitives: Sequence[Primitive]) -> RayCaster:
        """A caster over these primitives plus ``primitives`` (appended; ids continue), sharing the
        already compiled ones (cheap: use it for per-scan moving objects)."""
        out = RayCaster.__new__(RayCaster)
        out.primitives = self.primitives + list(primitives)
        out._c = self._c + [_Compiled(p) for p in primitives]
        out.chunk = self.chunk
        out._pack()
        return out

    def windows(self, o: np.ndarray) -> list[tuple[float, int, tuple]]:
        """Culling windows ``(dmin, prim, (az_lo, az_hi, el_lo, el_hi, dmin))`` of every primitive
        visible in principle from ``o``, sorted front to back (radians, metres)."""
        out = []
        for i in self._planes:
            w = self._c[i].window(o)
            if w is not None:
                out.append((w[4], i, w))
        if len(self._fin):
            q = self._H - o[:2]  # (P, 8, 2)
            e = np.roll(q, -1, axis=1) - q
            cross = e[..., 0] * (-q[..., 1]) + e[..., 1] * q[..., 0]
            inside = (cross >= -1e-12).all(1)
            t = np.clip(-(q * e).sum(2) / np.maximum((e * e).sum(2), 1e-18), 0.0, 1.0)
            dd = q + t[..., None] * e
            hmin = np.where(inside, 0.0, np.sqrt((dd**2).sum(2)).min(1))
            hmax = np.sqrt((q**2).sum(2)).max(1)
            ang = np.arctan2(q[..., 1], q[..., 0])
            rel = (ang - ang[:, :1] + np.pi) % (2 * np.pi) - np.pi
            az_lo = np.where(inside, -np.pi, ang[:, 0] + rel.min(1))
            az_hi = np.where(inside, np.pi, ang[:, 0] + rel.max(1))
            dz_lo, dz_hi = self._z[:, 0] - o[2], self._z[:, 1] - o[2]
            el_hi = np.arctan2(dz_hi, np.where(dz_hi > 0, hmin, hmax))
            el_lo = np.arctan2(dz_lo, np.where(dz_lo < 0, hmin, hmax))
            dmin = np.hypot(hmin, np.maximum(np.maximum(dz_lo, -dz_hi), 0.0))
            for k in range(len(self._fin)):
                out.append(
                    (
                        float(dmin[k]),
                        int(self._fin[k]),
                        (float(az_lo[k]), float(az_hi[k]), float(el_lo[k]), float(el_hi[k]), float(dmin[k])),
                    )
                )
        out.sort()
        return out

    def surface_distance(self, prim: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Distance (m) from each point ``P[i]`` (world) to the surface of primitive ``prim[i]``
        (inf where ``prim[i]`` is -1: no surface)."""
        prim = np.asarray(prim)
        out = np.full(len(prim), np.inf)
        for j in np.unique(prim[prim >= 0]):
            m = prim == j
            out[m] = self._c[int(j)].surface_distance(P[m])
        return out

    def cast(self, origin: np.ndarray, dirs: np.ndarray, max_range: float = np.inf) -> RayHits:
        o = np.asarray(origin, float)
        D = np.asarray(dirs, float)
        n = D.shape[0]
        best = np.full(n, np.inf)
        pid = np.full(n, -1, np.int32)
        # per-primitive windows, front to back
        wins = [w for w in self.windows(o) if w[0] <= max_range]
        for s in range(0, n, self.chunk):
            self._cast_chunk(o, D[s : s + self.chunk], best[s : s + self.chunk], pid[s : s + self.chunk], wins)
        best[best > max_range] = np.inf
        pid[~np.isfinite(best)] = -1
        normal = np.zeros((n, 3))
        hit = pid >= 0
        if hit.any():
            hidx = np.nonzero(hit)[0]
            order = hidx[np.argsort(pid[hidx], kind="stable")]
            ids = pid[order]
            cuts = np.flatnonzero(np.diff(ids)) + 1
            for grp in np.split(order, cuts):
                cp = self._c[pid[grp[0]]]
                P = o + best[grp, None] * D[grp]
                nn = cp.normals(P)
                flip = (nn * D[grp]).sum(1) > 0
                nn[flip] *= -1
                normal[grp] = nn
        return RayHits(best, pid, normal)

    def _cast_chunk(self, o, D, best, pid, wins) -> None:
        az = np.arctan2(D[:, 1], D[:, 0])
        el = np.arcsin(np.clip(D[:, 2], -1.0, 1.0))
        ab = np.minimum(((az + math.pi) * (180 / math.pi) / _BIN_DEG).astype(np.int64), _NA - 1)
        eb = np.minimum(((el + math.pi / 2) * (180 / math.pi) / _BIN_DEG).astype(np.int64), _NE - 1)
        key = ab * _NE + eb
        order = np.argsort(key, kind="stable")
        start = np.searchsorted(key[order], np.arange(_NA * _NE + 1))
        for dmin, i, (a0, a1, e0, e1, _) in wins:
            idx = _window_rays(order, start, a0, a1, e0, e1)
            if idx.size == 0:
                continue
            idx = idx[best[idx] > dmin]
            if idx.size == 0:
                continue
            t = self._c[i].intersect(o, D[idx])
            better = t < best[idx]
            if better.any():
                sel = idx[better]
                best[sel] = t[better]
                pid[sel] = i


def _window_rays(order: np.ndarray, start: np.ndarray, a0: float, a1: float, e0: float, e1: float) -> np.ndarray:
    """Indices of the rays whose (azimuth, elevation) bin intersects the window."""
    k = 180 / math.pi / _BIN_DEG
    pad = 1e-9
    eb0 = max(int(math.floor((e0 + math.pi / 2) * k - pad)), 0)
    eb1 = min(int(math.floor((e1 + math.pi / 2) * k + pad)), _NE - 1)
    if eb1 < eb0:
        return np.zeros(0, np.int64)
    if a1 - a0 >= 2 * math.pi - 1e-9:
        abins = np.arange(_NA)
    else:
        ab0 = int(math.floor((a0 + math.pi) * k - pad))
        ab1 = int(math.floor((a1 + math.pi) * k + pad))
        abins = np.arange(ab0, ab1 + 1) % _NA
    s = start[abins * _NE + eb0]
    e = start[abins * _NE + eb1 + 1]
    lens = e - s
    tot = int(lens.sum())
    if tot == 0:
        return np.zeros(0, np.int64)
    offs = np.repeat(s - np.concatenate(([0], np.cumsum(lens)[:-1])), lens)
    return order[offs + np.arange(tot)]
