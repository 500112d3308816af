"""The gateway in streaming mode end to end: a Zenoh router, the planning stages and the gateway
(``--stream``) as processes; the simulated PLC (ideal axes, 4x faster than real time) on this
test's event loop, and the recorder.  Upload stages the run without touching the PLC; Execute
streams it through a ring smaller than the program, with progress, trace and deviation as in a
batch run, recorded as one; the PLC executes exactly the planned setpoints."""
from __future__ import annotations

import io
import re
import time

import numpy as np
import pytest

from shared import bus
from shared.client import submit_points
from shared.csvio import read_table
from shared.machine import to_machine
from shared.mcap_io import read_recording
from shared.messages import Abort, Execute, Progress, Status, Trace
from shared.plc_interface import PlcState, StreamState

from deltaplan.cli import main
from deltaplan.execution import ExecutionError, execute, upload
from tests.services.plc_gateway.helpers import ROBOT, fresh
from tests.services.plc_gateway.test_service import NAME, POINTS, THESIS, Collector


def test_a_streamed_run_over_the_bus_executes_the_plan(ua, stream_stack, tmp_path):
    session, sim, recordings, endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    res = submit_points(session, POINTS, THESIS, NAME)
    n = len(res.joint.t)
    assert n > sim.model.p.stream_capacity              # it could not be held at once
    col = Collector(session, res.run)
    try:
        up = upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
        assert "staged for streaming in windows of 250" in up.status.detail
        assert sim.state == PlcState.Idle                  # nothing went to the PLC yet
        line = io.StringIO()
        ex = execute(session, NAME, res.run, samples=n, stream=line, tty=False)
        col.wait_state("done")
    finally:
        col.close()
    assert sim.state == PlcState.Done and sim.model.stream_state == StreamState.Ended
    # the CLI's progress line shows the ring's fill (samples and seconds ahead, of its capacity)
    ring_lines = [ln for ln in line.getvalue().splitlines() if "; ring " in ln]
    assert ring_lines, line.getvalue()
    assert re.search(rf"; ring \d+ ahead \(\d+\.\d{{3}} s\) of {sim.model.p.stream_capacity}, low-water "
                     rf"{sim.model.p.low_water}$", ring_lines[0]), ring_lines[0]
    executing = [m.detail for m in col.of("status", Status) if m.state == "executing"]
    assert any("samples ahead" in d for d in executing)
    assert "samples streamed in" in ex.status.detail and "ring at least" in ex.status.detail
    progress = col.of("progress", Progress)
    idx = [p.index for p in progress]
    assert len(idx) >= 20 and idx == sorted(idx) and idx[-1] == n - 1
    # every Progress carries the ring: the PLC's own capacity and low-water mark, the samples
    # ahead within the ring and the program, all of it streamed at the end
    cap, low = sim.model.p.stream_capacity, sim.model.p.low_water
    assert all(p.ring is not None and (p.ring.capacity, p.ring.low_water) == (cap, low) for p in progress)
    assert all(0 <= p.ring.ahead < cap and p.streamed <= n for p in progress)
    assert max(p.ring.ahead for p in progress) > low         # it started above the mark
    assert progress[-1].streamed == n and progress[-1].ring.ahead == 0
    # ideal axes: the trace is what the PLC commanded, the planned setpoints
    m_actual, _ = to_machine(ex.trace.positions, ROBOT)
    assert ex.trace.positions.shape == (n, 5)
    np.testing.assert_allclose(m_actual, res.joint.m, rtol=0, atol=1e-9)
    assert ex.deviation.max < 1e-6
    # the recording holds the streamed run as a batch one: its trace and its progress
    path = recordings / NAME / f"{res.run}.mcap"
    deadline = time.monotonic() + 10.0
    while True:
        rec = read_recording(path) if path.exists() else None
        traces = list(rec.decoded("trace")) if rec is not None else []
        if any(isinstance(t, Trace) for t in traces) or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    [trace] = [t for t in traces if isinstance(t, Trace)]
    np.testing.assert_array_equal(trace.positions, ex.trace.positions)
    recorded = [p for p in rec.decoded("progress") if isinstance(p, Progress)]
    assert len(recorded) >= 20 and all(p.ring is not None for p in recorded)
    # deltaplan trace RUN of the streamed run: from its recording and from the gateway's memory,
    # the trace the execution returned, sample for sample
    for source in (["--recordings", str(recordings)], ["--endpoint", endpoint]):
        out = tmp_path / f"trace-{source[0][2:]}.csv"
        assert main(["trace", res.run, "-o", str(out), *source]) == 0
        table = read_table(out)
        cells = np.array(table.rows, dtype=float)
        assert list(table.header[:6]) == ["t", "q1", "q2", "q3", "q4", "q5"] and cells.shape == (n, 14)
        np.testing.assert_array_equal(cells[:, 0], ex.trace.t)
        np.testing.assert_array_equal(cells[:, 1:6], ex.trace.positions)
        np.testing.assert_array_equal(cells[:, 11:14], ex.trace.tcp)


def test_abort_of_a_staged_run_discards_it_and_the_plc_is_untouched(ua, stream_stack):
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    res = submit_points(session, POINTS, THESIS, NAME)
    col = Collector(session, res.run)
    try:
        upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
        bus.publish(session, Abort(run=res.run, robot=NAME, source="test", reason="operator"))
        _t, st = col.wait_state("aborted")
    finally:
        col.close()
    assert st.detail == "operator: the run staged for streaming discarded (nothing was on the PLC)"
    assert sim.state == PlcState.Idle and sim.model.ring is None and sim.model.trace_count == 0
    with pytest.raises(ExecutionError) as info:             # nothing left to execute
        execute(session, NAME, res.run, samples=len(res.joint.t), stream=io.StringIO(), tty=False)
    assert info.value.code == "already_executed", info.value      # an aborted run never runs


def test_abort_during_a_streamed_run_stops_it_with_the_trace_of_what_ran(ua, stream_stack):
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    res = submit_points(session, POINTS, THESIS, NAME)
    n = len(res.joint.t)
    upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
    col = Collector(session, res.run)
    try:
        bus.publish(session, Execute(run=res.run, robot=NAME, source="test"))
        col.wait(lambda k, m: k == "progress" and m.index > n // 3, what="progress past 1/3")
        bus.publish(session, Abort(run=res.run, robot=NAME, source="test", reason="operator"))
        _t, st = col.wait_state("aborted", "failed", "done")
        col.wait(lambda k, m: k == "trace" and isinstance(m, Trace), what="the trace")
    finally:
        col.close()
    assert st.state == "aborted" and st.detail.startswith("operator: stopped at sample"), st.detail
    assert sim.state == PlcState.Idle and sim.model.stream_state == StreamState.Off
    stopped_at = sim.model.trace_count
    assert n // 3 < stopped_at < n
    trace = col.of("trace", Trace)[-1]
    m_actual, _ = to_machine(trace.positions, ROBOT)
    np.testing.assert_allclose(m_actual, res.joint.m[:stopped_at], rtol=0, atol=1e-9)
