"""The sensor samples a prealignment node missed, from the graph's recording: what a node restarted into a
running graph (nodes/rejoin.py) needs to compute the priors the node it replaces would have computed.

The sensor streams are volatile (a live driver keeps nothing for a late subscriber), but the graph records
them (`tls-registration run`: session.mcap, and session.1.mcap, ... after a recorder restart; the recorder
flushes every 0.2 s, io/recover.py reads a file cut mid-write). The restarted node holds what it receives
live until its rejoin window closes, then takes every sensor sample of the recording, then those of its own
that are newer than the recording's last of that stream: the filter then holds the same samples, in the
same order, as one that never died (a sample is never fed twice, none between the two is lost: the
recording reaches past the moment the node subscribed)."""

from __future__ import annotations

import re
from pathlib import Path

from ..io import messages as M
from ..io.bags import BagError, BagReader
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


def replay_history(
    sensors: SensorFeed, path: str | Path, topics: dict[str, str], held: list[tuple[str, object]]
) -> tuple[int, int, str | None, dict[str, int]]:
    """Feed ``sensors`` the samples of the recording ``path`` on ``topics`` (recorded topic name -> kind:
    imu, mag, gnss, pressure), then the ``held`` (kind, message) samples newer than the recording's last of
    their kind. Returns (samples from the recording, held samples fed, the first read error or None, the
    newest stamp fed per kind: a sample that comes in later and is not newer was fed already - the
    recorder may have had it before the node did)."""
    newest: dict[str, int] = {}
    n_rec, error = 0, None
    for f in recordings(path):
        try:
            reader = BagReader(f, list(topics))
            for m in reader:
                kind = topics[m.topic]
                try:
                    msg = m.decode()
                    t = M.stamp_ns(msg.header)
                except Exception:  # a corrupt message: the live node rejected it too
                    continue
                if t <= newest.get(kind, -1):
                    continue
                newest[kind] = t
                sensors.feed(kind, msg)
                n_rec += 1
            error = error or reader.error
        except BagError as e:
            error = error or str(e)
    n_held = 0
    for kind, msg in held:
        t = M.stamp_ns(msg.header)
        if t > newest.get(kind, -1):
            newest[kind] = t
            sensors.feed(kind, msg)
            n_held += 1
    return n_rec, n_held, error, newest
