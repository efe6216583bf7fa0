"""Chunked scans: one scan sent as several PointCloud2 messages, reassembled before ingest (ROS-free).

Convention (README "Topic contract"): a scan too large for one DDS message is published on
``/scanner/points`` as ``n`` PointCloud2 messages that all carry

* ``header.stamp`` = the scan start (the same stamp in every chunk: it identifies the scan), and
* ``header.frame_id`` = ``<sensor_frame>#chunk=<i>/<n>``, ``i`` = 0 .. n-1 (zero-based chunk index).

Every chunk has the same fields (names, datatypes, offsets, point_step, endianness). Chunks may arrive
in any order, interleaved with other scans; the scan is assembled in chunk-index order. An organised
scan may be split by rows (every chunk with the same width and height > 1): the rows are stacked and
the result stays organised. Otherwise the result is unorganised (height 1).

The scan is processed when all ``n`` chunks are there. A scan whose chunks stop arriving for
``timeout_s`` (default 10 s, counted from its latest chunk) fails with ``incomplete: k of n chunks``;
so does a scan whose chunks disagree (layout, ``n``), or whose declared size exceeds ``max_points``
(this one fails as soon as the running total is over, without keeping the data). Chunks that arrive
for a scan already finished or failed are reported, never assembled into a phantom scan.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

__all__ = [
    "CHUNK_RE",
    "ChunkInfo",
    "parse_chunk_frame",
    "chunk_frame_id",
    "ChunkAssembler",
    "Assembled",
    "ChunkFailure",
    "split_cloud",
]

CHUNK_RE = re.compile(r"^(?P<frame>.*)#chunk=(?P<i>\d+)/(?P<n>\d+)$")


@dataclass(frozen=True)
class ChunkInfo:
    frame: str  # sensor frame without the suffix
    index: int  # 0-based
    count: int  # n


class ChunkError(ValueError):
    """A frame id with a malformed '#chunk=' suffix."""


def parse_chunk_frame(frame_id: str) -> ChunkInfo | None:
    """``'riegl_vz_socs#chunk=2/8'`` -> ChunkInfo('riegl_vz_socs', 2, 8); None for a plain frame id.
    Raises :class:`ChunkError` for a frame id that has ``#chunk=`` but not a valid ``i/n``."""
    if "#chunk=" not in frame_id:
        return None
    m = CHUNK_RE.match(frame_id)
    if m is None:
        raise ChunkError(f"frame_id {frame_id!r}: chunk suffix must be '#chunk=i/n'")
    i, n = int(m["i"]), int(m["n"])
    if n < 1 or i >= n:
        raise ChunkError(f"frame_id {frame_id!r}: chunk index {i} not in 0..{n - 1}")
    return ChunkInfo(m["frame"], i, n)


def chunk_frame_id(frame: str, i: int, n: int) -> str:
    return f"{frame}#chunk={i}/{n}"


@dataclass
class Assembled:
    """A complete scan: ``msg`` is a PointCloud2-like object (duck-typed, for io.pointcloud2.decode)."""

    stamp_ns: int
    frame: str
    msg: object
    n_chunks: int


@dataclass
class ChunkFailure:
    stamp_ns: int
    frame: str
    reason: str
    n_points_declared: int = 0


@dataclass
class _Group:
    frame: str
    stamp_ns: int
    n: int
    layout: tuple
    last_ns: int
    organised_width: int | None
    parts: dict[int, tuple[np.ndarray, int]] = field(default_factory=dict)  # i -> (bytes, rows)
    declared: int = 0


def _layout(msg) -> tuple:
    return (
        tuple((f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields),
        int(msg.point_step),
        bool(msg.is_bigendian),
    )


def _payload(msg) -> np.ndarray:
    """The chunk's point bytes without row padding (validated against the declared size)."""
    h, w, step, row = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    data = msg.data
    raw = np.frombuffer(
        memoryview(np.ascontiguousarray(data) if isinstance(data, np.ndarray) else data).cast("B"), dtype=np.uint8
    )
    if h * w == 0:
        raise ValueError("empty chunk (zero points)")
    if step <= 0 or row < w * step:
        raise ValueError(f"row_step {row} smaller than width*point_step = {w * step}")
    if raw.size != row * h:
        raise ValueError(f"data has {raw.size} bytes, expected row_step*height = {row * h}")
    if row == w * step:
        return raw.copy()  # own the bytes: the transport buffer is not kept alive
    return np.ascontiguousarray(raw.reshape(h, row)[:, : w * step]).reshape(-1)


class ChunkAssembler:
    """Collects chunks by (sensor frame, stamp) and hands out complete scans or failures.

    ``add(msg, now_ns)`` returns ``None`` (waiting for more), an :class:`Assembled` or a
    :class:`ChunkFailure`; ``expire(now_ns)`` returns the failures of scans that timed out; ``flush()``
    fails everything still pending (node shutdown). Times are the caller's clock (monotonic ns).
    """

    def __init__(self, timeout_s: float = 10.0, max_points: int | None = None, max_pending: int = 8):
        self.timeout_ns = int(timeout_s * 1e9)
        self.max_points = max_points
        self.max_pending = max_pending
        self.groups: dict[tuple[str, int], _Group] = {}
        self.closed: dict[tuple[str, int], tuple[int, str]] = {}  # key -> (until_ns, what happened)
        self.notes: list[str] = []  # late / duplicate chunks that were dropped (for the log)
        self._evicted: list[ChunkFailure] = []

    def __len__(self):
        return len(self.groups)

    def add(self, msg, now_ns: int, stamp_ns: int | None = None):
        info = parse_chunk_frame(msg.header.frame_id)
        if info is None:
            raise ValueError("not a chunk (frame_id has no '#chunk=i/n' suffix)")
        if stamp_ns is None:
            stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        key = (info.frame, stamp_ns)
        self._forget_closed(now_ns)
        if key in self.closed:
            self.notes.append(
                f"chunk {info.index}/{info.count} of {info.frame}@{stamp_ns} dropped: "
                f"scan already {self.closed[key][1]}"
            )
            return None
        g = self.groups.get(key)
        if g is None:
            if len(self.groups) >= self.max_pending:  # bound the memory: the oldest waits no longer
                old = min(self.groups.values(), key=lambda x: x.last_ns)
                fail = self._fail(
                    old,
                    now_ns,
                    f"incomplete: {len(old.parts)} of {old.n} chunks "
                    f"(more than {self.max_pending} chunked scans pending)",
                )
                self._evicted.append(fail)
            w = int(msg.width) if int(msg.height) > 1 else None
            g = _Group(info.frame, stamp_ns, info.count, _layout(msg), now_ns, w)
            self.groups[key] = g
        g.last_ns = now_ns
        if info.count != g.n:
            return self._fail(
                g, now_ns, f"incomplete: {len(g.parts)} of {g.n} chunks (chunk {info.index} says n = {info.count})"
            )
        if _layout(msg) != g.layout:
            return self._fail(
                g,
                now_ns,
                f"incomplete: {len(g.parts)} of {g.n} chunks "
                f"(chunk {info.index}/{g.n} has different fields or point_step)",
            )
        if info.index in g.parts:
            self.notes.append(f"duplicate chunk {info.index}/{g.n} of {g.frame}@{stamp_ns} ignored")
            return None
        h, w = int(msg.height), int(msg.width)
        g.declared += h * w
        if self.max_points is not None and g.declared > self.max_points:
            return self._fail(
                g,
                now_ns,
                f"scan too large: more than {self.max_points} points in "
                f"{len(g.parts) + 1} of {g.n} chunks > max_points {self.max_points}",
            )
        try:
            payload = _payload(msg)
        except ValueError as e:
            return self._fail(g, now_ns, f"malformed PointCloud2: chunk {info.index}/{g.n}: {e}")
        if g.organised_width is not None and (h <= 1 or w != g.organised_width):
            g.organised_width = None
        g.parts[info.index] = (payload, h)
        if len(g.parts) < g.n:
            return None
        return self._assemble(g, now_ns)

    def take_evicted(self) -> list[ChunkFailure]:
        out, self._evicted = self._evicted, []
        return out

    def expire(self, now_ns: int) -> list[ChunkFailure]:
        out = self.take_evicted()
        for g in sorted(self.groups.values(), key=lambda x: x.last_ns):
            if now_ns - g.last_ns >= self.timeout_ns:
                out.append(
                    self._fail(
                        g,
                        now_ns,
                        f"incomplete: {len(g.parts)} of {g.n} chunks (none for {self.timeout_ns / 1e9:.1f} s)",
                    )
                )
        return out

    def flush(self, why: str = "shut down before the last chunk") -> list[ChunkFailure]:
        out = self.take_evicted()
        for g in sorted(self.groups.values(), key=lambda x: x.last_ns):
            out.append(self._fail(g, g.last_ns, f"incomplete: {len(g.parts)} of {g.n} chunks ({why})"))
        return out

    # ------------------------------------------------------------------ internals
    def _forget_closed(self, now_ns):
        for k in [k for k, (until, _) in self.closed.items() if until < now_ns]:
            del self.closed[k]

    def _close(self, g: _Group, now_ns: int, what: str):
        self.groups.pop((g.frame, g.stamp_ns), None)
        self.closed[(g.frame, g.stamp_ns)] = (now_ns + max(self.timeout_ns, 1) * 3, what)

    def _fail(self, g: _Group, now_ns: int, reason: str) -> ChunkFailure:
        self._close(g, now_ns, "failed")
        return ChunkFailure(g.stamp_ns, g.frame, reason, g.declared)

    def _assemble(self, g: _Group, now_ns: int) -> Assembled:
        fields_t, step, big = g.layout
        parts = [g.parts[i] for i in range(g.n)]
        data = parts[0][0] if g.n == 1 else np.concatenate([p for p, _ in parts])
        g.parts.clear()
        n_pts = data.size // step
        if g.organised_width is not None:
            height, width = sum(h for _, h in parts), g.organised_width
        else:
            height, width = 1, n_pts
        fields = [SimpleNamespace(name=nm, offset=off, datatype=dt, count=ct) for nm, off, dt, ct in fields_t]
        stamp = SimpleNamespace(sec=g.stamp_ns // 1_000_000_000, nanosec=g.stamp_ns % 1_000_000_000)
        msg = SimpleNamespace(
            header=SimpleNamespace(stamp=stamp, frame_id=g.frame),
            height=height,
            width=width,
            fields=fields,
            is_bigendian=big,
            point_step=step,
            row_step=step * width,
            data=data,
            is_dense=False,
        )
        self._close(g, now_ns, "assembled")
        return Assembled(g.stamp_ns, g.frame, msg, g.n)


def split_cloud(msg, n_chunks: int, make_msg) -> list:
    """Split a PointCloud2-like ``msg`` into ``n_chunks`` chunk messages by the convention above.

    ``make_msg(frame_id, height, width, row_step, data)`` builds one message (e.g. with the rosbags
    typestore); organised clouds are split by rows. For drivers, tests and ``ingest-files --chunk-points``.
    """
    h, w, step, row = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    raw = np.frombuffer(
        memoryview(msg.data).cast("B")
        if not isinstance(msg.data, np.ndarray)
        else np.ascontiguousarray(msg.data).view(np.uint8).reshape(-1),
        dtype=np.uint8,
    )
    frame = msg.header.frame_id
    out = []
    n_chunks = max(1, min(int(n_chunks), h if h > 1 else w))
    if h > 1:
        bounds = np.linspace(0, h, n_chunks + 1).astype(int)
        for i in range(n_chunks):
            a, b = bounds[i], bounds[i + 1]
            out.append(make_msg(chunk_frame_id(frame, i, n_chunks), b - a, w, row, raw[a * row : b * row]))
    else:
        bounds = np.linspace(0, w, n_chunks + 1).astype(int)
        for i in range(n_chunks):
            a, b = bounds[i], bounds[i + 1]
            out.append(make_msg(chunk_frame_id(frame, i, n_chunks), 1, b - a, (b - a) * step, raw[a * step : b * step]))
    return out
