"""The scan: one setup's point cloud with its identity, attributes and recorded status.

Every scan that comes in ends with a status and a reason (DEVELOPERS.md: never silent loss).
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field

import numpy as np


class ScanStatus(str, enum.Enum):
    PENDING = "pending"  # received, not yet processed
    REGISTERED = "registered"  # pose determined and accepted by the block adjustment
    FLAGGED = "flagged"  # registered, but a quality test asks for a check (reason says which)
    FAILED = "failed"  # could not be used (reason says why); never enters the network


#: the statuses of a scan the network has placed: a pose it holds (registered, or registered and flagged
#: for a check); what the stages take back (/tls/scan_poses), what the map and the plan view show
PLACED = (ScanStatus.REGISTERED.value, ScanStatus.FLAGGED.value)

_SCAN_ID = re.compile(r"scan_([0-9]+)")


def scan_id(index: int) -> str:
    """Scan ids in arrival order: scan_0000, scan_0001, ..."""
    return f"scan_{index:04d}"


def scan_index(sid: str) -> int:
    """The index of a scan id, the inverse of :func:`scan_id`: 'scan_0003' -> 3. Frame ids and record
    names on the topics carry scan ids; anything else raises ValueError saying what was expected."""
    m = _SCAN_ID.fullmatch(sid) if isinstance(sid, str) else None
    if m is None:
        raise ValueError(f"not a scan id (scan_NNNN): {sid!r}")
    return int(m.group(1))


def is_scan_id(name) -> bool:
    """Whether ``name`` is a scan id ('scan_0003'), e.g. the name of a scan's status record."""
    return isinstance(name, str) and _SCAN_ID.fullmatch(name) is not None


def registration_name(a: int, b: int) -> str:
    """The name of the pairwise registration of scan b (new) into scan a: 'registration scan_0002->scan_0003'
    (its status record's name, its observation id in the block adjustment)."""
    return f"registration {scan_id(a)}->{scan_id(b)}"


def registration_ends(name: str) -> tuple[int, int]:
    """(a, b) of a registration name, the inverse of :func:`registration_name`; ValueError for anything else."""
    head, _, ends = name.partition(" ") if isinstance(name, str) else ("", "", "")
    a, sep, b = ends.partition("->")
    if head != "registration" or not sep:
        raise ValueError(f"not a registration name (registration scan_NNNN->scan_NNNN): {name!r}")
    return scan_index(a), scan_index(b)


@dataclass
class Scan:
    """A scan in its own scanner frame.

    points: (N, 3) float64, metres, scanner frame (REP 103: right-handed, z up of the instrument).
    attributes: optional per-point arrays of length N, e.g. ``reflectance`` (dB), ``deviation``,
        ``ring``/``column`` grid indices of an organised scan.
    """

    index: int
    stamp_ns: int
    points: np.ndarray
    frame_id: str = "scanner"
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    status: ScanStatus = ScanStatus.PENDING
    reason: str = ""
    filter_report: dict[str, int] = field(default_factory=dict)
    grid_shape: tuple[int, int] | None = None  # (rows, cols) of an organised scan
    noise: object | None = None  # core/noise.py ScanNoise: measured at ingest (range noise, point spacing)

    @property
    def id(self) -> str:
        return scan_id(self.index)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def fail(self, reason: str) -> Scan:
        self.status = ScanStatus.FAILED
        self.reason = reason
        return self

    def subset(self, mask: np.ndarray) -> Scan:
        """A copy with only the points where ``mask`` is true (attributes follow)."""
        return Scan(
            index=self.index,
            stamp_ns=self.stamp_ns,
            points=self.points[mask],
            frame_id=self.frame_id,
            attributes={k: v[mask] for k, v in self.attributes.items()},
            status=self.status,
            reason=self.reason,
            filter_report=dict(self.filter_report),
            grid_shape=None,
        )


#: diagnostic level of each status (diagnostic_msgs/DiagnosticStatus: OK 0, WARN 1, ERROR 2)
STATUS_LEVEL = {"registered": 0, "accepted": 0, "pending": 1, "flagged": 1, "failed": 2, "rejected": 2}


def status_record(
    name: str, status: str, reason: str, stage: str, stamp_ns: int = 0, values: dict | None = None
) -> dict:
    """One entry of ``/tls/network/status``: every scan and every registration gets one.

    name: the scan id (``scan_0003``) or ``registration scan_0002->scan_0003``; stage: the node or
    core stage that decided (``scan_ingest``, ``icp_registration``, ``block_adjuster``, ...).
    """
    v = {"status": status, "reason": reason, "stage": stage, "stamp_ns": str(int(stamp_ns))}
    v.update({k: str(x) for k, x in (values or {}).items()})
    return {
        "level": STATUS_LEVEL.get(status, 1),
        "name": name,
        "message": f"{status}: {reason}" if reason else status,
        "hardware_id": stage,
        "values": v,
    }


#: the record that opens every block-adjuster status array: whether it is the full snapshot (every scan,
#: every registration, the global test: what an earlier snapshot said and this one does not is gone) or
#: the changes since the last update (records whose status or reason changed; the rest is as before)
SNAPSHOT_RECORD = "network snapshot"


def snapshot_kind(records: list[dict]) -> str:
    """'full' or 'delta' for the block-adjuster records of one /tls/network/status message ('full'
    for a message without the opening record: older recordings published full snapshots only)."""
    for r in records:
        if r.get("name") == SNAPSHOT_RECORD and r.get("hardware_id") == "block_adjuster":
            return "delta" if r.get("values", {}).get("snapshot") == "delta" else "full"
    return "full"
