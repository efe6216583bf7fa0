"""Bags: MCAP with the ROS 2 profile (write and read) and rosbag2 folders (read, via rosbags).

Written files use ``ros2msg`` schemas with all dependencies, ``cdr`` message encoding and zstd chunks,
so that mcap-ros2-support, rosbags and ``ros2 bag`` read them back. Reading a truncated or corrupt
file yields every message that could be recovered and then records the problem in
:attr:`BagReader.error` instead of raising in the middle of a replay.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from . import messages
from .qos import TOPIC_QOS, QosSpec, qos_metadata

#: the first 8 bytes of every MCAP file
MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagError(ValueError):
    """A bag that cannot be read at all (missing, empty, not MCAP, no rosbag2 folder, no scans): one
    line naming the file and what is wrong with it."""


class BagNotFoundError(BagError, FileNotFoundError):
    """No file or folder at the bag's path."""


def check_bag(path: str | os.PathLike) -> Path:
    """``path`` as a Path if it can be a bag: an MCAP file (starts with the MCAP magic) or a rosbag2
    folder (holds metadata.yaml); else :class:`BagError` naming the file and what is wrong."""
    p = Path(path)
    if not p.exists():
        raise BagNotFoundError(f"bag not found: {p}")
    if p.is_dir():
        if not (p / "metadata.yaml").is_file():
            raise BagError(
                f"{p}: a directory but no rosbag2 folder (no metadata.yaml); give an .mcap file or a bag folder"
            )
        return p
    size = p.stat().st_size
    if size == 0:
        raise BagError(f"{p}: empty file (0 bytes), no bag")
    with open(p, "rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise BagError(
            f"{p}: not an MCAP file (it starts with {head[:8]!r}, an MCAP file with {MCAP_MAGIC!r}); "
            "give an .mcap file or a rosbag2 folder"
        )
    return p


@dataclass
class BagMessage:
    topic: str
    msgtype: str  # e.g. 'sensor_msgs/msg/PointCloud2'
    log_time_ns: int
    data: bytes  # CDR

    def decode(self):
        return messages.deserialize(self.data, self.msgtype)


class BagWriter:
    """Write CDR messages to an MCAP file (ROS 2 profile). Use as a context manager."""

    def __init__(self, path: str | os.PathLike, chunk_size: int = 4 * 1024 * 1024):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        self._w = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library="tls_registration")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._seq = 0
        self.count = 0

    def channel(self, topic: str, msgtype: str, qos: list[QosSpec] | None = None) -> int:
        """The channel of (topic, type), registered on first use with the publishers' QoS ``qos`` (default:
        the contract's, io/qos.py ``TOPIC_QOS``) as rosbag2's ``offered_qos_profiles``."""
        key = (topic, msgtype)
        if key not in self._channels:
            if msgtype not in self._schemas:
                self._schemas[msgtype] = self._w.register_schema(
                    name=msgtype, encoding="ros2msg", data=messages.msgdef(msgtype).encode()
                )
            self._channels[key] = self._w.register_channel(
                topic=topic,
                message_encoding="cdr",
                schema_id=self._schemas[msgtype],
                metadata={"offered_qos_profiles": qos_metadata(qos if qos is not None else TOPIC_QOS.get(topic))},
            )
        return self._channels[key]

    def write(self, topic: str, msgtype: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None):
        cid = self.channel(topic, msgtype)
        self._seq += 1
        self._w.add_message(
            channel_id=cid,
            log_time=int(log_time_ns),
            data=bytes(data),
            publish_time=int(publish_time_ns if publish_time_ns is not None else log_time_ns),
            sequence=self._seq,
        )
        self.count += 1

    def write_msg(self, topic: str, msgtype: str, msg, log_time_ns: int):
        self.write(topic, msgtype, messages.serialize(msg, msgtype), log_time_ns)

    def flush(self):
        """Finish the chunk in progress and write it to the file (no fsync: a killed process loses
        nothing the kernel already has; io/recover.py reads such a file back)."""
        if self._fh is not None:
            self._w.flush()

    def close(self):
        if self._fh is not None:
            self._w.finish()
            self._fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class BagReader:
    """Iterate the messages of an MCAP file or a rosbag2 folder (MCAP or sqlite3 storage) in log-time order.

    ``topics`` restricts to a set of topic names. After iteration, ``error`` holds the reason if the
    file was truncated or corrupt (the messages before the damage were still delivered). A path that
    cannot be a bag (missing, empty, not MCAP, a directory without metadata.yaml) raises
    :class:`BagError` here, before anything is read.
    """

    def __init__(self, path: str | os.PathLike, topics: Iterable[str] | None = None):
        self.path = Path(path)
        self.topics = set(topics) if topics else None
        self.error: str | None = None
        check_bag(self.path)

    def __iter__(self) -> Iterator[BagMessage]:
        if self.path.is_dir():
            yield from self._iter_rosbag2()
        else:
            yield from self._iter_mcap()

    def _iter_mcap(self) -> Iterator[BagMessage]:
        from mcap.reader import make_reader

        try:
            with open(self.path, "rb") as fh:
                summary_ok = True
                try:
                    reader = make_reader(fh)
                    summary = reader.get_summary()
                    summary_ok = summary is not None and bool(summary.chunk_indexes)
                except Exception:
                    summary_ok = False
                if summary_ok:
                    it = reader.iter_messages(topics=list(self.topics) if self.topics else None, log_time_order=True)
                    for schema, channel, msg in it:
                        yield BagMessage(channel.topic, schema.name, msg.log_time, msg.data)
                    return
                # no usable summary (truncated file): stream it from the start
                yield from self._stream_mcap(fh)
        except Exception as e:  # corrupt file: record and stop
            self.error = f"{type(e).__name__}: {e}"

    def _stream_mcap(self, fh) -> Iterator[BagMessage]:
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader

        fh.seek(0)
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, int]] = {}
        pending: list[BagMessage] = []
        try:
            for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, rec.schema_id)
                elif isinstance(rec, Message):
                    topic, sid = channels[rec.channel_id]
                    if self.topics is None or topic in self.topics:
                        pending.append(BagMessage(topic, schemas.get(sid, ""), rec.log_time, rec.data))
        except Exception as e:
            self.error = f"bag truncated or corrupt after {len(pending)} messages ({type(e).__name__}: {e})"
        pending.sort(key=lambda m: m.log_time_ns)
        yield from pending

    def _iter_rosbag2(self) -> Iterator[BagMessage]:
        from rosbags.highlevel import AnyReader

        try:
            with AnyReader([self.path], default_typestore=messages.TYPESTORE) as reader:
                conns = [c for c in reader.connections if self.topics is None or c.topic in self.topics]
                for conn, t, raw in reader.messages(connections=conns):
                    yield BagMessage(conn.topic, conn.msgtype, t, bytes(raw))
        except Exception as e:
            self.error = f"{type(e).__name__}: {e}"
