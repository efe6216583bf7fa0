"""Registration stage: each new scan against the already-registered scans (the guide's 5.4 and 5.3.1).

For a new scan B with its prior pose (prealignment) the stage (:mod:`.stage`)
1. finds candidate neighbours by overlap: the registered scans whose coarse voxels intersect B's
   voxels placed by the prior (core/overlap.py), ranked by shared voxels;
2. registers B against the best ``max_neighbours`` of them with the fine ICP (core/icp/), each
   seeded by the prior expressed relative to that neighbour (:mod:`.start`: the start and its
   covariance), with the start's covariance for the Mahalanobis plausibility test; when the ICP from
   the prior is not accepted, the search strategies of :mod:`.search` and :mod:`.axial_search`
   (axial search, windowed global search, restarts, the global fallback), each result checked
   (:mod:`.checks`), and a result with a weakly determined rotation run again by the fine ICP alone
   from the same start (:mod:`.basin_check`: two basins give a covariance that covers both);
3. returns every pairwise result (accepted or not, with reasons; :mod:`.records`) and a pose estimate
   of B from the best accepted one.
Only accepted registrations enter the network; a rejected one is reported and never used.
"""

from .records import PairwiseRegistration, RegistrationOutcome, pair_record
from .stage import RegistrationStage
from .start import composed_start_cov, relative_start_cov

__all__ = [
    "RegistrationStage",
    "PairwiseRegistration",
    "RegistrationOutcome",
    "pair_record",
    "relative_start_cov",
    "composed_start_cov",
]
