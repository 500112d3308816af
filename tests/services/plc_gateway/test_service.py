"""The plc_gateway service end to end: a Zenoh router, the planning stages and the gateway as
processes on free loopback ports; the simulated PLC (the real server code, 20x faster than real
time) on this test's event loop behind a TCP relay that can cut the link after a number of
bytes, so a dropped connection lands mid-upload deterministically."""
from __future__ import annotations

import io
import signal
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from shared import bus, keys
from shared.client import submit_points
from shared.config import load_robot
from shared.machine import to_machine
from shared.messages import Abort, Deviation, Error, Execute, Progress, Status, Trace, Upload
from shared.plc_interface import PlcState
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.execution import ExecutionError, execute, upload
from services.plc_sim.server import PlcSimServer
from tests.conftest import REPO, Spawner, start_router, wait_until
from tests.services.plc_gateway.helpers import CuttingProxy, fresh, sim_config

ROBOT = load_robot()
NAME = ROBOT.name
POINTS = read_points(str(REPO / "examples" / "pick_and_place.csv"))
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)   # 10.3 s, 10303 samples
TAU = 0.01               # servo time constant of the simulated PLC [s]
SCALE = 20.0             # simulated PLC clock vs wall clock


class ArmedProxy(CuttingProxy):
    """A :class:`CuttingProxy` that cuts every link once ``arm(n)`` bytes went upstream."""

    def __init__(self, target_port: int) -> None:
        super().__init__(target_port)
        self.cut_after: int | None = None
        self.sent = 0

    def arm(self, nbytes: int) -> None:
        self.sent, self.cut_after = 0, nbytes

    def _sent(self, nbytes: int) -> None:
        if self.cut_after is not None:
            self.sent += nbytes
            if self.sent >= self.cut_after:
                self.cut_after = None
                self.cut()


class Collector:
    """Every message of one run (and its Progress) with the wall time it arrived."""

    def __init__(self, session, run: str) -> None:
        self.run = run
        self.items: list[tuple[float, str, object]] = []
        self.cond = threading.Condition()
        self.subs = [bus.subscribe(session, keys.run_prefix(NAME, run), self._on),
                     bus.subscribe(session, keys.progress_key(NAME), self._on)]

    def _on(self, key, msg) -> None:
        if msg.run != self.run:
            return
        kind = keys.parse_key(key).kind
        with self.cond:
            self.items.append((time.monotonic(), kind, msg))
            self.cond.notify_all()

    def of(self, kind: str, cls=None) -> list:
        with self.cond:
            return [m for _t, k, m in self.items if k == kind and (cls is None or isinstance(m, cls))]

    def states(self) -> list[str]:
        return [m.state for m in self.of("status", Status)]

    def wait(self, pred, timeout: float = 10.0, what: str = "a message"):
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                for t, k, m in self.items:
                    if pred(k, m):
                        return t, m
                left = deadline - time.monotonic()
                if left <= 0:
                    got = [(k, getattr(m, "state", type(m).__name__)) for _t, k, m in self.items
                           if k != "progress"]
                    raise AssertionError(f"no {what} within {timeout} s; got {got}")
                self.cond.wait(min(left, 0.1))

    def wait_state(self, *states: str, timeout: float = 10.0):
        return self.wait(lambda k, m: k == "status" and m.state in states, timeout,
                         f"status {' or '.join(states)}")

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


@pytest.fixture(scope="module")
def stack(ua):
    """(endpoint, session, sim, proxy, gateway Proc): everything up for the module's tests."""
    spawner = Spawner()
    t0 = time.monotonic()

    def scaled() -> float:
        return t0 + (time.monotonic() - t0) * SCALE

    sim = PlcSimServer(sim_config(servo_tau=TAU), clock=scaled)
    proxy = ArmedProxy(int(sim.endpoint.rsplit(":", 1)[1]))

    async def up():
        await sim.start()
        await proxy.__aenter__()
    try:
        ua.run(up())
        endpoint, _router = start_router(spawner)
        for stage in ("segmenter", "timescaler", "kinematics"):
            spawner.python("-m", f"services.{stage}", "--endpoint", endpoint, name=stage)
        gw = spawner.python("-m", "services.plc_gateway", "--endpoint", endpoint, "--plc",
                            proxy.endpoint, "--insecure", "--plan-wait", "0.5", name="plc_gateway")
        with bus.open_session(endpoint) as session:
            bus.wait_alive(session, NAME, ["segmenter", "timescaler", "kinematics", "plc_gateway"],
                           timeout=20)
            gw.wait_line(r"connected to the PLC", timeout=10)
            _warm_up(session)
            yield endpoint, session, sim, proxy, gw
    finally:
        spawner.close()

        async def down():
            await proxy.__aexit__(None, None, None)
            await sim.stop()
        ua.run(down())


def _warm_up(session, attempts: int = 3) -> None:
    """One plan through the fresh stages.  The stages publish with Zenoh's default congestion
    control (drop), and right after start-up an MB-sized message is sometimes dropped (about one
    first plan in four here; never seen in steady state): so the first plan may be retried."""
    from shared.errors import TransportError
    for k in range(attempts):
        try:
            submit_points(session, POINTS, THESIS, NAME, stage_timeout=3.0)
            return
        except TransportError:
            if k == attempts - 1:
                raise


def _plan(session, settings=THESIS):
    return submit_points(session, POINTS, settings, NAME)


def _reset(ua, sim):
    ua.run(fresh(sim, servo_tau=TAU))


def test_upload_execute_trace_and_deviation_within_the_servo_following_error(ua, stack, tmp_path):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    res = _plan(session)
    n = len(res.joint.t)
    col = Collector(session, res.run)
    err = io.StringIO()
    try:
        up = upload(session, NAME, res.run, stream=err, tty=False)
        col.wait_state("uploaded")
        assert "10303 samples" in up.status.detail and up.restarts == 0
        ups = [m for m in col.of("status", Status) if m.state == "uploading"]
        assert ups[0].progress == 0.0 and ups[-1].progress == 1.0
        assert all(a.progress <= b.progress for a, b in zip(ups, ups[1:]))
        got_p, got_v = sim.model.trajectory
        assert np.array_equal(got_p, res.joint.m) and np.array_equal(got_v, res.joint.dm)
        assert sim.state == PlcState.Loaded

        ex = execute(session, NAME, res.run, samples=n, stream=err, tty=False)
        col.wait_state("done")            # this subscriber may see it a moment later
    finally:
        col.close()
    # statuses in order, progress at 50 Hz or more, index advancing, values in joint space
    states = col.states()
    assert states[0] == "uploading" and "uploaded" in states
    assert states[states.index("uploaded") + 1] == "executing" and states[-1] == "done"
    prog = col.of("progress", Progress)
    assert ex.progress_count == len(prog) >= 20
    assert ex.progress_rate >= 50.0
    idx = [p.index for p in prog]
    assert idx == sorted(idx) and idx[-1] == n - 1
    assert all(p.ring is None and p.streamed is None for p in prog)      # a batch run: no ring
    last = prog[-1]
    assert np.allclose(last.positions, res.joint.q[-1], atol=1e-3)
    assert np.linalg.norm(last.tcp - res.task.pos[-1]) < 1e-3
    # the trace: every cycle, actual joints and TCP (FK) within the first-order lag's bound
    tr, dev = ex.trace, ex.deviation
    assert isinstance(tr, Trace) and isinstance(dev, Deviation)
    assert tr.t.shape == (n,) and tr.positions.shape == (n, 5) and tr.tcp.shape == (n, 3)
    m_actual, _ = to_machine(tr.positions, ROBOT)
    bound = TAU * np.abs(np.diff(res.joint.m, axis=0)).max(axis=0) / ROBOT.cycle
    assert (np.abs(m_actual - res.joint.m).max(axis=0) <= bound * (1 + 1e-6) + 1e-9).all()
    e_tcp = np.linalg.norm(tr.tcp - res.task.pos, axis=1)
    v_peak = np.linalg.norm(res.task.vel, axis=1).max()               # 0.05 m/s
    assert e_tcp.max() <= 1.02 * TAU * v_peak                          # lag: tau * speed
    assert e_tcp.max() >= 0.8 * TAU * v_peak                           # and it is modelled
    assert dev.max == pytest.approx(e_tcp.max(), rel=1e-6, abs=1e-9)
    assert dev.rms == pytest.approx(np.sqrt(np.mean(e_tcp ** 2)), rel=1e-6, abs=1e-9)
    assert dev.axis_max.shape == (5,) and (dev.axis_max[:3] > 0).all()
    assert "TCP deviation max" in ex.status.detail
    # text bars on a non-terminal: plain lines, no carriage returns
    text = err.getvalue()
    assert "\r" not in text and "upload   [" in text and "100.0%" in text

    # the gateway still holds the trace: `deltaplan trace RUN --endpoint` gets it from the bus
    from deltaplan.cli import main as cli
    out = tmp_path / "trace.csv"
    assert cli(["trace", res.run, "--endpoint", endpoint, "-o", str(out)]) == 0
    from shared.csvio import read_table
    table = read_table(out)
    assert len(table.rows) == n
    assert np.allclose(table.floats("x"), tr.tcp[:, 0]) and np.allclose(table.floats("q2"), tr.positions[:, 1])


def test_a_plan_with_violations_or_without_a_trajectory_is_never_uploaded(ua, stack):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    res = submit_points(session, read_points(str(REPO / "tests" / "data" / "out_of_reach.csv")), THESIS, NAME)
    assert not res.report.ok and res.report.violations
    col = Collector(session, res.run)
    try:
        with pytest.raises(ExecutionError) as info:
            upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
        _t, err = col.wait(lambda k, m: k == "error", what="an Error")
        col.wait_state("failed")
    finally:
        col.close()
    assert info.value.code == "limits" and info.value.exit_code == 3
    assert "not uploaded: the plan breaks" in str(info.value)
    assert res.report.violations[0].message in str(info.value)
    assert isinstance(err, Error) and err.code == "limits" and err.stage == "plc_gateway"
    assert col.states() == ["failed"]
    assert sim.state == PlcState.Idle and sim.model.sample_count == 0   # the PLC never heard of it

    ghost = keys.new_run_id()          # a run the gateway has no joint trajectory for
    with pytest.raises(ExecutionError) as info:
        upload(session, NAME, ghost, stream=io.StringIO(), tty=False)
    assert info.value.code == "no_plan" and "no joint trajectory" in str(info.value)
    with pytest.raises(ExecutionError) as info:   # nor can it be executed
        execute(session, NAME, ghost, samples=10, stream=io.StringIO(), tty=False)
    assert info.value.code == "not_loaded"
    assert sim.state == PlcState.Idle


def test_abort_during_execution_stops_the_plc_and_discards_the_trajectory(ua, stack):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    res = _plan(session)
    n = len(res.joint.t)
    upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
    col = Collector(session, res.run)
    try:
        bus.publish(session, Execute(run=res.run, robot=NAME, source="test"))
        col.wait(lambda k, m: k == "progress" and m.index > n // 3, what="progress past 1/3")
        t_abort = time.monotonic()
        bus.publish(session, Abort(run=res.run, robot=NAME, source="test", reason="operator"))
        t_done, st = col.wait_state("aborted", "failed", "done")
        col.wait(lambda k, m: k == "trace" and isinstance(m, Deviation), what="the deviation")
    finally:
        col.close()
    assert st.state == "aborted" and st.detail.startswith("operator: stopped at sample")
    assert t_done - t_abort < 1.0
    assert sim.state == PlcState.Idle
    stopped_at = sim.model.trace_count
    assert n // 3 < stopped_at < n
    time.sleep(0.1)
    assert sim.model.trace_count == stopped_at and sim.model.current_index < n - 1   # not moving
    trace = col.of("trace", Trace)[-1]
    assert len(trace.t) == stopped_at
    with pytest.raises(ExecutionError) as info:          # aborted: never started again
        execute(session, NAME, res.run, samples=n, stream=io.StringIO(), tty=False)
    assert info.value.code == "already_executed", str(info.value)
    assert info.value.exit_code == 2 and "already aborted" in str(info.value)


def test_dropped_connection_mid_upload_is_reported_and_the_upload_starts_again(ua, stack):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    res = _plan(session)
    col = Collector(session, res.run)
    err = io.StringIO()
    try:
        proxy.arm(300_000)                # about 2 of the 6 chunks of 160 kB, then the cable goes
        up = upload(session, NAME, res.run, stream=err, tty=False)
        col.wait_state("uploaded")
    finally:
        col.close()
    assert proxy.cuts >= 1 and up.restarts == 1
    lost = [m for m in col.of("status", Status) if "connection to the PLC lost" in m.detail]
    assert len(lost) == 1 and lost[0].state == "uploading" and lost[0].progress == 0.0
    assert "uploading again from the start (attempt 2)" in lost[0].detail
    assert "connection lost and recovered: 2 attempts" in up.status.detail
    assert "connection to the PLC lost" in err.getvalue()
    assert sim.state == PlcState.Loaded                     # committed once, complete, CRC ok
    assert np.array_equal(sim.model.trajectory[0], res.joint.m)
    assert any("connection to the PLC lost" in line for line in gw.stderr)


def test_plc_fault_mid_run_fails_the_run_with_the_fault_text(ua, stack):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    res = _plan(session)
    n = len(res.joint.t)
    upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
    col = Collector(session, res.run)
    text = "A2 drive fault: following error 12.5 deg exceeds 10 deg"

    async def fault():
        sim.model.state = PlcState.Fault
        sim.model.fault_text = text
    try:
        bus.publish(session, Execute(run=res.run, robot=NAME, source="test"))
        col.wait(lambda k, m: k == "progress" and m.index > n // 4, what="progress past 1/4")
        ua.run(fault())
        _t, st = col.wait_state("failed", "done", "aborted")
        _t, err = col.wait(lambda k, m: k == "error", what="an Error")
    finally:
        col.close()
    assert st.state == "failed" and text in st.detail
    assert err.code == "plc_fault" and text in err.message


def test_malformed_and_stale_messages_are_answered_and_survived(ua, stack):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    run = keys.new_run_id()
    col = Collector(session, run)
    try:
        for kind in ("joint", "report", "upload", "execute"):
            session.put(keys.run_key(NAME, run, kind), b"\x93not msgpack at all")
        other = keys.new_run_id()         # envelope of another run on this run's key
        session.put(keys.run_key(NAME, run, "abort"),
                    Abort(run=other, robot=NAME, source="test").to_msgpack())
        session.put(keys.run_key(NAME, run, "upload"),            # a type on the wrong key
                    Execute(run=run, robot=NAME, source="test").to_msgpack())
        col.wait(lambda k, m: len(col.of("error")) >= 4, what="4 errors")
        stale = Upload(run=run, robot=NAME, source="replay", stamp_ns=time.time_ns() - 3600 * 10**9)
        session.put(keys.run_key(NAME, run, "upload"), stale.to_msgpack())
        col.wait(lambda k, m: k == "error" and m.code == "stale", what="the stale refusal")
        col.wait(lambda k, m: k == "status" and "a replay?" in m.detail, what="its status")
    finally:
        col.close()
    codes = [e.code for e in col.of("error", Error)]
    assert codes.count("decode") == 4 and codes[-1] == "stale"
    assert "a replay?" in col.of("error", Error)[-1].message
    assert gw.popen.poll() is None and sim.state == PlcState.Idle
    # the joint and report of that run are marked unusable: an upload says so
    with pytest.raises(ExecutionError) as info:
        upload(session, NAME, run, stream=io.StringIO(), tty=False)
    assert info.value.code == "decode" and "not usable" in str(info.value)
    # and a good run still goes through
    res = _plan(session)
    assert upload(session, NAME, res.run, stream=io.StringIO(), tty=False).status.state == "uploaded"


def test_gateway_process_liveliness_and_clean_stop_on_sigint_and_sigterm(spawn, own_router,
                                                                       capsys, tmp_path):
    endpoint, _router = own_router
    gws = {sig: spawn.python("-m", "services.plc_gateway", "--endpoint", endpoint, "--robot",
                             str(path), "--plc", "opc.tcp://127.0.0.1:9", "--insecure",
                             "--attempts", "1", name=f"gw-{sig.name}")
           for sig, path in ((signal.SIGINT, _robot_copy(tmp_path, "gw-a")),
                                                (signal.SIGTERM, _robot_copy(tmp_path, "gw-b")))}
    with bus.open_session(endpoint) as s:
        for gw in gws.values():
            gw.wait_line(r"plc_gateway: ready", timeout=20)
        wait_until(lambda: {(r, "plc_gateway") for r in ("gw-a", "gw-b")}
                   <= set(bus.alive_services(s, None, 0.5)), what="the liveliness tokens")
        for sig, gw in gws.items():
            assert gw.stop(sig) == 0
        wait_until(lambda: not any(svc == "plc_gateway" and r in ("gw-a", "gw-b")
                                   for r, svc in bus.alive_services(s, None, 0.5)),
                   what="the tokens to go")
    for gw in gws.values():
        assert any("stopped (0 jobs" in line for line in gw.stderr)
        assert not any("Traceback" in line for line in gw.stderr)
    # secure by default: without certificates it is a configuration error, not a silent
    # fallback to an unencrypted link
    from services.plc_gateway.__main__ import main as gateway_main
    assert gateway_main(["--endpoint", endpoint]) == 2
    assert "secure mode needs --certs" in capsys.readouterr().err


_ROBOT_TOML = (REPO / "shared" / "robots" / "rl5_1450.toml").read_text()


def _robot_copy(folder, name: str):
    """The default robot config under another name (two gateways, two liveliness tokens)."""
    import re
    text, n = re.subn(r'(?m)^name\s*=\s*"[^"]*"', f'name = "{name}"', _ROBOT_TOML, count=1)
    assert n == 1
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def test_submit_upload_execute_command_shows_bars_and_ends_with_the_deviation(ua, stack, tmp_path,
                                                                              capsys):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    from deltaplan.cli import main as cli
    base = ["submit", str(REPO / "examples" / "pick_and_place.csv"), "--endpoint", endpoint]
    code = cli(["submit", str(REPO / "tests" / "data" / "out_of_reach.csv"), "--endpoint", endpoint,
                "-o", str(tmp_path / "bad"), "--execute"])
    assert code == 3 and "not uploaded: the plan breaks a limit" in capsys.readouterr().err
    assert not (tmp_path / "bad" / "machine.csv").exists()
    code = cli(base + ["-o", str(tmp_path / "ok"), "--v-max", "0.05", "--a-max", "0.2",
                       "--j-max", "0.4", "--execute"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    lines = cap.out.strip().splitlines()
    assert any(x.startswith("uploaded: 10303 samples") for x in lines)
    assert any(x.startswith("executed: 10303 samples") for x in lines)
    assert lines[-2].startswith("deviation (actual vs planned TCP): max 0.5")
    assert lines[-1].startswith("  per axis max [mrad]: A1 ")
    assert "upload   [" in cap.err and "execute  [" in cap.err and "\r" not in cap.err
    assert len(read_table_rows(tmp_path / "ok" / "trace.csv")) == 10303


def read_table_rows(path):
    from shared.csvio import read_table
    return read_table(path).rows


# ---------------------------------------------------------------- the gate (issue 11, item 1)

def _offer(session, joint, report) -> str:
    """A new run with this Joint and Report on the bus, as a forger would put them."""
    run = keys.new_run_id()
    for msg in (joint, report):
        bus.publish(session, msg.with_envelope(run=run, robot=NAME, source="kinematics"), wait_matched=2.0)
    return run


def forged_joint(joint, lie: str):
    """The attack of issue 11: A1 steps 2 mrad every 50 samples (2000 rad/s^2, limit 20).
    ``derivatives``: q steps, dq / ddq / dddq keep their values, m follows q through the machine
    map.  ``machine``: q is honest, the machine coordinates m take the steps."""
    n = len(joint.t)
    steps = np.zeros((n, 5))
    steps[:, 0] = 2e-3 * (np.arange(n) // 50)
    if lie == "derivatives":
        q = joint.q + steps
        return replace(joint, q=q, m=to_machine(q, ROBOT)[0])
    return replace(joint, m=to_machine(joint.q + steps, ROBOT)[0])


@pytest.mark.parametrize("lie, code, words", [
    ("derivatives", "limits", "A1 acceleration 2000"),
    ("machine", "inconsistent", "machine position m1"),
])
def test_a_forged_joint_is_refused_with_a_named_error_and_the_plc_stays_idle(ua, stack, lie, code, words):
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    res = _plan(session)
    assert res.report.ok
    run = _offer(session, forged_joint(res.joint, lie), res.report)
    col = Collector(session, run)
    try:
        with pytest.raises(ExecutionError) as info:
            upload(session, NAME, run, stream=io.StringIO(), tty=False)
        _t, err = col.wait(lambda k, m: k == "error", what="an Error")
        bus.publish(session, Execute(run=run, robot=NAME, source="test"))
        col.wait(lambda k, m: k == "error" and m.code == "not_loaded", what="the Execute refused")
    finally:
        col.close()
    assert info.value.code == code and info.value.exit_code == 3, str(info.value)
    assert f"run {run} not uploaded" in str(info.value) and words in str(info.value), str(info.value)
    assert isinstance(err, Error) and err.code == code and words in err.message
    assert "executing" not in col.states()
    # the PLC never heard of it
    assert sim.state == PlcState.Idle and sim.model.sample_count == 0 and sim.model.trace_count == 0


def test_the_first_sample_must_be_where_the_plc_says_the_robot_is(ua, stack):
    """A PLC that does not move to the start itself (--start-tolerance): a plan 5 motor degrees
    away on A2 is refused naming the axis and the distance; from where the robot is it runs."""
    endpoint, session, sim, proxy, gw = stack
    res = _plan(session)
    m0 = res.joint.m[0]
    away = m0 + np.array([0.0, 5.0, 0.0, 0.0, 0.0])
    ua.run(fresh(sim, servo_tau=TAU, start_tolerance=0.01, home=tuple(away)))
    with pytest.raises(ExecutionError) as info:
        upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
    assert info.value.code == "start", str(info.value)
    assert "the first sample is not where the robot is: A2 is 5 deg away" in str(info.value)
    assert sim.state == PlcState.Idle and sim.model.sample_count == 0
    try:
        ua.run(fresh(sim, servo_tau=TAU, start_tolerance=0.01, home=tuple(m0)))
        up = upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
        assert up.status.state == "uploaded"
        done = execute(session, NAME, res.run, samples=len(res.joint.t), stream=io.StringIO(), tty=False)
        assert done.status.state == "done"
    finally:
        _reset(ua, sim)


def _status_json(spawn, endpoint):
    """``deltaplan status --json``; its --timeout far beyond the wait here: it must end because
    every service answered, not because the time ran out."""
    import json
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", endpoint, "--service",
                     "plc_gateway", "--json", "--timeout", "600")
    assert p.wait(60) == 0, p.stderr
    return json.loads(p.stdout[0])


def test_status_shows_the_plc_link_as_the_gateway_reports_it(ua, stack, spawn):
    """``deltaplan status`` shows the gateway's PLC link (endpoint, connected, secure, the PLC's
    state read now): Idle, then Loaded after an upload; a cut link shows as not connected
    until the next command reconnects."""
    endpoint, session, sim, proxy, gw = stack
    _reset(ua, sim)
    [plc] = _status_json(spawn, endpoint)["plc"]
    assert plc == {"robot": NAME, "service": "plc_gateway", "endpoint": proxy.endpoint,
                   "connected": True, "secure": False, "state": "Idle", "state_age_s": 0}
    res = _plan(session)
    upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
    assert sim.state == PlcState.Loaded
    obj = _status_json(spawn, endpoint)
    assert obj["plc"][0]["state"] == "Loaded" and obj["plc"][0]["connected"] is True
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", endpoint)
    assert p.wait(30) == 0
    assert f"{NAME} PLC {proxy.endpoint}: connected, insecure, state Loaded (read 0 s ago)" in p.stdout
    try:
        async def _cut():
            proxy.cut()
        ua.run(_cut())
        [plc] = _status_json(spawn, endpoint)["plc"]
        assert plc["connected"] is False and plc["state"] == "Loaded"     # the last state read
    finally:
        _reset(ua, sim)
    # the next command reconnects (an abort of the loaded run), and status sees the link again
    bus.publish(session, Abort(run=res.run, robot=NAME, source="test", reason="operator"))
    wait_until(lambda: _status_json(spawn, endpoint)["plc"][0]["connected"], timeout=30,
               what="the PLC link back")


def test_the_plc_link_never_shows_credentials_and_says_unknown_before_connecting():
    from services.plc_gateway.client import ClientConfig
    from services.plc_gateway.service import Gateway
    gw = Gateway(ROBOT, ClientConfig(endpoint="opc.tcp://user:secret@10.0.0.9:4840"))
    assert gw.plc_link() == {"endpoint": "opc.tcp://10.0.0.9:4840", "connected": "no",
                             "secure": "no", "state": "unknown", "state_age_s": ""}
    assert gw.alive_info().link == gw.plc_link()
