"""Streaming to the real simulated PLC over OPC UA on loopback (its clock at 4x, ideal axes):
a streamed run executes exactly the batch setpoints while the ring never held the program; a
paused source ends in the feed hold, reported as an underrun; a bad window never reaches the
PLC and stops the robot along the path; a PLC without streaming is told apart."""
import asyncio
import time
from collections import deque
from dataclasses import replace

import numpy as np
import pytest

from shared.errors import WindowError
from shared.plc_interface import STREAM_METHODS, STREAM_VARIABLES, NodeMap, PlcState, StreamState
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.pipeline import plan
from services.plc_gateway.client import ClientConfig, PlcClient, PlcError
from services.plc_gateway.stream import (
    SourceRefused,
    StreamOptions,
    StreamRefused,
    Window,
    slice_joint,
    stream_to_plc,
    windows_of,
)
from services.plc_sim.model import PlcParams
from services.plc_sim.server import PlcSimServer
from tests.services.plc_gateway.helpers import ROBOT, sim_config
from tests.services.plc_sim.setpoint_limits import assert_smooth_hold, assert_within_limits

SCALE = 4.0


@pytest.fixture(scope="module")
def pick():
    pts = read_points("examples/pick_and_place.csv")
    return plan(pts, ROBOT, PlanSettings().with_file_limits(pts.limits)).joint


@pytest.fixture(scope="module")
def fast_sim(ua):
    """A simulated PLC whose clock runs at SCALE times the wall clock (as --time-scale)."""
    t0 = time.monotonic()
    sim = PlcSimServer(sim_config(servo_tau=0.0), clock=lambda: t0 + (time.monotonic() - t0) * SCALE)
    ua.run(sim.start())
    yield sim
    ua.run(sim.stop())


@pytest.fixture
def sim(ua, fast_sim):
    ua.run(fast_sim.power_cycle(PlcParams.from_robot(ROBOT, servo_tau=0.0)))
    return fast_sim


async def _stream(sim, source, **kw):
    async with PlcClient(ClientConfig(sim.endpoint)) as plc:
        report = await stream_to_plc(plc, source, ROBOT, ROBOT.cycle, **kw)
        trace, _ = await plc.read_trace()
        return report, trace


def test_a_streamed_run_executes_the_batch_setpoints(ua, sim, pick):
    n = len(pick.t)
    report, trace = ua.run(_stream(sim, windows_of(pick, 250)))
    final = report.final
    assert final.state == PlcState.Done and final.stream_state == StreamState.Ended
    assert report.samples == n == final.write_index and report.windows == -(-n // 250)
    np.testing.assert_array_equal(trace, pick.m)        # ideal axes: the trace is the setpoints
    low, cap = sim.model.p.low_water, sim.model.p.stream_capacity
    assert cap < n                                       # the program never fitted the ring
    assert report.min_ahead > low                        # the feeder kept it above the mark
    assert max(a for _, a in report.fill) <= cap


def _paused_after(joint, samples):
    """Windows of the first ``samples``, then a source with nothing ready (a paused planner)."""
    yield from windows_of(slice_joint(joint, 0, samples), 250)
    while True:
        yield None


def test_a_paused_source_ends_in_the_feed_hold_reported_as_underrun(ua, sim, pick):
    report, trace = ua.run(_stream(sim, _paused_after(pick, 3000)))
    final = report.final
    low = sim.model.p.low_water
    assert final.state == PlcState.Fault and final.stream_state == StreamState.Underrun
    assert final.fault_text.startswith(f"stream underrun: {low} samples ahead at sample {3000 - 1 - low} ")
    assert "stopped along the path at sample" in final.fault_text
    np.testing.assert_array_equal(trace[:3000 - low], pick.m[:3000 - low])
    assert_within_limits(trace, ROBOT)
    assert_smooth_hold(trace, pick.m[:3000], sim.model.p.stream_stop_time, ROBOT)


def _forged(joint, bad_window):
    for w in windows_of(joint, 250):
        if w.offset == 250 * bad_window:
            m = np.array(w.joint.m)
            m[100, 0] += 2.0                             # 2 deg on A1 the joints do not show
            w = Window(w.offset, replace(w.joint, m=m))
        yield w


def test_a_forged_window_is_refused_and_the_robot_stops_along_the_path(ua, sim, pick):
    with pytest.raises(StreamRefused) as exc:
        ua.run(_stream(sim, _forged(pick, 8)))
    text = str(exc.value)
    assert exc.value.code == "inconsistent"
    assert text.startswith("stream window at samples 2000..2249 refused by the gate at stream sample 2100: ")
    assert "(the gate counts from stream sample 1997)" in text
    assert "stopped along the path at sample" in text
    m = sim.model
    assert m.state == PlcState.Stopped and m.stream_state == StreamState.Stopped
    assert m.ring.write_index == 2000                    # nothing of the window reached the PLC
    executed = m._trace_p[:m.trace_count]
    assert_within_limits(executed, ROBOT)


def test_a_plc_without_streaming_is_told_apart(ua, sim, pick):
    nodes = dict(NodeMap().nodes)
    nodes.update(dict.fromkeys((*STREAM_METHODS, *STREAM_VARIABLES), ""))

    async def go():
        async with PlcClient(ClientConfig(sim.endpoint, node_map=NodeMap(nodes=nodes))) as plc:
            assert not plc.has_streaming()
            await stream_to_plc(plc, windows_of(pick), ROBOT, ROBOT.cycle)
    with pytest.raises(PlcError, match="has no streaming mode"):
        ua.run(go())
    assert sim.model.state == PlcState.Idle


def test_a_window_that_does_not_follow_stops_the_stream(ua, sim, pick):
    def gap():
        for w in windows_of(pick, 250):
            if w.offset != 250 * 20:                         # one window left out
                yield w

    with pytest.raises(StreamRefused) as exc:
        ua.run(_stream(sim, gap()))
    assert exc.value.code == "inconsistent"
    assert str(exc.value).startswith("stream window at 5250 does not follow sample 4999; the robot "
                                     "stopped along the path at sample ")
    assert sim.model.state == PlcState.Stopped and sim.model.ring.write_index == 5000


def _failing_after(joint, samples):
    """Windows of the first ``samples``, then the windowed planner's refusal of the next."""
    yield from windows_of(slice_joint(joint, 0, samples), 250)
    raise WindowError("window 12 (t = 3.000-3.249 s): a limit", window=12, t_start=3.0, t_end=3.249,
                      check="velocity", segment="Line A-B", index=0, value=2.0, limit=1.0)


def test_a_source_refusal_while_moving_stops_the_robot_along_the_path(ua, sim, pick):
    with pytest.raises(SourceRefused) as exc:
        ua.run(_stream(sim, _failing_after(pick, 3000)))
    text = str(exc.value)
    assert exc.value.exit_code == 3 and isinstance(exc.value.cause, WindowError)
    assert text.startswith("window 12 (t = 3.000-3.249 s): a limit; the robot stopped along the path at sample ")
    m = sim.model
    assert m.state == PlcState.Stopped and m.stream_state == StreamState.Stopped
    assert m.ring.write_index == 3000                    # nothing after the refusal was written
    executed = m._trace_p[:m.trace_count]
    assert len(executed) > 1                             # it moved: Stop was the feed hold, not Abort
    assert_within_limits(executed, ROBOT)
    assert_smooth_hold(executed, pick.m[:3000], m.p.stream_stop_time, ROBOT)


def test_with_a_wake_each_window_is_written_as_it_comes_not_at_the_next_status_read(ua, pick):
    """The bus adapter's ``wake``: a feeder that reads the status every 3 s (``period``) is
    still fed by the windows as they arrive after Start, one every 20 ms: the run ends Done
    with the batch setpoints.  Without the wake they would wait for the next status read and
    the ring (the first 750 samples at 4x: 0.19 s) would run dry: an underrun."""
    t0 = time.monotonic()
    sim = PlcSimServer(sim_config(servo_tau=0.0, watchdog_timeout=None, stream_capacity=30_000),
                       clock=lambda: t0 + (time.monotonic() - t0) * SCALE)
    windows = list(windows_of(pick, 250))
    queue: deque = deque(windows[:3])
    wake = asyncio.Event()
    done = {"reads": 0}

    def source():
        while True:
            if queue:
                w = queue.popleft()
                yield w
                if w is windows[-1]:
                    return
            else:
                yield None

    async def produce():
        for w in windows[3:]:
            await asyncio.sleep(0.02)
            queue.append(w)
            wake.set()

    async def go():
        await sim.start()
        try:
            async with PlcClient(ClientConfig(sim.endpoint)) as plc:
                status = plc.stream_status

                async def counted():
                    done["reads"] += 1
                    return await status()
                plc.stream_status = counted  # type: ignore[method-assign]
                producer: list = []

                def moving(_st):
                    if not producer:
                        producer.append(asyncio.create_task(produce()))
                report = await stream_to_plc(plc, source(), ROBOT, ROBOT.cycle, wake=wake, on_status=moving,
                                             options=StreamOptions(period=3.0, lead=0))
                trace, _ = await plc.read_trace()
                return report, trace
        finally:
            await sim.stop()

    report, trace = ua.run(go(), timeout=30)
    assert report.final.state == PlcState.Done, report.final
    assert report.windows == len(windows) and done["reads"] <= 3
    np.testing.assert_array_equal(trace, pick.m)
