"""A node that (re)joins a running graph: what the other nodes kept latched tells it where the work stands.

The launcher restarts a node that died (launcher.py); the restarted node must not lose an accepted
registration nor redo finished work differently. Every stage's outputs are reliable and transient local
with a deep history (io/qos.py ``SCANS_KEPT``, ``EVENTS_KEPT``, ``STATUS_KEPT``), and the nodes subscribe
transient local, so a node that starts late receives, within a moment of discovery, every reduced scan,
prior, registration and status the others still hold, and the block adjuster's latest poses. A node's
own history dies with it: what it had published is known again from what the others report.

:class:`RejoinWindow`: a node first takes that history in (``rejoin_wait_s``, longer while it keeps
arriving) and only then acts. :class:`GraphRecord`: what the history says - the adjusted pose of each
scan, the block adjuster's latest record of each scan, and every scan any stage has reported.
"""

from __future__ import annotations

import time

import numpy as np

from ..app.records import project_voxel_of
from ..core.feedback import detached_scans
from ..core.scan import is_scan_id, scan_index


class RejoinWindow:
    """Open for ``wait_s`` from the moment ``ready()`` first holds (the node has matched a publisher of
    the graph's state: discovery done; at most ``20 * wait_s`` after its start without one), and while
    latched messages keep coming (each within ``quiet_s`` of the last, up to ``3 * wait_s``), and - with
    ``complete`` - until what has arrived is consistent (``complete()``: e.g. every scan with an adjusted
    pose has its cloud; the big latched messages can come seconds after the small ones on a loaded
    machine), at most ``10 * wait_s``; :meth:`closing` is True once, when it closes."""

    def __init__(self, wait_s: float, quiet_s: float = 0.5, ready=None, complete=None):
        self.created = time.monotonic()
        self.t0: float | None = None if ready is not None else self.created
        self.ready = ready
        self.complete = complete
        self.wait_s, self.quiet_s = float(wait_s), float(quiet_s)
        self.last = self.created
        self.closed = self.wait_s <= 0

    def note(self) -> None:
        """A message arrived (while open: the history may not be in yet)."""
        if not self.closed:
            self.last = time.monotonic()

    def is_open(self) -> bool:
        if self.closed:
            return False
        now = time.monotonic()
        if self.t0 is None:
            if not (self.ready() or now - self.created > 20 * self.wait_s):
                return True
            self.t0 = self.last = now
        if now - self.t0 < self.wait_s:
            return True
        if self.complete is not None and not self.complete() and now - self.t0 < 10 * self.wait_s:
            return True
        return now - self.last < self.quiet_s and now - self.t0 < 3 * self.wait_s

    def closing(self) -> bool:
        """True exactly once: the first call after the window closed."""
        if self.closed or self.is_open():
            return False
        self.closed = True
        return True


class GraphRecord:
    """What the graph's latched history says about each scan (fed by the node's own subscriptions)."""

    def __init__(self):
        self.adjusted: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # index -> latest (T, C) on scan_poses
        self.adjuster: dict[int, dict] = {}  # index -> the block adjuster's latest record of the scan
        self.reported: dict[str, set[int]] = {}  # stage (hardware_id) -> scans it reported
        self.stamps: set[int] = set()  # the acquisition stamps of the scans reported
        # (voxel m, the scan that decided it): the project voxel of scene_preset auto, from scan_ingest records
        self.voxel: tuple[float, int] | None = None

    def pose(self, index: int, T, C) -> None:
        self.adjusted[int(index)] = (np.asarray(T, float), None if C is None else np.asarray(C, float))

    def status(self, records: list[dict]) -> None:
        for r in records:
            name = str(r.get("name", ""))
            if not is_scan_id(name):
                continue
            i = scan_index(name)
            stage = str(r.get("hardware_id", ""))
            self.reported.setdefault(stage, set()).add(i)
            try:
                stamp = int(r.get("values", {}).get("stamp_ns", 0))
            except (TypeError, ValueError):
                stamp = 0
            if stamp:
                self.stamps.add(stamp)
            if stage == "block_adjuster":
                self.adjuster[i] = r
            elif stage == "scan_ingest":
                self._note_voxel(i, r.get("values", {}))

    def _note_voxel(self, index: int, values: dict) -> None:
        """The project voxel (scene_preset auto) an ingest record names (app/records.py ``project_voxel_of``)."""
        pv = project_voxel_of(index, values)
        if pv is not None and (self.voxel is None or pv[1] < self.voxel[1]):
            self.voxel = pv

    def detached(self) -> set[int]:
        """The scans whose latest block-adjuster record is failed or placed by their prior only."""
        return set(detached_scans(list(self.adjuster.values())))

    def known(self, *stages: str) -> set[int]:
        """The scans reported by any of ``stages`` (all stages when none is named)."""
        keys = stages or tuple(self.reported)
        out: set[int] = set()
        for k in keys:
            out |= self.reported.get(k, set())
        return out
