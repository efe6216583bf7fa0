"""Start the node graph as separate processes, and stop it cleanly.

This is the project's own launcher (``ros2 launch`` is not on PyPI); ``launch/onboard.launch.py``
starts the same graph where ``ros2 launch`` exists. Every process gets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the caller set the variable (a scanner on another
host needs SUBNET), a ``ROS_DOMAIN_ID`` and the Fast DDS profile for large clouds.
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


@dataclass
class NodeProcess:
    name: str
    proc: subprocess.Popen
    log: Path | None = None


@dataclass
class Graph:
    """A running set of node processes."""

    env: dict
    log_dir: Path | None = None
    procs: list[NodeProcess] = field(default_factory=list)

    def start(
        self, name: str, params_file: str | None = None, params: dict | None = None, remaps: dict | None = None
    ) -> NodeProcess:
        cmd = [sys.executable, "-m", MODULES[name], "--ros-args"]
        if params_file:
            cmd += ["--params-file", str(params_file)]
        for k, v in (params or {}).items():
            cmd += ["-p", f"{k}:={_param_literal(v)}"]
        for a, b in (remaps or {}).items():
            cmd += ["-r", f"{a}:={b}"]
        out = None
        log = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = self.log_dir / f"{name}.log"
            out = open(log, "wb")
        proc = subprocess.Popen(
            cmd, env=self.env, stdout=out or subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True
        )
        np_ = NodeProcess(name, proc, log)
        self.procs.append(np_)
        return np_

    def alive(self) -> list[str]:
        return [p.name for p in self.procs if p.proc.poll() is None]

    def stop(self, timeout: float = 5.0, names: list[str] | None = None) -> dict[str, int]:
        """SIGINT each process, wait up to ``timeout`` s, then SIGKILL what is left. Returns exit codes."""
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
                p.proc.kill()
                codes[p.name] = p.proc.wait()
        return codes


def _param_literal(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_param_literal(x) for x in v) + "]"
    if isinstance(v, str):
        return v
    return repr(v)
