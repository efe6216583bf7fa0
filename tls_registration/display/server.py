"""Read-only web server of the field display: Python's http.server with server-sent events.

GET ``/`` (the page), ``/static/app.js``, ``/static/app.css``, ``/api/state`` (compact JSON snapshot),
``/api/map`` (decimated plan view of ``/tls/map``), ``/events`` (SSE: one ``state`` event per change,
at most every ``min_interval_s``), ``/healthz``. Nothing else: every other method answers 405, there
are no write endpoints. Bound to 127.0.0.1 unless told otherwise. The page puts every string from
the graph into the DOM with ``textContent`` / attributes, never as HTML.
"""

from __future__ import annotations

import json
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from .state import DisplayState

STATIC = Path(__file__).resolve().parent / "static"
_FILES = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/static/app.css": ("app.css", "text/css; charset=utf-8"),
}
_CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)


def dumps(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default).encode()


def _default(o):
    try:
        return float(o)
    except (TypeError, ValueError):
        return str(o)


class DisplayServer:
    def __init__(self, state: DisplayState, host: str = "127.0.0.1", port: int = 8765, min_interval_s: float = 0.2):
        self.state = state
        self.min_interval_s = float(min_interval_s)
        self.stopping = threading.Event()
        self.httpd = ThreadingHTTPServer((host, int(port)), self._handler())
        self.httpd.daemon_threads = True
        self.thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self) -> DisplayServer:
        self.thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2}, name="field-display-http", daemon=True
        )
        self.thread.start()
        return self

    def stop(self):
        self.stopping.set()
        with self.state.changed:
            self.state.changed.notify_all()
        self.httpd.shutdown()
        self.httpd.server_close()
        if self.thread is not None:
            self.thread.join(timeout=2.0)

    def _handler(self):
        """The request handler class bound to this server (http.server makes one instance per request)."""
        return type("Handler", (DisplayRequestHandler,), {"display": self})


class DisplayRequestHandler(BaseHTTPRequestHandler):
    """The display's read-only endpoints (the module docstring): GET and HEAD of the page, its static
    files, the state and map snapshots, the health check and the event stream; 405 for every other
    method. ``display`` is the :class:`DisplayServer` whose state it serves (set on the subclass that
    :meth:`DisplayServer._handler` makes)."""

    display: DisplayServer
    protocol_version = "HTTP/1.1"
    server_version = "tls-field-display"

    def log_message(self, *args):  # quiet: the node logs what matters
        pass

    def _headers(self, code, ctype, length=None, extra=None):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", _CSP)
        self.send_header("Referrer-Policy", "no-referrer")
        if length is not None:
            self.send_header("Content-Length", str(length))
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()

    def _send(self, code, ctype, body: bytes):
        self._headers(code, ctype, len(body))
        if self.command != "HEAD":
            self.wfile.write(body)

    def do_HEAD(self):
        self.do_GET()

    def do_GET(self):
        path = self.path.split("?", 1)[0]
        if path in _FILES:
            name, ctype = _FILES[path]
            try:
                body = (STATIC / name).read_bytes()
            except OSError:
                return self._send(404, "text/plain; charset=utf-8", b"not found")
            return self._send(200, ctype, body)
        if path == "/api/state":
            return self._send(200, "application/json", dumps(self.display.state.snapshot()))
        if path == "/api/map":
            return self._send(200, "application/json", dumps(self.display.state.map_json()))
        if path == "/healthz":
            return self._send(200, "text/plain; charset=utf-8", b"ok")
        if path == "/events" and self.command == "GET":
            return self._events()
        return self._send(404, "text/plain; charset=utf-8", b"not found")

    def _refuse(self):
        self._send(HTTPStatus.METHOD_NOT_ALLOWED, "text/plain; charset=utf-8", b"read-only")

    do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _refuse

    def _events(self):
        self.close_connection = True
        self._headers(200, "text/event-stream", extra={"Connection": "close"})
        rev = -1
        last_sent = 0.0
        try:
            self.wfile.write(b"retry: 1000\n\n")
            while not self.display.stopping.is_set():
                cur = self.display.state.wait(rev, timeout=10.0)
                if self.display.stopping.is_set():
                    break
                if cur == rev:
                    self.wfile.write(b": keep-alive\n\n")
                    self.wfile.flush()
                    continue
                dt = time.monotonic() - last_sent
                if dt < self.display.min_interval_s:  # coalesce bursts (one adjustment = many messages)
                    time.sleep(self.display.min_interval_s - dt)
                snap = self.display.state.snapshot()
                rev = snap["rev"]
                self.wfile.write(b"event: state\ndata: " + dumps(snap) + b"\n\n")
                self.wfile.flush()
                last_sent = time.monotonic()
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass
