"""What the tests that run real nodes share: a free local port, waiting for a condition, reading a
results file that may be half written, spinning a probe node's executor until something arrived."""

import json
import socket
import time
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout: float, what: str, step: float = 0.1):
    """The first truthy value of ``pred()`` within ``timeout`` s, else an AssertionError naming ``what``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def read_json(path: Path):
    """The JSON in ``path``, or None while it does not exist or is being written."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def spin_until(executor, seconds: float, until) -> bool:
    """Spin ``executor`` until ``until()`` holds (True) or ``seconds`` have passed (False)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        if until():
            return True
    return False


class LiveDemo:
    """The demo bag, plus one malformed scan between its 4th and 5th, replayed through the whole node graph
    (`tls-registration run`, recorded, rate 8, config/small_interior.yaml) on its own ROS domain, with the
    field display node started beside the graph before the replay. One live run for the tests that watch it
    (test_display_browser: the page following it) and those that check what it left (test_graph_e2e)."""

    RATE = 8.0  # the display and a browser share the two cores with the graph
    TIMEOUT_S = 300  # `run --timeout`: how long the last scan may take after the playback on a loaded machine

    def __init__(self, tmp: Path, demo: Path, params: Path, domain: int):
        import subprocess
        import sys
        import urllib.request

        from tls_registration.launcher import graph_env

        self.tmp, self.domain = tmp, domain
        self.bag = self._with_malformed_scan(demo, tmp / "demo_plus_malformed.mcap")
        self.out = tmp / "run"
        self.env = graph_env(domain)
        self.env.pop("TLS_DISPLAY_SCREENSHOT", None)
        self.params = params
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.display_log = tmp / "field_display.log"
        with open(self.display_log, "wb") as log:
            self.display = subprocess.Popen(
                [sys.executable, "-m", "tls_registration.nodes.display", "--ros-args", "-p", f"port:={self.port}"],
                env=self.env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

        def up():
            try:
                with urllib.request.urlopen(self.url + "healthz", timeout=1) as r:
                    return r.status == 200
            except OSError:
                return False

        wait_for(up, 30, "the display's web server")
        self.procs = []
        self.graph = self.start_graph(self.bag, self.out, "graph", record=True)
        self._rc = None

    @staticmethod
    def _with_malformed_scan(demo: Path, bag: Path) -> Path:
        """The demo bag with a PointCloud2 whose data is shorter than row_step says (valid CDR, invalid
        cloud) half-way between its 4th and 5th scans."""
        import numpy as np

        from tls_registration.io import messages as M
        from tls_registration.io.bags import BagReader, BagWriter

        scans = [m for m in BagReader(demo, ["/scanner/points"])]
        t_bad = (scans[3].log_time_ns + scans[4].log_time_ns) // 2
        bad = M.pointcloud(t_bad - 10**9, "riegl_vz_socs", np.zeros((1000, 3)))
        bad.data = bad.data[: len(bad.data) // 3]
        with BagWriter(bag) as w:
            injected = False
            for m in BagReader(demo):
                if not injected and m.log_time_ns > t_bad:
                    w.write_msg("/scanner/points", M.POINTCLOUD2, bad, t_bad)
                    injected = True
                w.write(m.topic, m.msgtype, m.data, m.log_time_ns)
        return bag

    def start_graph(self, bag: Path, out: Path, name: str, record: bool = False, rate: float = RATE):
        """`tls-registration run` of ``bag`` on this domain (the display keeps following); its output in
        tmp/NAME.log."""
        import subprocess
        import sys

        cmd = [sys.executable, "-m", "tls_registration.cli", "run", "--bag", str(bag), "--out", str(out)]
        cmd += ["--rate", str(rate), "--domain-id", str(self.domain), "--params", str(self.params)]
        cmd += ["--timeout", str(self.TIMEOUT_S)]
        cmd += [] if record else ["--no-record"]
        with open(self.tmp / f"{name}.log", "wb") as log:
            p = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(p)
        return p

    def wait(self, timeout: float = 400) -> tuple[int, str]:
        """The first graph run's exit code and output, once it has ended."""
        rc = self.graph.wait(timeout=timeout)
        return rc, (self.tmp / "graph.log").read_text()

    def stop_display(self):
        self.stop([self.display])

    def stop(self, procs=None):
        import subprocess

        procs = self.procs + [self.display] if procs is None else procs
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
