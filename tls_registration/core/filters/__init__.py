"""Scan ingest filters (the guide's section 3.3), ROS-free and vectorised.

``apply_filters(scan, config, registered_neighbours)`` runs, in this order, each filter
individually enable-able in :class:`FilterConfig` (one module each):

1. ``invalid``        NaN / inf coordinates and zero-range points (:mod:`.range_gate`).
2. ``range_gate``     points nearer than ``min_range_m`` (default 0.5 m; 1.8 m removes a robot
                      carriage, guide Fig. 13) or farther than ``max_range_m`` (off by default).
3. ``reflectance``    points below ``reflectance_min_db`` (default -25 dB: deliberately low so that
                      black surfaces survive, guide Fig. 10); an upper threshold is off by default so
                      retro-reflective targets (> 0 dB) are kept.  Needs the ``reflectance`` attribute
                      (:mod:`.reflectance`).
4. ``deviation``      pulse-shape deviation above ``deviation_max`` (mixed signals).  Needs the
                      ``deviation`` attribute (:mod:`.deviation`).
5. ``mixed_pixels``   mixed pixels found by geometry (for scans without a deviation field, or in
                      addition to it): along a row, a column or a diagonal of the range image a
                      run of 1..``mixed_max_run`` pixels lies strictly *between* the ranges of its
                      two neighbours and off the continuation (linear in inverse range, exact for a
                      plane at any incidence) of the surface on either side; narrow grazing faces and
                      smooth continuations are kept (:mod:`.mixed_pixels`).  Organised scans use
                      ``ring``/``column``; an unorganised scan is re-gridded from its azimuth /
                      elevation (angular step estimated from the point count over the covered angular
                      area; :mod:`.range_image`, :mod:`.point_cells`).
6. ``flying_points``  isolated returns on the range image: a pixel in front of every return of its
                      window and enclosed by returns, or a lone return (:mod:`.flying_points`).
7. ``moving_objects`` points lying in the free space of an overlapping registered scan, which saw
                      *through* the place or had a beam there that came back with nothing
                      (:mod:`.moving_objects`); a neighbour that would remove more than
                      ``moving_max_fraction`` of the scan is ignored (probably misregistered) and
                      counted in ``filter_report['moving_neighbours_ignored']``.  A free-space point
                      that the mixed-pixel test kept by a veto, in a patch of such suspects, is counted
                      as a mixed pixel instead (``mixed_free_space``;
                      ``filter_report['mixed_pixels_free_space']``).

``scan.filter_report`` gets ``{filter name: points removed}`` for every filter (0 when disabled or
when the needed attribute is missing).  A scan with no point left is marked FAILED with the reason.
The chain itself (the order, the codes, the report) is :mod:`.chain`.
"""

from .chain import apply_filters, check_filtered, filter_codes, filter_masks, filter_report, kept_attributes
from .config import FILTER_NAMES, FilterConfig
from .range_image import range_image_from_grid, regrid_unorganised

__all__ = [
    "FilterConfig",
    "FILTER_NAMES",
    "apply_filters",
    "filter_masks",
    "filter_codes",
    "range_image_from_grid",
    "regrid_unorganised",
    "filter_report",
    "kept_attributes",
    "check_filtered",
]
