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
import threading
import time

import numpy as np

from ..core.scan import PLACED, snapshot_kind
from .links import bundle_summary, link_row
from .network import RegView, ScanView, as_float, as_int, redundancy_class, reg_ends, scan_order
from .plan import decimate_plan, ellipse, weak_arrows
from .warnings import Situation, crew_warnings

__all__ = ["DisplayState", "decimate_plan", "ellipse", "redundancy_class"]


class DisplayState:
    """Thread-safe: the node's callbacks write, the web server's threads read snapshots."""

    def __init__(
        self,
        max_map_points: int = 50_000,
        prior_far_m: float = 0.5,
        prior_far_deg: float = 5.0,
        spacing_m: float = 6.5,
        limit_mm: float = 10.0,
    ):
        self.max_map_points = int(max_map_points)
        self.prior_far_m, self.prior_far_deg = float(prior_far_m), float(prior_far_deg)
        self.default_spacing = float(spacing_m)
        self.default_limit_mm = float(limit_mm)
        self.lock = threading.RLock()
        self.changed = threading.Condition(self.lock)
        self.revision = 0
        self.map_revision = 0
        self.sessions = 0
        self.run_ended_at: float | None = None  # the graph stopped publishing (the page keeps the state)
        self._reset()
        self._cache: tuple[int, dict] | None = None

    # ------------------------------------------------------------ bookkeeping
    def _reset(self):
        self.scans: dict[str, ScanView] = {}
        self.regs: dict[str, RegView] = {}
        self.poses: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
        self.priors: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
        self.marker_pos: dict[str, tuple[float, float, str]] = {}
        self.link_figs: dict[tuple[str, str], dict] = {}  # (a, b) -> overlap and cloud-to-cloud figures
        self.global_test: dict = {}
        self.limit_mm = self.default_limit_mm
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
            s = self.scans[sid] = ScanView(sid, scan_order(sid))
        return s

    # ------------------------------------------------------------ inputs
    def on_status(self, records: list[dict]):
        """One /tls/network/status message (``io.messages.read_diagnostics``)."""
        with self.lock:
            snap = [r for r in records if r.get("hardware_id") == "block_adjuster"]
            # this display's own requests (an exclusion) come back on the topic: the adjuster answers them
            events = [r for r in records if r.get("hardware_id") not in ("block_adjuster", "field_display")]
            for r in snap + events:
                name = str(r.get("name", ""))
                if name.startswith("scan_"):
                    self._check_session(name, as_int(r.get("values", {}).get("stamp_ns")))
            if snap:
                # a delta (the changes since the adjuster's last update) says nothing of what it omits
                self._apply_snapshot(snap, full=snapshot_kind(snap) == "full")
            for r in events:
                self._apply_event(r)
            self._bump()

    def _apply_event(self, r: dict):
        name, v = str(r.get("name", "")), dict(r.get("values", {}))
        if name.startswith("registration "):
            ends = reg_ends(name)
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
            stamp = as_int(v.get("stamp_ns"))
            s.stamp_ns = stamp or s.stamp_ns
            status = v.get("status", "pending")
            # the ICP stage's "not registered (yet)" of a scan a later one connected: the adjuster's later
            # verdict holds (a late display gets both from the kept history, in no particular order)
            if s.from_snapshot and s.status in PLACED and v.get("role") == "unregistered":
                return
            # a stage event never overrides the adjuster's verdict on a registered scan, but a failure is news
            if not s.from_snapshot or status == "failed" or s.status == "pending":
                s.status, s.reason, s.stage = status, v.get("reason", r.get("message", "")), r.get("hardware_id", "")
                s.values = v

    def _apply_snapshot(self, snap: list[dict], full: bool = True):
        seen_scans, seen_regs = set(), set()
        for r in snap:
            name, v = str(r.get("name", "")), dict(r.get("values", {}))
            if name.startswith("registration "):
                ends = (v.get("a"), v.get("b")) if v.get("a") and v.get("b") else reg_ends(name)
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
                s.stamp_ns = as_int(v.get("stamp_ns")) or s.stamp_ns
                s.status, s.reason, s.stage, s.values = (
                    v.get("status", "pending"),
                    v.get("reason", ""),
                    "block_adjuster",
                    v,
                )
                s.from_snapshot = True
                seen_scans.add(name)
            elif name == "network global test":
                self.global_test = {**v, "passed": v.get("status") == "registered", "text": v.get("reason", "")}
                lim = as_float(v.get("stationing_limit_mm"))
                self.limit_mm = lim if lim is not None and lim > 0 else self.limit_mm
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

    def on_link_figures(self, figs: dict):
        """The cloud-to-cloud figures of links ((a, b) -> display/slices.py ``cloud_to_cloud``)."""
        with self.lock:
            changed = False
            for k, v in figs.items():
                if v is not None and self.link_figs.get(k) != v:
                    self.link_figs[k] = v
                    changed = True
            if changed:
                self._bump()

    def links_to_measure(self) -> list[tuple[str, str]]:
        """The links of the adjusted network whose two scans are placed (for the cloud-to-cloud figures)."""
        with self.lock:
            return [
                (g.a, g.b)
                for g in self.regs.values()
                if g.status in ("accepted", "flagged", "removed") and g.a in self.poses and g.b in self.poses
            ]

    def on_run_ended(self, ended: bool = True):
        """The graph stopped (no publisher of the status left) or started again: the page keeps the final
        state and says the run has ended."""
        with self.lock:
            now = time.time() if ended else None
            if (self.run_ended_at is None) != (now is None):
                self.run_ended_at = now
                self._bump()

    # ------------------------------------------------------------ outputs
    def details(self) -> dict:
        """What is one tap away: every scan's and registration's full reason and figures, the global test."""
        with self.lock:
            return {
                "scans": {
                    s.id: {"status": s.status, "reason": s.reason, "values": dict(s.values)}
                    for s in self.scans.values()
                },
                "regs": {
                    g.name: {
                        "a": g.a,
                        "b": g.b,
                        "status": g.status,
                        "reason": g.reason,
                        "values": dict(g.values),
                        "icp": dict(g.icp),
                    }
                    for g in self.regs.values()
                },
                "global": dict(self.global_test),
            }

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
        """(x, y, source, heading) of a scan on the plan: adjusted pose, else marker, else prior; the
        heading (rad, counter-clockwise from project x: where a hand placing the scan starts) from the
        same pose, None from a marker."""
        p = self.poses.get(s.id)
        if p is not None and s.status in PLACED and (not s.stamp_ns or p[0] == s.stamp_ns):
            return float(p[1][0, 3]), float(p[1][1, 3]), "adjusted", _heading(p[1])
        if s.id in self.marker_pos and not s.from_snapshot:
            x, y, _ = self.marker_pos[s.id]
            return float(x), float(y), "adjusted", None
        q = self.priors.get(s.id)
        if q is not None and np.all(np.isfinite(q[1][:2, 3])):
            return float(q[1][0, 3]), float(q[1][1, 3]), "prior", _heading(q[1])
        return None

    def _build(self) -> dict:
        scans = sorted(self.scans.values(), key=lambda s: (s.index, s.id))
        regs = sorted(self.regs.values(), key=lambda g: (scan_order(g.b), scan_order(g.a)))
        pos, out_scans = self._scan_rows(scans)
        nbrs, spacing = self._adjusted_network(pos)
        out_regs, arrows = self._reg_rows(regs, pos)
        sit = Situation(
            scans,
            regs,
            pos,
            nbrs,
            spacing,
            self.poses,
            self.priors,
            self.global_test,
            self.prior_far_m,
            self.prior_far_deg,
            self.limit_mm,
        )
        warnings, guides = crew_warnings(sit)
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
            "limit_mm": self.limit_mm,
            "ended": self.run_ended_at,
            "bundle": bundle_summary(out_regs, self.global_test),
        }

    def _scan_rows(self, scans: list[ScanView]) -> tuple[dict, list[dict]]:
        """The plan position of each scan that has one (id -> (x, y, source)) and the page's scan rows
        (the stationing ellipse only for an adjusted position)."""
        pos = {}
        out_scans = []
        for s in scans:
            p = self._position(s)
            if p is not None:
                pos[s.id] = p
            e = None
            mm = as_float(s.values.get("stationing_sigma_position_mm"))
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
                    "yaw": None if p is None or p[3] is None else round(p[3], 5),
                    "mm": mm,
                    "e": None if e is None else [round(e[0], 5), round(e[1], 5), round(e[2], 3)],
                }
            )
        return pos, out_scans

    def _adjusted_network(self, pos: dict) -> tuple[dict[str, set[str]], float]:
        """The network as the adjuster has it (ICP pairs of a scan not yet adjusted are drawn, not
        counted): each scan's neighbours, and the setup spacing, the median edge length on the plan
        clipped to 2..15 m (the configured spacing while no edge is placed)."""
        active = [g for g in self.regs.values() if g.status in ("accepted", "flagged") and g.from_snapshot]
        nbrs: dict[str, set[str]] = {}
        for g in active:
            nbrs.setdefault(g.a, set()).add(g.b)
            nbrs.setdefault(g.b, set()).add(g.a)
        lengths = [math.dist(pos[g.a][:2], pos[g.b][:2]) for g in active if g.a in pos and g.b in pos]
        spacing = float(np.clip(np.median(lengths), 2.0, 15.0)) if lengths else self.default_spacing
        return nbrs, spacing

    def _reg_rows(self, regs: list[RegView], pos: dict) -> tuple[list[dict], list[dict]]:
        """The page's registration rows (both ends placed, not rejected) and the weak-direction arrows of
        the flagged ones."""
        out_regs, arrows = [], []
        for g in regs:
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
                    **link_row(g, self.link_figs.get((g.a, g.b))),
                }
            )
            if g.status == "flagged":
                arrows += weak_arrows(g, pos, self.poses)
        return out_regs, arrows


def _heading(T: np.ndarray) -> float | None:
    """The heading of pose ``T`` (rad, REP 103: counter-clockwise from x), None if not finite."""
    h = math.atan2(float(T[1, 0]), float(T[0, 0]))
    return h if math.isfinite(h) else None
