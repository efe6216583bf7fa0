"""Start the node graph as separate processes, supervise it, and stop it cleanly.

This is the project's own launcher (``ros2 launch`` is not on PyPI); ``launch/onboard.launch.py``
starts the same graph where ``ros2 launch`` exists. Every process gets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the caller set the variable (a scanner on another
host needs SUBNET), a ``ROS_DOMAIN_ID`` and the Fast DDS profile for large clouds.

Supervision (:meth:`Graph.supervise`, called by ``tls-registration run`` twice a second): a supervised
node that exits while the graph is not being stopped is started again with the same command line after
a back-off (``RestartPolicy``: 1 s, doubling up to 10 s), at most ``max_restarts`` times; every death and
restart is an :class:`Event`, printed in the launcher's log and published on ``tls/network/status``
(hardware_id ``launcher``, name ``node <name>``) by :class:`StatusReporter`. A restarted node rebuilds
its state from what the other nodes keep latched (docs/ARCHITECTURE.md "Supervision").

Nodes die with the launcher: each runs in its own process group (a Ctrl-C in the terminal reaches the
launcher only, which stops the nodes in order) and asks the kernel for SIGTERM when its parent dies
(``prctl(PR_SET_PDEATHSIG)``, set by the node itself at start-up, nodes/__init__.py, when
``TLS_LAUNCHER_PID`` names its parent), so a SIGKILL of the launcher leaves no orphan.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from .dds_shm import release_dead_participants

GRAPH = ["scan_ingest", "prealignment", "icp_registration", "block_adjuster"]
MODULES = {
    "scan_ingest": "tls_registration.nodes.ingest",
    "prealignment": "tls_registration.nodes.prealignment",
    "icp_registration": "tls_registration.nodes.icp",
    "block_adjuster": "tls_registration.nodes.adjuster",
    "mcap_recorder": "tls_registration.nodes.recorder",
    "bag_player": "tls_registration.nodes.player",
    "field_display": "tls_registration.nodes.display",
}
#: the variable a child checks its parent against before it asks for the parent-death signal
LAUNCHER_PID_ENV = "TLS_LAUNCHER_PID"


def graph_env(domain_id: int | None = None, base: dict | None = None) -> dict:
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    if "FASTDDS_DEFAULT_PROFILES_FILE" not in env:
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(
            resources.files("tls_registration") / "resources" / "fastdds_local.xml"
        )
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def domain_from_env(env: dict | None = None) -> int | None:
    """``ROS_DOMAIN_ID`` of the environment as an int (None when unset or empty); a value that is not a
    domain id (0-232) is refused with the valid range named."""
    raw = (os.environ if env is None else env).get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return None
    try:
        d = int(raw)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID={raw!r} is not an integer (valid: 0-232)") from None
    if not 0 <= d <= 232:
        raise ValueError(f"ROS_DOMAIN_ID={d} out of range (valid: 0-232)")
    return d


@dataclass(frozen=True)
class RestartPolicy:
    """How a dying node is restarted: after ``backoff_s`` (doubled with each restart of that node, at
    most ``backoff_max_s``), at most ``max_restarts`` times per node."""

    max_restarts: int = 3
    backoff_s: float = 1.0
    backoff_max_s: float = 10.0

    def delay(self, restarts: int) -> float:
        return min(self.backoff_max_s, self.backoff_s * 2.0**restarts)


@dataclass
class Event:
    """A supervised node died, was restarted or was given up (``kind``: died | restarted | given_up)."""

    kind: str
    node: str
    exit_code: int
    restarts: int
    max_restarts: int
    text: str

    def status(self) -> dict:
        """Its record on tls/network/status (level WARN, ERROR once given up)."""
        return {
            "level": 2 if self.kind == "given_up" else 1,
            "name": f"node {self.node}",
            "message": self.text,
            "hardware_id": "launcher",
            "values": {
                "node": self.node,
                "node_state": self.kind,
                "exit_code": str(self.exit_code),
                "restarts": str(self.restarts),
                "max_restarts": str(self.max_restarts),
            },
        }


def exit_text(code: int) -> str:
    """'killed by SIGKILL' / 'exit code 1'."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


@dataclass
class NodeProcess:
    name: str
    proc: subprocess.Popen
    log: Path | None = None
    cmd: list[str] = field(default_factory=list)
    supervised: bool = False
    restarts: int = 0
    died_at: float | None = None  # monotonic time its death was noticed (a restart is due)
    given_up: bool = False
    started_at: float = field(default_factory=time.monotonic)


@dataclass
class Graph:
    """A running set of node processes. ``ros_args``: given to every node (e.g. ``-r __ns:=/site_a``)."""

    env: dict
    log_dir: Path | None = None
    procs: list[NodeProcess] = field(default_factory=list)
    policy: RestartPolicy = field(default_factory=RestartPolicy)
    ros_args: list[str] = field(default_factory=list)
    stopping: bool = False

    def start(
        self,
        name: str,
        params_file: str | None = None,
        params: dict | None = None,
        remaps: dict | None = None,
        supervise: bool = False,
    ) -> NodeProcess:
        cmd = [sys.executable, "-m", MODULES[name], "--ros-args", *self.ros_args]
        if params_file:
            cmd += ["--params-file", str(params_file)]
        for k, v in (params or {}).items():
            cmd += ["-p", f"{k}:={_param_literal(v)}"]
        for a, b in (remaps or {}).items():
            cmd += ["-r", f"{a}:={b}"]
        np_ = NodeProcess(name, self._spawn(name, cmd), None, cmd, supervise)
        np_.log = self._log_path(name)
        self.procs.append(np_)
        return np_

    def _log_path(self, name: str) -> Path | None:
        return None if self.log_dir is None else self.log_dir / f"{name}.log"

    def _spawn(self, name: str, cmd: list[str]) -> subprocess.Popen:
        out = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self._log_path(name), "ab")  # a restart appends to the same log
        env = dict(self.env, **{LAUNCHER_PID_ENV: str(os.getpid())})
        try:
            # own session and process group: the terminal's Ctrl-C reaches the launcher, which stops the
            # nodes in order; the parent-death signal is set by the node (nodes/__init__.py)
            return subprocess.Popen(
                cmd, env=env, stdout=out or subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True
            )
        finally:
            if out is not None:
                out.close()

    def alive(self) -> list[str]:
        return [p.name for p in self.procs if p.proc.poll() is None]

    def supervise(self) -> list[Event]:
        """Notice supervised nodes that died and restart those whose back-off is over (see the module
        docstring). Returns what happened, for the caller to log and report."""
        events: list[Event] = []
        if self.stopping:
            return events
        now = time.monotonic()
        for p in self.procs:
            code = p.proc.poll()
            if not p.supervised or p.given_up or code is None:
                continue
            pol = self.policy
            if p.died_at is None:
                p.died_at = now
                if p.restarts >= pol.max_restarts:
                    p.given_up = True
                    events.append(
                        Event(
                            "given_up",
                            p.name,
                            code,
                            p.restarts,
                            pol.max_restarts,
                            f"{p.name} died ({exit_text(code)}) after {p.restarts} restarts: not restarted again",
                        )
                    )
                    continue
                delay = pol.delay(p.restarts)
                events.append(
                    Event(
                        "died",
                        p.name,
                        code,
                        p.restarts,
                        pol.max_restarts,
                        f"{p.name} died ({exit_text(code)}) after {now - p.started_at:.1f} s; "
                        f"restart {p.restarts + 1} of {pol.max_restarts} in {delay:.1f} s",
                    )
                )
            if now - p.died_at >= pol.delay(p.restarts):
                release_dead_participants()  # the dead node's shared-memory ports, or the new one can't listen
                p.proc = self._spawn(p.name, p.cmd)
                p.restarts += 1
                p.died_at = None
                p.started_at = now
                events.append(
                    Event(
                        "restarted",
                        p.name,
                        code,
                        p.restarts,
                        pol.max_restarts,
                        f"{p.name} restarted (restart {p.restarts} of {pol.max_restarts}, pid {p.proc.pid}): "
                        "it rebuilds its state from the graph's latched topics",
                    )
                )
        return events

    def given_up(self) -> list[str]:
        return [p.name for p in self.procs if p.given_up]

    def stop(self, timeout: float = 5.0, names: list[str] | None = None) -> dict[str, int]:
        """SIGINT each process, wait up to ``timeout`` s, then SIGKILL what is left (its whole process
        group). Returns exit codes."""
        if names is None:
            self.stopping = True  # no restarts from now on
        targets = [p for p in self.procs if names is None or p.name in names]
        for p in targets:
            if p.proc.poll() is None:
                p.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        codes = {}
        for p in targets:
            try:
                codes[p.name] = p.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    p.proc.kill()
                codes[p.name] = p.proc.wait()
        if any(c == -signal.SIGKILL for c in codes.values()):
            release_dead_participants()  # what the killed ones held in /dev/shm
        return codes


class StatusReporter:
    """The launcher's own voice on ``tls/network/status`` (relative: under the graph's namespace):
    one DiagnosticStatus per supervision event, reliable and transient local (the last 100 kept), so a
    display or node that joins later still sees which node died and was restarted."""

    def __init__(self, domain_id: int | None, namespace: str = ""):
        import rclpy
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from .io import messages as M

        self._M = M
        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        kw = {"domain_id": domain_id} if domain_id is not None else {}
        rclpy.init(args=[], context=self.ctx, signal_handler_options=_no_signals(), **kw)
        self.node = rclpy.create_node("graph_supervisor", namespace=namespace or None, context=self.ctx)
        from diagnostic_msgs.msg import DiagnosticArray

        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.pub = self.node.create_publisher(DiagnosticArray, "tls/network/status", qos)

    def report(self, event: Event) -> None:
        M = self._M
        msg = M.diagnostic_array(time.time_ns(), [event.status()])
        self.pub.publish(M.serialize(msg, M.DIAGNOSTIC_ARRAY))

    def close(self) -> None:
        try:
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.ctx)


def _no_signals():
    from rclpy.signals import SignalHandlerOptions

    return SignalHandlerOptions.NO


def _param_literal(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_param_literal(x) for x in v) + "]"
    if isinstance(v, str):
        return v
    return repr(v)
