"""Params section ``adjustment``: the datum, data snooping, the tests' significance, the required stationing
accuracy, the inclination observations and the inclinometer offset."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..config import FRACTION, POSITIVE, PROBABILITY, load_section

#: the datum of the block adjustment (core/adjustment/block_adjustment.py ``BlockAdjustment.set_datum``)
DATUMS = ("levelled", "first", "free", "control")


@dataclass
class AdjustmentConfig:
    """Params section ``adjustment``: the datum (``levelled``: the first scan's position and heading,
    its roll and pitch from the inclinometer; ``first``: the first scan's whole pose; ``free``;
    ``control``), data ``snooping`` (Baarda, one blunder at a time) at the w-test significance
    ``alpha0``, the global test at ``alpha``, the required stationing accuracy ``stationing_limit_mm``
    (the display's colours, warnings) and the largest inclination sigma a prior's roll and pitch may
    have to enter as an observation (``max_inclination_sigma_deg``).  ``inclinometer_offset``: the
    instrument's constant inclinometer tilt offset (two unknowns, one instrument per acquisition) is
    estimated with the poses from the inclinations of setups at different headings, its prior zero within
    ``inclinometer_offset_sigma_mrad`` (the calibration bound) - a common offset is then no blunder of
    every inclination; reported with its sigma (AdjustmentResult.inclinometer_offsets, the network's
    global-test record, poses.json).  ``common_tilt``: the tilt common to the inclinations of all setups
    (about the project axes; core/adjustment/observations.py ``CommonTiltPrior``) as two unknowns held by
    their prior, zero within ``common_tilt_sigma_mrad``: the inclinations of one campaign share part of
    their errors (the prealignment carries its tilt, accelerometer bias and the adjusted poses from setup
    to setup; on a site the vertical is deflected by arcseconds), so the tilt of the whole block is not
    known better than that however many setups there are, nor the height of a setup at distance d from
    the datum better than sigma d (without it, a 550-setup traverse stated its far end's height 5 sigma
    too well: docs/BENCHMARKS.md, the 1000-setup campaign).  ``full_every_growth``: a full adjustment (every
    observation, every quality measure and status) once the network grew by this fraction of its scans
    since the last one; between two, each new scan gets a local adjustment (core/adjustment/
    local_adjustment.py: the scans since the last full one with their observations, their neighbours held
    by their joint covariance from it - the full adjustment's figures for them to first order), unless it
    asks for a full one (a loop, a misclosure, a blunder candidate, a changed network); and a full one at
    the end of a run.  The full one costs O(scans), so at a fixed fraction its cost per scan stays flat;
    0: a full adjustment after every scan."""

    datum: str = field(default="levelled", metadata={"choices": DATUMS})
    snooping: bool = True
    alpha0: float = field(default=0.001, metadata=PROBABILITY)
    alpha: float = field(default=0.05, metadata=PROBABILITY)
    stationing_limit_mm: float = field(default=10.0, metadata=POSITIVE)
    max_inclination_sigma_deg: float = field(default=0.5, metadata=POSITIVE)
    inclinometer_offset: bool = True
    inclinometer_offset_sigma_mrad: float = field(default=1.0, metadata=POSITIVE)
    common_tilt: bool = True
    common_tilt_sigma_mrad: float = field(default=0.01, metadata=POSITIVE)
    full_every_growth: float = field(default=0.02, metadata=FRACTION)

    @classmethod
    def from_dict(cls, d: dict | None) -> AdjustmentConfig:
        return load_section(cls, d, "adjustment")
