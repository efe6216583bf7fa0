"""Control points as the datum of the block adjustment (role ``control``; guide 6.2.3, 6.3.1, Figure 31).

Frame. The control points are given in the site's CRS (``site.crs``: a projected EPSG CRS, e.g. UTM with
ellipsoidal or a compound height). The run's project frame is the local east-north-up frame of the site
reference (``prealignment.project_frame: enu | auto``, core/georeference.py), and every point is taken into
it exactly (CRS -> ECEF -> ENU by pyproj, ``ProjectToCrs.to_project``): the adjustment stays in a metric
frame where the scans' distances are true; the CRS's scale factor and meridian convergence are PROJ's,
applied on the way out (poses.json ``crs``, the exports, the residuals below).

Levelled first-scan frame (``prealignment.project_frame: first_scan``, or ``auto`` without a GNSS fix at
the first scan). The project frame is then the levelled first scan, not the site's ENU frame: the control
points enter through the unknown levelled transform ``X_site = Rz(kappa) X_project + t`` between the two
(core/site_frame.py; four unknowns of the block adjustment, observations.py ``SiteFrame``, estimated with
the poses, with its covariance): the control coordinates' observation is ``v = Rz(kappa) X_c + t -
X_known`` (``ControlCoordinates.frame``). Datum defect: the network keeps its own datum - the first scan
(``adjustment.datum``: fixed, or its position and heading by minimal constraints with ``levelled``) - and
the transform carries project -> site; freeing the first scan instead would leave the same four degrees of
freedom to fix and lose the project frame the crew sees. The transform is determined by two control
points apart in plan (``min_spread_m``; their heights give t_z, the inclinometers the level): before that
the matched control points are pending (not in the adjustment; the report says so, with the rigid fit of
the check points when 3 are matched), once determined every match enters, and the poses in the site
frame and the CRS are ``T_site_project T_project_scan`` with the transform's covariance propagated
(``site_poses``). A control point removed by data snooping leaves the transform to the others; with fewer
than two left it is no unknown (its control points are then not used) and the report says so. Matching
starts from a levelled pair search (two targets and two points with the same plan distance and height
difference; the hypothesis matching most points, if unique) until the adjustment determines the
transform, then from the transform.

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

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .adjustment.observations import SiteFrame
from .control_points import ControlPoint, ControlPointCheck, ControlPointConfig
from .georeference import crs_poses
from .quality import control_point_table
from .scan import scan_id
from .site_frame import frame_sigmas, levelled_fit, site_poses
from .targets import Target

__all__ = ["ControlDatum", "control_key", "SITE_FRAME"]

#: the key of the levelled transform project -> site ENU in the block adjustment (first-scan project frame)
SITE_FRAME = "site ENU"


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
        self.frame = "enu"  # the project frame: 'enu', or 'first_scan' (through the site transform)
        self.site_frame: dict | None = None  # the last solve's transform project -> site ENU (first_scan)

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
    @property
    def levelled(self) -> bool:
        """The project frame is the levelled first scan: the control points enter through the site transform."""
        return self.frame != "enu"

    def enter(self, ba, scans: set[int] | None = None, frame: str = "enu") -> list[str]:
        """Match the targets of the scans with a pose in ``ba`` (``scans``: only these, e.g. the registered
        ones) and add the new control observations to it; returns the ids added. ``frame``: the project
        frame ('enu', or 'first_scan': through the site transform, module docstring)."""
        self.frame = frame
        added = []
        poses = {s: T for s, T in ba.poses.items() if s in self.targets and (scans is None or s in scans)}
        if self.levelled:
            T0s = self._site_starts(ba, poses)
            starts = lambda T: [T0 @ T for T0 in T0s]  # noqa: E731
        else:
            T0 = self._frame_start(poses)
            starts = lambda T: [T, T0 @ T]  # noqa: E731
        for s in sorted(poses):
            todo = [k for k in range(len(self.targets[s])) if (s, k) not in self.matches]
            taken = {m.point for m in self.matches.values() if m.scan == s}
            for k, j in self._match(s, starts(poses[s]), todo, taken):
                added += self._add(ba, s, k, j)
        if self.levelled and SITE_FRAME not in ba.frames:
            added += self._determine(ba, poses)
        return added

    def _site_starts(self, ba, poses: dict) -> list[np.ndarray]:
        """First-scan frame: the transforms project -> site ENU the matching starts from (a target is matched
        when either puts it within the gate): the adjustment's estimate once the control points determined
        it, and while the last solve did not determine it (before the first, or data snooping left too few
        control points: the estimate may be stale) the levelled pair search (:meth:`_pair_start`); [] when
        nothing can be matched yet. Not the 6-DOF rigid fit of the check points: both frames are level, and
        a symmetric layout of control points (a zigzag along a path is point-symmetric) fits a triangle of
        targets turned by 180 degrees and tilted by a few degrees as well as the true one."""
        out = [SiteFrame.matrix(ba.frames[SITE_FRAME])] if SITE_FRAME in ba.frames else []
        if self.site_frame is None:
            P = [T[:3, :3] @ t.centre + T[:3, 3] for s, T in poses.items() for t in self.targets[s]]
            T = self._pair_start(np.array(P).reshape(-1, 3))
            out += [] if T is None else [T]
        return out

    def _pair_start(self, P: np.ndarray) -> np.ndarray | None:
        """The levelled transform project -> site from two targets and two points (any role) with the same
        plan distance (>= ``min_spread_m``) and height difference within twice the gate: both frames are
        level, so two points fix it. The hypothesis that matches most distinct points within the gate, if
        it is unique (another one as good elsewhere - a symmetric layout, equal heights that do not tell
        the two ends apart - and nothing is matched), refitted over every target it matches; None without
        one."""
        g = self.cfg.match_gate_m
        reps: list[np.ndarray] = []
        for x in P:
            if all(np.linalg.norm(x - r) > g for r in reps):
                reps.append(x)
        if len(reps) < 2 or len(self.X) < 2:
            return None
        R = np.array(reps)
        dX = self.X[:, None] - self.X[None]
        dXh = np.linalg.norm(dX[..., :2], axis=2)
        best: list[tuple[int, float, np.ndarray]] = []
        for a, b in itertools.combinations(range(len(R)), 2):
            d = R[a] - R[b]  # against dX[i, j] = X_i - X_j: target a is point i, b is j
            dh = float(np.linalg.norm(d[:2]))
            if dh < self.min_spread_m:
                continue
            for i, j in zip(*np.nonzero((np.abs(dXh - dh) < 2 * g) & (np.abs(dX[..., 2] - d[2]) < 2 * g))):
                T = levelled_fit(R[[a, b]], self.X[[i, j]])
                D = np.linalg.norm((R @ T[:3, :3].T + T[:3, 3])[:, None] - self.X[None], axis=2)
                hit = D.min(axis=1) <= g
                if not hit.any():
                    continue
                n = len(set(D.argmin(axis=1)[hit].tolist()))
                best.append((n, -float(D.min(axis=1)[hit].mean()), T))
        if not best:
            return None
        best.sort(key=lambda h: (h[0], h[1]), reverse=True)
        n, _, T = best[0]
        c = R.mean(axis=0)
        rivals = [
            h
            for h in best[1:]
            if h[0] == n and np.linalg.norm(h[2][:3, :3] @ c + h[2][:3, 3] - T[:3, :3] @ c - T[:3, 3]) > g
        ]
        if n < 2 or rivals:
            return None
        for _ in range(5):  # refined over every target it matches (the start is two targets' fit)
            D = np.linalg.norm((R @ T[:3, :3].T + T[:3, 3])[:, None] - self.X[None], axis=2)
            hit = D.min(axis=1) <= g
            j = D.argmin(axis=1)
            if len(set(j[hit].tolist())) < 2:
                break
            Tn = levelled_fit(R[hit], self.X[j[hit]])
            if np.allclose(Tn, T, atol=1e-9):
                break
            T = Tn
        return T

    def _pending(self) -> list[_Match]:
        """Matched control points not in the adjustment (first-scan frame, transform not yet determined)."""
        return [m for m in self.matches.values() if m.obs_id is None and self.roles[m.point] == "control"]

    def _determine(self, ba, poses: dict) -> list[str]:
        """First-scan frame: once the pending control points determine the site transform (two apart in plan
        by ``min_spread_m``), its start value (levelled fit of their targets placed with the current poses)
        into the adjustment and every pending match entered; returns the ids added."""
        pend = [m for m in self._pending() if m.scan in poses]
        X = {m.point: self.X[m.point] for m in pend}
        pts = list(X.values())
        base = max((float(np.linalg.norm(a[:2] - b[:2])) for i, a in enumerate(pts) for b in pts[i + 1 :]), default=0)
        if base < self.min_spread_m:
            return []
        P = np.array([poses[m.scan][:3, :3] @ self.targets[m.scan][m.k].centre + poses[m.scan][:3, 3] for m in pend])
        ba.set_site_frame(SITE_FRAME, levelled_fit(P, np.array([self.X[m.point] for m in pend])))
        added = []
        for m in sorted(pend, key=lambda m: (m.scan, m.k)):
            added += self._add(ba, m.scan, m.k, m.point)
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
        if not todo or not len(self.X) or not Ts:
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
        if self.levelled and SITE_FRAME not in ba.frames:  # pending: the site transform is not determined yet
            self.matches[(s, k)] = _Match(s, k, j, None)
            return []
        key = control_key(c.name)
        ids = []
        if key not in ba.obs:
            frame = SITE_FRAME if self.levelled else None
            ids.append(ba.set_control_coordinates(key, self.X[j], cov=np.eye(3) * c.sigma**2, id=key, frame=frame))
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

    def after_solve(self, ba, res=None) -> None:
        """The re-tested control points the solve kept: restored (named in the report); the solve's site
        transform (``res``: its AdjustmentResult; first-scan frame), None while the control points do not
        determine it."""
        for key in getattr(self, "_retested", []):
            if key not in ba.rejected and key not in self.restored:
                self.restored.append(key.removeprefix("control point "))
        self._retested = []
        if self.levelled:
            self.site_frame = None if res is None else res.site_frames.get(SITE_FRAME)

    def site_poses(self, ba, scans) -> dict:
        """First-scan frame: scan -> (T_site_scan, 6x6 covariance in the site ENU frame) of the last solve
        (core/site_frame.py), {} while the control points do not determine the site transform."""
        if not self.levelled or self.site_frame is None:
            return {}
        return site_poses(ba.marginals, ba.poses, self.site_frame, scans)

    def crs_json(self, ba, placed: list, georeference, site) -> dict:
        """First-scan frame, the site transform determined: poses.json's ``site_reference`` (with the levelled
        transform project -> ENU and its covariance) and ``crs`` (core/georeference.py ``crs_poses`` through
        the transform, each pose's covariance with the transform's share) for ``placed`` = (scan id, index,
        T_project_scan); ``georeference`` the ENU -> CRS ProjectToCrs, ``site`` the SiteReference."""
        T_sp, d = self.T_site_project(), self.last["datum"]
        sp = self.site_poses(ba, [k for _, k, _ in placed])
        crs = crs_poses(
            georeference.with_site_transform(T_sp),
            [(sid, T) for sid, _, T in placed],
            {sid: sp[k][1] for sid, k, _ in placed if k in sp},
        )
        crs["datum"] = {
            "control_points": d["control_points"],
            "holds_datum": d["holds_datum"],
            "rejected": [r["control_point"] for r in self.last["rejected"]],
            "file": self.source,
            "method": "control points in the CRS as weighted observations of the block adjustment through the "
            "levelled transform project -> site ENU (core/control_datum.py); " + d["rule"],
        }
        ref = {"lat_deg": site.lat_deg, "lon_deg": site.lon_deg, "h_m": site.h_m, "crs": self.crs}
        ref |= {
            "T_enu_project": T_sp,
            "site_transform": d.get("site_transform"),
            "method": "project = the levelled first scan; ENU (local east-north-up at this WGS84 point, ellipsoidal "
            "height) = T_enu_project project, the control points' levelled transform (t, kappa about the vertical)",
        }
        return {"site_reference": ref, "crs": crs}

    def T_site_project(self) -> np.ndarray | None:
        """The last solve's transform project -> site ENU (4x4), None when not determined or in the ENU frame."""
        return None if self.site_frame is None or not self.levelled else SiteFrame.matrix(self.site_frame["value"])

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
        if self.levelled:
            self._ba_rejected = ba.rejected
            return self._site_datum_state(names, base, levelled, sig)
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

    def _site_datum_state(self, names: list, base: float, levelled: bool, sig: float) -> dict:
        """:meth:`datum_state` in the first-scan frame: whether the control points determine the site
        transform (two active ones apart in plan), its estimate and sigmas."""
        f = self.site_frame
        holds = f is not None and len(names) >= 2 and base >= self.min_spread_m
        pend = sorted({self.points[m.point].name for m in self._pending()})
        out = {
            "control_points": [n.removeprefix("control point ") for n in names],
            "n": len(names),
            "spread_m": 0.0,
            "baseline_m": base,
            "levelled": levelled,
            "holds_datum": bool(holds),
            "heading_sigma_rad": math.sqrt(2.0) * sig / base if holds and base > 0 else math.inf,
            "pending": pend,
            "rule": f"project frame = the levelled first scan: the control points give the levelled transform "
            f"project -> site ENU (t_x, t_y, t_z, kappa; unknowns of the block adjustment) once 2 of them "
            f"{self.min_spread_m} m apart in plan are matched; before that they are pending, not in the adjustment",
        }
        if holds:
            C = np.asarray(f["covariance"], float)
            out["site_transform"] = {
                "t_m": np.asarray(f["value"][:3], float).tolist(),
                "kappa_deg": math.degrees(float(f["value"][3])),
                "sigma": frame_sigmas(C),
                "covariance": C.tolist(),
                "T_site_project": SiteFrame.matrix(f["value"]).tolist(),
                "method": f["method"],
            }
        else:
            n_seen = len(pend) + len(names)
            gone = [c.name for c in self.points if control_key(c.name) in self._ba_rejected]
            out["reason"] = (
                f"{n_seen} control point(s) matched"
                + (f" ({', '.join(pend)} pending)" if pend else "")
                + (f", {', '.join(gone)} removed by data snooping" if gone else "")
                + f": the transform project -> site needs 2 apart in plan by >= {self.min_spread_m} m (4 unknowns: "
                "t_x, t_y, t_z, kappa); not applied yet, the scans stay in the project frame"
            )
        return out

    # ------------------------------------------------------------ residuals
    def evaluate(self, poses: dict[int, np.ndarray], ba, ids: dict[int, str] | None = None) -> dict:
        """The residual tables after an adjustment (``poses``: the adjusted T_project_scan of the placed
        scans; ``ba`` the adjustment, for what it used and rejected): a JSON-ready dict."""
        ids = ids or {}
        if self.levelled and self.T_site_project() is None:
            return self._evaluate_pending(poses, ba, ids)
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
            "applied": True,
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
                if not self.levelled
                else "control points: weighted observations of the block adjustment through the levelled "
                "transform project (levelled first scan) -> site ENU, X_site = Rz(kappa) X + t, 4 unknowns "
                "estimated with the poses (target observation v = R_k^T (X_c - t_k) - p_scan, coordinates "
                "v = Rz(kappa) X_c + t - X_known with the point's sigma), the CRS coordinates taken into the "
                f"site ENU frame by pyproj; residuals d = crs(T_site_project T_project_scan p_scan) - X_known in "
                f"{self.crs or 'the CRS'} (m); check points are not in the adjustment (no rigid fit: the "
                "adjustment's transform)"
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

    def _evaluate_pending(self, poses: dict, ba, ids: dict) -> dict:
        """First-scan frame before the control points determine the site transform: not applied, said why;
        the residuals of the check-point evaluation (rigid fit) when 3 points are matched."""
        if self._finder is None:
            self._finder = self.as_check()
        chk = self._finder.evaluate(poses, ids)
        datum = self.datum_state(ba)
        out = chk | {
            "role": "control",
            "crs": self.crs,
            "applied": False,
            "datum": datum,
            "rejected": [
                {"control_point": c.name, "evidence": ba.rejected[control_key(c.name)]}
                for c in self.points
                if control_key(c.name) in ba.rejected
            ],
            "restored": [n for n in self.restored if control_key(n) not in ba.rejected],
            "check": {"rows": [], "table": control_point_table([])},
            "note": "control_points.role 'control' not applied yet: "
            + datum["reason"]
            + (
                "; the residuals below are those of a rigid fit (check points), not of the adjustment"
                if chk.get("ok")
                else ""
            ),
        }
        if not chk.get("ok"):
            out["reason"] = datum["reason"] + f" (rigid fit: {chk.get('reason', '')})"
        self.last = out
        return out

    def _row(self, m: _Match, T: np.ndarray, ba, ids: dict) -> dict:
        c, t = self.points[m.point], self.targets[m.scan][m.k]
        if self.levelled:
            T = self.T_site_project() @ T  # into the site ENU frame the known coordinates are in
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
            "method": f"d = crs({'T_site_project ' if self.levelled else ''}T_project_scan p_scan) - X_known "
            "(m, CRS axes); sigma_dist = sqrt(trace(C_target + sigma_cp^2 I)), without the pose's share",
        }
        if m.obs_id is not None and m.obs_id in ba.rejected:
            row["rejected"] = "target observation removed by data snooping"
        if key in ba.rejected:
            row["rejected"] = f"control point {c.name} removed by data snooping (wrong coordinates?)"
        return row
