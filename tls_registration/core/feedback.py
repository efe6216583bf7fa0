"""The one feedback loop: what the block adjustment's results change in the stages that start from
registered poses (docs/ARCHITECTURE.md "The one feedback loop"), offline and in the graph alike.

- :class:`PoseUpdates`: which adjusted poses are passed back to the prealignment filter and the ICP
  stage (new, or moved beyond a tolerance), and which are detached (failed after they had a pose).
- :func:`detached_scans`, :func:`failed_scans`: the scans a ``/tls/network/status`` message reports
  failed, by the block adjuster or by any stage.
- :class:`PreviousScanWait`: the graph's order, as offline where the adjustment after scan k-1 comes
  before the prior and the registration of scan k.
- :func:`relative_of`: the prior relative to the scan it was carried from, as the ICP start takes it.
"""

from __future__ import annotations

import time

import numpy as np

from .output_policy import OutputPolicy
from .scan import is_scan_id, scan_index


class PoseUpdates:
    """Which adjusted poses to pass on to the prealignment filter and the registration stage.

    The block adjustment re-solves the whole network after every scan, but a new scan moves only its
    neighbourhood (all of it only when a loop closes).
    Passing every pose on each time re-anchored every scan and re-processed the filter from the first
    scan: a per-scan cost growing with the campaign. A pose is passed on when it is new or moved by
    more than ``tol_m`` / ``tol_rad`` since it was last passed on (defaults: 0.1 mm, 5 urad = 0.15 mm
    at 30 m, far below the prior's and the ICP's uncertainty). /tls/scan_poses carries these poses (and
    every pose in the full snapshots, which the receivers' own PoseUpdates then pass over)."""

    def __init__(self, tol_m: float = 1e-4, tol_rad: float = 5e-6):
        self.tol_m, self.tol_rad = float(tol_m), float(tol_rad)
        self.last: dict[int, np.ndarray] = {}

    @classmethod
    def from_params(cls, params: dict | None) -> PoseUpdates:
        """The tolerance of ``outputs.pose_tolerance_m`` / ``pose_tolerance_rad``: the block adjuster
        publishes on /tls/scan_poses the poses that moved by more than it, and the stages (offline and in
        the prealignment and ICP nodes) pass on those that moved by more than it: one tolerance for both."""
        policy = OutputPolicy.from_params(params)
        return cls(policy.pose_tolerance_m, policy.pose_tolerance_rad)

    def changed(self, index: int, T: np.ndarray) -> bool:
        """True (and remembered) if ``T`` is new for this scan or moved beyond the tolerance."""
        T = np.asarray(T, float)
        old = self.last.get(index)
        if old is not None:
            dR = old[:3, :3].T @ T[:3, :3]
            ang = float(np.arccos(np.clip(0.5 * (np.trace(dR) - 1.0), -1.0, 1.0)))
            if np.linalg.norm(T[:3, 3] - old[:3, 3]) <= self.tol_m and ang <= self.tol_rad:
                return False
        self.last[index] = T.copy()
        return True

    def detached(self, index: int) -> bool:
        """Scan ``index``, passed on before, is now failed in the block adjustment (its registrations
        removed as blunders): forgotten here, so that a pose it gets again is passed on. True if it had one."""
        return self.last.pop(index, None) is not None


def relative_of(prior):
    """The prior relative to its predecessor as RegistrationStage.register takes it: (p, T_p_b, cov_p_b),
    or None (the first scan, or a prior without one)."""
    p = getattr(prior, "relative_to", None)
    if p is None or getattr(prior, "T_relative", None) is None or getattr(prior, "relative_cov", None) is None:
        return None
    return int(p), np.asarray(prior.T_relative, float), np.asarray(prior.relative_cov, float)


def _failed_scans(records: list[dict], stage: str | None = None) -> list[int]:
    """The scans (in record order) that a ``/tls/network/status`` snapshot reports failed, by ``stage``
    (its hardware_id) or by any stage - or placed by their prior only (the block adjuster's value
    ``placed_by`` 'prior': flagged, but no adjusted pose will come for them either)."""
    out = []
    for r in records:
        name = str(r.get("name", ""))
        v = r.get("values", {})
        gone = v.get("status") == "failed" or (
            v.get("placed_by") == "prior" and r.get("hardware_id") == "block_adjuster"
        )
        if gone and (stage is None or r.get("hardware_id") == stage) and is_scan_id(name):
            out.append(scan_index(name))
    return out


def detached_scans(records: list[dict]) -> list[int]:
    """The scans a ``/tls/network/status`` snapshot of the block adjuster reports failed or placed by their
    prior only (value ``placed_by`` 'prior': not connected to the datum): the nodes that keep registered
    poses (prealignment, ICP) detach them as the offline ``Session`` does after each adjustment
    (app/session.py)."""
    return _failed_scans(records, "block_adjuster")


def failed_scans(records: list[dict]) -> set[int]:
    """The scans a ``/tls/network/status`` message reports failed by any stage (ingest, prealignment, ICP
    registration, block adjustment): they will get no registered pose for now, so the prealignment node
    does not wait for one before the next prior (offline the next prior comes after them too)."""
    return set(_failed_scans(records))


class PreviousScanWait:
    """The wait of a node for the previous scan's adjustment, as offline where the adjustment after scan
    k-1 comes before the prior and the registration of scan k: ready once that scan is placed (its pose
    on /tls/scan_poses), known not placed (reported failed by any stage, :func:`failed_scans`, or failed
    in this node) or after ``wait_s``. Used by the prealignment and ICP nodes."""

    def __init__(self, wait_s: float = 30.0):
        self.wait_s = float(wait_s)
        self.placed: set[int] = set()
        self.failed: set[int] = set()

    def placed_now(self, index: int) -> bool:
        """Scan ``index`` has a pose from the adjustment; True the first time."""
        new = index not in self.placed
        self.placed.add(index)
        return new

    def note_failures(self, records: list[dict]) -> bool:
        """The scans a /tls/network/status message reports failed; True if any is new."""
        new = failed_scans(records) - self.failed
        self.failed |= new
        return bool(new)

    def ready(self, prev: int | None, since: float) -> bool:
        """Whether a scan whose predecessor is ``prev`` (None: none) and that has waited since ``since``
        (time.monotonic()) may go on."""
        return prev is None or prev in self.placed or prev in self.failed or time.monotonic() - since >= self.wait_s
