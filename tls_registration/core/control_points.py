"""Control points of a session: the total-station CSV, scanned targets matched to it, and the guide's
Figure 31 table of the residuals after each block adjustment (guide 6.2.3, 6.3).

Role ``check`` (the default, and the only one the session implements so far): the control points do not
enter the adjustment; they are independent check points. After each adjustment every target extracted
from a registered scan (core/targets.py) is put into the project frame with the adjusted pose,
``X = T_project_scan p_scan``. The project frame is not the control frame (the default datum is the
levelled first scan), so a rigid 6-DOF transform ``T_control_project`` is fitted to the matched pairs
(least squares, each pair weighted by the inverse of its centre covariance plus the control sigma, n
pairs, redundancy 3 n - 6), and the residuals are ``d = T_control_project X - X_known`` (control frame).

Matching: a target is matched to the nearest control point within ``match_gate_m`` (0.1 m) of it after
the transform. The transform comes from (in this order) the last fit, the identity (a CSV in project
coordinates), or a search over triangles of targets and control points with the same side lengths
(within twice the gate), whichever matches most distinct control points; the fit and the matching are
then iterated. A target farther than the gate from every control point is a tie point only (listed as
unmatched); a control point no target matched is listed as not seen.

Role ``control`` (core/control_datum.py): the control points are the datum - weighted observations of the
block adjustment, in the site's CRS (``site.crs``); points of role ``check`` in the same file stay
independent check points of that adjustment (no rigid fit: the project frame is then the control frame).

CSV: ``name,x,y,z[,sigma][,role]`` with a header line (metres; sigma per axis, default
``control_points.default_sigma_m``; role ``control`` or ``check``, default ``control_points.role``); ``#``
starts a comment line. Anything else is a :class:`ControlPointError` naming the file and the line.
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from .config import POSITIVE, ConfigError, load_section
from .quality import control_point_table
from .scan import scan_id
from .targets import Target
from .transforms import make_T, rpy_of

__all__ = [
    "ControlPoint",
    "ControlPointError",
    "ControlPointConfig",
    "ControlPointCheck",
    "parse_control_points",
    "rigid_fit",
]

ROLES = ("check", "control")


class ControlPointError(ConfigError):
    """A control-point file or setting that cannot be used; the message names the file and line."""


@dataclass
class ControlPoint:
    name: str
    X: np.ndarray  # (3,) control frame, m
    sigma: float  # m, per axis
    role: str = ""  # 'control' / 'check' from the file's role column; '' = control_points.role


@dataclass
class ControlPointConfig:
    """Params section ``control_points``: the CSV (``file``, '' = none), the ``role`` of its points without
    a role column (``check``: independent check points after a rigid fit; ``control``: the datum of the
    block adjustment, coordinates in ``site.crs``, core/control_datum.py), the matching gate, the default
    sigma of a point and the fewest matched points of a fit."""

    file: str = ""
    role: str = field(default="check", metadata={"choices": ROLES})
    match_gate_m: float = field(default=0.1, metadata=POSITIVE)
    default_sigma_m: float = field(default=0.002, metadata=POSITIVE)
    min_points: int = field(default=3, metadata={"min": 3})

    @classmethod
    def from_dict(cls, d: dict | None) -> ControlPointConfig:
        return load_section(cls, d, "control_points", error=ControlPointError)


def parse_control_points(text: str, p: str = "control points", default_sigma: float = 0.002) -> list[ControlPoint]:
    """The control points of a ``name,x,y,z[,sigma][,role]`` CSV text (``p`` names its source in the
    messages; io/control_points.py reads the file); raises :class:`ControlPointError` for anything it
    cannot use."""
    rows = [
        (n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        raise ControlPointError(f"{p}: no control points (empty file)")
    header = [h.strip().lower() for h in next(csv.reader([rows[0][1]]))]
    need = ["name", "x", "y", "z"]
    extra = header[4:]
    if header[:4] != need or any(h not in ("sigma", "role") for h in extra) or len(set(extra)) != len(extra):
        raise ControlPointError(
            f"{p}:{rows[0][0]}: header must be 'name,x,y,z[,sigma][,role]', got {','.join(header)!r}"
        )
    out, seen = [], set()
    for n, line in rows[1:]:
        vals = [v.strip() for v in next(csv.reader([line]))]
        if len(vals) != len(header):
            raise ControlPointError(
                f"{p}:{n}: {len(vals)} fields, expected {len(header)} ({','.join(header)}): {line!r}"
            )
        row = dict(zip(header, vals))
        name = row["name"]
        if not name:
            raise ControlPointError(f"{p}:{n}: empty name")
        if name in seen:
            raise ControlPointError(f"{p}:{n}: control point {name!r} appears twice")
        try:
            num = [float(row[k]) for k in ("x", "y", "z")] + ([float(row["sigma"])] if "sigma" in row else [])
        except ValueError:
            raise ControlPointError(f"{p}:{n}: not a number in {line!r}") from None
        if not all(math.isfinite(v) for v in num):
            raise ControlPointError(f"{p}:{n}: non-finite coordinate or sigma in {line!r}")
        sigma = num[3] if len(num) > 3 else default_sigma
        if not sigma > 0:
            raise ControlPointError(f"{p}:{n}: sigma must be positive, got {sigma}")
        role = row.get("role", "").lower()
        if role not in ("",) + ROLES:
            raise ControlPointError(f"{p}:{n}: role must be one of {', '.join(ROLES)}, got {row['role']!r}")
        seen.add(name)
        out.append(ControlPoint(name, np.array(num[:3]), float(sigma), role))
    if not out:
        raise ControlPointError(f"{p}: header only, no control points")
    return out


def rigid_fit(X: np.ndarray, Y: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """T (4x4) minimising sum w_i |T X_i - Y_i|^2 (Kabsch / Horn, weighted)."""
    w = np.ones(len(X)) if w is None else np.asarray(w, float)
    w = w / w.sum()
    mx, my = w @ X, w @ Y
    H = (X - mx).T @ ((Y - my) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return make_T(R, my - R @ mx)


def _apply(T, X):
    return X @ T[:3, :3].T + T[:3, 3]


def _non_collinear(X: np.ndarray, min_spread_m: float) -> bool:
    if len(X) < 3:
        return False
    s = np.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    return bool(s[1] / math.sqrt(len(X)) >= min_spread_m)


class ControlPointCheck:
    """Targets per scan and the check-point evaluation after each adjustment (see the module docstring)."""

    def __init__(self, points: list[ControlPoint], cfg: ControlPointConfig | None = None, source: str = ""):
        self.cfg = cfg or ControlPointConfig()
        self.points = points
        self.source = source
        self.Xk = np.array([c.X for c in points]) if points else np.zeros((0, 3))
        self.targets: dict[int, list[Target]] = {}
        self.T_fit: np.ndarray | None = None
        self.last: dict | None = None

    def set_targets(self, scan: int, targets: list[Target]) -> None:
        self.targets[int(scan)] = list(targets)

    # ------------------------------------------------------------ matching
    def _match(self, T: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Index of the control point within the gate of each (transformed) target, -1 if none."""
        if len(X) == 0 or len(self.Xk) == 0:
            return np.full(len(X), -1)
        Y = _apply(T, X)
        d = np.linalg.norm(Y[:, None, :] - self.Xk[None, :, :], axis=2)
        j = d.argmin(axis=1)
        return np.where(d[np.arange(len(X)), j] <= self.cfg.match_gate_m, j, -1)

    def _hypotheses(self, X: np.ndarray) -> list[np.ndarray]:
        """Transforms from triangles of distinct targets and control points with equal side lengths."""
        hyps = []
        if len(self.Xk) < 3:
            return hyps
        # distinct targets: merge observations within the gate
        reps: list[np.ndarray] = []
        for x in X:
            if all(np.linalg.norm(x - r) > self.cfg.match_gate_m for r in reps):
                reps.append(x)
        if len(reps) < 3:
            return hyps
        R = np.array(reps)
        tol = 2 * self.cfg.match_gate_m
        Dc = np.linalg.norm(self.Xk[:, None] - self.Xk[None], axis=2)
        tris = [t for t in itertools.combinations(range(len(R)), 3)]
        area = [np.linalg.norm(np.cross(R[b] - R[a], R[c] - R[a])) for a, b, c in tris]
        for k in np.argsort(area)[::-1][:30]:
            a, b, c = tris[k]
            if area[k] < 0.5:
                break
            dab, dac, dbc = (np.linalg.norm(R[a] - R[b]), np.linalg.norm(R[a] - R[c]), np.linalg.norm(R[b] - R[c]))
            for i, j in zip(*np.nonzero(np.abs(Dc - dab) < tol)):
                for m in np.nonzero((np.abs(Dc[i] - dac) < tol) & (np.abs(Dc[j] - dbc) < tol))[0]:
                    if m in (i, j):
                        continue
                    hyps.append(rigid_fit(R[[a, b, c]], self.Xk[[i, j, m]]))
            if len(hyps) > 2000:
                break
        return hyps

    # ------------------------------------------------------------ evaluation
    def evaluate(self, poses: dict[int, np.ndarray], scan_ids: dict[int, str] | None = None) -> dict:
        """The check-point report after an adjustment: ``poses`` = adjusted T_project_scan of the
        registered scans. Returns a JSON-ready dict (rows, Figure 31 table, fit, method, thresholds)."""
        obs = self._targets_in_project(poses)
        X = np.array([o[3] for o in obs]) if obs else np.zeros((0, 3))
        out = self._report_head(len(obs))
        T, reason = self._fit(X, obs) if obs else (None, "no targets extracted from the registered scans")
        if T is None:
            out["reason"] = reason
        else:
            self.T_fit = T
            out.update(self._residuals(T, X, obs, scan_ids or {}))
        self.last = out
        return out

    def _targets_in_project(self, poses: dict[int, np.ndarray]) -> list:
        """(scan, k, Target, X_project, C_project) of every target of a registered scan."""
        obs = []
        for s in sorted(self.targets):
            T = poses.get(s)
            if T is None:
                continue
            R = T[:3, :3]
            for k, t in enumerate(self.targets[s]):
                obs.append((s, k, t, R @ t.centre + T[:3, 3], R @ t.covariance @ R.T))
        return obs

    def _report_head(self, n_targets: int) -> dict:
        """The report before any fit: what was compared, how, and the thresholds."""
        cfg = self.cfg
        return {
            "role": cfg.role,
            "file": self.source,
            "n_control_points": len(self.points),
            "n_targets": n_targets,
            "gate_m": cfg.match_gate_m,
            "method": (
                "check points: the control points are not in the adjustment; targets of registered "
                "scans are put into the project frame with the adjusted poses, a rigid 6-DOF "
                "transform project -> control frame is fitted (weighted least squares over the "
                "matched targets), d = T_control_project T_project_scan p_scan - X_known"
            ),
            "matching": (
                f"nearest control point within {cfg.match_gate_m:.3f} m of the target after the "
                "transform (last fit, identity, or a search over triangles with equal side lengths)"
            ),
            "rows": [],
            "table": control_point_table([]),
            "fit": None,
            "unmatched_targets": [],
            "not_seen": [c.name for c in self.points],
            "ok": False,
        }

    def _best_start(self, X: np.ndarray) -> tuple[np.ndarray | None, tuple]:
        """Of the last fit, the identity and the triangle hypotheses, the transform that matches most
        distinct control points (ties: the smaller mean distance), with its (count, -mean) key."""
        best, best_key = None, (-1, 0.0)
        cands = ([self.T_fit] if self.T_fit is not None else []) + [np.eye(4)] + self._hypotheses(X)
        for T in cands:
            j = self._match(T, X)
            ok = j >= 0
            if not ok.any():
                continue
            d = np.linalg.norm(_apply(T, X[ok]) - self.Xk[j[ok]], axis=1)
            key = (len(set(j[ok].tolist())), -float(np.mean(d)))
            if key > best_key:
                best, best_key = T, key
        return best, best_key

    def _fit(self, X: np.ndarray, obs: list) -> tuple[np.ndarray | None, str]:
        """The rigid transform project -> control: from the best start, re-matched and re-fitted
        (weights 1 / (trace(C_target)/3 + sigma_cp^2)) until it stops moving (5 rounds at most); or
        None and the reason."""
        cfg = self.cfg
        T, best_key = self._best_start(X)
        if T is None or best_key[0] < cfg.min_points:
            return None, (
                f"{max(best_key[0], 0)} control point(s) matched within the gate of "
                f"{cfg.match_gate_m} m; the rigid fit needs >= {cfg.min_points} non-collinear"
            )
        for _ in range(5):
            j = self._match(T, X)
            ok = np.nonzero(j >= 0)[0]
            Y = self.Xk[j[ok]]
            if len(set(j[ok].tolist())) < cfg.min_points or not _non_collinear(Y, 0.05):
                return None, (
                    f"{len(set(j[ok].tolist()))} distinct control points matched (collinear or "
                    f"fewer than {cfg.min_points}): no rigid fit"
                )
            w = np.array([1.0 / (np.trace(obs[i][4]) / 3 + self.points[jj].sigma ** 2) for i, jj in zip(ok, j[ok])])
            Tn = rigid_fit(X[ok], Y, w)
            if np.allclose(Tn, T, atol=1e-9):
                return Tn, ""
            T = Tn
        return T, ""

    def _residuals(self, T: np.ndarray, X: np.ndarray, obs: list, ids: dict) -> dict:
        """The residual rows (guide Figure 31), the fit's summary, the unmatched targets and the control
        points not seen, after the fit T."""
        j = self._match(T, X)
        ok = np.nonzero(j >= 0)[0]
        D = _apply(T, X[ok]) - self.Xk[j[ok]]
        rows = []
        for i, jj, d in zip(ok, j[ok], D):
            s, k, t, _, C = obs[i]
            Cc = T[:3, :3] @ C @ T[:3, :3].T + self.points[jj].sigma ** 2 * np.eye(3)
            rows.append(
                {
                    "target": self.points[jj].name,
                    "scan": ids.get(s, scan_id(s)),
                    "id": f"{s}:{k}",
                    "used": True,
                    "kind": t.kind_name,
                    "n_points": t.n_points,
                    "dX": float(d[0]),
                    "dY": float(d[1]),
                    "dZ": float(d[2]),
                    "dist": float(np.linalg.norm(d)),
                    "sigma_dist": float(np.sqrt(np.trace(Cc))),
                    "method": "d = T_control_project T_project_scan p_scan - X_known (control frame, m); "
                    "sigma_dist = sqrt(trace(C_target + sigma_cp^2 I)) without the fit's own share",
                }
            )
        n = len(rows)
        return {
            "rows": rows,
            "table": control_point_table(rows),
            "ok": True,
            "fit": {
                "n": n,
                "n_distinct": len({r["target"] for r in rows}),
                "parameters": 6,
                "redundancy": 3 * n - 6,
                "T_control_project": T,
                "translation_m": T[:3, 3].tolist(),
                "rotation_deg": np.degrees(rpy_of(T)).tolist(),
                "rms_m": float(np.sqrt(np.mean(np.sum(D**2, axis=1)))),
                "method": "weighted least-squares rigid transform (Horn/Kabsch), weights 1 / (trace(C_target)/3 "
                "+ sigma_cp^2); redundancy = 3 n - 6",
            },
            "unmatched_targets": [
                {
                    "scan": ids.get(obs[i][0], scan_id(obs[i][0])),
                    "kind": obs[i][2].kind_name,
                    "X_control": _apply(T, X[i : i + 1])[0].tolist(),
                }
                for i in range(len(obs))
                if j[i] < 0
            ],
            "not_seen": [c.name for jj, c in enumerate(self.points) if jj not in set(j[ok].tolist())],
        }
