"""A PLC that dies or faults in the middle of a run leaves the gateway and the PLC in a safe,
reported state: the run ends with Status failed and an Error saying what happened, the robot is
not moving, the gateway keeps serving, and after the PLC is back a new upload and execute work.

The gateway is a real process on a router of its own; the plans are made in process and offered
on the bus (Joint + Report), as the kinematics stage would.  The dying PLC is a real plc_sim
process (SIGKILL); the faulting one is the simulator's server code on this test's event loop, so
the test can put its model into Fault mid-run."""
import io
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from shared import bus, keys
from shared.config import load_robot
from shared.messages import Status
from shared.plc_interface import MOVING, PlcState
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.execution import ExecutionError, execute, upload
from deltaplan.pipeline import plan_points
from services.plc_sim.server import PlcSimServer
from tests.conftest import REPO, wait_until
from tests.services.plc_gateway.helpers import LoopThread, free_port, sim_config

ROBOT = load_robot()
NAME = ROBOT.name
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)     # 10303 samples, 10.3 s
SCALE = 4.0                                                 # simulated PLC clock / wall clock


@pytest.fixture(scope="module")
def plan():
    return plan_points(read_points(str(REPO / "examples" / "pick_and_place.csv")), ROBOT, THESIS)


def offer(session, plan) -> str:
    """A new run whose Joint and Report are on the bus (what the gateway uploads from)."""
    run = keys.new_run_id()
    for msg in (plan.joint, plan.report):
        bus.publish(session, msg.with_envelope(run=run, robot=NAME, source="test"), wait_matched=2.0)
    return run


class Watch:
    """Status and Progress of one run."""

    def __init__(self, session, run: str) -> None:
        self.run, self.lock = run, threading.Lock()
        self.states: list[Status] = []
        self.index = -1
        self.subs = [bus.subscribe(session, keys.run_key(NAME, run, "status"), self._status),
                     bus.subscribe(session, keys.progress_key(NAME), self._progress)]

    def _status(self, _key, msg) -> None:
        with self.lock:
            self.states.append(msg)

    def _progress(self, _key, msg) -> None:
        if msg.run == self.run:
            with self.lock:
                self.index = max(self.index, int(msg.index))

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


@dataclass
class Interrupted:
    """An execution interrupted by the test: the run, what ``execute`` returned (``box["ok"]``)
    or raised (``box["error"]``), the run's Status / Progress, what the interruption returned,
    and when (``time.monotonic()``) ``execute`` came back."""

    run: str
    box: dict
    watch: Watch
    result: Any
    returned_at: float


def interrupt_execution(session, plan, part: int, act: Callable[[int], Any]) -> Interrupted:
    """Upload ``plan`` as a new run, execute it on a thread, call ``act(index)`` once progress
    is past 1/``part`` of the samples, and wait for ``execute`` to come back."""
    n = len(plan.joint.t)
    run = offer(session, plan)
    upload(session, NAME, run, stream=io.StringIO(), tty=False, timeout=20.0)
    watch = Watch(session, run)
    box: dict = {}

    def go() -> None:
        try:
            box["ok"] = execute(session, NAME, run, samples=n, stream=io.StringIO(), tty=False,
                                timeout=20.0)
        except Exception as exc:  # noqa: BLE001 - what the test looks at
            box["error"] = exc
    t = threading.Thread(target=go, name="execute")
    t.start()
    try:
        wait_until(lambda: watch.index > n // part, 20, what=f"progress past 1/{part} of the run")
        result = act(watch.index)
        t.join(40)
        returned_at = time.monotonic()
    finally:
        watch.close()
    return Interrupted(run, box, watch, result, returned_at)


def start_gateway(spawn, endpoint: str, plc_url: str, *extra: str):
    gw = spawn.python("-m", "services.plc_gateway", "--endpoint", endpoint, "--plc", plc_url,
                      "--insecure", *extra, name="plc_gateway")
    with bus.open_session(endpoint) as s:
        bus.wait_alive(s, NAME, ["plc_gateway"], timeout=20)
    return gw


def start_sim(spawn, url: str, scale: float = SCALE):
    sim = spawn.python("-m", "services.plc_sim", "--endpoint", url, "--insecure", "--time-scale",
                       str(scale), name="plc_sim")
    sim.wait_line(r"^plc_sim ready", timeout=30, stream="stdout")
    return sim


def test_plc_killed_mid_execution_fails_the_run_and_the_gateway_serves_on(own_router, spawn, plan):
    endpoint, _ = own_router
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    sim = start_sim(spawn, url)
    gw = start_gateway(spawn, endpoint, url)
    n = len(plan.joint.t)
    with bus.open_session(endpoint) as session:
        def kill(_index: int) -> float:
            os.kill(sim.pid, signal.SIGKILL)                 # the PLC is gone mid-motion
            return time.monotonic()
        got = interrupt_execution(session, plan, 4, kill)
        run, box, watch = got.run, got.box, got.watch
        reported = got.returned_at - got.result
        err = box.get("error")
        assert isinstance(err, ExecutionError), box
        assert err.state == "failed" and err.code == "transport", (err.code, str(err))
        assert url in str(err) and "did not answer" in str(err) and "gave up" in str(err)
        assert watch.states[-1].state == "failed" and url in watch.states[-1].detail
        assert "done" not in [s.state for s in watch.states]
        assert reported < 15, reported
        # the gateway is still there and answering
        assert gw.popen.poll() is None
        assert "plc_gateway" in {a.service for a in bus.query_alive(session, NAME)}
        # the PLC comes back (power-cycled: nothing loaded); the old run is never started
        start_sim(spawn, url)
        with pytest.raises(ExecutionError) as again:
            execute(session, NAME, run, samples=n, stream=io.StringIO(), tty=False, timeout=20.0)
        # started once: never again (services.plc_gateway.executed)
        assert again.value.code == "already_executed" and "plan it again" in str(again.value)
        # a new upload and execute work
        run2 = offer(session, plan)
        upload(session, NAME, run2, stream=io.StringIO(), tty=False, timeout=20.0)
        done = execute(session, NAME, run2, samples=n, stream=io.StringIO(), tty=False, timeout=20.0)
        assert done.status.state == "done" and done.trace is not None
        assert len(done.trace.t) >= n
    print(f"\nPLC killed mid-run: Status failed {reported:.2f} s later")


def test_plc_fault_mid_execution_stops_the_run_and_a_new_upload_works(own_router, spawn, plan):
    endpoint, _ = own_router
    ua = LoopThread()
    t0 = time.monotonic()
    sim = PlcSimServer(sim_config(), clock=lambda: t0 + (time.monotonic() - t0) * SCALE)
    try:
        ua.run(sim.start())
        gw = start_gateway(spawn, endpoint, sim.endpoint)
        n = len(plan.joint.t)
        text = "A3 drive fault: following error 11.0 deg exceeds 10 deg"
        with bus.open_session(endpoint) as session:
            async def fault() -> int:
                sim.model.advance(sim._clock())
                sim.model.state = PlcState.Fault
                sim.model.fault_text = text
                return int(sim.model.current_index)
            got = interrupt_execution(session, plan, 4, lambda _index: ua.run(fault()))
            box, watch, at = got.box, got.watch, got.result
            err = box.get("error")
            assert isinstance(err, ExecutionError), box
            assert err.state == "failed" and err.code == "plc_fault" and text in str(err)
            assert watch.states[-1].state == "failed" and text in watch.states[-1].detail
            # the PLC stays in Fault, still: the robot does not move on
            time.sleep(0.3)
            assert sim.state == PlcState.Fault and sim.state not in MOVING
            assert sim.model.current_index == at
            assert gw.popen.poll() is None
            run2 = offer(session, plan)
            upload(session, NAME, run2, stream=io.StringIO(), tty=False, timeout=20.0)
            done = execute(session, NAME, run2, samples=n, stream=io.StringIO(), tty=False,
                           timeout=20.0)
            assert done.status.state == "done"
    finally:
        ua.run(sim.stop())
        ua.close()
