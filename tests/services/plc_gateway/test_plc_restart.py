"""The PLC's link breaks during an execution: the gateway reports what is true.

* The simulated PLC (a real ``plc_sim`` process) is killed mid-run and started again at once on
  the same endpoint, within the client's reconnect window.  The gateway reconnects to a new
  server (new ServerStatus.StartTime, Idle, sample 0, nothing loaded): the run is ``failed`` with
  ``plc_restarted`` -- never ``aborted`` (nobody aborted it) and never ``done`` -- the gateway
  forgets the loaded run, the PLC does not move, and a new upload and execute work.
  (Before the fix the gateway said "aborted: the PLC stopped ... not on a deltaplan command".)
* The link (a TCP relay to the in-process simulator) is cut mid-run and comes back at once: the
  gateway's heartbeats stop meanwhile, the PLC's watchdog stops the motion along the path, and
  the run fails with the watchdog's text.  Without a watchdog the same server is still running
  and the run goes on to ``done``.
* The link is cut and, while nobody watches, the PLC stops: ``failed`` with
  ``plc_connection_lost``, with the trace of what ran (the same server still has it).
"""
from __future__ import annotations

import asyncio
import io
import os
import signal
import time

import pytest

from shared import bus
from shared.config import load_robot
from shared.plc_interface import MOVING, WATCHDOG_TIMEOUT, PlcState

from deltaplan.execution import ExecutionError, execute, upload
from services.plc_gateway.client import ClientConfig, PlcClient
from services.plc_sim.server import PlcSimServer
from tests.faults import test_plc_faults as faults
from tests.faults.test_plc_faults import interrupt_execution, offer, plan  # noqa: F401 - plan: the fixture
from tests.services.plc_gateway.helpers import CuttingProxy, LoopThread, free_port, sim_config

ROBOT = load_robot()
NAME = ROBOT.name
SCALE = 2.0                                                 # 5.2 s of wall time a run


def start_sim(spawn, url: str):
    return faults.start_sim(spawn, url, SCALE)


def start_gateway(spawn, endpoint: str, plc_url: str):
    # 8 attempts: the client keeps reconnecting for about 16 s, far longer than a restart
    return faults.start_gateway(spawn, endpoint, plc_url, "--attempts", "8")


def plc_state(url: str) -> tuple[PlcState, int]:
    async def read():
        async with PlcClient(ClientConfig(endpoint=url)) as plc:
            st = await plc.status()
            return st.state, st.current_index
    return asyncio.run(read())


def test_quick_plc_restart_mid_run_is_failed_plc_restarted_not_aborted(own_router, spawn, plan):  # noqa: F811 - the imported fixture
    endpoint, _ = own_router
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    sim = start_sim(spawn, url)
    gw = start_gateway(spawn, endpoint, url)
    n = len(plan.joint.t)
    with bus.open_session(endpoint) as session:
        def restart(index: int) -> tuple[int, float, float]:
            os.kill(sim.pid, signal.SIGKILL)                 # the PLC restarts ...
            sim.popen.wait(5)
            killed = time.monotonic()
            start_sim(spawn, url)                            # ... quickly, same endpoint
            return index, killed, time.monotonic() - killed
        got = interrupt_execution(session, plan, 5, restart)
        run, box, watch = got.run, got.box, got.watch
        at, killed, back = got.result
        reported = got.returned_at - killed
        err = box.get("error")
        assert isinstance(err, ExecutionError), box
        states = [s.state for s in watch.states]
        assert err.state == "failed" and err.code == "plc_restarted", (err.code, str(err), states)
        assert "aborted" not in states and "done" not in states, states
        last = watch.states[-1]
        assert last.state == "failed" and "restarted" in last.detail and run in last.detail
        assert "outcome is unknown" in last.detail and "aborted" not in last.detail
        assert url in last.detail
        # safe: the restarted PLC is not moving, and the gateway does not hold the run any more
        state, index = plc_state(url)
        assert state not in MOVING and state == PlcState.Idle and index == 0
        with pytest.raises(ExecutionError) as again:
            execute(session, NAME, run, samples=n, stream=io.StringIO(), tty=False, timeout=20.0)
        # started once: never again, whatever the PLC holds (services.plc_gateway.executed)
        assert again.value.code == "already_executed" and "plan it again" in str(again.value)
        assert gw.popen.poll() is None
        run2 = offer(session, plan)
        upload(session, NAME, run2, stream=io.StringIO(), tty=False, timeout=20.0)
        done = execute(session, NAME, run2, samples=n, stream=io.StringIO(), tty=False, timeout=30.0)
        assert done.status.state == "done" and done.deviation is not None
    print(f"\nPLC restarted at sample {at}: back after {back:.2f} s, Status failed "
          f"(plc_restarted) {reported:.2f} s after the kill")


@pytest.fixture
def proxied(own_router, spawn, request):
    """The simulator's server code on this test's loop behind a cutting relay, and a gateway
    process talking to it through the relay.  Indirect parameter: the watchdog timeout [s]
    (default the PLC's; None: no watchdog)."""
    endpoint, _ = own_router
    ua = LoopThread()
    t0 = time.monotonic()
    watchdog = getattr(request, "param", WATCHDOG_TIMEOUT)
    sim = PlcSimServer(sim_config(watchdog_timeout=watchdog),
                       clock=lambda: t0 + (time.monotonic() - t0) * SCALE)
    ua.run(sim.start())
    port = int(sim.endpoint.rsplit(":", 1)[1])
    proxy = CuttingProxy(port)
    ua.run(proxy.__aenter__())
    try:
        start_gateway(spawn, endpoint, proxy.endpoint)
        yield endpoint, ua, sim, proxy
    finally:
        ua.run(proxy.__aexit__())
        ua.run(sim.stop())
        ua.close()


def _cut(ua, proxy):
    def cut(_index: int) -> int:
        links = proxy.connections

        async def go():
            proxy.cut()
        ua.run(go())
        return links
    return cut


def test_link_cut_mid_run_trips_the_plc_watchdog_and_the_run_fails_with_its_text(proxied, plan):  # noqa: F811 - the imported fixture
    """The reconnect takes 0.2 s at least; the watchdog (60 ms) does not wait for it."""
    endpoint, ua, sim, proxy = proxied
    with bus.open_session(endpoint) as session:
        got = interrupt_execution(session, plan, 5, _cut(ua, proxy))
        err = got.box.get("error")
        assert isinstance(err, ExecutionError), got.box
        assert err.state == "failed" and err.code == "plc_fault", (err.code, str(err))
        assert "watchdog: no heartbeat for" in str(err), str(err)
        assert sim.model.state == PlcState.Fault and sim.model.fault_text.startswith("watchdog")
        assert len(sim.watchdog_log) == 1


@pytest.mark.parametrize("proxied", [None], indirect=True)
def test_link_cut_and_back_while_the_plc_runs_on_without_a_watchdog_ends_done(proxied, plan):  # noqa: F811 - the imported fixture
    endpoint, ua, sim, proxy = proxied
    with bus.open_session(endpoint) as session:
        got = interrupt_execution(session, plan, 5, _cut(ua, proxy))
        box, watch, links = got.box, got.watch, got.result
        assert proxy.connections > links          # the gateway did reconnect
        ok = box.get("ok")
        assert ok is not None and ok.status.state == "done", box
        details = [s.detail for s in watch.states]
        assert any("lost and recovered" in d and "kept running" in d for d in details), details


def test_link_cut_and_the_plc_stops_unobserved_is_failed_connection_lost(proxied, plan):  # noqa: F811 - the imported fixture
    endpoint, ua, sim, proxy = proxied
    with bus.open_session(endpoint) as session:
        async def cut_and_stop() -> None:   # one step of the loop: nothing sees in between
            proxy.cut()
            sim.model.advance(sim._clock())
            sim.model.abort(sim._clock())
        got = interrupt_execution(session, plan, 5, lambda _index: ua.run(cut_and_stop()))
        box, watch = got.box, got.watch
        err = box.get("error")
        assert isinstance(err, ExecutionError), box
        states = [s.state for s in watch.states]
        assert err.code == "plc_connection_lost" and err.state == "failed", (err.code, str(err))
        assert "aborted" not in states and "done" not in states, states
        assert "outcome is unknown" in str(err)
        assert "TCP deviation" in str(err)      # the same PLC kept the trace of what ran
        assert sim.state not in MOVING
