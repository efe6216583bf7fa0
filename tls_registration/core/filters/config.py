"""Settings of the ingest filters (:class:`FilterConfig`), the filter names in their order and the code
each filter writes for the points it removes (``k + 1`` for ``FILTER_NAMES[k]``, 0 = kept)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..config import load_section
from ..config_ranges import FILTER_RANGES

FILTER_NAMES = ("invalid", "range_gate", "reflectance", "deviation", "mixed_pixels", "flying_points", "moving_objects")

# the code of a removed point: 1 + the filter's index in FILTER_NAMES (the first filter in order that removes it)
(CODE_INVALID, CODE_RANGE_GATE, CODE_REFLECTANCE, CODE_DEVIATION, CODE_MIXED, CODE_FLYING, CODE_MOVING) = range(
    1, len(FILTER_NAMES) + 1
)


@dataclass
class FilterConfig:
    """Settings of the ingest filters (all lengths in metres, angles in degrees).

    Defaults are chosen to remove little that is real: a low reflectance floor, no upper
    reflectance limit, a range gate of 0.5 m (set ``min_range_m=1.8`` for a robot carriage).
    """

    # 1. invalid
    invalid: bool = True
    min_valid_range_m: float = 1e-6  # below this a point is "zero range"
    # 2. range gate
    range_gate: bool = True
    min_range_m: float = 0.5
    max_range_m: float | None = None  # None: no far limit
    # 3. reflectance (dB)
    reflectance: bool = True
    reflectance_min_db: float | None = -25.0  # careful: dark surfaces reach about -20 dB
    reflectance_max_db: float | None = None  # None keeps retro-reflectors / glass (> 0 dB)
    # 4. pulse-shape deviation
    deviation: bool = True
    deviation_max: float = 10.0  # larger deviation -> mixed signal (scanner units)
    # 5. mixed pixels by geometry
    mixed_pixels: bool = True
    mixed_noise_m: float = 0.0015  # 1-sigma range noise of the scanner: a + b x range ...
    mixed_noise_ppm: float = 15.0  # ... (b in ppm of the range)
    mixed_between_k: float = 5.0  # a mixed point lies between its two sides by > k sigma ...
    mixed_between_m: float = 0.03  # ... and by at least this (the limb of a small sphere)
    mixed_gap_m: float = 0.015  # min distance of a mixed point to each side's continuation
    mixed_gap_rel: float = 0.0008  # ... or this fraction of the range, whichever is larger
    mixed_smooth_ratio: float = 1.0  # miss of each side's extrapolation > ratio x its curvature
    mixed_quadratic: bool = True  # ... or off each side's second-order continuation by the gap
    mixed_limb: bool = True  # keep a pixel flagged only by that second-order test ...
    mixed_limb_lines: int = 2  # ... that has, on this many lines, an unflagged neighbour
    mixed_limb_m: float = 0.0  # ... nearer by at most the between threshold or this
    mixed_max_run: int = 2  # runs of up to this many mixed pixels between surfaces
    mixed_diagonals: bool = True  # also test along both diagonals of the grid
    mixed_strip: bool = True  # keep a pixel continuing smoothly along the perpendicular
    mixed_strip_frac: float = 0.25  # ... collinear to within this fraction of the gap
    mixed_continuation: bool = True  # keep a pixel that continues a smooth surface on any line
    mixed_continuation_frac: float = 0.5  # ... to within this fraction of the gap
    mixed_continuation_k: float = 5.0  # ... or to within k sigma of range noise (two pixels suffice;
    # ~2 sd of pixel - linear prediction, sqrt(6) sigma)
    mixed_skip: bool = True  # ... also continued past one flagged pixel
    mixed_flat: bool = True  # ... also a flat run of three pixels (narrow face edge-on)
    mixed_row_pair_k: float = 2.0  # keep a pixel with a row neighbour within k sigma (a
    # horizontal face seen edge-on: constant range along a row)
    mixed_free_space: bool = True  # a suspect kept by those vetoes that lies in a neighbour's
    # free space (moving-object test) is a mixed pixel
    # 6. flying points
    flying_points: bool = True
    flying_gap_m: float = 0.03  # in front of every return in the window by this ...
    flying_gap_rel: float = 0.01  # ... or this fraction of the range
    flying_radius: int = 2  # window half-size in grid steps (2: 5 x 5; 1..4)
    flying_min_directions: int = 8  # of the 8 grid directions, with a return within the radius
    flying_sor: bool = False  # also confirm with range-normalised SOR (cKDTree)
    flying_k: int = 8  # SOR: neighbours
    flying_factor: float = 5.0  # SOR: x median of (mean k-NN distance / range)
    flying_max_points: int = 3_000_000  # SOR: above this many points not run (cost gate)
    # 7. moving objects
    moving_objects: bool = True
    moving_bin_deg: float = 0.25  # range-image bin of the other scan
    moving_margin_m: float = 0.15  # other scan's range must be longer by this ...
    moving_margin_rel: float = 0.02  # ... or this fraction of the range
    moving_max_range_m: float | None = None  # ignore neighbour returns beyond (None: no limit)
    moving_max_fraction: float = 0.2  # a neighbour removing more is ignored
    moving_no_return: bool = True  # a beam of the other scan without any return is free space
    moving_max_other_points: int = 4_000_000  # other scans are randomly thinned to this
    seed: int = 0

    @classmethod
    def from_dict(cls, d: dict | None) -> FilterConfig:
        """Build from a (YAML) dict; unknown keys, wrong types and values out of range raise
        :class:`~tls_registration.core.config.ConfigError` naming them."""
        return load_section(cls, d, "filters", rules=FILTER_RANGES)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)
