"""The console's boundary: names in its routes (the one name rule: 400 naming the field), and
typed, depth- and size-limited JSON bodies (400 / 413 naming the field), on a real HTTP server
(no bus needed: every refusal here happens before the bus)."""
from __future__ import annotations

import http.client
import json
import threading
from urllib.parse import quote, urlsplit

import pytest

from shared import bus, keys
from shared.config import load_robot
from shared.mcap_io import RunWriter
from shared.messages import Status

from services.console import json_body, recordings
from services.console.server import MAX_BODY, Console, make_server, url_of
from tests.services.console.conftest import LIMITS

ROBOT = load_robot(None)
ROWS = [{"name": "A", "x": "0.0408", "y": "-0.0483", "z": "-1.46", "rho": "0", "arc": False},
        {"name": "B", "x": "0.0408", "y": "-0.0483", "z": "-1.35", "rho": "0", "arc": False}]
BAD_NAMES = ["..", ".", "%2e%2e", "．．", "a.b", "ｒｏｂｏｔ", "x" * 129, "a%2fb", "r%00"]


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    """A console (no router) whose recordings folder has a real recording just outside it."""
    top = tmp_path_factory.mktemp("console-names")
    recordings = top / "recordings"
    (recordings / ROBOT.name).mkdir(parents=True)
    secret = RunWriter(top / "X.mcap", robot="..", run="X")      # what ../X would reach
    secret.write_raw("deltaplan/rl5-1450/run/X/status",
                     Status(state="done", robot=ROBOT.name, run="X").to_msgpack(), 1, "")
    secret.close("test")
    c = Console(ROBOT, endpoint=f"tcp/127.0.0.1:{bus.free_port()}", recordings=recordings)
    server = make_server(c, "127.0.0.1", 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield url_of(server)
    server.shutdown()
    server.server_close()


def _raw(url: str, method: str, path: str, body: bytes | None = None, headers: dict | None = None):
    """One request with the path sent exactly as given (no client-side normalisation)."""
    u = urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=30)
    try:
        # non-ASCII as a browser sends it (percent-encoded UTF-8); '..' and '%2e' as they are
        conn.putrequest(method, quote(path, safe="/%"), skip_accept_encoding=True)
        hdrs = {"Content-Type": "application/json"} if body is not None else {}
        hdrs.update(headers or {})
        if body is not None and "Content-Length" not in hdrs:
            hdrs["Content-Length"] = str(len(body))
        for k, v in hdrs.items():
            conn.putheader(k, v)
        conn.endheaders()
        if body:
            conn.send(body)
        r = conn.getresponse()
        data = r.read()
        return r.status, (json.loads(data) if data else None)
    finally:
        conn.close()


def _post(url, path, obj):
    return _raw(url, "POST", path, json.dumps(obj).encode())


# ============================================================================ names in routes

@pytest.mark.parametrize("bad", BAD_NAMES)
def test_route_names_are_refused_with_the_field_named(console, bad):
    run = keys.new_run_id()
    for method, path, field in [("GET", f"/api/runs/{bad}/X", "robot"),
                                ("GET", f"/api/runs/{ROBOT.name}/{bad}", "run"),
                                ("GET", f"/api/plan/{bad}", "run"),
                                ("GET", f"/api/plan/{bad}/execution", "run"),
                                ("GET", f"/api/plan/{bad}/files/report.json", "run"),
                                ("POST", f"/api/plan/{bad}/execute", "run"),
                                ("POST", f"/api/runs/{bad}/{run}/replay", "robot")]:
        status, body = _raw(console, method, path, b"{}" if method == "POST" else None)
        assert status == 400, (path, status, body)
        assert body["error"]["field"] == field and body["error"]["kind"] == "name", body
        assert len(body["error"]["message"]) < 200


def test_dot_dot_does_not_read_a_recording_outside_the_folder(console):
    status, body = _raw(console, "GET", "/api/runs/../X")
    assert status == 400 and body["error"]["field"] == "robot"
    status, body = _raw(console, "GET", "/api/runs")
    assert status == 200 and "X.mcap" not in json.dumps(body)
    status, body = _raw(console, "GET", f"/api/runs/{ROBOT.name}/{keys.new_run_id()}")
    assert status == 404   # a valid name that has no recording: not found, as before


def test_read_run_and_the_listing_keep_to_the_folder(tmp_path):
    with pytest.raises(keys.KeyExprError):
        recordings.read_run(tmp_path, "..", "X")
    folder = tmp_path / "recordings"
    folder.mkdir()
    w = RunWriter(folder / ROBOT.name / "evil.mcap", robot=ROBOT.name, run="..")  # forged metadata
    w.close("test")
    assert recordings.list_recordings(folder) == []


# ============================================================================ typed JSON

@pytest.mark.parametrize("settings, field", [
    ({**LIMITS, "v_max": True}, "settings.v_max"),          # a bool is not a number
    ({**LIMITS, "a_max": False}, "settings.a_max"),
    ({**LIMITS, "j_max": [1]}, "settings.j_max"),
    ({**LIMITS, "cycle": {"s": 1}}, "settings.cycle"),
    ({**LIMITS, "fastest": "yes"}, "settings.fastest"),
    ({**LIMITS, "v_mxa": 1}, "settings.v_mxa"),              # unknown setting
    ([1, 2], "settings"),
    ({**LIMITS, "v_max": "1" * 5000}, "settings.v_max"),
    ({**LIMITS, "tool": 3}, "settings.tool"),                # a tool is a name
    ({**LIMITS, "tool": "no tool"}, "settings.tool"),
])
def test_wrong_types_in_settings_are_a_400_naming_the_field(console, settings, field):
    status, body = _post(console, "/api/plan", {"points": ROWS, "settings": settings})
    assert status == 400 and body["error"]["field"] == field, body
    assert field.split(".")[-1][:10] in body["error"]["message"]


@pytest.mark.parametrize("change, field", [
    ({"x": True}, "points[1].x"),
    ({"z": None, "y": {"a": 1}}, "points[1].y"),
    ({"name": 5}, "points[1].name"),
    ({"arc": [1]}, "points[1].arc"),
    ({"colour": "red"}, "points[1].colour"),
])
def test_wrong_types_in_rows_are_a_400_naming_row_and_column(console, change, field):
    rows = [dict(ROWS[0]), {**ROWS[1], **change}]
    for path in ("/api/plan", "/api/points/csv"):
        status, body = _post(console, path, {"points": rows, "settings": LIMITS})
        assert status == 400 and body["error"]["field"] == field, (path, body)
    status, body = _post(console, "/api/plan", {"points": [ROWS[0], 7], "settings": LIMITS})
    assert status == 400 and body["error"]["field"] == "points[1]"


def test_the_right_types_still_pass_to_the_planner(console):
    # numbers as numbers or text, arc as a bool or 0/1: typed checks pass, the bus is not there
    rows = [{**ROWS[0], "x": 0.0408, "arc": 0}, {**ROWS[1], "v": None, "arc": False}]
    status, body = _post(console, "/api/plan", {"points": rows, "settings": {"v_max": 0.05, "fastest": True}})
    assert status == 503, body


def test_json_nested_100k_deep_is_a_400_not_a_500(console):
    for raw in (b"[" * 100_000 + b"]" * 100_000,
                b'{"points": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
                b'{"settings": ' + b'{"a": ' * 50_000 + b"1" + b"}" * 50_001):
        status, body = _raw(console, "POST", "/api/plan", raw)
        assert status == 400 and "nested deeper than" in body["error"]["message"], (status, body)
    deep = b'{"points": ' + b"[" * (json_body.MAX_DEPTH) + b"]" * (json_body.MAX_DEPTH) + b"}"
    status, body = _raw(console, "POST", "/api/plan", deep)
    assert status == 400 and "nested deeper than" in body["error"]["message"]
    ok = b'{"points": ' + b"[" * (json_body.MAX_DEPTH - 2) + b"]" * (json_body.MAX_DEPTH - 2) + b"}"
    status, body = _raw(console, "POST", "/api/plan", ok)
    assert status == 400 and "nested" not in body["error"]["message"]     # the row type instead


def test_oversize_and_unbounded_bodies_are_refused(console):
    # the size is refused from the header: the 9 MiB are never sent, let alone read
    status, body = _raw(console, "POST", "/api/plan", b"", {"Content-Length": str(MAX_BODY + 1)})
    assert status == 413 and "larger than" in body["error"]["message"]
    # rfile.read(-1) would read until the client closes
    status, body = _raw(console, "POST", "/api/plan", b"", {"Content-Length": "-1"})
    assert status == 400 and "Content-Length" in body["error"]["message"]
    status, body = _raw(console, "POST", "/api/plan", b"", {"Transfer-Encoding": "chunked"})
    assert status == 411
    status, body = _raw(console, "POST", "/api/points/parse", json.dumps({"csv": "x", "filename": 3}).encode())
    assert status == 400 and body["error"]["field"] == "filename"


def test_a_megabyte_point_name_is_refused_and_never_echoed_whole(console):
    big = "N" * 1_000_000
    rows = [{**ROWS[0], "name": big}, ROWS[1]]
    status, body = _post(console, "/api/plan", {"points": rows, "settings": LIMITS})
    assert status == 400 and body["error"]["field"] == "points[0].name", str(body)[:300]
    assert len(json.dumps(body)) < 500
    # a name under the cell limit but over the points file's own limit: the parser's error
    rows = [{**ROWS[0], "name": "N" * 500}, ROWS[1]]
    status, body = _post(console, "/api/plan", {"points": rows, "settings": LIMITS})
    assert status == 422 and "longer than 100 characters" in body["error"]["message"], body
    assert len(json.dumps(body)) < 1000
    csv_text = "name,x,y,z\n" + "M" * 100_000 + ",0,0,-1.4\nB,0,0,-1.3\n"
    status, body = _post(console, "/api/points/parse", {"csv": csv_text})
    assert status == 422 and "longer than 100 characters" in body["error"]["message"]
    assert len(json.dumps(body)) < 1000, json.dumps(body)[:300]
