"""A gateway SIGKILLed mid-motion: the PLC's watchdog stops the robot by itself.

Real processes: a Zenoh router and the plc_gateway each their own process; the simulated PLC is
the real server code on this test's event loop, in real time (scale 1), so the PLC's own
timestamps (its ``state_log`` and ``watchdog_log``, wall clock) measure the stop against the
moment of the kill.  docs/plc-interface.md states the bound: at rest within WATCHDOG_TIMEOUT +
two ticks + watchdog_stop_time (60 + 10 + 25 = 95 ms) of the gateway's last heartbeat.  The
machine is shared and loaded, so the assertion allows ten times that; the figure is printed."""
from __future__ import annotations

import io
import os
import signal
import time

import numpy as np

from shared import bus
from shared.messages import Execute
from shared.plc_interface import WATCHDOG_TIMEOUT, PlcState

from deltaplan.execution import upload
from services.plc_sim.model import PlcParams
from services.plc_sim.server import PlcSimServer
from tests.conftest import wait_until
from tests.faults.test_plc_faults import NAME, Watch, offer, plan, start_gateway  # noqa: F401 - plan: the fixture
from tests.services.plc_gateway.helpers import LoopThread, sim_config

#: the documented bound [s]: timeout + two 5 ms ticks (to see the gap, to see the end) + the 25 ms ramp
BOUND = WATCHDOG_TIMEOUT + 2 * 0.005 + PlcParams.watchdog_stop_time
SLACK = 10.0


def test_a_sigkilled_gateway_leaves_no_unsupervised_motion(own_router, spawn, plan):  # noqa: F811 - the imported fixture
    endpoint, _ = own_router
    ua = LoopThread()
    sim = PlcSimServer(sim_config(servo_tau=0.01))
    ua.run(sim.start())
    try:
        gw = start_gateway(spawn, endpoint, sim.endpoint)
        n = len(plan.joint.t)
        with bus.open_session(endpoint) as session:
            run = offer(session, plan)
            upload(session, NAME, run, stream=io.StringIO(), tty=False, timeout=20.0)
            watch = Watch(session, run)
            try:
                bus.publish(session, Execute(run=run, robot=NAME, source="test"))
                wait_until(lambda: watch.index > n // 10, 20, what="progress past 1/10 of the run")
            finally:
                watch.close()
            assert sim.model.state == PlcState.Running and sim.watchdog.armed
            killed = time.monotonic()
            os.kill(gw.pid, signal.SIGKILL)
            wait_until(lambda: sim.model.state not in (PlcState.Running, PlcState.Stopping), 10,
                       what="the PLC to stop by itself")
            gw.popen.wait(5)
        model = sim.model
        assert model.state == PlcState.Fault, model.state
        assert model.fault_text.startswith("watchdog: no heartbeat for "), model.fault_text
        (tripped, gap, sample), = sim.watchdog_log           # once, and not before the kill
        assert tripped > killed and gap > WATCHDOG_TIMEOUT and n // 10 < sample < n - 1
        after = [(w, s) for w, s in sim.state_log if w > killed]
        assert [s for _w, s in after] == [PlcState.Stopping, PlcState.Fault], after
        (stopping, _), (at_rest, _) = after
        print(f"\nwatchdog: the PLC began to stop {1000 * (stopping - killed):.0f} ms and was at rest "
              f"{1000 * (at_rest - killed):.0f} ms after the SIGKILL (documented bound "
              f"{1000 * BOUND:.0f} ms; heartbeat gap {1000 * gap:.0f} ms); {model.fault_text}")
        assert at_rest - killed <= SLACK * BOUND
        # a controlled stop: the commanded motion decelerates along the path, no jump
        tp, tv = model.read_trace(0, model.trace_count)
        k0 = sample
        speed = np.abs(tv[k0:]).max(axis=1)
        assert speed[-1] < 0.5 * speed[0]                    # the servo lag still settling
        plan_step = np.abs(np.diff(plan.joint.m, axis=0)).max(axis=0)
        assert (np.abs(np.diff(tp[k0:], axis=0)).max(axis=0) <= plan_step * 1.01 + 1e-9).all()
        assert model.current_index < n - 1                  # stopped, not finished
        # the PLC says why; a restarted gateway takes over: a new upload clears the Fault
        gw2 = start_gateway(spawn, endpoint, sim.endpoint)
        with bus.open_session(endpoint) as session:
            run2 = offer(session, plan)
            up = upload(session, NAME, run2, stream=io.StringIO(), tty=False, timeout=20.0)
        assert up.status.state == "uploaded" and sim.model.state == PlcState.Loaded
        assert gw2.popen.poll() is None
    finally:
        ua.run(sim.stop())
        ua.close()
