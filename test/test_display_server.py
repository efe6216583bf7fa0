"""The display's web server (starlette on uvicorn): Host check, token and same origin for writes, bounded
connections with an idle timeout. In-process, no DDS."""

import http.client
import json
import socket
import threading
import time

import pytest
from live import free_port, wait_for
from test_display import chain

from tls_registration.display.server import DisplayServer, host_names
from tls_registration.display.state import DisplayState


@pytest.fixture()
def server():
    st = DisplayState()
    chain(st, 3)
    calls = []

    def on_write(kind, payload):
        if "scan" not in payload:
            raise ValueError("scan missing")
        calls.append((kind, payload))
        return {"sent": payload["scan"]}

    srv = DisplayServer(st, "127.0.0.1", free_port(), min_interval_s=0.05, on_write=on_write, idle_timeout_s=1).start()
    try:
        yield srv, calls
    finally:
        srv.stop()


def request(srv, method, path, body=None, headers=None):
    c = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=5)
    h = {"Host": f"127.0.0.1:{srv.port}"} | (headers or {})
    c.request(method, path, body=body, headers=h)
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, data


def test_host_header_must_name_the_bound_address(server):
    srv, _ = server
    assert request(srv, "GET", "/api/state")[0] == 200
    assert request(srv, "GET", "/api/state", headers={"Host": f"localhost:{srv.port}"})[0] == 200
    # a DNS-rebinding page: its own name resolved to 127.0.0.1
    for host in ("evil.example", f"evil.example:{srv.port}", f"192.168.1.50:{srv.port}"):
        status, body = request(srv, "GET", "/api/state", headers={"Host": host})
        assert status == 403 and b"host" in body
    assert "localhost" in host_names("127.0.0.1") and "evil.example" not in host_names("0.0.0.0")


def test_write_without_token_or_from_another_origin_is_refused(server):
    srv, calls = server
    body = json.dumps({"scan": "scan_0002", "x": 1.0, "y": 2.0, "yaw_deg": 10.0})
    js = {"Content-Type": "application/json"}
    ok = js | {"X-TLS-Token": srv.token, "Origin": f"http://127.0.0.1:{srv.port}"}
    assert request(srv, "POST", "/api/manual_prealignment", body, js)[0] == 403
    assert request(srv, "POST", "/api/manual_prealignment", body, js | {"X-TLS-Token": "guess"})[0] == 403
    assert request(srv, "POST", "/api/manual_prealignment", body, ok | {"Origin": "http://evil.example"})[0] == 403
    assert request(srv, "POST", "/api/manual_prealignment", body, ok | {"Sec-Fetch-Site": "cross-site"})[0] == 403
    form = ok | {"Content-Type": "application/x-www-form-urlencoded"}
    assert request(srv, "POST", "/api/manual_prealignment", body, form)[0] == 403
    assert calls == []
    status, data = request(srv, "POST", "/api/manual_prealignment", body, ok)
    assert status == 200 and json.loads(data) == {"ok": True, "sent": "scan_0002"}
    assert calls == [("manual_prealignment", json.loads(body))]
    status, data = request(srv, "POST", "/api/exclude_link", "{}", ok)
    assert status == 400 and "scan missing" in json.loads(data)["error"]
    assert request(srv, "POST", "/api/state", "{}", ok)[0] == 405  # reads take no writes


def test_idle_connections_cost_no_thread_and_are_closed(server):
    srv, _ = server
    n0 = threading.active_count()
    socks = [socket.create_connection(("127.0.0.1", srv.port)) for _ in range(200)]
    try:
        time.sleep(0.3)
        assert threading.active_count() <= n0 + 2
        # nothing sent: closed after the idle timeout (1 s here)
        for s in socks[:20]:
            s.settimeout(5)
        t0 = time.monotonic()
        assert all(s.recv(10) == b"" for s in socks[:20])
        assert time.monotonic() - t0 < 4
    finally:
        for s in socks:
            s.close()
    # and the server still answers
    wait_for(lambda: request(srv, "GET", "/healthz")[0] == 200, 5, "the server after the idle sockets")


def test_event_streams_are_bounded():
    st = DisplayState()
    srv = DisplayServer(st, "127.0.0.1", free_port(), min_interval_s=0.05, max_streams=2).start()
    conns = []
    try:
        for _ in range(2):
            c = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=5)
            c.request("GET", "/events", headers={"Host": f"127.0.0.1:{srv.port}"})
            r = c.getresponse()
            assert r.status == 200
            conns.append(c)
        wait_for(lambda: srv.streams == 2, 5, "two open streams")
        assert request(srv, "GET", "/events")[0] == 503
    finally:
        for c in conns:
            c.close()
        srv.stop()
