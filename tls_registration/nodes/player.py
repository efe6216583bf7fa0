"""bag_player: publish a recorded MCAP file or rosbag2 folder with its original timing.

Parameters:
  bag (string)                 MCAP file or rosbag2 folder
  rate (double, 1.0)           playback speed factor
  loop (bool, false)           start again at the end
  topics (string[], [])        publish only these (default: all but /ground_truth/*)
  wait_for_subscribers (int, 0)  before starting, wait until the scan topic has this many subscribers
                               and every other topic at least one
  wait_timeout_s (double, 30.0)
  start_delay_s (double, 0.5)  extra settle time after discovery
  shutdown_when_done (bool, true)

QoS: a topic is published with the QoS its publishers offered when it was recorded (the bag's
``offered_qos_profiles``, io/qos.py ``recorded_qos``): transient local when they all were (a latched topic
stays latched on replay, with the recorded depth), else reliable volatile with a queue of SENSORS_KEPT
(5000); /scanner/points recorded without QoS is replayed transient local with the last 4 scans kept, so
that a scan_ingest restarted mid-replay gets the scans it missed (it skips those the graph already has).
"""

from __future__ import annotations

import threading
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..io.bags import BagReader
from ..io.qos import QosSpec, recorded_qos
from .common import SENSORS_KEPT, TlsNode, msg_class, qos_events, ros_name, run

#: the last scans the player keeps for a scan_ingest that (re)joins mid-replay (a restart by the launcher:
#: the scans published while it was down are delivered when it is back; it skips those it already had)
POINTS_KEPT = 4


def replay_qos(specs: list[QosSpec] | None, topic: str = "") -> QoSProfile:
    """The QoS to replay a topic with, from its recorded publishers' QoS (see the module docstring); the
    scan topic without recorded QoS is kept latched for the last :data:`POINTS_KEPT` scans."""
    if not specs and topic.endswith("scanner/points"):
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=POINTS_KEPT,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
    if specs and all(s.durability == "transient_local" for s in specs):
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=max(s.depth for s in specs),
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
    return qos_events(SENSORS_KEPT)  # as deep as the sensor subscriptions (a busy reader loses nothing)


class BagPlayer(TlsNode):
    def __init__(self):
        super().__init__("bag_player")
        self.bag = self.param("bag", "")
        self.rate = float(self.param("rate", 1.0))
        self.loop = bool(self.param("loop", False))
        self.topics = [t for t in self.param("topics", [""]) if t]
        self.wait_subs = int(self.param("wait_for_subscribers", 0))
        self.wait_timeout = float(self.param("wait_timeout_s", 30.0))
        self.start_delay = float(self.param("start_delay_s", 0.5))
        self.shutdown_when_done = bool(self.param("shutdown_when_done", True))
        if not self.bag:
            raise SystemExit("bag_player: parameter 'bag' is required")
        if self.rate <= 0:
            raise SystemExit(f"bag_player: rate must be > 0, got {self.rate}")
        self.pubs = {}
        self.recorded_qos = recorded_qos(self.bag)
        self._stop = threading.Event()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self.play, daemon=True)
        self.thread.start()

    def publisher(self, topic, mtype):
        if topic not in self.pubs:
            # relative (nodes/common.py ros_name): a namespace given to the player reaches the topics
            self.pubs[topic] = self.create_publisher(
                msg_class(mtype), ros_name(topic), replay_qos(self.recorded_qos.get(topic), topic)
            )
        return self.pubs[topic]

    def play(self):
        try:
            reader = BagReader(self.bag, self.topics or None)
            # create publishers first so subscribers can match before the first message
            msgs = [m for m in reader if self.topics or not m.topic.startswith("/ground_truth")]
            if reader.error:
                self.get_logger().error(f"{self.bag}: {reader.error}; playing the {len(msgs)} messages before it")
            for m in msgs:
                self.publisher(m.topic, m.msgtype)
            self._wait_for_subscribers()
            while not self._stop.is_set():
                self.get_logger().info(f"playing {len(msgs)} messages from {self.bag} at rate {self.rate}")
                t0_bag = msgs[0].log_time_ns if msgs else 0
                t0 = time.monotonic()
                for m in msgs:
                    due = t0 + (m.log_time_ns - t0_bag) / 1e9 / self.rate
                    while not self._stop.is_set():
                        dt = due - time.monotonic()
                        if dt <= 0:
                            break
                        time.sleep(min(dt, 0.1))
                    if self._stop.is_set():
                        break
                    self.pubs[m.topic].publish(m.data)
                if not self.loop:
                    break
            self.get_logger().info("playback finished")
        except Exception as e:
            self.get_logger().error(f"playback failed: {type(e).__name__}: {e}")
        finally:
            self.done.set()
            if self.shutdown_when_done and not self._stop.is_set():
                time.sleep(1.0)  # let the last reliable messages go out
                rclpy.try_shutdown()

    def _wait_for_subscribers(self):
        if self.wait_subs > 0:
            deadline = time.monotonic() + self.wait_timeout

            # every topic needs a reader (the recorder takes all), the scan topic wait_for_subscribers
            def ready():
                return all(
                    p.get_subscription_count() >= (self.wait_subs if t.endswith("/points") else 1)
                    for t, p in self.pubs.items()
                )

            while not self._stop.is_set() and time.monotonic() < deadline and not ready():
                time.sleep(0.05)
            if not ready():
                self.get_logger().warning("not every topic has its subscribers; playing anyway")
        time.sleep(self.start_delay)

    def close(self):
        self._stop.set()
        self.thread.join(timeout=2.0)


def main(args=None):
    return run(BagPlayer, args)


if __name__ == "__main__":
    raise SystemExit(main())
