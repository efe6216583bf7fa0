"""The ROS 2 nodes: thin adapters around the core, one process each.

Importing this package first installs SIGINT/SIGTERM handlers that only set :data:`STOP`: a node
asked to stop while it is still importing its libraries (filterpy, scipy, rclpy take a second or two)
then exits 0 as soon as it reaches its loop, instead of dying from a KeyboardInterrupt in an import.
"""

import signal
import threading

STOP = threading.Event()


def _request_stop(*_):
    STOP.set()


if threading.current_thread() is threading.main_thread():
    for _sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_sig, _request_stop)
