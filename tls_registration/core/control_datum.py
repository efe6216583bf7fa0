"""Control points as the datum of the block adjustment (role ``control``; guide 6.2.3, 6.3.1, Figure 31).

Frame. The control points are given in the site's CRS (``site.crs``: a projected EPSG CRS, e.g. UTM with
ellipsoidal or a compound height). The run's project frame is the local east-north-up frame of the site
reference (``prealignment.project_frame: enu | auto``, core/georeference.py), and every point is taken into
it exactly (CRS -> ECEF -> ENU by pyproj, ``ProjectToCrs.to_project``): the adjustment stays in a metric
frame where the scans' distances are true; the CRS's scale factor and meridian convergence are PROJ's,
applied on the way out (poses.json ``crs``, the exports, the residuals below).

Observations. A target (core/targets.py: centre ``p`` in the scan frame with its covariance ``C_p``)
matched to control point ``c`` in scan ``k`` enters the block adjustment as a target observation
``v = R_k^T (X_c - t_k) - p`` with the unknown ``X_c``, and the point's known coordinates as an observation
``v = X_c - X_known`` with the point's sigma per axis (core/adjustment/observations.py
``TargetObservation``, ``ControlCoordinates``). The control points are thus weighted observations, not
fixed: a point seen from two scans has redundancy, and its residuals, partial redundancy and w-test are
the adjustment's.

Datum. The control points hold the network (``datum_state``) once at least 3 distinct non-collinear
points (spread about their best line >= ``min_spread_m``) are observed in the adjustment, or 2 (horizontal
baseline >= ``min_spread_m``) with the inclinometers' level (inclinations in the adjustment); before that
the datum is the ENU frame's as without control points - the GNSS fixes and the first prior's heading -
and the control points seen so far are observations beside them.
Once the control points hold it the prior's heading is no longer used (core/network/building.py
``weak_heading``: the heading sigma the control points give, sigma_xy sqrt(2) / baseline of the widest
pair).

Blunders. A wrong control point (a coordinate off in the file, a target moved since the survey) disagrees
with every scan that sees its target: the largest normalised residual is that of its control coordinates,
which data snooping (core/adjustment/snooping.py) removes - the point is named (``rejected``), the scans
are not moved by it. While the network is weak a wrong point can push the largest residual onto a good
neighbour (masking), so a control point removed is tested again at every adjustment with newer
observations than its removal (``retest``): taken out of the removals before the solve, removed again by
its data snooping if it is still the worst, else restored (``restored``). A point seen from one scan only
has no redundancy of its own (its target observation and its coordinates cannot be told apart).

Matching. A target of a scan with a pose in the adjustment is matched to the nearest control or check
point within ``match_gate_m`` of it, ``X = T_0 T_project_scan p``; each point at most once per scan (the
nearer target). ``T_0`` is the identity, or the rigid fit project -> control points of the check points
(core/control_points.py: triangles of equal side lengths) once that matches 3 points: with standalone
GNSS the ENU poses are metres off the points (a target is matched when either puts it within the gate).
A match is kept (not re-decided at every adjustment); a target matched to nothing is retried with the
next adjustment's pose and listed as a tie point only.

Residuals (guide Figure 31), per matched target after each adjustment:
``d = crs(T_project_scan p) - X_known`` in the CRS's axes (m): control points (in the adjustment) and check
points (independent of it, no rigid fit: the project frame is the control frame), in two tables.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .control_points import ControlPoint, ControlPointCheck, ControlPointConfig
from .quality import control_point_table
from .scan import scan_id
from .targets import Target

__all__ = ["ControlDatum", "control_key"]


def control_key(name: str) -> str:
    """The block adjustment's key of a control point's coordinates (the target unknown)."""
    return f"control point {name}"


@dataclass
class _Match:
    scan: int
    k: int  # the target's index in its scan
    point: int  # index into the control points
    obs_id: str | None  # the target observation in the adjustment (None: a check point)


class ControlDatum:
    """The control points of a run (role ``control``): matching, their observations in a
    :class:`~tls_registration.core.adjustment.BlockAdjustment`, the datum they give and their residual
    tables (see the module docstring)."""

    def __init__(
        self,
        points: list[ControlPoint],
        X_project: np.ndarray,
        cfg: ControlPointConfig,
        to_crs: Callable[[np.ndarray], np.ndarray] | None = None,
        source: str = "",
        crs: str = "",
        min_spread_m: float = 0.5,
    ):
        self.points = points
        self.X = np.asarray(X_project, float).reshape(-1, 3)  # project (ENU) coordinates of each point
        self.cfg = cfg
        self.to_crs = to_crs
        self.source = source
        self.crs = crs
        self.min_spread_m = float(min_spread_m)
        self.roles = [c.role or cfg.role for c in points]
        self.targets: dict[int, list[Target]] = {}
        self.matches: dict[tuple[int, int], _Match] = {}
        self.last: dict | None = None
        self.restored: list[str] = []  # control points removed while the network was weak, then restored
        self._retested: list[str] = []
        self._finder: ControlPointCheck | None = None  # the rigid fit the matching starts from

    def set_targets(self, scan: int, targets: list[Target]) -> None:
        self.targets[int(scan)] = list(targets)

    def as_check(self) -> ControlPointCheck:
        """The same points as check points after a rigid fit (core/control_points.py), in their project ENU
        coordinates (exact, no scale factor of the CRS in the fit), sharing the targets: for a run whose
        project frame is not the ENU frame (the levelled first scan), where they cannot be the datum."""
        pts = [ControlPoint(c.name, x, c.sigma, "check") for c, x in zip(self.points, self.X)]
        chk = ControlPointCheck(pts, replace(self.cfg, role="check"), self.source)
        chk.targets = self.targets
        return chk

    # ------------------------------------------------------------ into the adjustment
    def enter(self, ba, scans: set[int] | None = None) -> list[str]:
        """Match the targets of the scans with a pose in ``ba`` (``scans``: only these, e.g. the registered
        ones) and add the new control observations to it; returns the ids added."""
        added = []
        poses = {s: T for s, T in ba.poses.items() if s in self.targets and (scans is None or s in scans)}
        T0 = self._frame_start(poses)
        for s in sorted(poses):
            todo = [k for k in range(len(self.targets[s])) if (s, k) not in self.matches]
            taken = {m.point for m in self.matches.values() if m.scan == s}
            for k, j in self._match(s, [poses[s], T0 @ poses[s]], todo, taken):
                added += self._add(ba, s, k, j)
        return added

    def _frame_start(self, poses: dict) -> np.ndarray:
        """The transform project -> control points the matching starts from: the rigid fit of
        core/control_points.py (from the last fit, the identity or triangles of equal side lengths) once it
        matches >= 3 non-collinear points, else the identity. In an RTK run it is the identity within
        millimetres; standalone GNSS puts the first scans metres off the points, beyond the gate - the
        control observations then pull the network onto them."""
        if self._finder is None:
            self._finder = self.as_check()
        rep = self._finder.evaluate(poses)
        return np.asarray(rep["fit"]["T_control_project"], float) if rep.get("ok") else np.eye(4)

    def _match(self, s: int, Ts: list[np.ndarray], todo: list[int], taken: set[int]) -> list[tuple[int, int]]:
        """(target index, point index) of the scan's targets ``todo`` within the gate of a point not yet
        ``taken`` in this scan, placed with the nearer of the poses ``Ts``; one target per point, the
        nearer."""
        if not todo or not len(self.X):
            return []
        P = np.array([self.targets[s][k].centre for k in todo])
        D = np.min(
            [np.linalg.norm((P @ T[:3, :3].T + T[:3, 3])[:, None, :] - self.X[None], axis=2) for T in Ts], axis=0
        )
        best: dict[int, tuple[float, int]] = {}
        for i, k in enumerate(todo):
            j = int(D[i].argmin())
            if D[i, j] <= self.cfg.match_gate_m and j not in taken and (j not in best or D[i, j] < best[j][0]):
                best[j] = (float(D[i, j]), k)
        return sorted((k, j) for j, (_, k) in best.items())

    def _add(self, ba, s: int, k: int, j: int) -> list[str]:
        c, t = self.points[j], self.targets[s][k]
        if self.roles[j] != "control":
            self.matches[(s, k)] = _Match(s, k, j, None)
            return []
        key = control_key(c.name)
        ids = []
        if key not in ba.obs:
            ids.append(ba.set_control_coordinates(key, self.X[j], cov=np.eye(3) * c.sigma**2, id=key))
        oid = ba.add_target_observation(s, key, t.centre, t.covariance, id=f"target {c.name} in {scan_id(s)}")
        self.matches[(s, k)] = _Match(s, k, j, oid)
        return ids + [oid]

    def retest(self, ba) -> list[str]:
        """The control points removed by data snooping before the newest observations were added, taken
        out of ``ba.rejected`` for the next solve to test again (module docstring); returns their keys."""
        out = []
        for c in self.points:
            key = control_key(c.name)
            ev = ba.rejected.get(key)
            if ev is not None and ev.get("n_observations", 0) < ba.observations_added:
                del ba.rejected[key]
                out.append(key)
        self._retested = out
        return out

    def after_solve(self, ba) -> None:
        """The re-tested control points the solve kept: restored (named in the report)."""
        for key in getattr(self, "_retested", []):
            if key not in ba.rejected and key not in self.restored:
                self.restored.append(key.removeprefix("control point "))
        self._retested = []

    # ------------------------------------------------------------ the datum
    def datum_state(self, ba) -> dict:
        """Whether the control points hold the datum (module docstring): the distinct control points with an
        active target observation and active coordinates, their spread and the heading sigma they give."""
        act = ba.active()
        ctrl = {o.target: o for o in act if o.kind == "control"}
        names = sorted({o.target for o in act if o.kind == "target" and o.target in ctrl})
        X = np.array([ctrl[n].X for n in names]).reshape(-1, 3)
        levelled = any(o.kind == "inclination" for o in act)
        spread = float(np.linalg.svd(X - X.mean(axis=0), compute_uv=False)[1]) if len(X) >= 3 else 0.0
        base = (
            max(float(np.linalg.norm(a[:2] - b[:2])) for i, a in enumerate(X) for b in X[i + 1 :])
            if len(X) >= 2
            else 0.0
        )
        holds = (len(X) >= 3 and spread >= self.min_spread_m) or (
            len(X) >= 2 and levelled and base >= self.min_spread_m
        )
        sig = max((math.sqrt(ctrl[n].cov[0, 0]) for n in names), default=math.inf)
        return {
            "control_points": [n.removeprefix("control point ") for n in names],
            "n": len(names),
            "spread_m": spread,
            "baseline_m": base,
            "levelled": levelled,
            "holds_datum": bool(holds),
            "heading_sigma_rad": math.sqrt(2.0) * sig / base if holds and base > 0 else math.inf,
            "rule": f">= 3 distinct non-collinear control points (spread about their line >= {self.min_spread_m} "
            f"m) or 2 (baseline >= {self.min_spread_m} m) with the inclinometers' level; before that the datum of the "
            "ENU frame without control points (GNSS fixes, the first prior's heading), the control points seen so "
            "far observations beside them",
        }

    # ------------------------------------------------------------ residuals
    def evaluate(self, poses: dict[int, np.ndarray], ba, ids: dict[int, str] | None = None) -> dict:
        """The residual tables after an adjustment (``poses``: the adjusted T_project_scan of the placed
        scans; ``ba`` the adjustment, for what it used and rejected): a JSON-ready dict."""
        ids = ids or {}
        rows = {"control": [], "check": []}
        for m in sorted(self.matches.values(), key=lambda m: (m.scan, m.k)):
            T = poses.get(m.scan)
            if T is None:
                continue
            rows[self.roles[m.point]].append(self._row(m, T, ba, ids))
        used = [r for r in rows["control"] if r["used"]]
        rejected = [
            {"control_point": c.name, "evidence": ba.rejected[control_key(c.name)]}
            for c in self.points
            if control_key(c.name) in ba.rejected
        ]
        seen = {self.points[m.point].name for m in self.matches.values() if m.scan in poses}
        datum = self.datum_state(ba)
        out = {
            "role": "control",
            "file": self.source,
            "crs": self.crs,
            "n_control_points": sum(r == "control" for r in self.roles),
            "n_check_points": sum(r == "check" for r in self.roles),
            "n_targets": sum(len(v) for s, v in self.targets.items() if s in poses),
            "gate_m": self.cfg.match_gate_m,
            "method": (
                "control points: weighted observations of the block adjustment (target observation "
                "v = R_k^T (X_c - t_k) - p_scan, coordinates v = X_c - X_known with the point's sigma), the "
                f"CRS coordinates taken into the project ENU frame by pyproj; residuals d = crs(T_project_scan "
                f"p_scan) - X_known in {self.crs or 'the CRS'} (m); check points are not in the adjustment "
                "(no rigid fit: the project frame is the control frame)"
            ),
            "matching": f"nearest control or check point within {self.cfg.match_gate_m:.3f} m of T_project_scan "
            "p_scan (one target per point and scan), kept once made",
            "datum": datum,
            "rows": rows["control"],
            "table": control_point_table(used),
            "check": {"rows": rows["check"], "table": control_point_table(rows["check"])},
            "rejected": rejected,
            "restored": [n for n in self.restored if control_key(n) not in ba.rejected],
            "fit": None,
            "unmatched_targets": [
                {
                    "scan": ids.get(s, scan_id(s)),
                    "kind": t.kind_name,
                    "X_project": (poses[s][:3, :3] @ t.centre + poses[s][:3, 3]).tolist(),
                }
                for s in sorted(self.targets)
                if s in poses
                for k, t in enumerate(self.targets[s])
                if (s, k) not in self.matches
            ],
            "not_seen": [c.name for c in self.points if c.name not in seen],
            "ok": bool(used or rows["check"]),
        }
        if not out["ok"]:
            out["reason"] = "no target of a placed scan matched a control or check point within the gate"
        self.last = out
        return out

    def _row(self, m: _Match, T: np.ndarray, ba, ids: dict) -> dict:
        c, t = self.points[m.point], self.targets[m.scan][m.k]
        X = T[:3, :3] @ t.centre + T[:3, 3]
        known = self.X[m.point]
        if self.to_crs is not None:
            d = self.to_crs(X[None])[0] - self.to_crs(known[None])[0]
        else:
            d = X - known
        C = T[:3, :3] @ t.covariance @ T[:3, :3].T + c.sigma**2 * np.eye(3)
        key = control_key(c.name)
        used = m.obs_id is not None and m.obs_id not in ba.rejected and key not in ba.rejected
        row = {
            "target": c.name,
            "role": self.roles[m.point],
            "scan": ids.get(m.scan, scan_id(m.scan)),
            "id": f"{m.scan}:{m.k}",
            "used": bool(used),
            "kind": t.kind_name,
            "n_points": t.n_points,
            "dX": float(d[0]),
            "dY": float(d[1]),
            "dZ": float(d[2]),
            "dist": float(np.linalg.norm(d)),
            "sigma_dist": float(np.sqrt(np.trace(C))),
            "method": "d = crs(T_project_scan p_scan) - X_known (m, CRS axes); sigma_dist = sqrt(trace(C_target "
            "+ sigma_cp^2 I)), without the pose's share",
        }
        if m.obs_id is not None and m.obs_id in ba.rejected:
            row["rejected"] = "target observation removed by data snooping"
        if key in ba.rejected:
            row["rejected"] = f"control point {c.name} removed by data snooping (wrong coordinates?)"
        return row
