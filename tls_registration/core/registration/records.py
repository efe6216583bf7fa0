"""What the registration stage reports: one pairwise registration, the outcome of a new scan (every
pair tried, accepted or not, with reasons) and the ``/tls/network/status`` record of a pair."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import icp
from ..scan import status_record


@dataclass
class PairwiseRegistration:
    """One pairwise registration ``T_a_b`` (x_a = T_a_b x_b): scan B (new) into scan A (registered)."""

    a: int
    b: int
    result: icp.RegistrationResult
    start: str = ""  # where the ICP started: 'relative' (relative prior + network), 'absolute', 'global'
    noise_m: float | None = None  # the noise the ICP's thresholds and covariance used (core/noise.py)
    noise_note: str | None = None  # a configured icp.noise_m far from the measured noise

    @property
    def name(self) -> str:
        return f"registration scan_{self.a:04d}->scan_{self.b:04d}"


@dataclass
class RegistrationOutcome:
    """The outcome of registering a new scan: every pair tried, the pose (from the best accepted pair, else
    None) and why not, the candidate neighbours by overlap (scan, shared fraction)."""

    index: int
    pairs: list[PairwiseRegistration] = field(default_factory=list)
    T_project_scan: np.ndarray | None = None
    candidates: list[tuple[int, float]] = field(default_factory=list)
    reason: str = ""
    datum: bool = False  # the first scan: it defines the project frame, nothing to register
    # islands (scans placed by their prior only) registered against this scan once it was placed in the
    # network: pairs (a = this scan, b = the island), accepted or not
    retries: list[PairwiseRegistration] = field(default_factory=list)
    # 1: the scan's registration from its own prior; 2, 3, ...: registered again from a manual
    # prealignment (RegistrationStage.retry); the records carry it, so that the block adjuster replaces
    # the registrations of the earlier attempt (core/network/building.py supersede_registrations)
    attempt: int = 1

    @property
    def accepted(self) -> list[PairwiseRegistration]:
        return [p for p in self.pairs if p.result.accepted]


def pairs_text(pairs: list[PairwiseRegistration]) -> str:
    """The pairs tried and why each was not taken, for a reason text."""
    return "; ".join(f"against scan_{p.a:04d}: {', '.join(p.result.reasons) or p.result.status}" for p in pairs)


def pair_record(pair: PairwiseRegistration, stamp_ns: int, attempt: int = 1) -> dict:
    """The ``/tls/network/status`` entry of a pairwise registration as the ICP stage decided it; the
    block adjuster builds its network from these records plus the ``/tls/registrations`` poses.
    ``t_a_b_m``: the translation found (m, 0.1 um), with which the block adjuster pairs the record with its
    /tls/registrations message (two topics: their order is not guaranteed); ``attempt``: see
    :class:`RegistrationOutcome`."""
    r = pair.result
    s = r.sigmas
    values = {
        "icp_status": r.status,
        "overlap": f"{r.overlap_fraction:.3f}",
        "correspondences": r.n_correspondences,
        "rms_mm": f"{1000 * r.rms_m:.3f}",
        "iterations": r.iterations,
        "converged": r.converged,
        "sigma_xyz_mm": " ".join(f"{1000 * x:.3f}" for x in s[:3]),
        "sigma_rpy_deg": " ".join(f"{np.degrees(x):.5f}" for x in s[3:]),
        "covariance_inflation": f"{r.inflation:.2f}",
    }
    t = np.asarray(r.T, float)[:3, 3] if r.T is not None else None
    if t is not None and np.all(np.isfinite(t)):
        values["t_a_b_m"] = " ".join(f"{x:.7f}" for x in t)
    if r.prior_chi2 is not None and np.isfinite(r.prior_chi2):
        values["prior_chi2"] = f"{r.prior_chi2:.4g}"  # the prior's test (6 dof): how far the prior is off
    if attempt > 1:
        values["attempt"] = int(attempt)
    if pair.start:
        values["start"] = pair.start
    if pair.noise_m is not None:
        values["noise_mm"] = f"{1000 * pair.noise_m:.3f}"
    if pair.noise_note:
        values["noise_note"] = pair.noise_note
    for k, w in enumerate(r.weak_directions):
        values[f"weak_direction_{k}"] = w["text"]
    reason = (
        "; ".join(r.reasons)
        if r.reasons
        else (f"overlap {r.overlap_fraction:.0%}, RMS {1000 * r.rms_m:.2f} mm, {r.n_correspondences} correspondences")
    )
    if pair.noise_note:
        reason += "; " + pair.noise_note
    return status_record(pair.name, r.status, reason, "icp_registration", stamp_ns, values)
