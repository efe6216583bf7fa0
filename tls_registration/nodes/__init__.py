"""The ROS 2 nodes: thin adapters around the core, one process each.

Importing this package first installs SIGINT/SIGTERM/SIGHUP handlers that set :data:`STOP`: a node asked to
stop while it is still importing its libraries (filterpy, scipy, rclpy: two seconds alone, many more when a
whole graph starts at once on two cores) or building itself exits 0 at once (:data:`STARTED`: nothing to
save yet), instead of dying from a KeyboardInterrupt in an import or finishing the imports first.

A node started by the launcher (``TLS_LAUNCHER_PID`` = its parent) asks the kernel for SIGTERM when that
parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``); if the parent is already gone it stops at once. A node
told to stop whose launcher is gone (an orphan) exits hard after :data:`ORPHAN_GRACE_S` if its clean
shutdown has not finished by then: nothing may outlive a killed launcher for long.
"""

import os
import signal
import sys
import threading

from ..interrupt import StopInterrupt

STOP = threading.Event()
#: the signals that stop a node cleanly (SIGHUP: the terminal or ssh session closed)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: an orphaned node (its launcher died) that is still shutting down after this long exits hard
ORPHAN_GRACE_S = 3.0
_PR_SET_PDEATHSIG = 1


def _launcher_pid() -> int | None:
    try:
        return int(os.environ.get("TLS_LAUNCHER_PID", ""))
    except ValueError:
        return None


def orphaned() -> bool:
    """Whether this node was started by a launcher that is no longer its parent (the launcher died)."""
    pid = _launcher_pid()
    return pid is not None and os.getppid() != pid


def _hard_exit_later():
    """SIGALRM with its default action in ORPHAN_GRACE_S: the kernel ends the process then, whatever the
    interpreter is doing (a thread timer would need the GIL, which a call into DDS may hold)."""
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(int(ORPHAN_GRACE_S))


#: set by ``common.run`` while a node whose work may be cut short (``interrupt_on_stop``: its outputs are
#: messages, a scan half done is simply not published) spins: a stop signal then also raises
#: KeyboardInterrupt in the main thread, so that a node in the middle of a long callback (a scan's ingest
#: or ICP on a loaded machine) stops within a moment instead of after it
INTERRUPTIBLE = threading.Event()


#: set by ``common.run`` once the node exists: a stop before (while the process still imports its libraries,
#: seconds when a whole graph starts at once on two cores, or builds the node) has nothing to save or close
STARTED = threading.Event()


def _request_stop(*_):
    if not STARTED.is_set():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    if not STOP.is_set() and orphaned():
        _hard_exit_later()
    STOP.set()
    if INTERRUPTIBLE.is_set():
        INTERRUPTIBLE.clear()  # once: the node's shutdown itself is not interrupted
        raise StopInterrupt


def install_stop_handlers():
    """SIGINT, SIGTERM and SIGHUP set :data:`STOP` (main thread only)."""
    if threading.current_thread() is threading.main_thread():
        for sig in STOP_SIGNALS:
            signal.signal(sig, _request_stop)


def _die_with_launcher():
    """Ask for SIGTERM when the launcher dies (Linux); stop now if it already has."""
    if _launcher_pid() is None:
        return
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the orphan check below and at stop still hold
            pass
    if orphaned():  # the launcher died before the request was in place
        _request_stop()


install_stop_handlers()
_die_with_launcher()
