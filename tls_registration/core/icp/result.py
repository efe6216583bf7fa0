"""The outcome of a pairwise registration (:class:`RegistrationResult`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RegistrationResult:
    """Outcome of :func:`register`.

    T: 4x4 ``T_target_source`` (x_target = T x_source).  covariance: 6x6 (x, y, z, rx, ry, rz; m, rad)
    parent-frame perturbation in the target frame.  status: 'accepted' | 'flagged' | 'rejected'
    (accepted is False only for 'rejected').  reasons: plain-words findings with numbers.
    overlap_fraction: matched / all source samples; area_overlap_fraction: the same weighted by the surface
    area each sample stands for (nan when not known).  rms_m: RMS point-to-plane residual of the
    matched samples (voxel centroids).  information_eigenvalues: of the scaled information matrix
    (1/m^2, rotations as arc at lever_arm_m).  weak_directions: dicts with axis, kind, sigma (m or
    rad), sigma_metric_m, text.  covariance_textbook: ``s0^2 H^-1`` of the data.  inflation: see the
    package docstring.  correspondence_distance_m: the fine stage's last search distance (the final
    correspondences are the nearest planes within it).  sigmas: sqrt(diag(covariance)).
    """

    T: np.ndarray
    covariance: np.ndarray
    accepted: bool
    status: str
    reasons: list[str] = field(default_factory=list)
    overlap_fraction: float = 0.0
    area_overlap_fraction: float = float("nan")
    n_correspondences: int = 0
    n_samples: int = 0
    rms_m: float = float("nan")
    iterations: int = 0
    converged: bool = False
    information_eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(6))
    weak_directions: list[dict] = field(default_factory=list)
    condition_number: float = float("inf")
    lever_arm_m: float = 0.0
    inflation: float = 1.0
    covariance_textbook: np.ndarray | None = None
    freespace_fraction: float = float("nan")
    prior_chi2: float | None = None
    perturb_jumps: list[dict] = field(default_factory=list)
    correspondence_distance_m: float = float("nan")
    time_s: float = 0.0

    @property
    def sigmas(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def summary(self) -> str:
        s = self.sigmas
        return (
            f"{self.status}: overlap {self.overlap_fraction:.0%}, {self.n_correspondences} corr, "
            f"rms {self.rms_m * 1e3:.2f} mm, sigma t ({s[0] * 1e3:.2f}, {s[1] * 1e3:.2f}, {s[2] * 1e3:.2f}) mm, "
            f"r ({np.degrees(s[3]):.4f}, {np.degrees(s[4]):.4f}, {np.degrees(s[5]):.4f}) deg, "
            f"{self.iterations} it" + ("" if not self.reasons else "; " + "; ".join(self.reasons))
        )
