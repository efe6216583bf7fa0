"""External reliability in the crew's units: how far the scans would move if one observation were left out
of the adjustment (or, for one data snooping removed, put back in).

The crew does not act on a normalised residual; it acts when a doubtful observation matters for the
result. That is the change of the adjusted poses when the observation is removed (its *influence*, the
empirical counterpart of Baarda's external reliability), compared with the required stationing accuracy.

With the adjustment linearised at its solution (``v`` predicted minus observed, ``A_i`` the observation's
Jacobian, ``C_i`` its covariance, ``N^-1`` the datum-transformed inverse of the normal matrix of the last
solve, whose columns :class:`.marginals.Marginals` gives):

* an observation in the solution, removed:  ``dx = N^-1 A_i^T (C_i - A_i N^-1 A_i^T)^-1 v_i``
  (``C_i - A_i N^-1 A_i^T = C_vv,ii``; singular when nothing else determines what the observation
  determines: then its removal leaves the network undetermined, reported as such),
* an observation not in the solution (removed by data snooping), put back:
  ``dx = -N^-1 A_i^T (C_i + A_i N^-1 A_i^T)^-1 v_i``.

Both are one exact rank-d update of the linearised least-squares solution (Sherman-Morrison-Woodbury);
``dx`` holds, per scan, the project-frame perturbation ``(dt, dphi)`` of its pose; the effect on a scan
is ``1000 |dt|`` mm (the stationing accuracy's measure) and ``|dphi|`` in mgon. Cost: 6 solves with the
last factor per unknown block the observation touches. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .quality import RHO_MGON

__all__ = ["RemovalEffect", "removal_effect"]

B = 6
#: below this eigenvalue of the observation's redundancy matrix, nothing else determines what it determines
R_SINGULAR = 1e-6


@dataclass
class RemovalEffect:
    """How far each scan of the last solve moves when the observation ``oid`` is removed (``put_back``:
    when it, a removed observation, is put back)."""

    oid: str
    put_back: bool
    #: False: nothing else determines what the observation determines (removing it leaves scans free)
    determined: bool = True
    position_mm: dict = field(default_factory=dict)  # scan -> 1000 |dt|
    orientation_mgon: dict = field(default_factory=dict)  # scan -> |dphi| in mgon

    @property
    def worst(self) -> tuple:
        """(scan, mm) of the scan that moves most; (None, 0.0) when none moves."""
        if not self.position_mm:
            return None, 0.0
        k = max(self.position_mm, key=lambda s: self.position_mm[s])
        return k, float(self.position_mm[k])

    def as_values(self) -> dict:
        """The figures for a status record (strings, as diagnostic values are)."""
        k, mm = self.worst
        out = {
            "effect_determined": "true" if self.determined else "false",
            "effect_kind": "put back" if self.put_back else "removed",
        }
        if self.determined and k is not None:
            out["effect_mm"] = f"{mm:.3f}"
            out["effect_scan"] = str(k)
            out["effect_mgon"] = f"{max(self.orientation_mgon.values()):.3f}"
        return out


def removal_effect(ba, oid: str, put_back: bool | None = None) -> RemovalEffect | None:
    """The effect on the poses of removing the observation ``oid`` from the last solve of the block
    adjustment ``ba`` (or of putting it back when it is not in that solve; ``put_back`` forces the case).
    None when there is no last solve, the observation is unknown or touches no scan of the solve."""
    marg = getattr(ba, "marginals", None)
    o = ba.obs.get(oid) if hasattr(ba, "obs") else None
    if marg is None or o is None or not o.scans or any(k not in ba.poses for k in o.scans):
        return None
    if put_back is None:
        put_back = not o.enabled or oid in getattr(ba, "rejected", {})
    targets = dict(getattr(ba, "targets", {})) | dict(getattr(ba, "offsets", {}))
    try:
        g = type(o).linearise([o], ba.poses, targets, marg.blocks_scan, {})
    except (KeyError, ValueError):
        return None
    if g is None:
        return None
    v, C = g.v[0], g.C[0]
    G = np.zeros((marg.nblk * B, g.d))  # N^-1 A_i^T
    for blocks, J in g.slots:
        b = int(blocks[0])
        if b < 0:
            continue
        G += (marg.covariance_columns(b) / marg.scale) @ J[0].T
    if not np.any(G):
        return None
    AG = np.zeros((g.d, g.d))  # A_i N^-1 A_i^T
    for blocks, J in g.slots:
        b = int(blocks[0])
        if b >= 0:
            AG += J[0] @ G[b * B : b * B + B]
    AG = 0.5 * (AG + AG.T)
    eff = RemovalEffect(oid, bool(put_back))
    if put_back:
        dx = -G @ np.linalg.solve(C + AG, v)
    else:
        Cvv = C - AG
        # redundancy matrix C^-1/2 C_vv C^-1/2: an eigenvalue ~ 0 is a direction only this observation fixes
        L = np.linalg.cholesky(0.5 * (C + C.T))
        Li = np.linalg.inv(L)
        red = np.linalg.eigvalsh(Li @ Cvv @ Li.T)
        if red.min() < R_SINGULAR:
            eff.determined = False
            return eff
        dx = G @ np.linalg.solve(Cvv, v)
    for k, b in marg.blocks_scan.items():
        d = dx[b * B : b * B + B]
        eff.position_mm[k] = float(1000.0 * np.linalg.norm(d[:3]))
        eff.orientation_mgon[k] = float(RHO_MGON * np.linalg.norm(d[3:]))
    for k in getattr(marg, "fixed", ()):
        eff.position_mm.setdefault(k, 0.0)
        eff.orientation_mgon.setdefault(k, 0.0)
    return eff
