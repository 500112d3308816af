"""Keys, Zenoh configuration and helpers, and the generic stage service, with a real router
process and real service processes on loopback."""
import json
import re
import signal
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from shared import bus, keys
from shared.errors import TransportError
from shared.messages import Error, Trace
from shared.registry import decode

from tests.conftest import wait_until
from tests.shared.toy_stage import ToyAnswer, ToyRequest

ROBOT = "rl5-1450"
TOY = "tests/shared/toy_stage.py"


# ================================================================ keys

def test_key_builders_and_parse_back():
    run = keys.new_run_id()
    assert keys.run_key(ROBOT, run, "task") == f"deltaplan/{ROBOT}/run/{run}/task"
    assert keys.run_prefix(ROBOT, run) == f"deltaplan/{ROBOT}/run/{run}/**"
    assert keys.stage_input(ROBOT, "request") == f"deltaplan/{ROBOT}/run/*/request"
    assert keys.progress_key(ROBOT) == f"deltaplan/{ROBOT}/progress"
    assert keys.alive_key(ROBOT, "segmenter") == f"deltaplan/{ROBOT}/alive/segmenter"
    for kind in keys.RUN_KINDS:
        assert keys.parse_key(keys.run_key(ROBOT, run, kind)) == (ROBOT, run, kind, None)
    assert keys.parse_key(keys.progress_key(ROBOT)) == (ROBOT, None, "progress", None)
    assert keys.parse_key(keys.alive_key(ROBOT, "rec")) == (ROBOT, None, "alive", "rec")
    robot, run2, kind, _ = keys.parse_key(keys.run_key(ROBOT, run, "error"))
    assert (robot, run2, kind) == (ROBOT, run, "error")


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "a#", "q?", "a b", "@v", "x" * 129, None, 3,
                                 "tab\t"])
def test_names_are_validated(bad):
    with pytest.raises(keys.KeyExprError):
        keys.validate_name(bad, "run")
    with pytest.raises(keys.KeyExprError):
        keys.run_key(ROBOT, bad, "task")


@pytest.mark.parametrize("bad", ["deltaplan/r", "other/r/run/x/task", "deltaplan/r/run/x/nope",
                                 "deltaplan/r/run/x/task/more", "deltaplan/r*/progress",
                                 "deltaplan/r/alive"])
def test_parse_rejects_other_keys(bad):
    with pytest.raises(keys.KeyExprError):
        keys.parse_key(bad)
    assert keys.try_parse_key(bad) is None


def test_replay_keys_are_apart_from_run_keys():
    run, rid = keys.new_run_id(), keys.new_run_id()
    key = keys.replay_key(ROBOT, rid, run, "status")
    assert key == f"deltaplan/{ROBOT}/replay/{rid}/{run}/status"
    assert keys.parse_replay_key(key) == (ROBOT, rid, run, "status")
    assert keys.try_parse_key(key) is None                  # never taken for a run key
    assert keys.parse_replay_key(keys.run_key(ROBOT, run, "status")) is None
    assert keys.replay_pattern(ROBOT) == f"deltaplan/{ROBOT}/replay/*/*/*"
    for kind in (*keys.COMMAND_KINDS, *keys.INPUT_KINDS, "nope"):
        with pytest.raises(keys.KeyExprError, match="a replay publishes only"):
            keys.replay_key(ROBOT, rid, run, kind)
        assert keys.parse_replay_key(f"deltaplan/{ROBOT}/replay/{rid}/{run}/{kind}") is None
    assert set(keys.OBSERVATION_KINDS) | set(keys.COMMAND_KINDS) | set(keys.INPUT_KINDS) == \
        set(keys.RUN_KINDS) | set(keys.ROBOT_KINDS)


def test_run_ids_sort_by_time_and_carry_it():
    t = 1_797_000_000_123_456_789
    ids = [keys.new_run_id(t + k * 1_000_000) for k in range(5)]
    assert ids == sorted(ids)
    assert re.fullmatch(r"\d{8}T\d{9}Z-[0-9a-f]{6}", ids[0])
    assert keys.run_time_ns(ids[0]) == t // 1_000_000 * 1_000_000
    assert keys.run_time_ns("my-run") is None
    assert len({keys.new_run_id(t) for _ in range(50)}) == 50


def test_shard_of_is_stable_and_spread():
    # A fixed value: the same on every host and in every process (SHA-256, not hash()).
    assert keys.shard_of("20261214T012345123Z-abcdef", 7) == \
        int.from_bytes(__import__("hashlib").sha256(b"20261214T012345123Z-abcdef").digest()[:8],
                       "big") % 7
    counts = Counter(keys.shard_of(f"run-{i}", 4) for i in range(4000))
    assert set(counts) == {0, 1, 2, 3} and min(counts.values()) > 850
    assert keys.parse_shard("1/3") == (1, 3)
    for bad in ("3/3", "x", "1/0", "-1/2"):
        with pytest.raises(keys.KeyExprError):
            keys.parse_shard(bad)


# ================================================================ configuration

def test_configs_and_endpoint_resolution(monkeypatch):
    monkeypatch.delenv(bus.ENV_ENDPOINT, raising=False)
    assert bus.resolve_endpoint(None) == "tcp/127.0.0.1:7447"
    monkeypatch.setenv(bus.ENV_ENDPOINT, "tcp/10.0.0.5:7000")
    assert bus.resolve_endpoint(None) == "tcp/10.0.0.5:7000"
    assert bus.resolve_endpoint("tcp/127.0.0.1:9") == "tcp/127.0.0.1:9"
    c = bus.client_config("tcp/127.0.0.1:9")
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    r = bus.router_config(["tcp/127.0.0.1:9", "tcp/127.0.0.1:10"])
    assert json.loads(r.get_json("mode")) == "router"
    assert json.loads(r.get_json("listen/endpoints")) == ["tcp/127.0.0.1:9", "tcp/127.0.0.1:10"]
    assert json.loads(r.get_json("scouting/multicast/enabled")) is False
    with pytest.raises(TransportError, match="not a Zenoh locator"):
        bus.resolve_endpoint("localhost:7447")


def test_the_router_has_a_short_lease_the_clients_zenohs_and_all_reconnect_quickly():
    """The lease, keep-alive and reconnect of docs/deployment.md ("Lost links"): the router
    (deltaplan's own and deploy/zenohd.json5 as Zenoh reads it) announces a 3 s lease, the
    clients Zenoh's 10 s, longer than the router's wait for a stalled consumer (5 s); everyone
    tries to connect again after 250 ms, then every second.  tests/multihost/test_four_hosts.py measures
    what they give across hosts, tests/load/test_backpressure.py what the clients' lease keeps."""
    import zenoh
    retry = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2.0}
    zenohd = Path(__file__).resolve().parents[2] / "deploy" / "zenohd.json5"
    routers = (bus.router_config("tcp/127.0.0.1:9"),
               bus.router_config("tcp/127.0.0.1:9", connect=["tcp/10.0.0.6:7447"]),
               zenoh.Config.from_file(str(zenohd)))
    for conf, lease in ((bus.client_config("tcp/127.0.0.1:9"), 10000), *((r, 3000) for r in routers)):
        assert json.loads(conf.get_json("transport/link/tx/lease")) == lease
        assert json.loads(conf.get_json("transport/link/tx/keep_alive")) == 4
        assert json.loads(conf.get_json("connect/retry")) == retry


def test_unreachable_router_is_a_transport_error_naming_the_endpoint():
    ep = f"tcp/127.0.0.1:{bus.free_port()}"
    with pytest.raises(TransportError) as info:
        with bus.open_session(ep):
            pass
    assert ep in str(info.value) and info.value.exit_code == 4


def test_commands_exit_4_with_one_line_when_the_router_is_unreachable(spawn):
    ep = f"tcp/127.0.0.1:{bus.free_port()}"
    commands = [["status"], ["echo"], ["replay", "pyproject.toml"], ["up", "--no-router"]]
    procs = [spawn.python("-m", "deltaplan", *c, "--endpoint", ep) for c in commands]  # at once
    for c, p in zip(commands, procs):
        assert p.wait(20) == 4, (c, p.stderr)
        assert p.stderr[-1].startswith("error: cannot reach the Zenoh router at " + ep), p.stderr
        assert all(l.startswith("up: ") for l in p.stderr[:-1]), p.stderr  # up's own notes only


# ================================================================ publish / subscribe / liveliness

def test_publish_subscribe_decode_and_bad_payloads(session, router):
    run = keys.new_run_id()
    got, bad = [], []
    sub = bus.subscribe(session, keys.run_prefix(ROBOT, run), lambda k, m: got.append((k, m)),
                        on_error=lambda k, p, e: bad.append((k, p, e)))
    with bus.open_session(router) as other:
        assert bus.wait_matching(other, keys.run_key(ROBOT, run, "trace"))
        msg = Trace(t=np.arange(3.0), positions=np.zeros((3, 5)), velocities=np.zeros((3, 5)),
                    tcp=np.zeros((3, 3)), robot=ROBOT, run=run, source="test")
        key = bus.publish(other, msg)
        other.put(keys.run_key(ROBOT, run, "status"), b"\xc1")
        wait_until(lambda: got and bad, what="both samples")
    assert key == keys.run_key(ROBOT, run, "trace")
    assert got[0][0] == key and got[0][1] == msg
    assert bad[0][0].endswith("/status") and bad[0][2].code == "decode"
    sub.undeclare()


def test_liveliness_watch_and_wait(session, router):
    watcher = bus.AliveWatcher(session, ROBOT)
    try:
        with bus.open_session(router) as other:
            token = bus.declare_alive(other, ROBOT, "probe-a")
            assert not watcher.wait_for(ROBOT, ["probe-a"], 5)
            assert ("rl5-1450", "probe-a") in bus.alive_services(session, ROBOT)
            bus.wait_alive(session, ROBOT, ["probe-a"], timeout=2)
            token.undeclare()
            wait_until(lambda: "probe-a" not in watcher.services(ROBOT), what="token gone")
        with pytest.raises(TransportError, match="probe-b"):
            bus.wait_alive(session, ROBOT, ["probe-b"], timeout=0.3)
    finally:
        watcher.close()


# ================================================================ stage service processes

class Client:
    """Requests to toy stages and the answers (error or output) per run."""

    def __init__(self, session):
        self.session = session
        self.answers: dict[str, list] = {}
        self.cond = threading.Condition()
        # Answers only: a subscriber of our own on requests would make wait_matching moot.
        self.subs = [bus.subscribe_raw(session, f"deltaplan/{ROBOT}/run/*/{kind}", self._on)
                     for kind in ("segments", "error")]

    def _on(self, key, payload, _t):
        p = keys.parse_key(key)
        if p.kind in ("segments", "error"):
            with self.cond:
                self.answers.setdefault(p.run, []).append(decode(payload))
                self.cond.notify_all()

    def close(self):
        for sub in self.subs:
            sub.undeclare()

    def ready(self, timeout=10.0):
        """Wait until this session knows the stage's subscriber (else a put is dropped at the
        source: a stage that just logged "ready" is not yet known to an open session)."""
        assert bus.wait_matching(self.session, keys.run_key(ROBOT, "probe", "request"), timeout)
        return self

    def warm_up(self, shard, n, timeout=10.0):
        """Ask until the instance of shard ``shard`` of ``n`` answers (each instance's subscriber
        reaches this session on its own)."""
        run = next(r for r in (keys.new_run_id() for _ in range(1000)) if keys.shard_of(r, n) == shard)
        deadline = time.monotonic() + timeout
        while not self.answers.get(run):
            assert time.monotonic() < deadline, f"shard {shard}/{n} never answered"
            self.ask(run=run, x=0.0)
            with self.cond:
                self.cond.wait(0.2)
        return run

    def ask(self, run=None, **kw):
        run = run or keys.new_run_id()
        bus.publish(self.session, ToyRequest(robot=ROBOT, run=run, source="test", **kw),
                    kind="request")
        return run

    def wait(self, run, n=1, timeout=10.0):
        deadline = time.monotonic() + timeout
        with self.cond:
            while len(self.answers.get(run, [])) < n:
                left = deadline - time.monotonic()
                assert left > 0, f"no answer for run {run}"
                self.cond.wait(left)
            return self.answers[run]


def _toy(spawn, router, *extra):
    p = spawn.python(TOY, "--endpoint", router, *extra, name="toy " + " ".join(extra))
    p.wait_line(r"ready: robot rl5-1450, request -> segments", timeout=15)
    return p


def test_stage_answers_reports_errors_and_survives_malformed_input(spawn, router, session):
    stage = _toy(spawn, router)
    client = Client(session).ready()
    run = client.ask(x=1.5)
    [answer] = client.wait(run)
    assert isinstance(answer, ToyAnswer) and answer.y == 3.0 and answer.pid == stage.pid
    assert (answer.run, answer.robot, answer.source) == (run, ROBOT, "toy")
    assert np.array_equal(answer.values, [1.5, 1.5, 1.5])

    bad_run = keys.new_run_id()
    session.put(keys.run_key(ROBOT, bad_run, "request"), b"\x92\x01")          # not a map
    [err] = client.wait(bad_run)
    assert isinstance(err, Error) and err.code == "decode" and err.stage == "toy"
    assert err.details["key"] == keys.run_key(ROBOT, bad_run, "request")

    other = keys.new_run_id()  # envelope of another run than its key
    session.put(keys.run_key(ROBOT, other, "request"),
                ToyRequest(x=1, robot=ROBOT, run=keys.new_run_id()).to_msgpack())
    [err] = client.wait(other)
    assert err.code == "decode" and "run" in err.message

    wrong = keys.new_run_id()  # a message type the stage does not take
    session.put(keys.run_key(ROBOT, wrong, "request"), Error(stage="x", code="c", message="m",
                                                             robot=ROBOT, run=wrong).to_msgpack())
    [err] = client.wait(wrong)
    assert err.code == "decode" and "not accepted" in err.message

    [err] = client.wait(client.ask(x=1.0, fail="point"))
    assert (err.code, err.point, err.details["field"]) == ("point", "P3", "x")
    assert err.message == "point P3, field x: too close to P2"
    [err] = client.wait(client.ask(x=1.0, fail="crash"))
    assert err.code == "internal" and "RuntimeError: boom" in err.message

    [answer] = client.wait(client.ask(x=2.0))  # still going
    assert answer.y == 4.0
    assert sum("bad message" in l for l in stage.stderr) == 3  # one line per malformed input
    client.close()


def test_slow_handler_does_not_block_the_session(spawn, router, session):
    _toy(spawn, router)
    client = Client(session).ready()
    slow = client.ask(x=1.0, delay=1.0)
    time.sleep(0.1)
    t0 = time.monotonic()
    infos = bus.query_alive(session, ROBOT, timeout=1.0)     # answered while the handler sleeps
    assert any(a.service == "toy" for a in infos) and time.monotonic() - t0 < 0.9
    fast = client.ask(x=2.0)
    assert client.wait(slow)[0].y == 2.0 and client.wait(fast)[0].y == 4.0
    client.close()


def test_admission_refuses_beyond_the_queue_limits():
    """Pure logic: the count limit, the byte limit, other shards dropped, the busy Error."""
    from shared.config import load_robot
    from shared.service import StageService

    from tests.shared.toy_stage import handle
    svc = StageService("toy", "request", "segments", handle, robot=load_robot(None),
                       max_queue=2, max_queue_bytes=1000)
    runs = [keys.new_run_id() for _ in range(4)]
    key = lambda r: keys.run_key(ROBOT, r, "request")  # noqa: E731
    assert svc.admit(key(runs[0]), b"x" * 100) and svc.admit(key(runs[1]), b"x" * 100)
    assert not svc.admit(key(runs[2]), b"x" * 100)            # third run: count limit
    item = svc.lanes.get(block=False), svc.lanes.get(block=False), svc.lanes.get(block=False)
    assert [i[0] for i in item] == ["run", "run", "refuse"]
    [(err_key, err, wire)] = svc._take(item[2])
    assert err_key == keys.run_key(ROBOT, runs[2], "error")
    assert (err.code, err.stage, err.run) == ("busy", "toy", runs[2])
    assert "2 runs" in err.message and "limit is 2 runs" in err.message
    assert err.details["waiting"] == 2 and err.details["max_queue"] == 2
    assert decode(wire) == err                                  # the bytes it publishes
    svc._take(item[0])                                          # one done: room for one
    assert svc.admit(key(runs[3]), b"x" * 100) and svc.lanes.get(block=False)[0] == "run"

    svc = StageService("toy", "request", "segments", handle, robot=load_robot(None),
                       max_queue=10, max_queue_bytes=1000)
    assert svc.admit(key(keys.new_run_id()), b"x" * 600)
    assert not svc.admit(key(keys.new_run_id()), b"x" * 500)    # 1100 bytes > 1000
    assert svc.admit(key(keys.new_run_id()), b"x" * 400)        # 1000 bytes: at the limit
    assert svc.refused == 1

    svc = StageService("toy", "request", "segments", handle, robot=load_robot(None),
                       shard=(0, 2), max_queue=1)
    other = next(r for r in (keys.new_run_id() for _ in range(1000)) if keys.shard_of(r, 2) == 1)
    assert not svc.admit(key(other), b"x") and len(svc.lanes) == 0 and svc.refused == 0
    with pytest.raises(ValueError, match="max_queue 0"):
        StageService("toy", "request", "segments", handle, robot=load_robot(None), max_queue=0)


def test_large_runs_go_to_their_own_lane_by_size_or_after_decoding():
    """Pure logic: a payload over large_bytes is queued on the large lane; a small one that
    the stage's is_large finds large is decoded on the small lane, moved, and handled there;
    the admission count holds it until it is done."""
    from shared.config import load_robot
    from shared.service import StageService

    from tests.shared.toy_stage import handle
    svc = StageService("toy", "request", "segments", handle, robot=load_robot(None),
                       large_bytes=1000, is_large=lambda m: m.x > 10)
    key = lambda r: keys.run_key(ROBOT, r, "request")  # noqa: E731
    big, small, found = keys.new_run_id(), keys.new_run_id(), keys.new_run_id()
    assert svc.admit(key(big), b"x" * 1001)
    assert svc.lanes.get(large=False, block=False) is None
    assert svc.lanes.get(large=True, block=False) == ("run", key(big), b"x" * 1001)
    svc._waiting, svc._waiting_bytes = 0, 0
    for run, x in ((small, 1.0), (found, 11.0)):
        assert svc.admit(key(run), ToyRequest(x=x, robot=ROBOT, run=run).to_msgpack())
    [(_, answer, _wire)] = svc._take(svc.lanes.get(block=False))     # small: answered here
    assert answer.y == 2.0 and svc._waiting == 1
    assert svc._take(svc.lanes.get(block=False)) == [] and svc.moved == 1  # found large: moved
    assert svc.lanes.get(block=False) is None and svc._waiting == 1
    item = svc.lanes.get(large=True, block=False)
    assert item[0] == "msg" and item[2][1] == found
    [(_, answer, _wire)] = svc._take(item, large=True)
    assert answer.y == 22.0 and svc._waiting == 0 and svc._waiting_bytes == 0


def test_a_full_stage_answers_busy_and_serves_the_admitted_runs(spawn, router, session):
    _toy(spawn, router, "--max-queue", "2")
    client = Client(session).ready()
    runs = [client.ask(x=float(i), delay=1.0 if i == 0 else 0.0) for i in range(5)]
    answers = {r: client.wait(r, timeout=20)[0] for r in runs}
    done = [r for r in runs if isinstance(answers[r], ToyAnswer)]
    busy = [r for r in runs if isinstance(answers[r], Error)]
    assert done == runs[:2] and busy == runs[2:]  # the first in hand and one waiting
    assert all(answers[r].code == "busy" and "limit is 2 runs" in answers[r].message for r in busy)
    [answer] = client.wait(client.ask(x=3.0))     # room again
    assert answer.y == 6.0
    client.close()


def test_two_shards_answer_each_run_once(spawn, router, session):
    s0 = _toy(spawn, router, "--shard", "0/2")
    s1 = _toy(spawn, router, "--shard", "1/2")
    bus.wait_alive(session, ROBOT, ["toy-0of2", "toy-1of2"], timeout=5)
    client = Client(session)
    client.warm_up(0, 2)
    client.warm_up(1, 2)
    runs = [client.ask(x=float(i)) for i in range(16)]
    for run in runs:
        client.wait(run)
    time.sleep(0.3)  # a duplicate would arrive by now
    pids = {0: s0.pid, 1: s1.pid}
    for run in runs:
        [answer] = client.answers[run]
        assert answer.pid == pids[keys.shard_of(run, 2)]
        assert answer.source == f"toy-{keys.shard_of(run, 2)}of2"
    assert {keys.shard_of(r, 2) for r in runs} == {0, 1}
    # Malformed input of a run: only its owner reports it.
    bad = keys.new_run_id()
    session.put(keys.run_key(ROBOT, bad, "request"), b"\xc1")
    client.wait(bad)
    time.sleep(0.3)
    assert len(client.answers[bad]) == 1
    client.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stage_stops_cleanly_on_signals(spawn, router, session, sig):
    stage = _toy(spawn, router)
    bus.wait_alive(session, ROBOT, ["toy"], timeout=5)
    assert stage.stop(sig, timeout=10) == 0
    assert not any("Traceback" in l for l in stage.stderr), stage.stderr
    assert stage.wait_line(r"stopped \(0 handled, 0 errors, 0 refused\)", timeout=1)


def test_stage_help_and_bad_options(spawn):
    p = spawn.python(TOY, "--help")
    assert p.wait(20) == 0 and any("--shard" in l for l in p.stdout)
    p = spawn.python(TOY, "--shard", "2/2")
    assert p.wait(20) == 2 and p.stderr[-1] == "toy: error: shard: '2/2' needs 0 <= k < n"


# ================================================================ echo and status

def test_echo_prints_one_line_per_message(spawn, router, session):
    run = keys.new_run_id()
    echo = spawn.python("-m", "deltaplan", "echo", f"deltaplan/{ROBOT}/run/{run}/**",
                        "--endpoint", router, "--count", "2", "--timeout", "20")
    echo.wait_line("listening on", timeout=15)
    assert bus.wait_matching(session, keys.run_key(ROBOT, run, "trace"))
    msg = Trace(t=np.arange(4.0), positions=np.zeros((4, 5)), velocities=np.zeros((4, 5)),
                tcp=np.zeros((4, 3)), robot=ROBOT, run=run, source="probe")
    bus.publish(session, msg)
    session.put(keys.run_key(ROBOT, run, "status"), b"\xc1")
    assert echo.wait(20) == 0
    trace_line, bad_line = echo.stdout
    assert trace_line.startswith(f"deltaplan/{ROBOT}/run/{run}/trace deltaplan.Trace/1 ")
    assert "source=probe" in trace_line and "positions=<f8(4,5)" in trace_line
    assert "t=<f8(4)" in trace_line
    assert bad_line.startswith(f"deltaplan/{ROBOT}/run/{run}/status ? 1 bytes: decode:")


def test_status_lists_services_and_versions(spawn, router):
    stage = _toy(spawn, router)
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", router)
    assert p.wait(20) == 0
    assert p.stdout[0].split() == ["ROBOT", "SERVICE", "VERSION", "PID", "HOST", "SHARD", "UP",
                                 "HEALTH"]
    row = [l.split() for l in p.stdout[1:] if l.split()[1] == "toy"]
    assert row and row[0][0] == ROBOT and row[0][3] == str(stage.pid) and row[0][5] == "0/1"
    assert row[0][7] == "ok"
    assert re.fullmatch(r"\d+\.\d+.*", row[0][2])


def test_outputs_reach_a_subscriber_that_started_just_before(spawn, router, session):
    """The toy's session learns of a new subscriber (a next stage just restarted, here an echo
    process) a moment late; the runner waits for it instead of dropping the output."""
    _toy(spawn, router)
    client = Client(session).ready()
    for i in range(3):
        run = keys.new_run_id()
        echo = spawn.python("-m", "deltaplan", "echo", f"deltaplan/{ROBOT}/run/{run}/segments",
                            "--endpoint", router, "--count", "1", "--timeout", "20")
        echo.wait_line("listening on", timeout=15)
        # the router knows echo's subscriber once another session learns of it (on a loaded
        # machine its declaration can reach the router after echo's line): from then on it is
        # the toy's session alone that may not know it yet
        assert bus.wait_matching(session, f"deltaplan/{ROBOT}/run/{run}/segments", 10)
        client.ask(run=run, x=float(i))          # at once: the toy may not know echo yet
        assert echo.wait(20) == 0, echo.stderr          # (echo knows no ToyAnswer: shows "?")
        assert echo.stdout[0].startswith(f"deltaplan/{ROBOT}/run/{run}/segments "), echo.stdout
    client.close()


def test_put_matched_waits_for_a_subscriber(session, router):
    key = keys.run_key(ROBOT, keys.new_run_id(), "trace")
    t0 = time.monotonic()
    assert bus.put_matched(session, key, b"x", wait=0.3) is False       # nobody: waits, puts
    assert 0.25 < time.monotonic() - t0 < 2
    got = []
    with bus.open_session(router) as other:
        sub = bus.subscribe_raw(other, key, lambda k, p, t: got.append(p))
        assert bus.wait_matching(session, key, 5)
        assert bus.put_matched(session, key, b"y", wait=1.0) is True
        wait_until(lambda: got == [b"y"], what="delivery")
        sub.undeclare()


def test_congestion_control_blocks_except_live_progress():
    import zenoh
    assert bus.congestion_for(keys.run_key(ROBOT, "r1", "joint")) == zenoh.CongestionControl.BLOCK
    assert bus.congestion_for(keys.progress_key(ROBOT)) == zenoh.CongestionControl.DROP
    # a replay's progress is played back into its own recording: none of it may be dropped
    replayed = keys.replay_key(ROBOT, keys.new_run_id(), "r1", "progress")
    assert bus.congestion_for(replayed) == zenoh.CongestionControl.BLOCK


def test_a_message_too_large_for_the_bus_is_an_error_of_the_stage_that_made_it():
    """A stage whose output a receiver could not decode answers with Error code too_large
    instead of publishing it (about 233 s of 1 ms samples for a Joint)."""
    from shared.codec import DEFAULT_LIMITS, MessageTooLargeError
    from shared.config import load_robot
    from shared.service import StageService
    n = DEFAULT_LIMITS.max_message_bytes // 8 + 1
    big = ToyAnswer(y=1.0, pid=1, values=np.zeros(n), robot=ROBOT)
    with pytest.raises(MessageTooLargeError, match=r"ToyAnswer/1 is 64\.0 MiB on the wire, over the 64 MiB"):
        big.to_msgpack()
    svc = StageService("toy", "request", "segments", lambda m, r: big, robot=load_robot(None))
    run = keys.new_run_id()
    [(key, err)] = svc.process(keys.run_key(ROBOT, run, "request"),
                               ToyRequest(x=1.0, robot=ROBOT, run=run).to_msgpack())
    assert key == keys.run_key(ROBOT, run, "error")
    assert err.code == "too_large" and "too long to go over the bus" in err.message
    assert err.details["limit"] == DEFAULT_LIMITS.max_message_bytes


def test_a_stage_encodes_each_output_once_and_publishes_those_bytes(monkeypatch):
    """The check that an output encodes (else an Error) yields the very bytes the worker
    publishes: a large output (a Joint: 2.9 MB) is not encoded a second time."""
    from shared.config import load_robot
    from shared.service import StageService

    from tests.shared.toy_stage import handle
    calls = []
    encode = ToyAnswer.to_msgpack
    monkeypatch.setattr(ToyAnswer, "to_msgpack", lambda self: calls.append(1) or encode(self))
    svc = StageService("toy", "request", "segments", handle, robot=load_robot(None))
    run = keys.new_run_id()
    assert svc.admit(keys.run_key(ROBOT, run, "request"),
                     ToyRequest(x=2.0, robot=ROBOT, run=run).to_msgpack())
    [(key, answer, wire)] = svc._take(svc.lanes.get(block=False))
    assert key == keys.run_key(ROBOT, run, "segments") and len(calls) == 1
    assert isinstance(answer, ToyAnswer) and decode(wire) == answer and answer.run == run


def test_ask_trace_gets_both_answers_on_the_one_key(session, router):
    """The gateway answers get .../trace with a Trace and a Deviation on the same key; the
    default consolidation would keep one of them (the console's own get did, before it used
    bus.ask_trace)."""
    from shared.messages import Deviation
    run = keys.new_run_id()
    key = keys.run_key(ROBOT, run, "trace")
    trace = Trace(t=np.arange(3.0), positions=np.zeros((3, 5)), velocities=np.zeros((3, 5)),
                  tcp=np.zeros((3, 3)), robot=ROBOT, run=run, source="test")
    dev = Deviation(max=1e-4, rms=5e-5, axis_max=np.zeros(5), axis_rms=np.zeros(5),
                    robot=ROBOT, run=run, source="test")

    def answer(query):
        query.reply(key, trace.to_msgpack())
        query.reply(key, dev.to_msgpack())
    with bus.open_session(router) as other:
        q = other.declare_queryable(key, answer)
        try:
            wait_until(lambda: len(list(session.get(key, timeout=1.0))) >= 1, what="the queryable")
            assert bus.ask_trace(session, ROBOT, run) == (trace, dev)
            consolidated = [r.ok for r in session.get(key, timeout=1.0) if r.ok is not None]
            assert len(consolidated) == 1                 # what a plain get keeps
            assert bus.ask_trace(session, ROBOT, keys.new_run_id(), timeout=0.5) == (None, None)
        finally:
            q.undeclare()
