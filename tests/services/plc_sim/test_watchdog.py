"""The simulated PLC's watchdog: the pure rule (services/plc_sim/watchdog.py) and the real
OPC UA server with a real client writing Heartbeat (in process, on a loop thread)."""
import asyncio
import time

import numpy as np
import pytest

from shared.plc_interface import PlcState

from services.plc_gateway.client import ClientConfig, PlcClient
from services.plc_sim.watchdog import Watchdog
from tests.services.plc_gateway.helpers import sim_server


def test_the_watchdog_arms_only_on_a_recent_heartbeat_and_counts_new_values_only():
    w = Watchdog(0.06)
    assert not w.arm(10.0)                       # never a heartbeat: a client without one runs
    assert w.expired(20.0) is None
    assert w.beat(7, 10.0, moving=False) and not w.beat(7, 10.05, moving=False)
    assert w.arm(10.05) and w.expired(10.05) is None
    assert w.expired(10.07) == pytest.approx(0.07)   # the repeated 7 did not count
    w.disarm()
    assert w.expired(11.0) is None
    assert not w.arm(10.2)                       # 0.2 s old at Start: not armed
    assert w.beat(8, 10.3, moving=True) and w.armed          # a heartbeat during the motion arms it
    assert Watchdog(None).arm(0.0) is False


async def _run(sim, beats: int, n: int = 3000):
    """Upload a ramp on A1, Start with a heartbeat, beat ``beats`` times 10 ms apart, stop
    beating; returns the wall time of the last heartbeat."""
    async with PlcClient(ClientConfig(sim.endpoint)) as plc:
        p = np.zeros((n, 5))
        p[:, 0] = np.linspace(0.0, 300.0, n)
        v = np.zeros((n, 5))
        v[:, 0] = 300.0 / ((n - 1) * 0.001)
        await plc.upload(p, v, 0.001)
        k = 1
        if beats:
            await plc.heartbeat(k)
        await plc.start()
        last = time.monotonic()
        for _ in range(beats):
            k += 1
            await plc.heartbeat(k)
            last = time.monotonic()
            await asyncio.sleep(0.01)
        return last


def test_heartbeats_keep_a_run_going_and_their_end_stops_it_with_the_reason():
    async def go():
        async with sim_server(servo_tau=0.01) as sim:
            last = await _run(sim, 40)
            assert sim.model.state == PlcState.Running and sim.watchdog.armed
            deadline = time.monotonic() + 5
            while sim.model.state != PlcState.Fault and time.monotonic() < deadline:
                await asyncio.sleep(0.005)
            assert sim.model.state == PlcState.Fault
            assert sim.model.fault_text.startswith("watchdog: no heartbeat for ")
            (w, gap, sample), = sim.watchdog_log
            assert gap > 0.06 and 0 < sample < 3000
            states = [s for _w, s in sim.state_log]
            assert states[-2:] == [PlcState.Stopping, PlcState.Fault]
            async with PlcClient(ClientConfig(sim.endpoint)) as plc:
                st = await plc.status()
                assert st.state == PlcState.Fault and "watchdog" in st.fault_text
            print(f"\nwatchdog: tripped {1000 * (w - last):.0f} ms after the last heartbeat "
                  f"(gap {1000 * gap:.0f} ms), Fault {1000 * (sim.state_log[-1][0] - last):.0f} ms after it")
    asyncio.run(go())


def test_a_client_that_never_sends_a_heartbeat_is_not_stopped():
    async def go():
        async with sim_server(servo_tau=0.0) as sim:
            await _run(sim, 0, n=400)
            deadline = time.monotonic() + 5
            while sim.model.state == PlcState.Running and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
            assert sim.model.state == PlcState.Done and not sim.watchdog_log
    asyncio.run(go())


def test_a_plc_without_the_1_1_variables_has_no_watchdog_and_no_move_to_start():
    """An interface 1.0 PLC (here: Heartbeat and MovesToStart mapped to nodes it lacks): the
    client's heartbeat is a no-op (False) and MovesToStart reads False, so the first-sample rule
    applies; nothing fails."""
    from dataclasses import replace as dc_replace
    from types import MappingProxyType

    from shared.plc_interface import NodeMap

    async def go():
        async with sim_server() as sim:
            base = NodeMap()
            nodes = dict(base.nodes, Heartbeat="s=DeltaRobot.NoHeartbeat", MovesToStart="s=DeltaRobot.NoMove")
            cfg = ClientConfig(sim.endpoint, node_map=dc_replace(base, nodes=MappingProxyType(nodes)))
            async with PlcClient(cfg) as plc:
                assert await plc.heartbeat(1) is False
                assert await plc.heartbeat(2) is False
                assert await plc.moves_to_start() is False
                assert await plc.state() == PlcState.Idle
    asyncio.run(go())
