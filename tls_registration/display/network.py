"""The network as the field display holds it: one view per scan and per registration, and the plain
reading of the values in ``/tls/*`` status records (numbers arrive as text; a name the display does not
understand is shown as it is, not refused)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..core.scan import scan_index

#: partial redundancy classes (mean over the 6 components of a registration)
R_CONTROLLED, R_WEAK = 0.3, 0.1

#: a weak direction as the ICP stage words it: "translation along (x, y, z)" in scan A's frame
AXIS = re.compile(r"(translation along|rotation about) \(([-\d.]+), ([-\d.]+), ([-\d.]+)\)")


def redundancy_class(r: float | None) -> str:
    if r is None or not math.isfinite(r):
        return "unknown"
    return "controlled" if r >= R_CONTROLLED else ("weak" if r >= R_WEAK else "uncontrolled")


def scan_order(sid: str) -> int:
    """The index of a scan id for ordering (core/scan.py ``scan_index``); -1 for a name that is none: the
    display shows whatever it is sent."""
    try:
        return scan_index(sid)
    except ValueError:
        return -1


def as_float(v) -> float | None:
    """A record value as a finite float, else None."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def as_int(v) -> int:
    """A record value as an int (a float is truncated), else 0."""
    try:
        return int(str(v).strip())
    except (TypeError, ValueError):
        x = as_float(v)
        return int(x) if x is not None else 0


def reg_ends(name: str) -> tuple[str, str] | None:
    """The two scan ids of a record named ``registration scan_a->scan_b``; None if it is not one."""
    try:
        a, b = name.split(" ", 1)[1].split("->")
        return a.strip(), b.strip()
    except (IndexError, ValueError):
        return None


def translation_axis(text: str) -> np.ndarray | None:
    """The axis (scan A's frame) of a weak direction worded "translation along (x, y, z)"; None for a
    rotation or a text in another form."""
    m = AXIS.search(text)
    if not m or m.group(1) != "translation along":
        return None
    return np.array([float(m.group(2)), float(m.group(3)), float(m.group(4))])


@dataclass
class ScanView:
    id: str
    index: int
    stamp_ns: int = 0
    status: str = "pending"
    reason: str = ""
    stage: str = ""
    values: dict = field(default_factory=dict)
    from_snapshot: bool = False  # last said by a block-adjuster snapshot


@dataclass
class RegView:
    name: str
    a: str
    b: str
    status: str = "pending"
    reason: str = ""
    values: dict = field(default_factory=dict)
    icp: dict = field(default_factory=dict)  # the ICP stage's record values (weak directions)
    from_snapshot: bool = False

    @property
    def redundancy(self) -> float | None:
        return as_float(self.values.get("partial_redundancy_mean"))
