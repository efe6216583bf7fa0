"""mcap_recorder: record topics of the graph to MCAP (ROS 2 profile, zstd chunks).

Parameters:
  output (string, default 'session.mcap')       file to write (its folder is created)
  topics (string[], default [] = every topic)   record only these; otherwise every topic that appears
  discovery_period_s (double, 0.5)              how often to look for new topics
  flush_period_s (double, 0.2)                  how often the chunk in progress is written out
Messages are written as received (CDR) with the receive time as log time. The file is finished
(summary and index written) on Ctrl-C / SIGTERM / SIGHUP, so it is readable by rosbags and mcap tools.

Crash-safe: chunks are small (1 MiB) and the one in progress is written to the file every
``flush_period_s``, so a SIGKILL loses at most the chunk in progress, the last ~0.2-0.5 s of messages
(a power cut also what the kernel had not yet written to the disk); the file then lacks its summary
and end magic, and ``tls-registration recover FILE`` (io/recover.py) rewrites it into a complete one.
An existing ``output`` (a recorder restarted by the launcher) is never overwritten: the next free name
``<stem>.1.mcap``, ``<stem>.2.mcap``, ... is used.

QoS as rosbag2 records it: a topic is subscribed once a publisher of it is seen, transient local when every
publisher offers it (a latched topic's kept messages are recorded too) and best effort when one offers only
that, with a queue as deep as the deepest publisher's; each channel's ``offered_qos_profiles`` metadata
lists the publishers' QoS (io/qos.py), so a replay can offer latched topics as latched again.
"""

from __future__ import annotations

import time
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..io import messages as M
from ..io.bags import BagWriter
from ..io.qos import QosSpec
from .common import SENSORS_KEPT, TlsNode, msg_class, run


def offered_spec(q) -> QosSpec:
    """An rclpy QoSProfile (a publisher's, from get_publishers_info_by_topic) as a QosSpec."""
    return QosSpec(
        depth=int(q.depth),
        reliability="best_effort" if q.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable",
        durability="transient_local" if q.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile",
        history="keep_all" if q.history == HistoryPolicy.KEEP_ALL else "keep_last",
    )


#: small messages at 100-1000 Hz (a replay at 10x): their queue holds SENSORS_KEPT, seconds of them, so that a
#: recorder starved for a moment loses none (a reliable reader acknowledges a sample on arrival: one pushed
#: out of a full queue before the recorder took it is lost, and 1000 were one second of a 10x replay)
SENSOR_TYPES = (M.IMU, M.MAGNETIC_FIELD, M.NAVSATFIX, M.FLUID_PRESSURE)


def subscription_qos(specs: list[QosSpec], mtype: str = "") -> QoSProfile:
    """What rosbag2's recorder does: the QoS that matches every publisher and gets their kept messages
    (a sensor stream's queue: :data:`SENSOR_TYPES`)."""
    floor = SENSORS_KEPT if mtype in SENSOR_TYPES else 1000
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max([floor] + [s.depth for s in specs]),
        reliability=ReliabilityPolicy.BEST_EFFORT
        if any(s.reliability == "best_effort" for s in specs)
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if specs and all(s.durability == "transient_local" for s in specs)
        else DurabilityPolicy.VOLATILE,
    )


#: the chunk size of the record: small, so that little is held in memory between flushes
CHUNK_BYTES = 1024 * 1024


def free_name(output: str) -> str:
    """``output`` if it does not exist (or is empty), else the first free ``<stem>.<k><suffix>``."""
    p = Path(output)
    if not p.exists() or p.stat().st_size == 0:
        return str(p)
    k = 1
    while p.with_name(f"{p.stem}.{k}{p.suffix}").exists():
        k += 1
    return str(p.with_name(f"{p.stem}.{k}{p.suffix}"))


class McapRecorder(TlsNode):
    drain_on_stop_s = 1.0  # on Ctrl-C, first record what is already on its way

    def __init__(self):
        super().__init__("mcap_recorder")
        self.output = free_name(self.param("output", "session.mcap"))
        self.wanted = [t for t in self.param("topics", [""]) if t]
        self.writer = BagWriter(self.output, chunk_size=CHUNK_BYTES)
        self.unflushed = 0
        self.create_timer(float(self.param("flush_period_s", 0.2)), self.flush)
        self.subs = {}
        self.counts: dict[str, int] = {}
        self.create_timer(float(self.param("discovery_period_s", 0.5)), self.discover)
        self.discover()
        self.get_logger().info(f"recording {'all topics' if not self.wanted else self.wanted} to {self.output}")

    def discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or (self.wanted and topic not in self.wanted):
                continue
            if topic in ("/rosout", "/parameter_events") and not self.wanted:
                continue
            mtype = types[0]
            specs = [offered_spec(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
            if not specs:
                continue  # no publisher yet: its QoS decides how to subscribe (next discovery)
            try:
                cls = msg_class(mtype)
            except (ImportError, AttributeError):
                self.get_logger().warning(f"cannot record {topic}: message type {mtype} not installed")
                self.subs[topic] = None
                continue
            self.writer.channel(topic, mtype, specs)
            self.subs[topic] = self.create_subscription(
                cls,
                topic,
                lambda data, t=topic, m=mtype: self.on_message(t, m, data),
                subscription_qos(specs, mtype),
                raw=True,
            )

    def on_message(self, topic: str, mtype: str, data: bytes):
        self.writer.write(topic, mtype, data, time.time_ns())
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.unflushed += 1

    def flush(self):
        if self.unflushed:
            self.writer.flush()
            self.unflushed = 0

    def close(self):
        self.writer.close()
        print(f"wrote {sum(self.counts.values())} messages on {len(self.counts)} topics to {self.output}", flush=True)


def main(args=None):
    return run(McapRecorder, args)


if __name__ == "__main__":
    raise SystemExit(main())
