"""The console's JSON API without a browser: the pure logic (services.console's json_body,
points_table, error_json, plan_view, recordings, run_view), the HTTP plumbing of a console without a bus, and the
real stack (plan through the services, validation errors with their row, downloads, recorded runs and replay)."""
from __future__ import annotations

import dataclasses
import json
import math
import re
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from shared import bus, keys
from shared.config import load_robot
from shared.errors import InputError
from shared.messages import Error
from shared.plan_files import write_plan
from shared.points import columns, read_points
from shared.segments import SegmentKind
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from services.console import error_json, json_body, plan_view, points_table, recordings
from services.console.server import Console, make_server, plotly_js, url_of
from tests.conftest import DATA, REPO, wait_until
from tests.services.console.conftest import EXAMPLE, LIMITS

ROBOT = load_robot(None)


def example_rows() -> list[dict]:
    return points_table.parse_csv(EXAMPLE.read_text(), EXAMPLE.name)


# ============================================================================ pure logic

def test_rows_round_trip_through_the_points_csv():
    rows = example_rows()
    assert [r["name"] for r in rows] == ["A", "B", "C", "D"]
    assert rows[1]["q4"] == "-49.8" and rows[1]["rho"] == "0.04" and rows[0]["v"] == ""
    table = points_table.table_from_rows(rows)
    original = read_points(EXAMPLE)
    for a, b in zip(table.points, original.points):
        assert (a.name, a.x, a.y, a.z, a.rho, a.arc, a.v, a.v_blend) == (b.name, b.x, b.y, b.z, b.rho, b.arc, b.v,
                                                                         b.v_blend)
        assert math.isclose(a.q4, b.q4, abs_tol=1e-15) and a.q5 == b.q5


def test_the_relative_slow_down_p_round_trips_through_the_points_csv():
    path = REPO / "examples" / "line_arc_blends.csv"
    rows = points_table.parse_csv(path.read_text(), path.name)
    text = points_table.rows_to_csv(rows)
    assert text.splitlines()[0].split(",")[10] == "p"
    again = points_table.table_from_rows(points_table.parse_csv(text, path.name))
    assert [p.p for p in again.points] == [p.p for p in read_points(path).points] == [None] * 5 + [0.3, None]


def test_csv_writes_limit_columns_only_when_used_and_accepts_a_decimal_comma():
    rows = example_rows()
    assert points_table.rows_to_csv(rows).splitlines()[0] == "name,x,y,z,rho,arc,q4,q5,v,v_blend"
    rows[2]["j_max"] = "0,01"
    rows[2]["arc"] = True
    text = points_table.rows_to_csv(rows)
    assert text.splitlines()[0].endswith(",v_max,a_max,j_max")
    assert text.splitlines()[3].split(",")[5] == "1" and text.splitlines()[3].endswith(",,,0.01")


def test_the_move_column_is_written_when_used_and_a_ptp_row_comes_back_as_ptp():
    from shared.points import MoveKind
    rows = example_rows()
    assert all(r["move"] == "" for r in rows) and "move" not in points_table.rows_to_csv(rows).splitlines()[0]
    rows[2]["move"] = "ptp"
    text = points_table.rows_to_csv(rows)
    assert text.splitlines()[0].endswith(",v_blend,move") and text.splitlines()[3].endswith(",ptp")
    table = points_table.table_from_rows(rows)
    assert [p.move for p in table.points] == [MoveKind.LIN, MoveKind.LIN, MoveKind.PTP, MoveKind.LIN]
    assert [r["move"] for r in points_table.rows_from_table(table)] == ["", "", "ptp", ""]
    rows[2]["move"] = "jog"
    with pytest.raises(InputError) as info:
        points_table.table_from_rows(rows)
    err = error_json.input_error_json(info.value, table_rows=True)
    assert (err["row"], err["column"]) == (2, "move")


def test_a_bad_cell_names_its_table_row_and_column():
    rows = example_rows()
    rows[1]["x"] = "abc"
    with pytest.raises(InputError) as info:
        points_table.table_from_rows(rows)
    err = error_json.input_error_json(info.value, table_rows=True)
    assert (err["row"], err["column"], err["text"]) == (1, "x", "'abc' is not a number")
    rows[1]["x"] = "0.04"
    rows[3]["name"] = "#D"
    with pytest.raises(InputError) as info:
        points_table.table_from_rows(rows)
    assert error_json.input_error_json(info.value, table_rows=True)["row"] == 3


def test_an_imported_file_error_names_the_file_line():
    text = EXAMPLE.read_text().replace("-0.1,0.1,-1.35", "-0.1,zz,-1.35")
    with pytest.raises(InputError) as info:
        points_table.parse_csv(text, "pp.csv")
    err = error_json.input_error_json(info.value, table_rows=False)
    assert err["line"] == 6 and err["column"] == "y" and "row" not in err


def test_settings_blank_is_the_robot_value_and_bad_ones_name_the_setting():
    s = points_table.settings_from_json({"v_max": "0.05", "a_max": 0.2, "j_max": "", "cycle": None, "fastest": True})
    assert s == PlanSettings(v_max=0.05, a_max=0.2, fastest=True)
    with pytest.raises(InputError) as info:
        points_table.settings_from_json({"j_max": "-1"})
    assert error_json.input_error_json(info.value, table_rows=False)["setting"] == "j_max"


def test_a_stage_error_maps_to_the_row_of_its_point_and_the_segment():
    table = points_table.table_from_rows(example_rows())
    err = Error(stage="segmenter", code="point", message="point B, field rho: no blend here", point="B",
                details={"field": "rho", "index": 1})
    out = error_json.remote_error_json(err, table, None)
    assert (out["row"], out["column"], out["text"]) == (1, "rho", "no blend here")
    segs = [{"index": 0, "name": "Line A-B", "point": 1}, {"index": 1, "name": "Blend at B", "point": 1}]
    err = Error(stage="timescaler", code="segment", message="segment Blend at B: too fast for a=0.2 m/s^2",
                segment="Blend at B", details={"index": 1})
    out = error_json.remote_error_json(err, table, segs)
    assert (out["segment_index"], out["row"]) == (1, 1)
    assert out["text"] == "too fast for a=0.2 m/s\u00b2" and out["hint"]


def test_plan_json_marks_each_violation_at_its_samples_tcp_position():
    table = points_table.table_from_rows([dict(r, j_max="0.01") if r["name"] == "C" else r for r in example_rows()])
    settings = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, strict=True)     # keeps C's speeds
    res = plan_points(table, ROBOT, settings)
    out = plan_view.plan_json("r1", res.task, res.joint, res.report, ROBOT, plan=res.plan, table=table,
                              settings=settings)
    assert not out["ok"] and out["violation_count"] == len(out["violations"]) >= 1
    v = next(v for v in out["violations"] if v["check"] != "strict")
    assert v["segment"] == "Blend at C" and v["check"] == "tcp_jerk" and v["plot"]["quantity"] == "jerk"
    assert v["pos"] == res.task.pos[v["sample"]].tolist()
    seg = next(s for s in out["segments"] if s["name"] == "Blend at C")
    assert seg["point_name"] == "C" and seg["j_max"] == 0.01 and seg["violations"]
    assert len(out["series"]["t"]) <= plan_view.MAX_SERIES + len(out["violations"]) + 1
    assert v["sample"] * ROBOT.cycle in [pytest.approx(t) for t in out["series"]["t"]]
    assert out["points"][1]["dir"] == pytest.approx(plan_view.wrist_direction(math.radians(-49.8), 0.0))
    json.loads(json_body.dumps(out))  # plain JSON


def test_wrist_direction_is_the_tool_axis():
    assert plan_view.wrist_direction(0.0, 0.0) == pytest.approx([0, 0, -1])
    assert plan_view.wrist_direction(math.pi / 2, math.pi / 2) == pytest.approx([0, 1, 0], abs=1e-15)


def test_no_recordings_folder_lists_nothing(tmp_path):
    assert recordings.list_recordings(tmp_path / "none") == []
    with pytest.raises(json_body.ApiError) as info:
        recordings.read_run(tmp_path, "rl5-1450", "nope")
    assert info.value.status == 404


# ============================================================================ HTTP without a bus

@pytest.fixture(scope="module")
def offline():
    """A console whose router is not there (never connected)."""
    console = Console(ROBOT, endpoint=f"tcp/127.0.0.1:{bus.free_port()}", recordings="/nonexistent")
    server = make_server(console, "127.0.0.1", 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield url_of(server)
    server.shutdown()
    server.server_close()


def _req(url, body=None, headers=None, method=None):
    data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    req = urllib.request.Request(url, data=data, method=method,
                                 headers=headers if headers is not None else {"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.headers, r.read()   # (names case-insensitive, as HTTP has them)
    except urllib.error.HTTPError as e:
        return e.code, e.headers, e.read()


def test_the_app_and_plotly_are_served_locally(offline):
    status, headers, body = _req(offline + "/", headers={})
    assert status == 200 and headers["Content-Type"].startswith("text/html") and b"/static/app.js" in body
    assert b"http" not in body.split(b"<body>")[0].replace(b"http-equiv", b"")  # no CDN in the head
    for name in ("app.js", "style.css", "plotly.min.js"):
        status, headers, body = _req(f"{offline}/static/{name}", headers={})
        assert status == 200 and len(body) > 1000, name
    assert plotly_js() is not None
    assert _req(offline + "/static/../server.py", headers={})[0] == 404


def test_without_the_bus_planning_says_so_in_plain_words(offline):
    status, _h, body = _req(offline + "/api/info", headers={})
    info = json.loads(body)
    assert status == 200 and info["bus"] is False and info["defaults"]["v_max"] == ROBOT.tcp.velocity
    status, _h, body = _req(offline + "/api/plan", {"points": example_rows(), "settings": LIMITS})
    assert status == 503 and "cannot be reached" in json.loads(body)["error"]["message"]


def test_the_info_lists_every_run_state_the_app_shows(offline):
    """The app gets the run states from the server (shared/run_state.py), not from a list of its own."""
    status, _h, body = _req(offline + "/api/info", headers={})
    states = json.loads(body)["states"]
    assert status == 200
    assert list(states) == ["idle", "uploading", "uploaded", "executing", "done", "aborted", "failed", "error"]
    terminal = {s for s, v in states.items() if v["terminal"]}
    assert terminal == {"done", "aborted", "failed", "error"}
    assert {s for s, v in states.items() if v["busy"]} == {"uploading", "executing"}
    assert {s for s, v in states.items() if v["startable"]} == {"uploaded", "done", "aborted"}
    assert {s for s, v in states.items() if v["failed"]} == {"failed", "error"}
    assert {s: v["tone"] for s, v in states.items()} == {
        "idle": "busy", "uploading": "busy", "uploaded": "ok", "executing": "busy", "done": "ok",
        "aborted": "bad", "failed": "bad", "error": "bad"}
    assert all(v["word"] for v in states.values())
    app = (Path(json_body.__file__).with_name("static") / "app.js").read_text()
    assert "const TERMINAL" not in app and "info.states" in app


def test_the_info_gives_the_segment_kinds_and_columns_the_app_shows(offline):
    """The app gets the segment kinds (shared.segments.SegmentKind) and the table's columns
    (shared.points.columns) from the server: app.js compares no segment kind (nor an on / off
    column such as arc) with a literal of its own, and holds none of the server's speed-cell words."""
    status, _h, body = _req(offline + "/api/info", headers={})
    info = json.loads(body)
    assert status == 200 and info["columns"] == columns()
    kinds = info["segment_kinds"]
    assert list(kinds) == [k.value for k in SegmentKind]
    assert all(v["word"] and v["fixed"] for v in kinds.values())
    assert {k for k, v in kinds.items() if v["corner"]} == {"blend"}
    assert {k for k, v in kinds.items() if v["end_speed"]} == {"line"}
    assert kinds["reorient"]["fixed"] == "wrist only"
    app = (Path(json_body.__file__).with_name("static") / "app.js").read_text()
    assert "info.segment_kinds" in app
    for word in [k.value for k in SegmentKind] + [c["name"] for c in columns() if c["kind"] == "flag"]:
        compared = rf"""[!=]==?\s*["'`]{word}["'`]|["'`]{word}["'`]\s*[!=]==?|case\s*["'`]{word}["'`]"""
        assert not re.search(compared, app), f"app.js compares {word!r} with a literal of its own"
    for v in kinds.values():
        assert f'"{v["fixed"]}"' not in app


def test_validation_happens_before_the_bus(offline):
    rows = example_rows()
    rows[0]["z"] = ""
    status, _h, body = _req(offline + "/api/plan", {"points": rows, "settings": LIMITS})
    err = json.loads(body)["error"]
    assert status == 422 and (err["row"], err["column"]) == (0, "z")


def test_posts_must_be_json_from_the_same_origin(offline):
    assert _req(offline + "/api/plan", b"points=1", headers={"Content-Type": "application/x-www-form-urlencoded"})[0] \
        == 415
    assert _req(offline + "/api/plan", {"points": []},
                headers={"Content-Type": "application/json", "Origin": "http://evil.example"})[0] == 403
    assert _req(offline + "/api/plan", b"{", headers={"Content-Type": "application/json"})[0] == 400
    assert _req(offline + "/api/plan/nope/files/report.json", headers={})[0] == 404


def test_points_csv_export_and_import(offline):
    status, _h, body = _req(offline + "/api/points/csv", {"points": example_rows()})
    csv_text = json.loads(body)["csv"]
    assert status == 200 and csv_text.startswith("name,x,y,z,rho,arc,q4,q5,v,v_blend\nA,0.0408,")
    status, _h, body = _req(offline + "/api/points/parse", {"csv": csv_text})
    assert status == 200 and json.loads(body)["points"] == example_rows()
    status, _h, body = _req(offline + "/api/points/parse", {"csv": "name,x\nA,1\n", "filename": "bad.csv"})
    err = json.loads(body)["error"]
    assert status == 422 and "missing column 'y'" in err["message"] and err["line"] == 1


# ============================================================================ the real stack

def _plan(stack, rows, settings=LIMITS):
    return stack.post("/api/plan", {"points": rows, "settings": settings})


def test_plan_through_the_bus_is_the_in_process_plan(stack):
    status, out = _plan(stack, example_rows())
    assert status == 200, out
    res = plan_points(read_points(EXAMPLE), ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
    assert out["ok"] and out["duration"] == res.report.duration and out["samples"] == res.report.samples
    assert [s["name"] for s in out["segments"]] == ["Line A-B", "Blend at B", "Line B-C", "Blend at C", "Line C-D"]
    assert [s["point_name"] for s in out["segments"]] == ["B", "B", "C", "C", "D"]
    assert out["peaks"] == json.loads(json.dumps(res.report.peaks_dict()))
    assert out["series"]["pos"][0][:3] == np.round(res.task.pos[:3 * out["stride"]:out["stride"], 0], 7).tolist()
    # the downloads are the files `deltaplan plan` writes: the trajectories byte for byte, the
    # report's checks and numbers equal
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        paths = write_plan(tmp, res.task, res.joint, res.report)
        for p in paths:
            _status, headers, body = stack.get(f"/api/plan/{out['run']}/files/{p.name}")
            assert f'filename="{out["run"]}-{p.name}"' in headers["Content-Disposition"]
            if p.suffix == ".csv":
                assert body == p.read_bytes(), p.name
            else:
                got, want = json.loads(body), json.loads(p.read_text())
                for k in ("ok", "robot", "duration", "cycle", "samples", "segments", "violations", "peaks"):
                    assert got[k] == want[k], k


def test_a_rule_broken_at_a_point_comes_back_with_its_row(stack):
    rows = example_rows()
    rows[0]["rho"] = "0.02"
    status, out = _plan(stack, rows)
    err = out["error"]
    assert status == 422 and err["stage"] == "segmenter"
    assert (err["row"], err["point"], err["column"]) == (0, "A", "rho") and "first point" in err["text"]


def test_a_segment_that_cannot_be_planned_names_the_segment_and_lists_the_segments(stack):
    status, out = _plan(stack, example_rows(), {**LIMITS, "j_max": "0.01", "strict": True})
    err = out["error"]
    assert status == 422 and err["stage"] == "timescaler" and err["segment"] == "Line A-B"
    assert err["segment_index"] == 0 and err["row"] == 1
    assert [s["name"] for s in out["segments"]][:2] == ["Line A-B", "Blend at B"]


def test_a_limit_violation_is_reported_per_segment(stack):
    rows = [dict(r, j_max="0.01") if r["name"] == "C" else r for r in example_rows()]
    status, out = _plan(stack, rows, {**LIMITS, "strict": True})       # keeps the given speeds
    assert status == 200 and not out["ok"]
    names = {v["segment"] for v in out["violations"] if v["check"] != "strict"}
    assert names == {"Blend at C"}
    assert any(v["check"] == "strict" for v in out["violations"])
    status, lowered = _plan(stack, rows)           # without Strict the planner lowers them
    assert status == 200 and lowered["ok"] and lowered["adjustments"]
    seg = out["segments"][3]
    assert any(v["check"] == "tcp_jerk" for v in seg["violations"]) and seg["j_max"] == 0.01


def test_recorded_runs_are_listed_opened_and_replayed(stack):
    status, planned = _plan(stack, example_rows())
    run = planned["run"]
    deadline = time.monotonic() + 15
    while True:
        _s, listing = stack.get_json("/api/runs")
        mine = [r for r in listing["runs"] if r["run"] == run]
        if mine and mine[0]["kinds"].get("report"):
            break
        assert time.monotonic() < deadline, listing
        time.sleep(0.2)
    assert mine[0]["outcome"] == "planned" and mine[0]["robot"] == ROBOT.name
    status, opened = stack.get_json(f"/api/runs/{ROBOT.name}/{run}")
    assert status == 200 and opened["plan"]["duration"] == planned["duration"]
    assert opened["plan"]["series"]["speed"] == planned["series"]["speed"]
    assert [r["name"] for r in opened["rows"]] == ["A", "B", "C", "D"] and opened["settings"]["v_max"] == 0.05
    # replay publishes the recorded observations again as a replay: its own keys and id, never
    # the request, a stage input or a command, and nothing on the run's keys
    got = threading.Event()
    with bus.open_session(stack.endpoint) as session:
        seen, on_run = [], []

        def on_message(key, msg):
            seen.append((key, msg))
            if key.endswith("/report"):
                got.set()
        sub = bus.subscribe(session, keys.replay_pattern(ROBOT.name), on_message)
        sub_run = bus.subscribe(session, keys.run_prefix(ROBOT.name, run), lambda k, m: on_run.append(k))
        status, out = stack.post(f"/api/runs/{ROBOT.name}/{run}/replay", {"speed": 0})
        assert status == 200 and out["replaying"] and out["replay"] != run
        assert got.wait(10), seen
        time.sleep(0.5)
        sub.undeclare()
        sub_run.undeclare()
    assert on_run == []
    parsed = [keys.parse_replay_key(k) for k, _m in seen]
    assert {(p.replay, p.run) for p in parsed} == {(out["replay"], run)}
    assert {p.kind for p in parsed} <= set(keys.OBSERVATION_KINDS) and "report" in {p.kind for p in parsed}
    assert all(m.run == out["replay"] and m.source == "replay" for _k, m in seen)
    # recorded into a file of its own; the runs view still shows the run as it was
    own = stack.recordings / ROBOT.name / f"{run}.replay-{out['replay']}.mcap"
    deadline = time.monotonic() + 15
    while not own.exists():
        assert time.monotonic() < deadline, "the replay's own recording"
        time.sleep(0.2)
    _s, listing = stack.get_json("/api/runs")
    mine = [r for r in listing["runs"] if r["run"] == run]
    assert len(mine) == 1 and mine[0]["outcome"] == "planned" and len(mine[0]["files"]) == 1, mine
    assert stack.get_json(f"/api/runs/{ROBOT.name}/no-such-run")[0] == 404


def test_blank_speeds_are_chosen_and_the_switches_reach_the_planner(stack):
    """Blank speeds are as fast as allowed (no switch needed); the table says which speeds the
    planner used, those of the in-process plan.  A given v_blend too fast for blend B is lowered
    (listed in ``adjustments``), refused with Strict, and kept with Limits along the path."""
    rows = [dict(r, v="", v_blend="") for r in example_rows()]
    status, fast = _plan(stack, rows, LIMITS)
    assert status == 200 and fast["ok"] and fast["limits"] == "vector"
    res = plan_points(points_table.table_from_rows(rows), ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
    used = [s["v_used"] for s in fast["segments"]]
    assert used == [{"start": i.v_start, "end": i.v_end, "mid": i.v_mid} for i in res.task.segments]
    assert any(u["mid"] != s["v_mid"] for u, s in zip(used, fast["segments"]) if s["kind"] == "blend")
    quick = [dict(r, v_blend="0.05") if r["v_blend"] not in ("", None) else r for r in example_rows()]
    status, lowered = _plan(stack, quick, LIMITS)
    assert status == 200 and lowered["ok"]
    assert any(a["segment"] == "Blend at B" and a["quantity"] == "v_blend" for a in lowered["adjustments"])
    status, strict = _plan(stack, quick, {**LIMITS, "strict": True})
    assert status == 200 and not strict["ok"] and strict["settings"]["strict"] is True
    assert any(v["check"] == "strict" and v["segment"] == "Blend at B" for v in strict["violations"])
    status, thesis = _plan(stack, quick, {**LIMITS, "path_limits": True})
    assert status == 200 and thesis["limits"] == "path" and thesis["adjustments"] == []
    assert thesis["settings"]["path_limits"] is True


def test_deltaplan_console_says_when_its_port_is_taken(spawn):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        proc = spawn.python("-m", "deltaplan", "console", "--port", str(port), "--endpoint", "tcp/127.0.0.1:1")
        assert proc.wait(20) == 4
    assert any(f"cannot serve on 127.0.0.1:{port}" in line for line in proc.stderr), proc.stderr


# ==================================================== limits above the robot's, examples (issue 17)

def test_a_setting_above_the_robots_limit_is_a_422_naming_the_field(offline):
    status, _h, body = _req(offline + "/api/plan", {"points": example_rows(),
                                                    "settings": {**LIMITS, "a_max": "50"}})
    err = json.loads(body)["error"]
    assert status == 422
    assert ((err["kind"], err["field"], err["setting"], err["value"], err["limit"])
            == ("limit", "a_max", "a_max", 50, 10))
    assert err["message"] == ("a_max 50 m/s^2 is above the robot's TCP limit 10 m/s^2 (tcp.acceleration in "
                              "rl5_1450.toml)")
    assert err["robot_field"] == "tcp.acceleration"


def test_a_points_limit_above_the_robots_is_a_422_naming_its_row(offline):
    rows = [dict(r, v_max="2") if r["name"] == "C" else r for r in example_rows()]
    status, _h, body = _req(offline + "/api/plan", {"points": rows, "settings": LIMITS})
    err = json.loads(body)["error"]
    assert status == 422 and (err["field"], err["point"], err["row"]) == ("v_max", "C", 2)
    assert "setting" not in err
    assert err["text"] == "2 m/s is above the robot's TCP limit 1.5 m/s (tcp.velocity in rl5_1450.toml)"


def test_examples_load_with_their_limits_line(offline):
    status, _h, body = _req(offline + "/api/examples", headers={})
    names = [e["name"] for e in json.loads(body)["examples"]]
    assert status == 200 and names == sorted(p.stem for p in (EXAMPLE.parent).glob("*.csv"))
    status, _h, body = _req(offline + "/api/examples/pick_and_place", headers={})
    out = json.loads(body)
    assert status == 200 and out["settings"] == LIMITS and out["points"] == example_rows()
    assert _req(offline + "/api/examples/..%2Fshared", headers={})[0] == 404
    assert _req(offline + "/api/examples/nope", headers={})[0] == 404
    # an imported file's limits line comes back as the settings it fills
    status, _h, body = _req(offline + "/api/points/parse", {"csv": EXAMPLE.read_text()})
    assert status == 200 and json.loads(body)["settings"] == LIMITS
    # and the table exported with its limit fields carries them as its limits line
    status, _h, body = _req(offline + "/api/points/csv", {"points": example_rows(), "settings": LIMITS})
    text = json.loads(body)["csv"]
    assert status == 200 and text.startswith("# limits: v_max=0.05 a_max=0.2 j_max=0.4\nname,x,y,z,")
    assert points_table.parse_csv_file(text)["settings"] == LIMITS


FIXTURE = EXAMPLE.parent / "fixture_frame.csv"


def test_an_example_in_a_frame_loads_with_its_frames_and_exports_them(offline):
    status, _h, body = _req(offline + "/api/examples/fixture_frame", headers={})
    out = json.loads(body)
    assert status == 200 and out["frames"] == "fixture origin=0.05,-0.02,-1.4 rpy=2,0,30"
    assert [r["frame"] for r in out["points"]] == ["", "fixture", "fixture", "fixture", "fixture", ""]
    status, _h, body = _req(offline + "/api/points/csv", {"points": out["points"], "settings": out["settings"],
                                                          "frames": out["frames"]})
    text = json.loads(body)["csv"]
    assert status == 200 and "# frame: fixture origin=0.05,-0.02,-1.4 rpy=2,0,30\n" in text
    assert text.splitlines()[2].endswith(",frame")      # the column only where a row uses it
    again = points_table.parse_csv_file(text)
    assert again["frames"] == out["frames"] and again["points"] == out["points"]


@pytest.mark.parametrize("frames, status, words", [
    ("fixture origin=0,0,-1.4\nplate origin=0,0", 422, "frames, row 2: frame line: origin='0,0' is not three"),
    ("a origin=0,0,0\na origin=1,0,0", 422, "frame 'a' is defined twice"),
    ("base origin=0,0,0", 422, "is the robot's base frame"),
    (["a origin=0,0,0"], 400, "frames: must be text"),
    ("x" * 40_000, 400, "frames: over 32768 characters"),
])
def test_bad_frames_are_refused_before_the_bus_naming_the_line(offline, frames, status, words):
    got, _h, body = _req(offline + "/api/plan", {"points": example_rows(), "settings": LIMITS, "frames": frames})
    assert got == status and words in json.loads(body)["error"]["message"], body


def test_a_plan_in_a_frame_through_the_bus_is_the_in_process_plan(stack):
    ex = points_table.example_json("fixture_frame")
    status, out = stack.post("/api/plan", {"points": ex["points"], "settings": ex["settings"], "frames": ex["frames"]})
    assert status == 200, out
    table = read_points(FIXTURE)
    res = plan_points(table, ROBOT, PlanSettings().with_file_limits(table.limits))
    assert out["ok"] and out["duration"] == res.report.duration and out["frames"] == ex["frames"]
    assert out["series"]["pos"][0][:3] == np.round(res.task.pos[:3 * out["stride"]:out["stride"], 0], 7).tolist()


def test_an_unreachable_point_has_a_hint_and_no_machine_csv():
    table = read_points(str(DATA / "out_of_reach.csv"))
    res = plan_points(table, ROBOT, PlanSettings())
    out = plan_view.plan_json("r2", res.task, res.joint, res.report, ROBOT, plan=res.plan, table=table)
    assert out["violations"][0]["check"] == "reach"
    assert out["hint"].startswith("Move point B: its z is 0.317 m above the reachable zone")
    assert sorted(plan_view.plan_files(res.task, res.joint, res.report)) == ["report.json", "trajectory.csv"]


def test_a_degraded_service_shows_in_the_info(stack):
    """What the recorder publishes on its health key when it cannot write reaches /api/info
    (the recorder's own publishing: tests/services/recorder/test_health.py)."""
    def health():
        status, info = stack.get_json("/api/info")
        assert status == 200
        return info["health"].get("recorder", {})

    key = keys.health_key(ROBOT.name, "recorder")
    with bus.open_session(stack.endpoint) as session:
        [base] = [a for a in bus.query_alive(session, ROBOT.name) if a.service == "recorder"]
        degraded = dataclasses.replace(base, health="degraded", detail="cannot write /x: No space")
        try:
            bus.put_matched(session, key, degraded.to_msgpack(), 5.0)
            got = wait_until(lambda: health().get("health") == "degraded" and health(),
                             what="the degraded recorder in /api/info")
            assert got["detail"] == "cannot write /x: No space"
        finally:
            bus.put_matched(session, key, base.to_msgpack(), 5.0)
        wait_until(lambda: health().get("health") == "ok", what="the recorder ok again")


def test_the_robot_model_and_its_poses_are_served_as_robot_view_makes_them(offline):
    """GET /api/robot is the model of shared.robot_model's shapes and the config's work zone;
    POST /api/robot/poses answers link_poses for the joints sent (FK consistency), bounded."""
    from shared.robot_model import link_poses

    from services.console import robot_view
    status, _h, body = _req(offline + "/api/robot", headers={})
    assert status == 200 and json.loads(body) == json.loads(json_body.dumps(robot_view.model_json(ROBOT)))
    q = [[0.3, -0.2, 0.1, 1.0, 0.4], [0.0, 0.0, 0.0, 0.0, 0.0]]
    status, _h, body = _req(offline + "/api/robot/poses", {"q": q})
    out = json.loads(body)
    want = link_poses(np.array(q), ROBOT).world[:, :, :3, :4].reshape(2, -1, 12)
    assert status == 200 and out["ok"] == [True, True]
    np.testing.assert_allclose(np.asarray(out["poses"]), want, rtol=0, atol=5e-7)
    status, _h, body = _req(offline + "/api/robot/poses", {"q": [[0, 0, 0, 0]]})
    assert status == 400 and json.loads(body)["error"]["field"] == "q"
    status, _h, body = _req(offline + "/api/robot/poses", {"q": [[0] * 5] * (robot_view.MAX_POSE_REQUEST + 1)})
    assert status == 400 and "at most" in json.loads(body)["error"]["message"]
def test_the_settings_name_a_tool_and_the_points_show_its_axis():
    import dataclasses

    from shared.tools import Tool, tool_axis
    assert points_table.settings_from_json({"tool": " probe "}).tool == "probe"
    assert points_table.settings_from_json({"tool": ""}).tool is None
    # a point with q4 / q5 shows the planned tool's axis; one with an axis shows that axis, unit
    robot = dataclasses.replace(ROBOT, tools=(Tool("probe", (0.03, 0.0, 0.1), (0.0, 0.5, 0.0)),))
    table = points_table.table_from_rows([
        {"name": "A", "x": "0", "y": "0", "z": "-1.35", "q4": "0", "q5": "0"},
        {"name": "B", "x": "0.1", "y": "0", "z": "-1.35", "axis_x": "0.3", "axis_y": "0.4", "axis_z": "-1.2"}])
    res = plan_points(table, robot, PlanSettings(tool="probe"))
    out = plan_view.plan_json("r1", res.task, res.joint, res.report, robot, plan=res.plan, table=table)
    assert out["points"][0]["dir"] == pytest.approx(tool_axis(0.0, 0.0, robot.tools[0]).tolist(), abs=1e-15)
    assert out["points"][0]["dir"] != pytest.approx([0, 0, -1])
    assert out["points"][1]["dir"] == pytest.approx([0.3 / 1.3, 0.4 / 1.3, -1.2 / 1.3], abs=1e-15)
    # a console whose robot lacks the tool shows the default tool's axis
    bare = plan_view.plan_json("r1", res.task, res.joint, res.report, ROBOT, plan=res.plan, table=table)
    assert bare["points"][0]["dir"] == pytest.approx([0, 0, -1])


# ==================================================== a session's axis limits (issue 16, item 5)

def test_axis_limit_settings_are_five_cells_blank_the_robots_and_a_bad_one_names_its_axis():
    s = points_table.settings_from_json({"axis_v_max": ["0.5", "", None, "1,5", 2], "axis_a_max": ["", "", "", "", ""]})
    assert s == PlanSettings(axis_v_max=[0.5, None, None, 1.5, 2.0])          # every cell blank: null
    with pytest.raises(InputError) as info:
        points_table.settings_from_json({"axis_j_max": ["", "", "fast", "", ""]})
    err = error_json.input_error_json(info.value, table_rows=False)
    assert (err["setting"], err["axis"], err["field_words"]) == ("axis_j_max", 2, "axis jerk limit of A3")
    assert err["text"] == "'fast' is not a number"
    for bad in (["1"] * 4, "1", {"a1": 1}, [True, "", "", "", ""]):
        with pytest.raises(json_body.ApiError) as api:
            points_table.check_settings({"axis_v_max": bad})
        assert api.value.status == 400 and "settings.axis_v_max" in str(api.value.body)


def test_the_info_gives_the_robots_axis_limits(offline):
    _status, _h, body = _req(offline + "/api/info", headers={})
    d = json.loads(body)["defaults"]
    assert d["axis_v_max"] == [a.velocity for a in ROBOT.axes]
    assert d["axis_a_max"] == [a.acceleration for a in ROBOT.axes] and d["axis_j_max"] == [a.jerk for a in ROBOT.axes]


def test_an_axis_limit_above_the_robots_is_a_422_naming_the_axis(offline):
    above = ROBOT.axes[1].velocity + 1
    status, _h, body = _req(offline + "/api/plan", {"points": example_rows(),
                                                    "settings": {**LIMITS, "axis_v_max": ["", str(above), "", "", ""]}})
    err = json.loads(body)["error"]
    assert status == 422
    assert ((err["kind"], err["setting"], err["axis"], err["value"], err["limit"], err["robot_field"])
            == ("limit", "axis_v_max", 1, above, ROBOT.axes[1].velocity, "axes.a2.velocity"))
    assert err["message"] == (f"axis_v_max A2 {above:g} rad/s is above the robot's limit "
                              f"{ROBOT.axes[1].velocity:g} rad/s (axes.a2.velocity in rl5_1450.toml)")


def test_a_sessions_axis_limits_reach_every_stage_through_the_bus(stack):
    """The session's lower arm velocity through the bus: the plan is the in-process plan with the
    same settings (slower than without, every arm joint within the limit), and its settings say so."""
    fast = {"v_max": "0.5", "a_max": "2", "j_max": "20"}
    rows = [dict(r, v="", v_blend="") for r in example_rows()]
    status, free = _plan(stack, rows, fast)
    assert status == 200 and free["ok"]
    status, out = _plan(stack, rows, {**fast, "axis_v_max": ["0.4", "0.4", "0.4", "", ""]})
    assert status == 200 and out["ok"], out
    want = plan_points(points_table.table_from_rows(rows), ROBOT,
                       PlanSettings(v_max=0.5, a_max=2, j_max=20, axis_v_max=[0.4, 0.4, 0.4, None, None]))
    assert out["duration"] == want.report.duration > free["duration"]
    assert float(np.abs(want.joint.dq[:, :3]).max()) <= 0.4 * (1 + 1e-9)
    assert out["settings"]["axis_v_max"] == [0.4, 0.4, 0.4, None, None]
    assert out["axis_limits"][0]["velocity"] == pytest.approx(math.degrees(0.4))
