"""The sensor samples a prealignment node missed, from the graph's recording: what a node restarted into a
running graph (nodes/rejoin.py) needs to compute the priors the node it replaces would have computed.

The sensor streams are volatile (a live driver keeps nothing for a late subscriber), but the graph records
them (`tls-registration run`: session.mcap, and session.1.mcap, ... after a recorder restart; the recorder
flushes every 0.2 s, io/recover.py reads a file cut mid-write). The restarted node holds what it receives
live until its rejoin window closes, then takes every sensor sample of the recording, then those of its own
that are newer than the recording's last of that stream: the filter then holds the same samples, in the
same order, as one that never died (a sample is never fed twice, none between the two is lost: the
recording reaches past the moment the node subscribed: :func:`history_gap` says when it does not yet, and the
node waits for the recorder's next flush)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..core.scan import is_scan_id, scan_index
from ..io import messages as M
from ..io.bags import BagError, BagReader
from .records import project_voxel_of
from .sensor_feed import SensorFeed


def recordings(path: str | Path) -> list[Path]:
    """The graph's recording ``path`` and the files a restarted recorder continued it in (``<stem>.N.mcap``),
    in order; those that exist."""
    p = Path(path)
    more = []
    for f in p.parent.glob(f"{p.stem}.*{p.suffix}"):
        m = re.fullmatch(re.escape(p.stem) + r"\.(\d+)" + re.escape(p.suffix), f.name)
        if m:
            more.append((int(m.group(1)), f))
    return [f for f in [p, *(f for _, f in sorted(more))] if f.is_file()]


@dataclass
class History:
    """The sensor samples of a recording: (kind, message, stamp) in recorded order, each stream's newest
    stamp, the newest log time (the recorder's clock when it received the message) and the read error."""

    samples: list[tuple[str, object, int]] = field(default_factory=list)
    newest: dict[str, int] = field(default_factory=dict)
    last_log_ns: int = -1
    error: str | None = None


def read_history(path: str | Path, topics: dict[str, str]) -> History:
    """The samples of the recording ``path`` (and its continuations) on ``topics`` (recorded topic name ->
    kind: imu, mag, gnss, pressure); a sample not newer than its stream's last is skipped (the recorder
    may have had it twice across a restart), a corrupt one too (the live node rejected it as well)."""
    h = History()
    for f in recordings(path):
        try:
            reader = BagReader(f, list(topics))
            for m in reader:
                kind = topics[m.topic]
                h.last_log_ns = max(h.last_log_ns, int(m.log_time_ns))
                try:
                    msg = m.decode()
                    t = M.stamp_ns(msg.header)
                except Exception:
                    continue
                if t <= h.newest.get(kind, -1):
                    continue
                h.newest[kind] = t
                h.samples.append((kind, msg, t))
            h.error = h.error or reader.error
        except BagError as e:
            h.error = h.error or str(e)
    return h


def recorded_project_voxel(path: str | Path, status_topic: str) -> tuple[float, int] | None:
    """(project voxel m, the scan that decided it) from the scan_ingest records on ``status_topic`` of the
    recording ``path`` (and its continuations), or None (no such record, no recording): what a scan_ingest
    node restarted into the running graph reduces every later scan at (``scene_preset: auto`` decides the
    voxel once per project, from its first scan; the latched records died with the node that sent them)."""
    best = None
    for f in recordings(path):
        try:
            for m in BagReader(f, [status_topic]):
                try:
                    recs = M.read_diagnostics(m.decode())
                except Exception:
                    continue
                for r in recs:
                    name = str(r.get("name", ""))
                    if r.get("hardware_id") != "scan_ingest" or not is_scan_id(name):
                        continue
                    pv = project_voxel_of(scan_index(name), r.get("values", {}))
                    if pv is not None and (best is None or pv[1] < best[1]):
                        best = pv
        except BagError:
            continue
    return best


def history_gap(
    h: History, held: list[tuple[str, object]], closed_ns: int, flush_s: float = 0.5, live_s: float = 2.0
) -> str:
    """Why the recording ``h`` does not yet reach the samples the node ``held`` ('' when it does): for every
    stream the node received, the recording must hold that stream up to its first sample received (else the
    samples between were published before the node's subscription matched and are not yet written); and the
    recorder must have written what it received up to ``flush_s`` before ``closed_ns`` (wall clock, the
    node's rejoin window closing, while samples come in: those of a stream the node has not received since). The
    recorder flushes every 0.2 s (nodes/recorder.py): a lagging file is a recorder behind, not data lost.
    Nothing received while the recorder received samples within ``live_s`` of ``closed_ns``: the node's own
    subscriptions have not matched yet, and the samples published until they do would be lost between the
    recording read now and the first live one: wait for that first one."""
    first: dict[str, int] = {}
    for kind, msg in held:
        first.setdefault(kind, M.stamp_ns(msg.header))
    behind = [f"{k} {(t - h.newest.get(k, -1)) / 1e9:.2f} s" for k, t in first.items() if h.newest.get(k, -1) < t]
    if behind:
        return "the recording ends before the first sample received: " + ", ".join(behind)
    if first and h.last_log_ns < closed_ns - int(flush_s * 1e9):
        lag = (closed_ns - h.last_log_ns) / 1e9 if h.last_log_ns >= 0 else float("inf")
        return f"the recording's newest sample was received {lag:.1f} s before the node's rejoin window closed"
    if not first and h.samples and h.last_log_ns >= closed_ns - int(live_s * 1e9):
        # nothing received, but the recorder is receiving the sensors: this node's subscriptions have not
        # matched yet (discovery on a loaded machine); what is published until they do is in no recording read now
        return "no sensor sample received yet while the recording shows them coming in (subscriptions not matched)"
    return ""


def feed_history(sensors: SensorFeed, h: History, held: list[tuple[str, object]]) -> tuple[int, int, dict[str, int]]:
    """Feed ``sensors`` the recorded samples of ``h``, then the ``held`` (kind, message) samples newer than
    the recording's last of their kind. Returns (samples from the recording, held samples fed, the newest
    stamp fed per kind: a sample that comes in later and is not newer was fed already)."""
    for kind, msg, _ in h.samples:
        sensors.feed(kind, msg)
    newest = dict(h.newest)
    n_held = 0
    for kind, msg in held:
        t = M.stamp_ns(msg.header)
        if t > newest.get(kind, -1):
            newest[kind] = t
            sensors.feed(kind, msg)
            n_held += 1
    return len(h.samples), n_held, newest


def replay_history(
    sensors: SensorFeed, path: str | Path, topics: dict[str, str], held: list[tuple[str, object]]
) -> tuple[int, int, str | None, dict[str, int]]:
    """Feed ``sensors`` the samples of the recording ``path`` on ``topics`` (recorded topic name -> kind:
    imu, mag, gnss, pressure), then the ``held`` (kind, message) samples newer than the recording's last of
    their kind. Returns (samples from the recording, held samples fed, the first read error or None, the
    newest stamp fed per kind: a sample that comes in later and is not newer was fed already - the
    recorder may have had it before the node did)."""
    h = read_history(path, topics)
    n_rec, n_held, newest = feed_history(sensors, h, held)
    return n_rec, n_held, h.error, newest
