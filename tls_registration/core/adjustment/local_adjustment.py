"""Local adjustment (sequential least squares): the scans added since the last full adjustment, adjusted
with the observations that touch them and what the full adjustment knows of their neighbours.

Model.  The full adjustment of the network's observations ``O`` gives the solution ``x0`` with the
cofactor matrix ``Q_xx`` (:mod:`.marginals`).  New observations ``N`` (registrations and inclinations of the
new scans ``L``) touch ``L`` and some scans of the network, the references ``R`` (and the inclinations'
parameters: the common tilt, an inclinometer offset).  For the least-squares solution of ``O + N`` on
``(R, L)`` the observations ``O`` enter only through the marginal of ``x0`` on ``R``: its values and
joint covariance ``C_RR``.  So the local adjustment - unknowns ``R`` and ``L``, observations ``N`` and one
:class:`.observations.PosePrior` ``(x0_R, C_RR)`` - gives the full adjustment's poses and covariances of
``L`` and ``R`` (exactly for linear observation equations, to first order here), the partial
redundancies and normalised residuals of ``N``, and ``v^T P v`` and ``n - u`` of the full adjustment as
``Omega_0 + Omega_local`` and ``f_0 + f_local`` (the global test of the whole network).  What it does not
update: the scans of the network beyond ``R`` (they keep the full adjustment's poses and covariances) and
the quality measures of ``O``.  That is honest while the new observations agree with the network and move
it little, and wrong after a loop closure (the loop's misclosure spreads over the loop, the covariances
along it shrink) or a blunder: :func:`local_adjustment` says when a full adjustment is needed instead
(:class:`LocalVerdict`):

* the prior's test: ``T = v^T Q_vv^+ v`` of the prior (the references moved against their covariance)
  over chi2(rank) at ``alpha0``: the new observations do not agree with the network (a misclosure);
* a new observation's normalised residual over the critical value: a blunder for data snooping to find
  in the full adjustment;
* a loop closes: two references more than :data:`LOOP_LINKS` registrations apart in the network;
* a reference moved by more than :data:`MOVE_TOL_M` / :data:`ROT_TOL_RAD` or, larger,
  :data:`MOVE_TOL_SIGMA` of its stated sigma (what the full adjustment would move beyond it is not
  updated), or its stationing sigma shrank by more than
  :data:`SHRINK_TOL` (a loop closed: the network's accuracy changed);
* the network changed otherwise since the full adjustment (an observation removed, disabled or put back,
  an observation between old scans, one not a registration or inclination, an unknown parameter, a
  reference the full adjustment did not connect to the datum), Gauss-Newton did not converge, or the
  local network has a datum defect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .observations import PosePrior

__all__ = [
    "FullSnapshot",
    "LocalVerdict",
    "local_adjustment",
    "LOOP_LINKS",
    "MOVE_TOL_M",
    "MOVE_TOL_SIGMA",
    "ROT_TOL_RAD",
    "SHRINK_TOL",
]

#: a reference may move by at most this in a local adjustment (m; the full adjustment would move the network
#: beyond it by less), else a full adjustment runs
MOVE_TOL_M = 2e-3
#: ... and turn by at most this (rad, the rotation matrix entries; 2 mm at 10 m)
ROT_TOL_RAD = 2e-4
#: ... or, larger, by at most this fraction of its stated sigma (position: sqrt trace C_tt; rotation: the
#: largest sigma of its three angles): the rest of the network would move by about as much, far inside
#: its stated accuracy
MOVE_TOL_SIGMA = 0.1
#: ... and its stationing sigma (sqrt trace of the position covariance) shrink by at most this fraction
SHRINK_TOL = 0.1
#: a loop closes when two references of the new scans are more than this many registrations apart in the
#: network of the full adjustment (then its misclosure spreads over the scans between them)
LOOP_LINKS = 3
#: the id of the prior in the local adjustment
PRIOR_ID = "network of the last full adjustment"
#: the observation kinds a local adjustment takes (anything else: a full adjustment)
LOCAL_KINDS = ("registration", "inclination")


@dataclass
class FullSnapshot:
    """What a local adjustment needs of the last full adjustment of ``ba``: its poses and parameters, its
    covariances (the Marginals of its last solve), the blocks of its unknowns, its fixed and unconnected
    scans, the observations it used, and its ``v^T P v`` and ``n - u``."""

    poses: dict
    offsets: dict
    marginals: object
    blocks_scan: dict
    blocks_par: dict
    fixed: set
    unconnected: set
    active_ids: frozenset
    rejected: frozenset
    n_put: int
    omega: float
    dof: int
    n_scans: int
    sigma_pos: dict = field(default_factory=dict)  # scan -> sqrt(trace C_tt) of the full adjustment
    sigma_rot: dict = field(default_factory=dict)  # scan -> the largest sigma of its rotation (rad)
    adjacency: dict | None = None  # scan -> the scans its registrations reach (built at the first local one)
    columns: dict = field(default_factory=dict)  # block -> its 6 columns of s^2 Q_xx (computed once)

    def neighbours(self, ba) -> dict:
        """The registration graph of the full adjustment (its observations do not change while this
        snapshot is used: a local adjustment checks that)."""
        if self.adjacency is None:
            adj: dict = {}
            for o in ba.obs.values():
                if o.kind == "registration" and o.id in self.active_ids:
                    adj.setdefault(o.i, set()).add(o.j)
                    adj.setdefault(o.j, set()).add(o.i)
            self.adjacency = adj
        return self.adjacency

    def joint_covariance(self, blocks: list) -> np.ndarray:
        """``s^2 Q_xx`` of the full adjustment on ``blocks`` (6m x 6m), each block's columns computed once
        (6 solves with its factor) and kept: the references of the next local adjustments are mostly the
        same scans."""
        B = 6
        m = len(blocks)
        C = np.zeros((B * m, B * m))
        for j, bp in enumerate(blocks):
            col = self.columns.get(bp)
            if col is None:
                col = self.columns[bp] = self.marginals.covariance_columns(int(bp))
            for i, a in enumerate(blocks):
                C[i * B : i * B + B, j * B : j * B + B] = col[int(a) * B : int(a) * B + B]
        return 0.5 * (C + C.T)

    @classmethod
    def of(cls, ba, res) -> FullSnapshot | None:
        unk = getattr(ba, "last_unknowns", None)
        if ba.marginals is None or unk is None:
            return None
        return cls(
            poses={k: T.copy() for k, T in ba.poses.items()},
            offsets={k: np.asarray(v, float).copy() for k, v in ba.offsets.items()},
            marginals=ba.marginals,
            blocks_scan=dict(unk.blocks_scan),
            blocks_par=dict(unk.blocks_par),
            fixed=set(unk.fixed),
            unconnected={u["scan"] for u in res.unconnected},
            active_ids=frozenset(o.id for o in ba.active()),
            rejected=frozenset(ba.rejected),
            n_put=ba.observations_added,
            omega=float(res.global_test.get("value", 0.0) or 0.0) * ba.sigma0_prior**2,
            dof=int(res.redundancy["n_minus_u"]),
            n_scans=len(unk.blocks_scan) + len(unk.fixed),
            sigma_pos={k: math.sqrt(max(float(np.trace(C[:3, :3])), 0.0)) for k, C in res.pose_cov.items()},
            sigma_rot={k: math.sqrt(max(float(np.max(np.diag(C)[3:])), 0.0)) for k, C in res.pose_cov.items()},
        )


@dataclass
class LocalVerdict:
    """Whether the local adjustment stands (``ok``) or a full adjustment is needed, and why."""

    ok: bool
    reason: str = ""
    record: dict = field(default_factory=dict)


def _full(reason: str) -> tuple[None, None, LocalVerdict]:
    return None, None, LocalVerdict(False, reason)


def _far_references(R: list, adj: dict):
    """Two of the references ``R`` more than :data:`LOOP_LINKS` registrations apart in the registration
    graph ``adj`` (a breadth-first search of that depth from each), or None."""
    if len(R) < 2:
        return None
    for n, a in enumerate(R[:-1]):
        seen, front = {a}, [a]
        for _ in range(LOOP_LINKS):
            front = [b for x in front for b in adj.get(x, ()) if b not in seen]
            seen.update(front)
        for b in R[n + 1 :]:
            if b not in seen:
                return a, b
    return None


def local_adjustment(ba, snap: FullSnapshot):
    """The local adjustment of the scans ``ba`` gained since ``snap`` (module docstring): (result, the local
    BlockAdjustment, verdict); result and local adjustment None when the verdict asks for a full one.
    ``ba`` is not changed; the result's poses of the new scans are the ones to keep."""

    active = ba.active()
    if snap.rejected != frozenset(ba.rejected):
        return _full("data snooping's removals changed since the full adjustment")
    new = [o for o in active if o.id not in snap.active_ids]
    if len(active) - len(new) != len(snap.active_ids):
        return _full("an observation of the full adjustment was removed or disabled")
    if not new:
        return _full("no new observation")
    if any(ba._seq.get(o.id, 0) <= snap.n_put for o in new):
        return _full("an earlier observation was put back")
    if any(o.kind not in LOCAL_KINDS for o in new):
        return _full("a new observation of a kind the local adjustment does not take")
    old = set(snap.blocks_scan) | snap.fixed
    L = [k for k in dict.fromkeys(k for o in new for k in o.scans) if k not in old]
    if not L:
        return _full("a new observation between scans of the full adjustment (a loop or a retry)")
    Ls = set(L)
    if any(o.kind == "registration" and not (set(o.scans) & Ls) for o in new):
        return _full("a new registration between scans of the full adjustment (a loop or a retry)")
    # (a scan with an observation of the full adjustment was one of its unknowns: not in L)
    R = [k for k in dict.fromkeys(k for o in new for k in o.scans) if k not in Ls]
    if not R:
        return _full("the new scans are not connected to the network (an island)")
    if any(k in snap.unconnected for k in R):
        return _full("a reference was not connected to the datum in the full adjustment")
    far = _far_references(R, snap.neighbours(ba))
    if far is not None:
        return _full(f"a loop closes: scans {far[0]} and {far[1]} are more than {LOOP_LINKS} registrations apart")
    est = {k for k in ba.offsets if k not in ba.offsets_fixed}
    P = list(dict.fromkeys(p for o in new if o.kind == "inclination" for p in (o.offset, o.common) if p in est))
    if any(p not in snap.blocks_par for p in P):
        return _full("an inclination parameter is estimated now but was not in the full adjustment")
    free = [k for k in R if k not in snap.fixed]
    blocks = [snap.blocks_scan[k] for k in free] + [snap.blocks_par[p] for p in P]
    C = snap.joint_covariance(blocks)
    # every component of a scan's block, the first two of a parameter's (the rest is padding)
    keep = list(range(6 * len(free))) + [6 * len(free) + 6 * n + c for n in range(len(P)) for c in (0, 1)]
    C = C[np.ix_(keep, keep)]
    loc = ba.empty_like()
    # the datum of the full adjustment: where the prior leaves a direction free (the levelled datum scan's
    # position and heading, held by minimal constraints) the same constraints hold it; elsewhere the prior
    # holds every direction and there is no defect
    loc.set_datum(ba.datum, ba.datum_scan)
    for k in R:
        loc.add_scan(k, snap.poses[k])
        if k in snap.fixed:
            loc.freeze(k, snap.poses[k])
    for k in L:
        loc.add_scan(k, ba.poses.get(k))
    for key in {p for o in new if o.kind == "inclination" for p in (o.offset, o.common) if p is not None}:
        if key in ba.offsets:
            loc.offsets[key] = np.asarray(snap.offsets.get(key, ba.offsets[key]), float).copy()
            if key not in P:
                loc.offsets_fixed.add(key)
                loc.offsets[key] = np.zeros(2)
    loc.common_tilts = set(ba.common_tilts) & set(P)
    for o in new:
        loc.add_observation(o)
    if free or P:
        T0 = np.stack([snap.poses[k] for k in free]) if free else np.zeros((0, 4, 4))
        p0 = np.stack([snap.offsets[p][:2] for p in P]) if P else np.zeros((0, 2))
        lam, V = np.linalg.eigh(0.5 * (C + C.T))
        held = lam > 1e-12 * max(float(lam.max()), 1e-30)
        U = None if held.all() else V[:, held]
        cov = 0.5 * (C + C.T) if U is None else np.diag(lam[held])
        loc.add_observation(PosePrior(PRIOR_ID, tuple(free), T0, tuple(P), p0, cov, U))
    try:
        res = loc.solve(snooping=False)
    except (np.linalg.LinAlgError, ValueError) as e:
        return _full(f"the local adjustment failed: {e}")
    if not res.converged or res.warnings:
        return _full("the local adjustment: " + ("; ".join(res.warnings) or "not converged"))
    crit = ba.critical_w
    prior = res.observations.get(PRIOR_ID)
    if prior is not None:
        gt = prior.group_test
        if gt.get("threshold") is not None and gt["value"] > gt["threshold"]:
            return _full(
                f"the new observations disagree with the network (the references' test T = {gt['value']:.1f} > "
                f"{gt['threshold']:.1f}, {gt['dof']} dof: a misclosure)"
            )
    for o in res.observations.values():
        if o.id != PRIOR_ID and np.isfinite(o.w_max) and o.w_max > crit:
            return _full(f"{o.id}: |w| = {o.w_max:.2f} > {crit:.2f} (for data snooping in the full adjustment)")
    for k in free:
        T, T0 = res.poses[k], snap.poses[k]
        dt = float(np.linalg.norm(T[:3, 3] - T0[:3, 3]))
        dr = float(np.max(np.abs(T[:3, :3] - T0[:3, :3])))
        tol_t = max(MOVE_TOL_M, MOVE_TOL_SIGMA * snap.sigma_pos.get(k, 0.0))
        tol_r = max(ROT_TOL_RAD, MOVE_TOL_SIGMA * snap.sigma_rot.get(k, 0.0))
        if dt > tol_t or dr > tol_r:
            return _full(f"reference {k} moved by {1e3 * dt:.2f} mm / {dr:.1e} rad (over the local tolerance)")
        s_new = math.sqrt(max(float(np.trace(res.pose_cov[k][:3, :3])), 0.0))
        s_old = snap.sigma_pos.get(k)
        if s_old and s_new < (1.0 - SHRINK_TOL) * s_old:
            return _full(
                f"reference {k}'s stationing sigma shrank from {1e3 * s_old:.2f} to {1e3 * s_new:.2f} mm (a loop)"
            )
    # the whole network's global test: Omega_0 + Omega_local over f_0 + f_local
    from .quality import global_test

    s0 = ba.sigma0_prior
    om_loc = float(res.global_test.get("value", 0.0) or 0.0) * s0**2
    gtest, vf, _ = global_test(snap.omega + om_loc, snap.dof + int(res.redundancy["n_minus_u"]), s0, ba.alpha)
    gtest["method"] += (
        "; the full adjustment's v^T P v and n - u plus the local adjustment's (sequential least squares)"
    )
    res.global_test, res.variance_factor = gtest, vf
    res.mode = "local"
    record = {
        "new_scans": [str(k) for k in L],
        "references": [str(k) for k in R],
        "parameters": [str(p) for p in P],
        "prior_test": None if prior is None else prior.group_test,
        "method": "local adjustment: the scans since the last full adjustment with their observations, "
        "the references held by their joint covariance from it (sequential least squares); the other scans "
        "keep the full adjustment's poses and covariances",
    }
    res.observations.pop(PRIOR_ID, None)
    for k in R:  # the references keep the full adjustment's figures (the rest of the network is not updated)
        res.poses.pop(k, None)
        res.pose_cov.pop(k, None)
        res.stationing.pop(k, None)
    res.dead_ends = [d for d in res.dead_ends if d["scan"] in Ls]
    res.unconnected = [d for d in res.unconnected if d["scan"] in Ls]
    return res, loc, LocalVerdict(True, "", record)
