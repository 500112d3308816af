"""``deltaplan status``: ``--service`` (the compose healthchecks) and ``--json``, against a real
router, a real stage process (the toy stage) and the real recorder.  The gateway's PLC link is
checked with the gateway's own stack: tests/services/plc_gateway/test_service.py."""
from __future__ import annotations

import json
import socket

import pytest

from deltaplan.commands.status import matches, missing_services

ROBOT = "rl5-1450"
TOY = "tests/shared/toy_stage.py"


def _toy(spawn, endpoint):
    p = spawn.python(TOY, "--endpoint", endpoint, name="toy")
    p.wait_line(r"ready: robot rl5-1450, request -> segments", timeout=15)
    return p


def test_a_name_matches_the_service_and_its_shards_only():
    assert matches("segmenter", "segmenter") and matches("segmenter", "segmenter-1of2")
    assert not matches("segmenter", "segmenter2") and not matches("segmenter", "segmenter-1of")
    assert not matches("plc", "plc_gateway") and not matches("recorder", "segmenter")
    alive = [(ROBOT, "segmenter-0of2"), (ROBOT, "recorder")]
    assert missing_services(["segmenter", "recorder", "kinematics", "kinematics"], alive) == ["kinematics"]
    assert missing_services([], alive) == []


def test_status_service_and_json_name_host_pid_and_the_recorder_health(spawn, own_router, tmp_path):
    endpoint, _router = own_router
    toy = _toy(spawn, endpoint)
    rec = spawn.python("-m", "services.recorder", "--endpoint", endpoint, "--recordings",
                       str(tmp_path), name="recorder")
    rec.wait_line(r"ready", timeout=20)
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", endpoint, "--service", "toy",
                     "--service", "recorder", "--json", "--timeout", "20")
    assert p.wait(30) == 0, p.stderr
    [line] = p.stdout                                           # one JSON object, one line
    obj = json.loads(line)
    assert obj["ok"] is True and obj["missing"] == [] and obj["endpoint"] == endpoint
    by_name = {s["service"]: s for s in obj["services"]}
    assert set(by_name) == {"toy", "recorder"}
    for name, proc in (("toy", toy), ("recorder", rec)):
        s = by_name[name]
        assert s["answered"] and s["robot"] == ROBOT and s["pid"] == proc.pid
        assert s["host"] == socket.gethostname() and s["version"] and s["uptime_s"] >= 0
    assert by_name["toy"]["counters"]["handled"] == 0 and by_name["toy"]["link"] == {}
    [recorder] = obj["recorder"]
    assert recorder["health"] == "ok" and recorder["counters"]["recorded"] >= 0
    assert "dropped" in recorder["counters"] and obj["plc"] == []   # no gateway on this bus

    # a named service that is absent: exit 4 naming it (and only it), the table still printed
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", endpoint, "--service", "toy",
                     "--service", "plc_gateway", "--service", "nosuch", "--timeout", "0.5")
    assert p.wait(30) == 4
    assert p.stderr[-1] == f"error: not alive on {endpoint}: plc_gateway, nosuch"
    rows = {l.split()[1]: l.split() for l in p.stdout[1:] if l.startswith(ROBOT)}
    assert rows["toy"][3] == str(toy.pid) and rows["toy"][4] == socket.gethostname()
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", endpoint, "--service", "nosuch",
                     "--json", "--timeout", "0.3")
    assert p.wait(30) == 4
    obj = json.loads(p.stdout[0])
    assert obj["ok"] is False and obj["missing"] == ["nosuch"]


def test_status_service_waits_for_a_service_that_comes_up(spawn, own_router):
    """The healthcheck of a container that is starting: status asks again until the token is in
    (bounded by --timeout), then exits 0 at once."""
    endpoint, _router = own_router
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", endpoint, "--service", "toy",
                     "--timeout", "60")
    _toy(spawn, endpoint)
    assert p.wait(70) == 0, p.stderr
    assert any(l.split()[1:2] == ["toy"] for l in p.stdout[1:])


def test_status_without_a_router_exits_4_naming_it(spawn):
    from shared.bus import free_port
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", endpoint, "--service", "toy")
    assert p.wait(30) == 4
    assert p.stderr[-1].startswith(f"error: cannot reach the Zenoh router at {endpoint}")


@pytest.mark.parametrize("argv", [["--timeout", "x"], ["--timeout", "nan"], ["--timeout", "inf"],
                                  ["--timeout", "0"], ["--timeout", "-1"], ["--service"]])
def test_bad_status_options_are_refused(spawn, argv):
    p = spawn.python("-m", "deltaplan", "status", *argv)
    assert p.wait(30) == 2 and "usage:" in "\n".join(p.stderr)


@pytest.mark.parametrize("name", ["", "a/b", "**", "x" * 200])
def test_a_bad_service_name_is_refused_before_asking_the_bus(spawn, name):
    from shared.bus import free_port
    p = spawn.python("-m", "deltaplan", "status", "--service", name, "--endpoint",
                     f"tcp/127.0.0.1:{free_port()}")                     # no router there
    assert p.wait(30) == 2
    [line] = p.stderr
    assert line.startswith("error: ") and "--service" in line
