"""The console's server as an attacker meets it (services.console.server on uvicorn, no bus):
a request trickled a byte at a time, a connection that never speaks, more connections than
the bound, a body larger than its route takes, any HTTP method, a route that fails inside:
each ends in a bounded time or a one-line JSON answer, and the server goes on serving."""
from __future__ import annotations

import contextlib
import http.client
import json
import socket
import threading
import time
from urllib.parse import urlsplit

import pytest

from shared import bus
from shared.config import load_robot

from services.console import handler
from services.console.server import Console, make_server, url_of
from tests.services.console.test_auth import Client, serving
from tests.services.console.test_strict_inputs import _raw

ROBOT = load_robot(None)
#: the bounds of the server under test [s]: short, so that the tests wait little
REQUEST_S, IDLE_S = 0.5, 1
#: how long a test waits for what must happen within those bounds (never reached when it works)
GIVE_UP_S = 15.0


@contextlib.contextmanager
def bounded(**bounds):
    c = Console(ROBOT, endpoint=f"tcp/127.0.0.1:{bus.free_port()}", recordings="/nonexistent")
    server = make_server(c, "127.0.0.1", 0, **{"request_timeout": REQUEST_S, "idle_timeout": IDLE_S, **bounds})
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield c, url_of(server), server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()


def _connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=GIVE_UP_S)
    s.settimeout(0.05)
    return s


def _closed_while_trickling(s: socket.socket, head: bytes, drip: bytes) -> tuple[bool, bytes]:
    """Send ``head``, then ``drip`` a byte every 50 ms until the server closes the connection
    (True, what it answered) or GIVE_UP_S pass (False)."""
    s.sendall(head)
    got = b""
    end = time.monotonic() + GIVE_UP_S
    i = 0
    while time.monotonic() < end:
        try:
            s.sendall(drip[i % len(drip):i % len(drip) + 1])
            i += 1
        except OSError:       # (reset: the server closed it)
            return True, got
        try:
            chunk = s.recv(65536)
        except TimeoutError:
            continue
        except OSError:
            return True, got
        if not chunk:
            return True, got
        got += chunk
    return False, got


def test_a_request_head_trickled_a_byte_at_a_time_is_cut_off():
    with bounded() as (_c, url, port):
        with _connect(port) as s:
            closed, got = _closed_while_trickling(s, b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n",
                                                  b"X-Slow: aaaaaaaaaaaaaaaaaaaaaaa\r\n")
        assert closed and got == b"", got[:200]
        assert Client(url).get("/api/info")[0] == 200


_SLOW_HEAD = (b"POST /api/points/parse HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
              b"Content-Length: 100000\r\n\r\n")


def test_a_body_trickled_a_byte_at_a_time_is_cut_off():
    with bounded() as (_c, url, port):
        with _connect(port) as s:
            closed, got = _closed_while_trickling(s, _SLOW_HEAD, b"a")
        assert closed and got == b"", got[:200]
        assert Client(url).get("/api/info")[0] == 200


def test_slow_bodies_hold_no_worker_thread():
    """The body is read on the event loop: 60 bodies that do not come (more than the 40 worker
    threads, and for longer than the client below waits) leave the console answering."""
    with bounded(request_timeout=60) as (_c, url, port):
        slow = [_connect(port) for _ in range(60)]
        try:
            for s in slow:
                s.sendall(_SLOW_HEAD + b'{"csv": "')
            assert _raw(url, "GET", "/api/session")[0] == 200     # each of the 60 has its head in by now
            assert Client(url).get("/api/info")[0] == 200
        finally:
            for s in slow:
                s.close()


def test_a_connection_that_never_speaks_is_closed_and_one_between_requests_too():
    with bounded() as (_c, _url, port):
        for request in (b"", b"GET /api/session HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"):
            with _connect(port) as s:
                s.sendall(request)
                got, end = b"", time.monotonic() + GIVE_UP_S
                while time.monotonic() < end:
                    try:
                        chunk = s.recv(65536)
                    except TimeoutError:
                        continue
                    if not chunk:
                        break
                    got += chunk
                else:
                    pytest.fail("the idle connection stayed open")
            assert got.startswith(b"HTTP/1.1 200") if request else got == b""


def _status(url: str, path: str) -> int:
    u = urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=GIVE_UP_S)
    try:
        conn.request("GET", path)
        return conn.getresponse().status
    finally:
        conn.close()


def test_more_connections_than_the_bound_are_answered_503_until_some_close():
    """``max_connections`` counts the connection asking too: with 4, three others may be open."""
    with bounded(max_connections=4, idle_timeout=60) as (_c, url, port):
        u = urlsplit(url)
        kept: list[http.client.HTTPConnection] = []
        try:
            for n in range(3):
                assert _status(url, "/api/session") == 200, f"with {n} others open"
                conn = http.client.HTTPConnection(u.hostname, u.port, timeout=GIVE_UP_S)
                conn.request("GET", "/api/session")
                assert conn.getresponse().read()     # (the connection stays open, counted)
                kept.append(conn)
            assert _status(url, "/api/session") == 503
        finally:
            for conn in kept:
                conn.close()
        end = time.monotonic() + GIVE_UP_S
        while _status(url, "/api/session") != 200:
            assert time.monotonic() < end, "the closed connections were never counted out"


def test_the_login_and_logout_take_a_small_body_only(users_file):
    with serving(users_file) as url:
        big = {"user": "operator", "password": "x", "pad": "p" * handler.MAX_OPEN_BODY}
        for path in ("/api/login", "/api/logout"):
            status, body = _raw(url, "POST", path, json.dumps(big).encode(), {"Origin": url})
            assert status == 413 and body["error"]["message"] == "request larger than 16 KiB", body
        # a route of a session takes 8 MiB: without one it is refused before its body is read
        status, body = _raw(url, "POST", "/api/plan", b"", {"Origin": url, "Content-Length": str(handler.MAX_BODY)})
        assert status == 401, body


@pytest.mark.parametrize("method", ["PATCH", "OPTIONS", "TRACE", "PUT", "DELETE", "PROPFIND"])
def test_any_method_is_answered_in_json(method):
    with bounded() as (_c, url, _port):
        status, body = _raw(url, method, "/api/info")
        assert status == 404 and body["error"]["message"] == f"no {method} /api/info"
        status, body = _raw(url, method, "/api/info", headers={"Origin": "http://evil.example"})
        assert status == 403 and "evil.example" in body["error"]["message"]


def test_a_route_that_fails_inside_answers_one_line_never_a_traceback(monkeypatch):
    with bounded() as (c, url, _port):
        def broken():
            raise RuntimeError("boom\nTraceback (most recent call last):\n  File \"console.py\", line 1")
        monkeypatch.setattr(c, "info", broken)
        status, body = _raw(url, "GET", "/api/info")
        assert status == 500 and body["error"]["message"] == "internal error: RuntimeError: boom", body
        assert "Traceback" not in json.dumps(body)
        monkeypatch.undo()
        assert _raw(url, "GET", "/api/info")[0] == 200


def test_a_request_h11_cannot_parse_is_a_json_400():
    with bounded() as (_c, _url, port):
        head = b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        for raw in (head + b"Bad Header\r\n\r\n",
                    head + b"X-Big: " + b"a" * 20_000):  # (no end yet, and over 16 KiB)
            with socket.create_connection(("127.0.0.1", port), timeout=GIVE_UP_S) as s:
                s.sendall(raw)
                got = b""
                while chunk := s.recv(65536):
                    got += chunk
            head, _, body = got.partition(b"\r\n\r\n")
            assert head.startswith(b"HTTP/1.1 400") and b"connection: close" in head.lower(), got[:300]
            assert json.loads(body)["error"]["message"].startswith("not a valid HTTP request: ")
