"""The network's records: every scan and registration with its status, the network state an adjustment
returns, and one adjustment's outcome indexed for the status updates."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..adjustment import AdjustmentResult
from ..scan import registration_name, scan_id


@dataclass
class ScanState:
    index: int
    stamp_ns: int
    status: str = "pending"
    reason: str = ""
    T: np.ndarray | None = None
    covariance: np.ndarray | None = None
    prior_T: np.ndarray | None = None
    prior_cov: np.ndarray | None = None
    sigma_position_mm: float | None = None
    sigma_orientation_mgon: float | None = None
    notes: list[str] = field(default_factory=list)
    stage_failed: bool = False  # failed by ingest / prealignment / ICP: final; else recomputed per solve
    placed_by: str = ""  # 'prior': not connected to the datum, placed by its (or its component's) prior
    # the prior is absolute (a manual prior: its error against the plan's frame, not the project frame's;
    # by_prior.against_project_frame)
    prior_absolute: bool = False

    @property
    def id(self) -> str:
        return scan_id(self.index)


@dataclass
class RegistrationState:
    a: int
    b: int
    T: np.ndarray
    covariance: np.ndarray
    stamp_ns: int
    status: str
    reason: str
    icp: dict = field(default_factory=dict)
    redundancy_mean: float | None = None
    redundancy: list | None = None
    residuals: list | None = None
    w_max: float | None = None
    values: dict = field(default_factory=dict)
    #: how far the scans move when it is removed, or put back when removed (core/adjustment/reliability.py)
    effect: object = None

    @cached_property
    def name(self) -> str:
        """Its name (a and b are fixed once made; formatted once: every adjustment looks it up for every
        registration)."""
        return registration_name(self.a, self.b)


@dataclass
class AdjustmentOutcome:
    """One adjustment's result (None: nothing adjusted) indexed for the status updates: the ids data
    snooping removed, its records by id, the dead ends and the unconnected scans by scan."""

    res: AdjustmentResult | None
    removed: set
    snoop_by_id: dict
    dead_ends: dict
    unconnected: dict

    @classmethod
    def of(cls, res: AdjustmentResult | None) -> AdjustmentOutcome:
        return cls(
            res,
            set(res.rejected) if res else set(),
            {e.get("id"): e for e in (res.snooping if res else [])},
            {d["scan"]: d for d in (res.dead_ends if res else [])},
            {d["scan"]: d for d in (res.unconnected if res else [])},
        )


@dataclass
class NetworkState:
    scans: list[ScanState]
    registrations: list[RegistrationState]
    global_test: dict
    adjustment: dict
