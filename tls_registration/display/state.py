"""The field display's model of the network, built only from what the graph publishes on ``/tls/*``.

Plain Python and numpy (no rclpy): the node feeds decoded messages in, the web server reads compact
JSON snapshots out. Inputs:

- ``/tls/network/status`` records (``io.messages.read_diagnostics``): the block adjuster publishes
  after each adjustment the records that changed, and every few adjustments a full snapshot (every scan,
  every registration, the global test; its opening 'network snapshot' record says which); the other
  stages publish single events (ingest failures, priors, ICP pair records with weak directions);
- ``/tls/scan_poses``: adjusted pose + stationing covariance of each registered scan (when it moved);
- ``/tls/prealignment``: the prior of each scan (position of a pending scan, "prior far from result");
- ``/tls/map``: the merged map, reduced here to a plan view of at most ``max_map_points`` cells;
- ``/tls/network/markers``: only used to place scans before the first status snapshot arrives (a
  display started late gets the latched markers at once).

Scan ids may be published again by a restarted graph: a known id with another stamp starts a new
session, and a block-adjuster snapshot replaces whatever an earlier snapshot said.
"""

from __future__ import annotations

import math
import re
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.scan import PLACED, scan_index, snapshot_kind

#: partial redundancy classes (mean over the 6 components of a registration)
R_CONTROLLED, R_WEAK = 0.3, 0.1

#: warnings of one level are listed in this order (what needs a decision on site first)
KIND_ORDER = ["failed", "blunder", "global_test", "dead_end", "uncontrolled", "accuracy", "prior_far", "weak_direction"]
_AXIS = re.compile(r"(translation along|rotation about) \(([-\d.]+), ([-\d.]+), ([-\d.]+)\)")
_SIGMA = re.compile(r"sigma ([\d.]+) (mm|m|cm)")


def redundancy_class(r: float | None) -> str:
    if r is None or not math.isfinite(r):
        return "unknown"
    return "controlled" if r >= R_CONTROLLED else ("weak" if r >= R_WEAK else "uncontrolled")


def _scan_order(sid: str) -> int:
    """The index of a scan id for ordering (core/scan.py ``scan_index``); -1 for a name that is none: the
    display shows whatever it is sent."""
    try:
        return scan_index(sid)
    except ValueError:
        return -1


def _float(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _int(v) -> int:
    try:
        return int(str(v).strip())
    except (TypeError, ValueError):
        x = _float(v)
        return int(x) if x is not None else 0


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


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


@dataclass
class ScanView:
    id: str
    index: int
    stamp_ns: int = 0
    status: str = "pending"
    reason: str = ""
    stage: str = ""
    values: dict = field(default_factory=dict)
    from_snapshot: bool = False  # last said by a block-adjuster snapshot


@dataclass
class RegView:
    name: str
    a: str
    b: str
    status: str = "pending"
    reason: str = ""
    values: dict = field(default_factory=dict)
    icp: dict = field(default_factory=dict)  # the ICP stage's record values (weak directions)
    from_snapshot: bool = False

    @property
    def redundancy(self) -> float | None:
        return _float(self.values.get("partial_redundancy_mean"))


def _reg_ends(name: str) -> tuple[str, str] | None:
    try:
        a, b = name.split(" ", 1)[1].split("->")
        return a.strip(), b.strip()
    except (IndexError, ValueError):
        return None


class DisplayState:
    """Thread-safe: the node's callbacks write, the web server's threads read snapshots."""

    def __init__(
        self, max_map_points: int = 50_000, prior_far_m: float = 0.5, prior_far_deg: float = 5.0, spacing_m: float = 6.5
    ):
        self.max_map_points = int(max_map_points)
        self.prior_far_m, self.prior_far_deg = float(prior_far_m), float(prior_far_deg)
        self.default_spacing = float(spacing_m)
        self.lock = threading.RLock()
        self.changed = threading.Condition(self.lock)
        self.revision = 0
        self.map_revision = 0
        self.sessions = 0
        self._reset()
        self._cache: tuple[int, dict] | None = None

    # ------------------------------------------------------------ bookkeeping
    def _reset(self):
        self.scans: dict[str, ScanView] = {}
        self.regs: dict[str, RegView] = {}
        self.poses: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
        self.priors: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
        self.marker_pos: dict[str, tuple[float, float, str]] = {}
        self.global_test: dict = {}
        self.adjustments = 0
        self.last_adjustment_time: float | None = None
        self._map = decimate_plan(np.zeros((0, 3)))  # the old acquisition's map is not this one's
        self.map_revision += 1
        self.sessions += 1

    def _bump(self):
        self.revision += 1
        self.changed.notify_all()

    def _check_session(self, sid: str, stamp_ns: int):
        """A known scan id with another (non-zero) stamp: the graph was restarted on a new acquisition."""
        if not stamp_ns:
            return
        s = self.scans.get(sid)
        known = s.stamp_ns if s else (self.priors.get(sid, (0,))[0] or self.poses.get(sid, (0,))[0])
        if known and known != stamp_ns:
            self._reset()

    def _scan(self, sid: str) -> ScanView:
        s = self.scans.get(sid)
        if s is None:
            s = self.scans[sid] = ScanView(sid, _scan_order(sid))
        return s

    # ------------------------------------------------------------ inputs
    def on_status(self, records: list[dict]):
        """One /tls/network/status message (``io.messages.read_diagnostics``)."""
        with self.lock:
            snap = [r for r in records if r.get("hardware_id") == "block_adjuster"]
            events = [r for r in records if r.get("hardware_id") != "block_adjuster"]
            for r in snap + events:
                name = str(r.get("name", ""))
                if name.startswith("scan_"):
                    self._check_session(name, _int(r.get("values", {}).get("stamp_ns")))
            if snap:
                # a delta (the changes since the adjuster's last update) says nothing of what it omits
                self._apply_snapshot(snap, full=snapshot_kind(snap) == "full")
            for r in events:
                self._apply_event(r)
            self._bump()

    def _apply_event(self, r: dict):
        name, v = str(r.get("name", "")), dict(r.get("values", {}))
        if name.startswith("registration "):
            ends = _reg_ends(name)
            if ends is None:
                return
            g = self.regs.get(name)
            if g is None:
                g = self.regs[name] = RegView(name, *ends)
            g.icp = v
            if not g.from_snapshot:
                g.status = v.get("icp_status", v.get("status", "pending"))
                g.reason = v.get("reason", "")
        elif name.startswith("scan_"):
            s = self._scan(name)
            stamp = _int(v.get("stamp_ns"))
            s.stamp_ns = stamp or s.stamp_ns
            status = v.get("status", "pending")
            # a stage event never overrides the adjuster's verdict on a registered scan, but a failure is news
            if not s.from_snapshot or status == "failed" or s.status == "pending":
                s.status, s.reason, s.stage = status, v.get("reason", r.get("message", "")), r.get("hardware_id", "")
                s.values = v

    def _apply_snapshot(self, snap: list[dict], full: bool = True):
        seen_scans, seen_regs = set(), set()
        for r in snap:
            name, v = str(r.get("name", "")), dict(r.get("values", {}))
            if name.startswith("registration "):
                ends = (v.get("a"), v.get("b")) if v.get("a") and v.get("b") else _reg_ends(name)
                if not ends:
                    continue
                g = self.regs.get(name)
                if g is None:
                    g = self.regs[name] = RegView(name, *ends)
                g.status, g.reason, g.values, g.from_snapshot = (
                    v.get("status", "accepted"),
                    v.get("reason", ""),
                    v,
                    True,
                )
                seen_regs.add(name)
            elif name.startswith("scan_"):
                s = self._scan(name)
                s.stamp_ns = _int(v.get("stamp_ns")) or s.stamp_ns
                s.status, s.reason, s.stage, s.values = (
                    v.get("status", "pending"),
                    v.get("reason", ""),
                    "block_adjuster",
                    v,
                )
                s.from_snapshot = True
                seen_scans.add(name)
            elif name == "network global test":
                self.global_test = {"passed": v.get("status") == "registered", "text": v.get("reason", "")}
        # what an earlier full snapshot said and this one does not (a restarted adjuster) is gone; scans
        # and registrations only stages have reported so far stay until the adjuster includes them
        if full:
            for k in [k for k, s in self.scans.items() if s.from_snapshot and k not in seen_scans]:
                del self.scans[k]
            for k in [k for k, g in self.regs.items() if g.from_snapshot and k not in seen_regs]:
                del self.regs[k]
        self.adjustments += 1
        self.last_adjustment_time = time.time()

    def on_scan_pose(self, stamp_ns: int, child: str, T: np.ndarray, C: np.ndarray):
        self._pose_into("poses", stamp_ns, child, T, C)

    def on_prior(self, stamp_ns: int, child: str, T: np.ndarray, C: np.ndarray):
        self._pose_into("priors", stamp_ns, child, T, C)

    def _pose_into(self, table: str, stamp_ns: int, child: str, T: np.ndarray, C: np.ndarray):
        with self.lock:
            self._check_session(child, int(stamp_ns))  # may reset: look the table up after it
            getattr(self, table)[child] = (int(stamp_ns), np.asarray(T, float), np.asarray(C, float))
            s = self._scan(child)
            s.stamp_ns = s.stamp_ns or int(stamp_ns)
            self._bump()

    def on_markers(self, positions: dict[str, tuple[float, float, str]], deleted=(), reset: bool = True):
        """Scan positions from /tls/network/markers: id -> (x, y, 'flagged'|'failed'|'registered').
        ``reset``: the message replaces every marker (a full MarkerArray, opened by DELETEALL); else
        the positions are added or modified and the ``deleted`` ids removed."""
        with self.lock:
            if reset:
                self.marker_pos = {}
            for sid in deleted:
                self.marker_pos.pop(sid, None)
            self.marker_pos.update(positions)
            for sid, (_, _, st) in positions.items():
                s = self._scan(sid)
                if not s.from_snapshot and s.status == "pending":
                    s.status = st
            self._bump()

    def on_map(self, xyz: np.ndarray):
        plan = decimate_plan(xyz, self.max_map_points)
        with self.lock:
            self._map = plan
            self.map_revision += 1
            self._bump()

    # ------------------------------------------------------------ outputs
    def map_json(self) -> dict:
        with self.lock:
            return dict(self._map, rev=self.map_revision)

    def wait(self, revision: int, timeout: float) -> int:
        """Block until the revision differs from ``revision`` (or timeout); returns the current one."""
        with self.changed:
            if self.revision == revision:
                self.changed.wait(timeout)
            return self.revision

    def snapshot(self) -> dict:
        with self.lock:
            if self._cache and self._cache[0] == self.revision:
                return self._cache[1]
            snap = self._build()
            self._cache = (self.revision, snap)
            return snap

    def _position(self, s: ScanView):
        """(x, y, source) of a scan on the plan: adjusted pose, else marker, else prior."""
        p = self.poses.get(s.id)
        if p is not None and s.status in PLACED and (not s.stamp_ns or p[0] == s.stamp_ns):
            return float(p[1][0, 3]), float(p[1][1, 3]), "adjusted"
        if s.id in self.marker_pos and not s.from_snapshot:
            x, y, _ = self.marker_pos[s.id]
            return float(x), float(y), "adjusted"
        q = self.priors.get(s.id)
        if q is not None and np.all(np.isfinite(q[1][:2, 3])):
            return float(q[1][0, 3]), float(q[1][1, 3]), "prior"
        return None

    def _build(self) -> dict:
        scans = sorted(self.scans.values(), key=lambda s: (s.index, s.id))
        pos = {}
        out_scans = []
        for s in scans:
            p = self._position(s)
            if p is not None:
                pos[s.id] = p
            e = None
            mm = _float(s.values.get("stationing_sigma_position_mm"))
            pose = self.poses.get(s.id)
            if pose is not None and p is not None and p[2] == "adjusted":
                e = ellipse(pose[2][:2, :2])
            out_scans.append(
                {
                    "id": s.id,
                    "n": s.index,
                    "st": s.status,
                    "r": s.reason[:400],
                    "x": None if p is None else round(p[0], 3),
                    "y": None if p is None else round(p[1], 3),
                    "src": None if p is None else p[2],
                    "mm": mm,
                    "e": None if e is None else [round(e[0], 5), round(e[1], 5), round(e[2], 3)],
                }
            )
        # the network as the adjuster has it (ICP pairs of a scan not yet adjusted are drawn, not counted)
        active = [g for g in self.regs.values() if g.status in ("accepted", "flagged") and g.from_snapshot]
        nbrs: dict[str, set[str]] = {}
        for g in active:
            nbrs.setdefault(g.a, set()).add(g.b)
            nbrs.setdefault(g.b, set()).add(g.a)
        lengths = [math.dist(pos[g.a][:2], pos[g.b][:2]) for g in active if g.a in pos and g.b in pos]
        spacing = float(np.clip(np.median(lengths), 2.0, 15.0)) if lengths else self.default_spacing
        out_regs, arrows = [], []
        for g in sorted(self.regs.values(), key=lambda g: (_scan_order(g.b), _scan_order(g.a))):
            if g.status == "rejected" or g.a not in pos or g.b not in pos:
                continue
            r = g.redundancy
            cls = "removed" if g.status == "removed" else redundancy_class(r)
            out_regs.append(
                {
                    "a": g.a,
                    "b": g.b,
                    "st": g.status,
                    "c": cls,
                    "rd": None if r is None else round(r, 3),
                    "r": "" if g.status == "accepted" else g.reason[:400],
                }
            )
            if g.status == "flagged":
                arrows += self._weak_arrows(g, pos)
        warnings, guides = self._warnings(scans, pos, nbrs, spacing)
        counts = {k: sum(1 for s in scans if s.status == k) for k in ("registered", "pending", "failed", "flagged")}
        return {
            "rev": self.revision,
            "map_rev": self.map_revision,
            "session": self.sessions,
            "adjustments": self.adjustments,
            "time": time.time(),
            "last_adjustment": self.last_adjustment_time,
            "scans": out_scans,
            "regs": out_regs,
            "arrows": arrows,
            "warnings": warnings,
            "guides": guides,
            "global": self.global_test,
            "counts": counts,
            "spacing_m": round(spacing, 2),
        }

    def _weak_arrows(self, g: RegView, pos) -> list[dict]:
        """Weak translation directions of a flagged registration, as plan arrows at the edge's middle.
        The ICP axis is in scan A's frame; it is rotated into the project frame with A's adjusted pose."""
        out = []
        pa = self.poses.get(g.a)
        R = pa[1][:3, :3] if pa is not None else np.eye(3)
        for k in sorted(x for x in g.icp if x.startswith("weak_direction_")):
            text = str(g.icp[k])
            m = _AXIS.search(text)
            if not m or m.group(1) != "translation along":
                continue
            ax = R @ np.array([float(m.group(2)), float(m.group(3)), float(m.group(4))])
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

    def _warnings(self, scans, pos, nbrs, spacing):
        W, G = [], []
        lo, hi = max(2, round(0.75 * spacing)), max(3, round(1.2 * spacing))
        reach = f"~{lo}-{hi} m"
        by_id = {s.id: s for s in scans}
        placed = [s.id for s in scans if s.id in pos and s.status in PLACED and pos[s.id][2] == "adjusted"]

        def warn(kind, level, subject, text, guidance="", at=None):
            W.append(
                {
                    "k": kind,
                    "lvl": level,
                    "s": subject,
                    "t": text,
                    "g": guidance,
                    "at": None if at is None else [round(at[0], 3), round(at[1], 3)],
                }
            )

        for s in scans:
            reason = s.reason or ""
            if s.status == "failed":
                near = self._nearest(s.id, pos, placed)
                if "not registered" in reason and near:
                    gd = (
                        f"move the setup closer to {near} so the scans overlap more (within {reach}), or add a "
                        f"setup between them"
                    )
                else:
                    gd = "scan this setup again" + (f" (it should overlap {near})" if near else "")
                warn(
                    "failed",
                    2,
                    [s.id],
                    f"{s.id} failed: {reason or 'no reason given'}",
                    gd,
                    pos[s.id][:2] if s.id in pos else None,
                )
            if s.status == "flagged" and "dead end" in reason:
                g = self._dead_end_guidance(s.id, pos, nbrs, placed, spacing, reach)
                nb = sorted(nbrs.get(s.id, ()))
                via = f" (only {nb[0]} connects it)" if len(nb) == 1 else ""
                warn(
                    "dead_end",
                    1,
                    [s.id],
                    f"{s.id} is a dead end: a single registration holds it{via}, so "
                    "nothing checks its pose. Add a connecting scan or a control point.",
                    g["t"] if g else "",
                    pos[s.id][:2] if s.id in pos else None,
                )
                if g:
                    G.append(g)
            if s.status == "flagged" and "stationing accuracy" in reason and "worse than" in reason:
                m = re.search(r"stationing accuracy ([\d.]+) mm worse than the required ([\d.]+) mm", reason)
                txt = (
                    f"{s.id}: stationing accuracy {m.group(1)} mm is worse than the required {m.group(2)} mm"
                    if m
                    else f"{s.id}: stationing accuracy worse than required"
                )
                warn(
                    "accuracy",
                    1,
                    [s.id],
                    txt,
                    f"add a setup that overlaps {s.id} and a well-determined neighbour",
                    pos[s.id][:2] if s.id in pos else None,
                )
            pf = self._prior_far(s)
            if pf:
                warn(
                    "prior_far",
                    1,
                    [s.id],
                    pf,
                    "check the compass away from steel, or enter the prior by hand if it keeps failing",
                    pos[s.id][:2] if s.id in pos else None,
                )
        for g in sorted(self.regs.values(), key=lambda g: (_scan_order(g.b), _scan_order(g.a))):
            label = f"registration {g.a} \u2192 {g.b}"
            mid = None
            if g.a in pos and g.b in pos:
                mid = (0.5 * (pos[g.a][0] + pos[g.b][0]), 0.5 * (pos[g.a][1] + pos[g.b][1]))
            if g.status == "removed":
                warn(
                    "blunder",
                    2,
                    [g.a, g.b],
                    f"{label} was removed as a blunder by the adjustment "
                    f"({g.reason.replace('removed as a blunder by data snooping: ', '')[:200]})",
                    f"check {g.a} and {g.b} (a person or an object moved?); rescan one of them if in doubt",
                    mid,
                )
                continue
            if g.status not in ("accepted", "flagged"):
                continue
            r = g.redundancy
            if r is not None and r < R_WEAK:
                warn(
                    "uncontrolled",
                    1,
                    [g.a, g.b],
                    f"{label} is uncontrolled: partial redundancy {r:.2f} < {R_WEAK}, no other measurement checks it",
                    f"add a setup that overlaps both {g.a} and {g.b}",
                    mid,
                )
            for k in sorted(x for x in g.icp if x.startswith("weak_direction_")):
                text = str(g.icp[k])
                m = _AXIS.search(text)
                if m and m.group(1) == "translation along":
                    pa = self.poses.get(g.a)
                    R = pa[1][:3, :3] if pa is not None else np.eye(3)
                    ax = R @ np.array([float(m.group(2)), float(m.group(3)), float(m.group(4))])
                    sm = _SIGMA.search(text)
                    sig = f" (sigma {sm.group(1)} {sm.group(2)})" if sm else ""
                    where = (
                        "vertically" if abs(ax[2]) > 0.8 else f"along the {plan_axis(ax[0], ax[1])} axis of the plan"
                    )
                    warn(
                        "weak_direction",
                        1,
                        [g.a, g.b],
                        f"{label} is weak {where}{sig}: the scans see too little structure across it (a corridor?)",
                        "add a setup that sees a cross wall, a door or a corner, or a target, from both",
                        mid,
                    )
                else:
                    warn(
                        "weak_direction",
                        1,
                        [g.a, g.b],
                        f"{label}: {text[:200]}",
                        "add a setup with more structure in common with both",
                        mid,
                    )
        gt = self.global_test
        if gt and gt.get("passed") is False:
            warn(
                "global_test",
                2,
                [],
                "the global test of the network failed: " + str(gt.get("text", ""))[:300],
                "look at the removed and flagged registrations first",
            )
        order = {k: i for i, k in enumerate(KIND_ORDER)}
        W.sort(key=lambda w: (-w["lvl"], order.get(w["k"], 99), -max([_scan_order(x) for x in w["s"]] or [-1])))
        del by_id
        return W, G

    def _nearest(self, sid, pos, candidates, exclude=()):
        if sid not in pos:
            return candidates[-1] if candidates else None
        best, bd = None, math.inf
        for c in candidates:
            if c == sid or c in exclude or c not in pos:
                continue
            d = math.dist(pos[sid][:2], pos[c][:2])
            if d < bd:
                best, bd = c, d
        return best

    def _dead_end_guidance(self, sid, pos, nbrs, placed, spacing, reach):
        """Where to put the next setup near a dead-end scan: towards the nearest registered scan it is not
        connected to (closes a loop), or, if none is within reach, where it also sees its one neighbour."""
        if sid not in pos:
            return None
        nb = nbrs.get(sid, set())
        x = self._nearest(sid, pos, placed, exclude=nb)
        target, why = None, ""
        if x is not None and math.dist(pos[sid][:2], pos[x][:2]) <= 3.0 * spacing:
            target, why = x, f"so it overlaps both {sid} and {x} and closes a loop"
        else:
            n = self._nearest(sid, pos, sorted(nb))
            if n is not None:
                target, why = n, f"where it also sees {n}, so it registers to both and closes a loop"
        px, py = pos[sid][:2]
        if target is None:
            return {
                "scan": sid,
                "x": px,
                "y": py,
                "tx": px,
                "ty": py,
                "t": f"place the next setup within {reach} of {sid} so that it overlaps it",
            }
        tx, ty = pos[target][:2]
        d = math.hypot(tx - px, ty - py)
        if d < 1e-6:
            return None
        step = float(np.clip(0.5 * d, 0.5 * spacing, spacing))
        step = min(step, d) if target in nb else step
        gx, gy = px + (tx - px) / d * step, py + (ty - py) / d * step
        return {
            "scan": sid,
            "x": round(px, 3),
            "y": round(py, 3),
            "tx": round(gx, 3),
            "ty": round(gy, 3),
            "t": f"place the next setup within {reach} of {sid}, towards {target} ({plan_direction(tx - px, ty - py)} "
            f"on the plan, {target} is {d:.1f} m away), {why}",
        }

    def _prior_far(self, s: ScanView) -> str:
        p, q = self.poses.get(s.id), self.priors.get(s.id)
        if p is None or q is None or s.status not in PLACED:
            return ""
        if s.stamp_ns and (p[0] != s.stamp_ns or q[0] != s.stamp_ns):
            return ""
        T, Tp, Cp = p[1], q[1], q[2]
        d = float(np.hypot(*(Tp[:2, 3] - T[:2, 3])))
        dyaw = math.degrees(abs(_wrap(_yaw(Tp) - _yaw(T))))
        sig_h = math.sqrt(max(0.0, 0.5 * (Cp[0, 0] + Cp[1, 1]))) if np.all(np.isfinite(Cp)) else math.inf
        sig_yaw = math.degrees(math.sqrt(max(0.0, Cp[5, 5]))) if np.isfinite(Cp[5, 5]) else math.inf
        far_yaw = dyaw > max(self.prior_far_deg, 3 * sig_yaw)
        far_pos = d > max(self.prior_far_m, 3 * sig_h)
        if far_yaw:
            return (
                f"{s.id}: the prior heading was {dyaw:.0f}\u00b0 off the adjusted result "
                f"(prior 1-sigma {sig_yaw:.1f}\u00b0): compass disturbed?"
            )
        if far_pos:
            return (
                f"{s.id}: the prior position was {d:.2f} m from the adjusted result "
                f"(prior 1-sigma {sig_h:.2f} m): sensors disturbed or the scanner was carried unusually?"
            )
        return ""
