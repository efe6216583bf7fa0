"""What the supervision tests share: a short cut of the demo bag, `tls-registration run` as a child process
whose node pids are read from its output, and process checks."""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from tls_registration.io.bags import BagReader, BagWriter

REPO = Path(__file__).resolve().parent.parent
DEMO = REPO / "bags" / "demo_two_rooms.mcap"
PARAMS = REPO / "config" / "small_interior.yaml"


def cut_demo(path: Path, n_scans: int) -> Path:
    """The demo bag up to (and 2 s after) its ``n_scans``-th scan: every topic, ground truth included."""
    scans = [m.log_time_ns for m in BagReader(DEMO, ["/scanner/points"])]
    t_end = scans[n_scans - 1] + 2 * 10**9
    with BagWriter(path) as w:
        for m in BagReader(DEMO):
            if m.log_time_ns <= t_end:
                w.write(m.topic, m.msgtype, m.data, m.log_time_ns)
    return path


def domain(offset: int) -> str:
    """A ROS domain of the range 120-139 (``TLS_TEST_DOMAIN_BASE`` moves it: two sessions of the suite on one
    machine must not share one, or their graphs hear each other), different per test."""
    return str(int(os.environ.get("TLS_TEST_DOMAIN_BASE", "120")) + offset % 20)


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


class Run:
    """`tls-registration run` in the background; its output is collected line by line."""

    def __init__(self, bag: Path | None, out: Path, dom: str, *extra: str, rate: float = 10.0, record: bool = False):
        """``bag`` None: the graph alone, as next to a live driver (until stopped)."""
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
        cmd = [sys.executable, "-m", "tls_registration.cli", "run", "--out", str(out)]
        cmd += ["--bag", str(bag)] if bag is not None else []
        cmd += ["--rate", str(rate), "--domain-id", dom, "--params", str(PARAMS), "--timeout", "300", *extra]
        if not record:
            cmd.append("--no-record")
        self.out = out
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def pids(self) -> dict[str, int]:
        """node -> its latest pid (the launcher prints 'started NAME (pid N)' and 'NAME restarted (... pid N)')."""
        out = {}
        for line in self.lines:
            m = re.search(r"started (\w+) \(pid (\d+)\)", line) or re.search(r"(\w+) restarted \(.*pid (\d+)\)", line)
            if m:
                out[m.group(1)] = int(m.group(2))
        return out

    def wait(self, timeout: float) -> int:
        rc = self.proc.wait(timeout=timeout)
        self._t.join(timeout=5)
        return rc

    def kill_node(self, name: str, sig=signal.SIGKILL) -> int:
        pid = self.pids()[name]
        os.kill(pid, sig)
        return pid

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def wait_for(pred, timeout: float, what: str, step: float = 0.2):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def poses_of(out: Path) -> dict[str, tuple[str, object]]:
    """poses.json of a run: scan id -> (status, 4x4 T_project_scan as a numpy array or None)."""
    import json

    import numpy as np

    scans = json.loads((Path(out) / "poses.json").read_text())["scans"]
    return {
        s["id"]: (s["status"], None if s.get("T_project_scan") is None else np.array(s["T_project_scan"], float))
        for s in scans
    }


def pose_differences(a: dict, b: dict) -> dict[str, tuple[float, float]]:
    """Per scan placed in both: (translation difference mm, rotation difference deg) between two
    :func:`poses_of` results."""
    import numpy as np

    out = {}
    for k in sorted(set(a) & set(b)):
        Ta, Tb = a[k][1], b[k][1]
        if Ta is None or Tb is None:
            continue
        R = Ta[:3, :3].T @ Tb[:3, :3]
        rot = np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
        out[k] = (float(np.linalg.norm(Ta[:3, 3] - Tb[:3, 3]) * 1e3), float(rot))
    return out


def transport_losses(out: Path) -> list[str]:
    """The prealignment's notes of sensor samples missing in its filter ("IMU gap ... during the carry"): on a
    machine starved far beyond the sensor queues (io: SENSORS_KEPT) samples are lost in transport and the
    priors cannot be those of `process`; a failed comparison says so."""
    log = Path(out) / "logs" / "prealignment.log"
    try:
        notes = [line[:200] for line in log.read_text().splitlines() if "IMU gap" in line]
    except OSError:
        notes = []
    return notes + _recording_losses(out)


def _recording_losses(out: Path) -> list[str]:
    """The IMU samples the graph's recording (session*.mcap, when it recorded) lacks against the bag replayed
    (the bag is the player's, named in its log): a restarted prealignment takes what it missed from that
    recording, so a recorder starved beyond its queue makes its priors differ for want of data."""
    from tls_registration.app.sensor_history import recordings
    from tls_registration.io.bags import BagError, BagReader

    rec = Path(out) / "session.mcap"
    log = Path(out) / "logs" / "bag_player.log"
    try:
        m = re.search(r"playing \d+ messages from (\S+) at rate", log.read_text())
    except OSError:
        return []
    if not m or not rec.exists():
        return []
    try:
        n_bag = sum(1 for _ in BagReader(m[1], ["/scanner/imu"]))
        n_rec = sum(sum(1 for _ in BagReader(f, ["/scanner/imu"])) for f in recordings(rec))
    except BagError:
        return []
    return [f"the recording holds {n_rec} of the bag's {n_bag} IMU samples"] if n_rec < n_bag else []
