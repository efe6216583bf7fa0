"""Web server of the field display: starlette on uvicorn (asyncio: an idle connection costs a socket, not
a thread), in a thread of its own next to the node's executor.

GET ``/`` (the page), ``/static/*``, ``/api/state`` (compact JSON snapshot), ``/api/map`` (decimated plan
view of ``/tls/map``), ``/api/slice?a=..&b=..`` (a vertical section across a link, both scans' points),
``/api/report`` (the full reasons and statistics of the last snapshot), ``/events`` (SSE: one ``state``
event per change, at most every ``min_interval_s``), ``/healthz``.

Writes (POST ``/api/manual_prealignment``, ``/api/exclude_link``) act on the graph, so they need:

* the token printed at start (as Jupyter does: ``http://127.0.0.1:8765/?token=...``), sent by the page in
  the ``X-TLS-Token`` header (compared in constant time);
* the same origin: an ``Origin`` or ``Sec-Fetch-Site`` header from another site is refused, and the body
  must be ``application/json`` (a cross-site form cannot send that without a preflight, which is refused);

else 403. Every request's ``Host`` header must name the bound address (or, bound to all interfaces, this
machine or an ``allowed_hosts`` name): a DNS-rebinding page gets 403. Bounded: at most
``max_connections`` connections and tasks (503 beyond), at most ``max_streams`` event streams, and a
connection that sends nothing for ``idle_timeout_s`` is closed (also one that never sent a request).
Bound to 127.0.0.1 unless told otherwise. The page puts every string from the graph into the DOM with
``textContent`` / attributes, never as HTML.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import math
import secrets
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import uvicorn
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response, StreamingResponse
from starlette.routing import Route
from uvicorn.protocols.http.h11_impl import H11Protocol

from .state import DisplayState

STATIC = Path(__file__).resolve().parent / "static"
_STATIC_FILES = {
    "app.js": "text/javascript; charset=utf-8",
    "app.css": "text/css; charset=utf-8",
}
_CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Content-Security-Policy": _CSP,
    "Referrer-Policy": "no-referrer",
}

#: a write handler: (kind, payload) -> what to tell the page; raises ValueError for a bad request
WriteHandler = Callable[[str, dict], dict]


def dumps(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default).encode()


def _default(o):
    try:
        x = float(o)
        return x if math.isfinite(x) else None
    except (TypeError, ValueError):
        return str(o)


class _Json(Response):
    media_type = "application/json"

    def render(self, content) -> bytes:
        return dumps(content)


class IdleClosingH11(H11Protocol):
    """uvicorn's h11 protocol, but a connection that never sends a request is closed after the keep-alive
    timeout too (uvicorn only times out idle connections between requests)."""

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self.timeout_keep_alive_task = self.loop.call_later(self.timeout_keep_alive, self.timeout_keep_alive_handler)


def host_names(host: str) -> set[str]:
    """The Host header values (without port) a page served from ``host`` may send: the bound address,
    and for loopback 'localhost'; for all interfaces this machine's names and addresses."""
    names = {host.lower().strip("[]")}
    try:
        ip = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return names
    if ip.is_loopback:
        names |= {"localhost", "127.0.0.1", "::1"}
    if ip.is_unspecified:
        names |= {"localhost", "127.0.0.1", "::1"}
        hn = socket.gethostname()
        names |= {hn.lower(), socket.getfqdn().lower()}
        try:
            names |= {a for a in socket.gethostbyname_ex(hn)[2]}
        except OSError:
            pass
        names |= _interface_addresses()
    return names


def _interface_addresses() -> set[str]:
    """The IPv4 addresses of this machine's interfaces (where a tablet on the LAN reaches it)."""
    out = set()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # no packet is sent: only the route's source address
            out.add(s.getsockname()[0])
    except OSError:
        pass
    return out


def request_host(headers) -> str:
    """The host of a Host header without its port ('[::1]:8765' -> '::1')."""
    h = headers.get("host", "").strip().lower()
    if h.startswith("["):
        return h[1 : h.find("]")] if "]" in h else h
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class DisplayServer:
    """The page, its API and its event stream for one :class:`DisplayState` (module docstring)."""

    def __init__(
        self,
        state: DisplayState,
        host: str = "127.0.0.1",
        port: int = 8765,
        min_interval_s: float = 0.2,
        token: str | None = None,
        on_write: WriteHandler | None = None,
        max_connections: int = 64,
        max_streams: int = 16,
        idle_timeout_s: float = 20.0,
        allowed_hosts: tuple = (),
        slice_source=None,
    ):
        self.state = state
        self.min_interval_s = float(min_interval_s)
        self.token = token or secrets.token_urlsafe(24)
        self.on_write = on_write
        self.max_streams = int(max_streams)
        self.streams = 0
        self.slice_source = slice_source  # (a, b, params) -> dict, the slice view's points
        self.stopping = threading.Event()
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, int(port)))
        self.sock.listen(128)
        self.host = host
        self.allowed = host_names(host) | {h.lower() for h in allowed_hosts}
        self.app = self._app()
        cfg = uvicorn.Config(
            self.app,
            log_level="warning",
            access_log=False,
            lifespan="off",
            http=IdleClosingH11,
            ws="none",
            limit_concurrency=int(max_connections),
            timeout_keep_alive=max(1, int(round(idle_timeout_s))),
            timeout_graceful_shutdown=1,
            server_header=False,
        )
        self.uv = uvicorn.Server(cfg)
        self.thread: threading.Thread | None = None

    # ------------------------------------------------------------ life cycle
    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def url(self) -> str:
        h = self.sock.getsockname()[0]
        return f"http://{'[' + h + ']' if ':' in h else h}:{self.port}/"

    @property
    def url_with_token(self) -> str:
        return f"{self.url}?token={self.token}"

    def start(self) -> DisplayServer:
        self.thread = threading.Thread(
            target=self.uv.run, kwargs={"sockets": [self.sock]}, name="field-display-http", daemon=True
        )
        self.thread.start()
        t0 = time.monotonic()
        while not self.uv.started and time.monotonic() - t0 < 10 and self.thread.is_alive():
            time.sleep(0.02)
        return self

    def stop(self):
        self.stopping.set()
        self.uv.should_exit = True
        if self.thread is not None:
            self.thread.join(timeout=3.0)
        try:
            self.sock.close()
        except OSError:
            pass

    # ------------------------------------------------------------ the application
    def _app(self) -> Starlette:
        routes = [
            Route("/", self.page, methods=["GET", "HEAD"]),
            Route("/index.html", self.page, methods=["GET", "HEAD"]),
            Route("/static/{name}", self.static, methods=["GET", "HEAD"]),
            Route("/api/state", self.api_state, methods=["GET", "HEAD"]),
            Route("/api/map", self.api_map, methods=["GET", "HEAD"]),
            Route("/api/slice", self.api_slice, methods=["GET"]),
            Route("/api/report", self.api_report, methods=["GET"]),
            Route("/events", self.events, methods=["GET"]),
            Route("/healthz", self.healthz, methods=["GET", "HEAD"]),
            Route("/api/manual_prealignment", self.write("manual_prealignment"), methods=["POST"]),
            Route("/api/exclude_link", self.write("exclude_link"), methods=["POST"]),
        ]
        app = Starlette(routes=routes)
        return _Guard(app, self)

    async def page(self, request: Request):
        return FileResponse(STATIC / "index.html", media_type="text/html; charset=utf-8", headers=_HEADERS)

    async def static(self, request: Request):
        name = request.path_params["name"]
        if name not in _STATIC_FILES:
            return PlainTextResponse("not found", 404, headers=_HEADERS)
        return FileResponse(STATIC / name, media_type=_STATIC_FILES[name], headers=_HEADERS)

    async def api_state(self, request: Request):
        return _Json(self.state.snapshot(), headers=_HEADERS)

    async def api_map(self, request: Request):
        return _Json(self.state.map_json(), headers=_HEADERS)

    async def api_report(self, request: Request):
        return _Json(self.state.details(), headers=_HEADERS)

    async def api_slice(self, request: Request):
        a, b = request.query_params.get("a", ""), request.query_params.get("b", "")
        if self.slice_source is None:
            return _Json({"error": "no scans kept for slices"}, 404, headers=_HEADERS)
        try:
            thick = float(request.query_params.get("thickness", "0.08"))
            out = await asyncio.to_thread(self.slice_source, a, b, thick)
        except ValueError as e:
            return _Json({"error": str(e)}, 400, headers=_HEADERS)
        return _Json(out, headers=_HEADERS)

    async def healthz(self, request: Request):
        return PlainTextResponse("ok", headers=_HEADERS)

    def write(self, kind: str):
        async def handler(request: Request):
            why = self._refuse_write(request)
            if why:
                return PlainTextResponse(why, 403, headers=_HEADERS)
            if self.on_write is None:
                return PlainTextResponse("this display does not take input", 403, headers=_HEADERS)
            try:
                body = await request.body()
                if len(body) > 65536:
                    raise ValueError("request too large")
                payload = json.loads(body or b"{}")
                if not isinstance(payload, dict):
                    raise ValueError("a JSON object is expected")
                out = await asyncio.to_thread(self.on_write, kind, payload)
            except (ValueError, TypeError, KeyError) as e:
                return _Json({"ok": False, "error": str(e)[:300]}, 400, headers=_HEADERS)
            return _Json({"ok": True, **(out or {})}, headers=_HEADERS)

        return handler

    def _refuse_write(self, request: Request) -> str:
        """Why a write is refused ('' when it is allowed): token, same origin, JSON body."""
        h = request.headers
        tok = h.get("x-tls-token", "")
        if not tok and h.get("authorization", "").lower().startswith(("token ", "bearer ")):
            tok = h["authorization"].split(" ", 1)[1].strip()
        if not tok or not hmac.compare_digest(tok.encode(), self.token.encode()):
            return "a write needs the display's token (printed when the display started)"
        origin = h.get("origin")
        if origin is not None and origin != f"http://{h.get('host', '')}":
            return "writes from another origin are refused"
        if h.get("sec-fetch-site", "same-origin") not in ("same-origin", "none"):
            return "writes from another site are refused"
        if h.get("content-type", "").split(";")[0].strip().lower() != "application/json":
            return "a write is a JSON body (Content-Type: application/json)"
        return ""

    async def events(self, request: Request):
        if self.streams >= self.max_streams:
            return PlainTextResponse("too many open event streams", 503, headers=_HEADERS)
        self.streams += 1

        async def stream():
            rev, last_ka = -1, time.monotonic()
            try:
                yield b"retry: 1000\n\n"
                while not self.stopping.is_set():
                    if self.state.revision != rev:
                        snap = self.state.snapshot()
                        rev = snap["rev"]
                        yield b"event: state\ndata: " + dumps(snap) + b"\n\n"
                        last_ka = time.monotonic()
                    elif time.monotonic() - last_ka > 10.0:
                        yield b": keep-alive\n\n"
                        last_ka = time.monotonic()
                    # coalesce bursts (one adjustment = many messages) and poll the revision
                    await asyncio.sleep(self.min_interval_s)
                    if await request.is_disconnected():
                        break
            finally:
                self.streams -= 1

        return StreamingResponse(
            stream(), media_type="text/event-stream", headers={**_HEADERS, "X-Accel-Buffering": "no"}
        )


class _Guard:
    """ASGI middleware: the Host check (403) before any route."""

    def __init__(self, app, server: DisplayServer):
        self.app, self.server = app, server

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
            if request_host(headers) not in self.server.allowed:
                resp = PlainTextResponse("host not allowed", 403, headers=_HEADERS)
                await resp(scope, receive, send)
                return
        await self.app(scope, receive, send)


__all__ = ["DisplayServer", "dumps", "host_names", "JSONResponse"]
