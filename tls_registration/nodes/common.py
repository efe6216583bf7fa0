"""What every node shares: the topic contract, QoS, raw (CDR) publishing, and a clean main().

Messages are built and read with :mod:`tls_registration.io.messages` (rosbags typestore) and travel as
CDR bytes: ``publisher.publish(bytes)`` and ``create_subscription(..., raw=True)``.
"""

from __future__ import annotations

import faulthandler
import importlib
import os
import sys
import time
from collections.abc import Callable

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from .. import heap  # noqa: E402
from ..io import messages as M  # noqa: E402
from ..io.qos import SCAN_POSES_KEPT, STATUS_KEPT, TARGETS_KEPT  # noqa: E402, F401  (the kept depths, shared with the bags)

#: default topic names of the contract, written absolute as they are without a namespace; the nodes
#: create them relative (:func:`ros_name`: ``tls/scans``), so that ``-r __ns:=/site_a`` puts the graph
#: under /site_a and ``-r tls/scans:=other`` remaps one (all remappable with --ros-args -r old:=new)
TOPICS = {
    "points": ("/scanner/points", M.POINTCLOUD2),
    "imu": ("/scanner/imu", M.IMU),
    "mag": ("/scanner/mag", M.MAGNETIC_FIELD),
    "gnss": ("/scanner/gnss", M.NAVSATFIX),
    "pressure": ("/scanner/pressure", M.FLUID_PRESSURE),
    "manual": ("/tls/manual_prealignment", M.POSE_WITH_COV_STAMPED),
    "scans": ("/tls/scans", M.POINTCLOUD2),
    "targets": ("/tls/targets", M.POINTCLOUD2),
    "prealignment": ("/tls/prealignment", M.ODOMETRY),
    # the prior relative to the scan it was carried from (frame = predecessor scan, child = scan;
    # frame 'project' for the first scan) and the network's relative pose of each scan a to the scan
    # the next prior is carried from (frame = scan a, child = that scan): the ICP start's covariance
    "prealignment_relative": ("/tls/prealignment/relative", M.ODOMETRY),
    "relative_poses": ("/tls/network/relative_poses", M.ODOMETRY),
    "registrations": ("/tls/registrations", M.ODOMETRY),
    "scan_poses": ("/tls/scan_poses", M.ODOMETRY),
    "poses": ("/tls/poses", M.POSE_ARRAY),
    "map": ("/tls/map", M.POINTCLOUD2),
    "markers": ("/tls/network/markers", M.MARKER_ARRAY),
    "status": ("/tls/network/status", M.DIAGNOSTIC_ARRAY),
    # project -> scan_NNNN of every placed scan (REP 105 style static frames), with each full snapshot
    "tf_static": ("/tf_static", M.TF_MESSAGE),
}
#: names that stay absolute under a namespace (tf2's convention: one /tf_static per ROS graph; remap it
#: to a namespaced one where two graphs share a domain)
ABSOLUTE_TOPICS = {"/tf_static", "/tf"}


def ros_name(topic: str) -> str:
    """The name a node creates for a contract topic: relative (``tls/scans``) unless it is one of
    :data:`ABSOLUTE_TOPICS`; a name given without a leading slash is taken as it is."""
    return topic if topic in ABSOLUTE_TOPICS else topic.lstrip("/")


#: the contract's key of each default topic name: where a node publishes an app/records.py ``Output``
TOPIC_KEYS = {topic: key for key, (topic, _) in TOPICS.items()}
OUTPUT_TOPICS = [
    "/tls/scans",
    "/tls/targets",
    "/tls/prealignment",
    "/tls/prealignment/relative",
    "/tls/registrations",
    "/tls/scan_poses",
    "/tls/network/relative_poses",
    "/tls/poses",
    "/tls/map",
    "/tls/network/markers",
    "/tls/network/status",
    "/tf_static",
]


def msg_class(msgtype: str):
    """'sensor_msgs/msg/PointCloud2' -> the rclpy message class."""
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def qos_events(depth: int = 100) -> QoSProfile:
    """Reliable, volatile: for streams where every message matters (scans, priors, registrations)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


#: the queue of a sensor stream: Fast DDS's default resource limit (max_samples 5000; a deeper KEEP_LAST
#: history is cut to it). 5 s of a 100 Hz IMU replayed at 10x: with 2000 a prealignment node starved for
#: 2 s on a loaded 2-core machine lost IMU samples ("IMU gap of 1.8 s during the carry"), and its prior
#: was not the one `process` computes
SENSORS_KEPT = 5000


def qos_sensor(depth: int = SENSORS_KEPT) -> QoSProfile:
    """Sensor streams (IMU at 100-200 Hz): reliable with a deep queue so a busy node loses nothing."""
    return qos_events(depth)


#: how many block-adjuster /tls/network/status and /tls/network/markers messages a late subscriber (the
#: field display) asks for: the adjuster keeps the last outputs.snapshot_every (10) of them, the last full
#: snapshot and the changes after it (a reader gets at most what the writer keeps)
SNAPSHOT_HISTORY = 100


def qos_latched(depth: int = 1) -> QoSProfile:
    """Network state snapshots (map, poses, markers): transient local so a late display gets the latest."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


class TlsNode(Node):
    """A Node with raw-CDR helpers bound to the topic contract. Parameters given in a params file
    are declared automatically, so the nested sections (``icp.*``) reach the core as they are."""

    def __init__(self, name: str, **kw):
        kw.setdefault("allow_undeclared_parameters", True)
        kw.setdefault("automatically_declare_parameters_from_overrides", True)
        super().__init__(name, **kw)

    def raw_publisher(self, key_or_topic: str, msgtype: str | None = None, qos: QoSProfile | None = None):
        topic, mtype = TOPICS.get(key_or_topic, (key_or_topic, msgtype))
        pub = self.create_publisher(msg_class(mtype), ros_name(topic), qos or qos_events())

        def publish(msg):
            pub.publish(M.serialize(msg, mtype))

        publish.publisher = pub
        return publish

    def raw_subscription(
        self, key_or_topic: str, callback: Callable, msgtype: str | None = None, qos: QoSProfile | None = None
    ):
        """Subscribe; ``callback(msg)`` gets the decoded rosbags message. A message that cannot be
        decoded is logged and reported to ``on_bad_message`` (never raised into the executor)."""
        topic, mtype = TOPICS.get(key_or_topic, (key_or_topic, msgtype))

        def cb(data: bytes):
            try:
                msg = M.deserialize(data, mtype)
            except Exception as e:  # corrupt CDR
                self.on_bad_message(topic, f"cannot decode {mtype}: {type(e).__name__}: {e}")
                return
            try:
                callback(msg)
            except Exception as e:  # a bug or bad content must not take the graph down
                self.get_logger().error(f"error handling {topic}: {type(e).__name__}: {e}")
                self.on_bad_message(topic, f"{type(e).__name__}: {e}")

        return self.create_subscription(msg_class(mtype), ros_name(topic), cb, qos or qos_events(), raw=True)

    def on_bad_message(self, topic: str, reason: str):
        self.get_logger().warning(f"bad message on {topic}: {reason}")

    def param(self, name: str, default):
        if not self.has_parameter(name):
            self.declare_parameter(name, default)
        return self.get_parameter(name).value


#: a node returns its heap's free memory to the system at most this often (tls_registration/heap.py)
RELEASE_EVERY_S = 10.0


def run(node_factory: Callable[[], Node], args=None) -> int:
    """main() of a node: init, spin, and a clean exit (code 0) on Ctrl-C / SIGINT / SIGTERM / SIGHUP.

    rclpy's own signal handlers are not used: ours set a flag, the executor spins in short slices and
    the node is shut down between callbacks. A node whose work may be cut short (``interrupt_on_stop``:
    scan_ingest, prealignment, icp_registration, whose outputs are messages) is also interrupted in the
    middle of one, so that it exits 0 within a moment even when a scan takes it many seconds; the block
    adjuster (its close writes the results) and the recorder (its file) finish their callback first.
    """
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from . import INTERRUPTIBLE, STARTED, install_stop_handlers, orphaned
    from . import STOP as stop  # set by our SIGINT/SIGTERM/SIGHUP handlers (installed at package import)

    install_stop_handlers()
    heap.configure()
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = SingleThreadedExecutor()
    try:
        node = node_factory()
        executor.add_node(node)
        STARTED.set()  # from now on a stop shuts the node down cleanly (before: exit 0 at once)
        if getattr(node, "interrupt_on_stop", False):
            INTERRUPTIBLE.set()
        try:
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
                heap.release(RELEASE_EVERY_S)
        except KeyboardInterrupt:  # a stop signal in the middle of a callback (interrupt_on_stop)
            pass
        finally:
            INTERRUPTIBLE.clear()
        # a node that must not lose what is already on its way (the recorder) takes it in first
        t_end = time.monotonic() + float(getattr(node, "drain_on_stop_s", 0.0))
        while rclpy.ok() and time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # a shutdown that hangs (in DDS, say) leaves the stacks of every thread in the node's log
        # before the launcher has to kill it, so the cause can be found
        faulthandler.dump_traceback_later(3.0, exit=False)
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            if orphaned():  # the launcher died: its own work done (the recorder's file), no DDS teardown
                sys.stdout.flush()
                os._exit(0)
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
    return 0


def params_dict(node: Node) -> dict:
    """All parameters of a node (from --params-file / -p) as a nested dict, every key checked
    (core/settings.py: an unknown key, a wrong type or a value out of range stops the node)."""
    # imported here: the player, recorder and display nodes share this module and need none of the stages
    from ..core.config import nest
    from ..core.settings import ROS_PARAMETERS, check_params

    flat = {name: p.value for name, p in node._parameters.items() if name not in ROS_PARAMETERS}
    return check_params(nest(flat))


def node_config(params: dict):
    """The nodes' own top-level keys of a checked params dict (core/settings.py ``NodeConfig``: the one
    place their defaults are written)."""
    from ..core.config import load_keys
    from ..core.settings import NodeConfig

    return load_keys(NodeConfig, params)
