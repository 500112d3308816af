"""One status code per kind of bad input, on every route family of the console, on a real HTTP
server without a bus (each refusal here happens before the bus):

* 400: the body is not what the route takes -- not JSON, not an object, too deep, a field of
  the wrong JSON type, an unknown field, text beyond its length bound, a bad name in the path;
* 422: a well-formed request whose values are invalid -- a cell that is no number, a point that
  breaks a rule, a limit above the robot's, a negative replay speed.
"""
from __future__ import annotations

import json
import threading

import pytest

from shared import bus, keys
from shared.config import load_robot

from services.console.server import Console, make_server, url_of
from tests.services.console.conftest import LIMITS
from tests.services.console.test_strict_inputs import ROWS, _raw

ROBOT = load_robot(None)


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    c = Console(ROBOT, endpoint=f"tcp/127.0.0.1:{bus.free_port()}",
                recordings=tmp_path_factory.mktemp("console-codes"))
    server = make_server(c, "127.0.0.1", 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield url_of(server)
    server.shutdown()
    server.server_close()


def _post(url: str, path: str, body: object) -> tuple[int, dict]:
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()
    return _raw(url, "POST", path, raw)


MALFORMED = [b"{", b"[1, 2]", b'"text"', b"{\"a\": " + b"[" * 40 + b"]" * 40 + b"}"]


def _assert(status: int, body: dict, want: int, field: str | None = None) -> None:
    assert status == want, (status, body)
    err = body["error"]
    assert err["message"] and "\n" not in err["message"]
    if field is not None:
        assert err.get("field") == field or err.get("setting") == field.split(".")[-1], err


# ------------------------------------------------------------------ points: parse and csv

@pytest.mark.parametrize("raw", MALFORMED)
def test_points_routes_a_malformed_body_is_400(console, raw):
    for path in ("/api/points/parse", "/api/points/csv"):
        status, body = _raw(console, "POST", path, raw)
        _assert(status, body, 400)


def test_points_routes_wrong_types_are_400_and_bad_values_422(console):
    _assert(*_post(console, "/api/points/parse", {"csv": 5}), 400)
    _assert(*_post(console, "/api/points/parse", {"csv": "name,x\n", "filename": 7}), 400, "filename")
    _assert(*_post(console, "/api/points/csv", {"points": "A,B"}), 400, "points")
    _assert(*_post(console, "/api/points/csv", {"points": [{"name": "A", "x": [1]}]}), 400, "points[0].x")
    # well-formed, invalid values
    status, body = _post(console, "/api/points/parse", {"csv": "name,x,y,z\nA,1,2\n"})
    _assert(status, body, 422)
    _assert(*_post(console, "/api/points/csv", {"points": ROWS, "settings": {**LIMITS, "a_max": "fast"}}),
            422)


# ------------------------------------------------------------------ plan

@pytest.mark.parametrize("raw", MALFORMED)
def test_plan_a_malformed_body_is_400(console, raw):
    _assert(*_raw(console, "POST", "/api/plan", raw), 400)


def test_plan_wrong_types_are_400_and_bad_values_422(console):
    _assert(*_post(console, "/api/plan", {"points": ROWS, "settings": {**LIMITS, "v_max": True}}), 400,
            "settings.v_max")
    _assert(*_post(console, "/api/plan", {"points": [dict(ROWS[0], z=[1])], "settings": LIMITS}),
            400)
    bad_cell = [dict(ROWS[0], z="high"), ROWS[1]]
    status, body = _post(console, "/api/plan", {"points": bad_cell, "settings": LIMITS})
    _assert(status, body, 422)
    assert (body["error"]["row"], body["error"]["column"]) == (0, "z")
    status, body = _post(console, "/api/plan", {"points": ROWS, "settings": {**LIMITS, "a_max": "50"}})
    _assert(status, body, 422)
    assert body["error"]["kind"] == "limit"
    status, body = _post(console, "/api/plan", {"points": ROWS, "settings": {**LIMITS, "cycle": "-1"}})
    _assert(status, body, 422)


# ------------------------------------------------------------------ plan commands and files

def test_plan_commands_a_malformed_body_is_400_a_bad_name_400_an_unknown_run_404(console):
    run = keys.new_run_id()
    for what in ("upload", "execute", "abort"):
        _assert(*_raw(console, "POST", f"/api/plan/{run}/{what}", b"{"), 400)
        _assert(*_raw(console, "POST", f"/api/plan/{run}/{what}", b"[]"), 400)
        _assert(*_raw(console, "POST", f"/api/plan/a.b/{what}", b"{}"), 400, "run")
        _assert(*_raw(console, "POST", f"/api/plan/{run}/{what}", b"{}"), 404)
    _assert(*_raw(console, "GET", f"/api/plan/{run}/files/report.json"), 404)


# ------------------------------------------------------------------ runs: replay

def test_replay_a_wrong_type_is_400_a_bad_value_422(console):
    run = keys.new_run_id()
    path = f"/api/runs/{ROBOT.name}/{run}/replay"
    _assert(*_raw(console, "POST", path, b"{"), 400)
    for speed in ("fast", True, [1], None):
        _assert(*_post(console, path, {"speed": speed}), 400, "speed")
    for speed in (-1, -0.5):
        _assert(*_post(console, path, {"speed": speed}), 422, "speed")
    _assert(*_raw(console, "POST", path, b'{"speed": 1e999}'), 422, "speed")   # inf
    _assert(*_raw(console, "POST", f"/api/runs/{ROBOT.name}/a.b/replay", b"{}"), 400, "run")
    # a good speed goes on to the bus, which is not there: 503, not a 4xx
    assert _post(console, path, {"speed": 2})[0] == 503
