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
