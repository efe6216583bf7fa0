"""Scan stamps checked against the sensor streams (ROS-free).

A scan's ``header.stamp`` is its start; its message arrives when the scan is done, so the stamp lies
before the arrival by the scan's duration (minutes, up to about an hour for a high-resolution scan).
The sensor samples (IMU, ...) carry stamps of the same clock and arrive as they are taken: the median
of (arrival - stamp) over the latest sensor samples is the offset between the two clocks. A scan whose
stamp, put on the arrival clock by that offset, is after its own arrival (by more than
``STAMP_AHEAD_S``) or more than ``STAMP_BEHIND_S`` before it is a stamp outlier (a wild stamp, e.g.
2^31-1 s): it fails with the reason instead of being fed to the prealignment filter, whose priors of
the scans around it it would disturb (the filter processes scans in stamp order). Scans are numbered
by arrival, never sorted by stamp.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["StampCheck", "STAMP_AHEAD_S", "STAMP_BEHIND_S"]

STAMP_AHEAD_S = 60.0
STAMP_BEHIND_S = 4 * 3600.0


class StampCheck:
    """The sensor clock's offset from the arrival clock (median of the latest ``window`` samples)
    and the check of each scan's stamp against it."""

    def __init__(self, window: int = 201):
        self.offsets: deque[int] = deque(maxlen=window)

    def add_sample(self, stamp_ns: int, arrival_ns: int) -> None:
        self.offsets.append(int(arrival_ns) - int(stamp_ns))

    def offset_ns(self) -> int | None:
        return int(np.median(np.fromiter(self.offsets, np.int64))) if self.offsets else None

    def check_scan(self, stamp_ns: int, arrival_ns: int) -> str | None:
        """The reason the scan's stamp is an outlier, or None (also when no sensor sample came yet:
        then the arrival clock itself is the reference)."""
        off = self.offset_ns() or 0
        lead = (int(stamp_ns) + off - int(arrival_ns)) / 1e9  # > 0: stamped after its own arrival
        if -STAMP_BEHIND_S <= lead <= STAMP_AHEAD_S:
            return None
        where = "after" if lead > 0 else "before"
        return (
            f"stamp outlier: header.stamp {int(stamp_ns) / 1e9:.3f} s lies {abs(lead):.4g} s {where} the scan's "
            f"arrival on the sensor clock (valid: from {STAMP_BEHIND_S:g} s before to {STAMP_AHEAD_S:g} s "
            "after); not registered, so that the scans around it keep their priors"
        )
