"""Recovery of a damaged MCAP record: what a killed recorder (or a full disk, a cut copy) leaves behind.

Such a file has no summary, no index and no end magic, and the seeking readers (mcap's ``make_reader``
with ``get_summary``/``iter_messages``, rosbags' ``AnyReader``) refuse it ("File end magic is invalid"),
while every record written before the damage is intact. :func:`recover` reads the file as a stream from
the start (mcap's ``StreamReader``: the header, then schemas, channels and chunks one after another, each
chunk checked and decompressed), stops at the first record that is cut or corrupt, and writes what came
before it into a new, complete MCAP (same profile, schemas, channels with their metadata - the recorded
QoS profiles - and messages with their times and sequence numbers; zstd chunks, summary, index), which the
seeking readers open. The recorder (nodes/recorder.py) writes small chunks and flushes them twice a
second, so what is lost is the last chunk in progress.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Recovery:
    """What :func:`recover` found and wrote."""

    source: Path
    output: Path
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    schemas: int = 0
    channels: int = 0
    complete: bool = False  # the source ended with its footer and end magic (nothing was damaged)
    damage: str | None = None  # where and why the stream stopped
    orphans: int = 0  # messages of a channel whose definition was lost (not written)

    def summary(self) -> str:
        state = (
            "the file was complete"
            if self.complete
            else f"damaged: {self.damage}"
            if self.damage
            else "it ended without its summary and end magic"
        )
        topics = ", ".join(f"{t} {n}" for t, n in sorted(self.per_topic.items()))
        return (
            f"recovered {self.messages} messages on {len(self.per_topic)} topics from {self.source} "
            f"({state}) into {self.output}" + (f": {topics}" if topics else "")
        )


def default_output(src: Path) -> Path:
    return src.with_name(f"{src.stem}.recovered{src.suffix or '.mcap'}")


def recover(src: str | os.PathLike, out: str | os.PathLike | None = None) -> Recovery:
    """Rewrite the readable part of the MCAP file ``src`` into ``out`` (default ``<stem>.recovered.mcap``).

    Raises FileNotFoundError for a missing file and ValueError for one that is not an MCAP file (its
    start magic) or an output that would overwrite the input."""
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    src = Path(src)
    if not src.is_file():
        raise FileNotFoundError(f"{src}: no such file")
    with open(src, "rb") as fh:
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise ValueError(f"{src}: not an MCAP file (no MCAP magic at its start)")
    dst = Path(out) if out is not None else default_output(src)
    if dst.exists() and dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the output must not be the damaged file itself")
    dst.parent.mkdir(parents=True, exist_ok=True)
    rep = Recovery(src, dst)
    schema_ids: dict[int, int] = {}  # source id -> output id
    channels: dict[int, tuple[int, str]] = {}  # source id -> (output id, topic)
    pending_channels: dict[int, Channel] = {}  # a channel whose schema is not (yet) written
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        w = Writer(fout, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD)
        header = _header(src)
        w.start(profile=header[0], library=header[1] or "tls_registration recover")

        def add_channel(c: Channel):
            sid = schema_ids.get(c.schema_id, 0) if c.schema_id else 0
            channels[c.id] = (w.register_channel(c.topic, c.message_encoding, sid, dict(c.metadata)), c.topic)
            rep.channels += 1

        try:
            for rec in StreamReader(fin, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    if rec.id not in schema_ids:
                        schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                        rep.schemas += 1
                        for cid, c in list(pending_channels.items()):
                            if c.schema_id == rec.id:
                                add_channel(pending_channels.pop(cid))
                elif isinstance(rec, Channel):
                    if rec.id in channels:
                        continue
                    if rec.schema_id and rec.schema_id not in schema_ids:
                        pending_channels[rec.id] = rec
                    else:
                        add_channel(rec)
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        rep.orphans += 1
                        continue
                    w.add_message(ch[0], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    rep.messages += 1
                    rep.per_topic[ch[1]] = rep.per_topic.get(ch[1], 0) + 1
                elif isinstance(rec, Footer):
                    rep.complete = True
        except Exception as e:  # the cut or corrupt record: everything before it is kept
            rep.complete = False
            rep.damage = f"stream stopped after {rep.messages} messages ({type(e).__name__}: {e})"
        w.finish()
    return rep


def _header(src: Path) -> tuple[str, str]:
    """(profile, library) of the file's Header record ('ros2' and '' if it cannot be read)."""
    from mcap.records import Header
    from mcap.stream_reader import StreamReader

    try:
        with open(src, "rb") as fh:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Header):
                    return rec.profile or "ros2", rec.library
                break
    except Exception:
        pass
    return "ros2", ""
