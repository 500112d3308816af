"""Live progress pushed (services.console.live): the console's event stream of a run, read as a
browser's EventSource reads it, during a real upload and execution on the simulated PLC (the
gateway publishes Progress at 100 Hz), counted against the Progress messages on the bus; the
stream's session check; and the bound on open streams (per session, in all)."""
from __future__ import annotations

import contextlib
import http.client
import json
import threading
import time
from urllib.parse import urlsplit

import pytest

from shared import bus, keys
from shared.config import load_robot
from shared.messages import Progress

from services.console import auth, json_body, live
from services.console.server import Console, make_server, url_of
from tests.services.console.conftest import OPERATOR, VIEWER
from tests.services.console.test_api import _plan, example_rows
from tests.services.console.test_auth import Client, serving

ROBOT = load_robot(None)
#: the pushed rate the console must keep (issue 14)
MIN_RATE_HZ = 50.0
#: how long a test waits for what must happen (never reached when it works) [s]
GIVE_UP_S = 15.0


def _open(url: str, path: str, headers: dict | None = None, timeout: float = 30):
    u = urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=timeout)
    conn.request("GET", path, headers={"Accept": "text/event-stream", **(headers or {})})
    return conn, conn.getresponse()


def _read(r):
    """(received at [s, monotonic], event, data) of an open event stream, as they come."""
    name = None
    for raw in r.fp:
        line = raw.decode().rstrip("\n")
        if line.startswith("event: "):
            name = line[7:]
        elif line.startswith("data: "):
            yield time.monotonic(), name, json.loads(line[6:])


def events(url: str, path: str, headers: dict | None = None, timeout: float = 30):
    """The events of a server-sent event stream, as they come (see :func:`_read`)."""
    conn, r = _open(url, path, headers, timeout)
    assert r.status == 200, (r.status, r.read()[:300])
    assert r.headers["Content-Type"].startswith("text/event-stream")
    try:
        yield from _read(r)
    finally:
        conn.close()


def test_progress_of_a_real_run_is_pushed_whole_at_50_hz_or_more(stack_with_plc):
    """Every Progress of the run the gateway put on the bus arrives as one event, in order: as
    many events as a subscriber of the bus counts, 100 a second."""
    stack = stack_with_plc
    status, plan = _plan(stack, example_rows())
    assert status == 200 and plan["ok"], plan
    run = plan["run"]
    on_bus: list[int] = []
    progress: list[tuple[float, dict]] = []
    sent: set[str] = set()
    done = None
    deadline = time.monotonic() + 60
    with bus.open_session(stack.endpoint) as session:
        sub = bus.subscribe(session, keys.progress_key(ROBOT.name),
                            lambda _k, m: on_bus.append(m.index) if isinstance(m, Progress) and m.run == run else None)
        try:
            for at, name, data in events(stack.url, f"/api/plan/{run}/events"):
                assert time.monotonic() < deadline, f"no done within 60 s: {data}"
                if name == "execution":
                    if "upload" not in sent:
                        sent.add("upload")
                        assert stack.post(f"/api/plan/{run}/upload", {})[0] == 200
                    elif data["state"] == "uploaded" and "execute" not in sent:
                        sent.add("execute")
                        assert stack.post(f"/api/plan/{run}/execute", {})[0] == 200
                    elif data["state"] in ("failed", "error"):
                        pytest.fail(f"the run failed: {data['detail']}")
                    elif "execute" in sent and data["state"] == "done":
                        done = data
                        break
                elif name == "progress":
                    progress.append((at, data))
        finally:
            sub.undeclare()
    assert done is not None
    n = len(progress)
    span = progress[-1][0] - progress[0][0]
    rate = (n - 1) / span
    print(f"\npushed progress: {n} events in {span:.3f} s = {rate:.1f} Hz; {len(on_bus)} Progress of the run "
          f"on the bus, {done['progress_count']} counted by the console")
    # each Progress on the bus is one event, in order, none lost, none twice (all came before
    # the gateway's Status done)
    assert [d["index"] for _at, d in progress] == on_bus, (n, len(on_bus))
    assert [d["progress_count"] for _at, d in progress] == list(range(1, n + 1))
    assert progress[-1][1]["index"] == plan["samples"] - 1           # the last sample came
    assert all(len(d["tcp"]) == 3 and len(d["positions"]) == 5 for _at, d in progress)
    assert n >= 20 and rate >= MIN_RATE_HZ


def test_the_stream_needs_a_session_and_ends_at_logout(users_file):
    with serving(users_file) as url:
        c = Client(url)
        assert c.get("/api/plan/R1/events")[0] == 401
        assert c.login(VIEWER)[0] == 200     # a viewer may watch
        got = []
        logged_out = None
        for at, name, _data in events(url, "/api/plan/R1/events", {"Cookie": c.cookie}):
            got.append(name)
            if name == "end":
                break
            if logged_out is None:
                cookie = c.cookie
                assert c.post("/api/logout")[0] == 200
                logged_out = at
                c.cookie = cookie
            assert time.monotonic() - logged_out < GIVE_UP_S, got
        # the first event is the whole view; after the logout the stream says so and closes
        assert got[0] == "execution" and got[-1] == "end"
        assert c.get("/api/plan/R1/events")[0] == 401


@contextlib.contextmanager
def _bounded_server(users_file, streams: live.Streams):
    console = Console(ROBOT, endpoint=f"tcp/127.0.0.1:{bus.free_port()}", recordings="/nonexistent")
    a = auth.Auth.from_file(users_file) if users_file is not None else None
    server = make_server(console, "127.0.0.1", 0, auth=a, streams=streams)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield url_of(server)
    finally:
        server.shutdown()
        server.server_close()


def _hold(url: str, cookie: str | None):
    """An open stream (its first event read), or the refusal (status, JSON, Retry-After)."""
    conn, r = _open(url, "/api/plan/R1/events", {"Cookie": cookie} if cookie else None)
    if r.status != 200:
        body = json.loads(r.read())
        conn.close()
        return r.status, body, r.headers["Retry-After"]
    assert next(_read(r))[1] == "execution"
    return conn


def test_open_streams_are_bounded_per_session_and_in_all(users_file):
    streams = live.Streams(per_session=2, total=3)
    with _bounded_server(users_file, streams) as url:
        a, b = Client(url), Client(url)
        assert a.login(VIEWER)[0] == 200 and b.login(OPERATOR)[0] == 200
        held = [_hold(url, a.cookie), _hold(url, a.cookie)]
        status, body, retry = _hold(url, a.cookie)
        assert status == 429 and "this session has 2 event streams open" in body["error"]["message"], body
        assert int(retry) >= 1 and len(streams) == 2
        held.append(_hold(url, b.cookie))
        status, body, _retry = _hold(url, b.cookie)
        assert status == 429 and "the console has 3 event streams open" in body["error"]["message"], body
        # the rest of the API answers as before
        assert a.get("/api/info")[0] == 200
        # a stream whose client went away is counted out: b may open one again
        held.pop(0).close()
        end = time.monotonic() + GIVE_UP_S
        while not isinstance(again := _hold(url, b.cookie), http.client.HTTPConnection):
            assert time.monotonic() < end, f"the closed stream was never counted out: {again}"
        held.append(again)
        for conn in held:
            conn.close()
        end = time.monotonic() + GIVE_UP_S
        while len(streams):
            assert time.monotonic() < end, f"{len(streams)} streams still counted after their clients closed"
            time.sleep(0.02)


def test_the_open_console_bounds_all_streams_and_checks_the_host():
    streams = live.Streams(per_session=1, total=2)
    with _bounded_server(None, streams) as url:
        port = url.rsplit(":", 1)[1]
        held = [_hold(url, None), _hold(url, None)]      # no session: the total alone bounds them
        assert _hold(url, None)[0] == 429
        for conn in held:
            conn.close()
        for host in (f"evil.example:{port}", f"10.0.0.7:{port}"):
            conn, r = _open(url, "/api/plan/R1/events", {"Host": host})
            assert r.status == 403 and "loopback names only" in json.loads(r.read())["error"]["message"]
            conn.close()


def test_head_of_a_stream_answers_its_headers_and_opens_none():
    streams = live.Streams(per_session=1, total=1)
    with _bounded_server(None, streams) as url:
        u = urlsplit(url)
        for _ in range(3):
            conn = http.client.HTTPConnection(u.hostname, u.port, timeout=GIVE_UP_S)
            conn.request("HEAD", "/api/plan/R1/events")
            r = conn.getresponse()
            assert r.status == 200 and r.headers["Content-Type"].startswith("text/event-stream")
            assert r.read() == b"" and len(streams) == 0
            conn.close()


def test_the_count_of_streams_is_exact_under_races():
    """Streams.open and the closers from 8 threads at once: never more than the bounds, and
    every closer counts out once, however often it is called."""
    streams = live.Streams(per_session=3, total=5)
    peak, lock = [0], threading.Lock()

    def client(session: str) -> None:
        for _ in range(200):
            try:
                close = streams.open(session)
            except json_body.ApiError:
                continue
            with lock:
                peak[0] = max(peak[0], len(streams))
            close()
            close()

    threads = [threading.Thread(target=client, args=(f"s{i % 3}",)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert 1 <= peak[0] <= 5 and len(streams) == 0 and not streams.count


def test_a_stopping_console_ends_its_streams_saying_so():
    """shutdown ends every open stream with an ``end`` event first (not by cutting it off at the
    graceful-shutdown timeout), then stops."""
    console = Console(ROBOT, endpoint=f"tcp/127.0.0.1:{bus.free_port()}", recordings="/nonexistent")
    streams = live.Streams()
    server = make_server(console, "127.0.0.1", 0, streams=streams)
    serving_thread = threading.Thread(target=server.serve_forever, daemon=True)
    serving_thread.start()
    try:
        url = url_of(server)
        held = [_open(url, "/api/plan/R1/events") for _ in range(3)]
        got = [_read(r) for _conn, r in held]
        assert [next(g)[1] for g in got] == ["execution"] * 3 and len(streams) == 3
        stopper = threading.Thread(target=server.shutdown)
        stopper.start()
        for g in got:
            assert next(g)[1:] == ("end", {"reason": "the console is stopping"})
        stopper.join(GIVE_UP_S)
        serving_thread.join(GIVE_UP_S)
        assert not serving_thread.is_alive() and len(streams) == 0
        assert _refused(streams)
    finally:
        server.shutdown()
        server.server_close()


def _refused(streams: live.Streams) -> bool:
    """A stopped Streams opens no more (429)."""
    try:
        streams.open(None)
    except json_body.ApiError as exc:
        return exc.status == 429
    return False
