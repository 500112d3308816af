"""The streaming mode of the simulated PLC without OPC UA: ring, indices, low-water mark, the
feed hold on underrun and on a refused write (an independent finite-difference check of the
executed setpoints against the robot's joint limits), protocol refusals."""
import numpy as np
import pytest

from shared.config import load_robot
from shared.plc_interface import PlcState, StreamState, crc32_of
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.pipeline import plan
from services.plc_sim.feed_hold import hold_cycles, hold_samples, hold_setpoints
from services.plc_sim.model import PlcModel, PlcParams, PlcRefused
from tests.services.plc_sim.setpoint_limits import assert_smooth_hold, assert_within_limits

ROBOT = load_robot()
DT = ROBOT.cycle
WINDOW = 250


@pytest.fixture(scope="module")
def pick():
    """The 10 s pick-and-place of examples/, planned: machine positions, velocities (N, 5)."""
    pts = read_points("examples/pick_and_place.csv")
    joint = plan(pts, ROBOT, PlanSettings().with_file_limits(pts.limits)).joint
    return np.array(joint.m), np.array(joint.dm)


def model(**kw):
    return PlcModel(PlcParams.from_robot(ROBOT, servo_tau=0.0, **kw), now=0.0)


def write(m, p, v, start, stop, now):
    m.stream_write(start, p[start:stop].ravel(), v[start:stop].ravel(),
                   crc32_of(p[start:stop], v[start:stop]), now)


def stream(m, p, v, *, until=None, tick=0.005, end=True):
    """Feed ``p``, ``v`` in windows, keeping the ring full, advancing in ``tick`` steps; stop
    feeding at sample ``until``.  Returns the final time."""
    n = len(p) if until is None else until
    m.begin_stream(DT, 0.0)
    w = 0
    while w < n and m.ring.free(0) >= min(WINDOW, n - w):
        write(m, p, v, w, min(w + WINDOW, n), 0.0)
        w = min(w + WINDOW, n)
    if end and w == len(p):
        m.end_stream(w, 0.0)
    m.start(0.0)
    t = 0.0
    while m.state in (PlcState.Running, PlcState.Stopping):
        t += tick
        m.advance(t)
        while w < n and m.state == PlcState.Running and m.ring.free(m.current_index) >= min(WINDOW, n - w):
            write(m, p, v, w, min(w + WINDOW, n), t)
            w = min(w + WINDOW, n)
        if end and w == len(p) and m.ring.end_index is None and m.state == PlcState.Running:
            m.end_stream(w, t)
    return t


def check_within_limits(setpoints):
    return assert_within_limits(setpoints, ROBOT)


def test_a_streamed_run_executes_the_batch_setpoints(pick):
    p, v = pick
    m = model()
    stream(m, p, v)
    assert m.state == PlcState.Done and m.stream_state == StreamState.Ended
    tp = m._trace_p[:m.trace_count]
    assert m.trace_count == len(p)
    np.testing.assert_array_equal(tp, p)          # ideal axes: the trace is the setpoints
    assert m.ring.capacity < len(p)               # the program never fitted the ring


def test_the_stream_and_batch_servo_traces_agree(pick):
    p, v = pick
    p, v = p[:3000], v[:3000]
    m = PlcModel(PlcParams.from_robot(ROBOT), now=0.0)
    stream(m, p, v)
    b = PlcModel(PlcParams.from_robot(ROBOT), now=0.0)
    b.begin_upload(len(p), DT, 0.0)
    for o in range(0, len(p), 2000):
        b.write_chunk(o, p[o:o + 2000].ravel(), v[o:o + 2000].ravel(), 0.0)
    b.commit(crc32_of(p, v), 0.0)
    b.start(0.0)
    b.advance(10.0)
    assert b.state == PlcState.Done and m.state == PlcState.Done
    np.testing.assert_allclose(m._trace_p[:m.trace_count], b._trace_p[:b.trace_count], rtol=0, atol=1e-9)


@pytest.mark.parametrize("until", [1500, 4321, 8000])
def test_underrun_stops_along_the_path_within_the_limits(pick, until):
    p, v = pick
    m = model()
    low = m.p.low_water
    assert low == hold_samples(m.p.stream_stop_time, DT) == 251
    stream(m, p, v, until=until)
    assert m.state == PlcState.Fault and m.stream_state == StreamState.Underrun
    trip = until - 1 - low
    assert m.fault_text.startswith(f"stream underrun: {low} samples ahead at sample {trip} ")
    assert "stopped along the path at sample" in m.fault_text
    executed = m._trace_p[:m.trace_count]
    np.testing.assert_array_equal(executed[:trip + 1], p[:trip + 1])   # the path itself up to the trip
    assert m.current_index < until - 1                                   # never beyond what came
    check_within_limits(executed)
    assert_smooth_hold(executed, p, m.p.stream_stop_time, ROBOT)
    # at rest at the end, on the path: the last setpoint between two buffered samples
    assert np.abs(m.actual_velocities).max() == 0.0
    tail = np.diff(executed[-4:], axis=0)
    assert np.abs(tail).max() < 1e-5                                     # deg per cycle


def test_a_bad_window_while_running_holds_then_faults(pick):
    p, v = pick
    m = model()
    m.begin_stream(DT, 0.0)
    write(m, p, v, 0, 2000, 0.0)
    m.start(0.0)
    m.advance(0.8)
    bad = p[2000:2250].copy()
    bad[10, 2] += 5.0                                         # a 5 deg step on A3
    with pytest.raises(PlcRefused) as exc:
        m.stream_write(2000, bad.ravel(), v[2000:2250].ravel(), crc32_of(bad, v[2000:2250]), 0.8)
    assert exc.value.status == "BadOutOfRange"
    assert "A3" in exc.value.message and "at sample 2009 " in exc.value.message  # the centre of the 2nd difference
    assert m.state == PlcState.Stopping and m.stream_state == StreamState.Holding
    assert m.ring.write_index == 2000                          # nothing of it stored
    m.advance(2.0)
    assert m.state == PlcState.Fault and m.stream_state == StreamState.Refused
    assert m.fault_text.startswith("StreamWrite: A3") and "stopped along the path" in m.fault_text
    check_within_limits(m._trace_p[:m.trace_count])


def test_protocol_refusals_do_not_fault(pick):
    p, v = pick
    m = model()
    with pytest.raises(PlcRefused, match="no stream takes samples"):
        write(m, p, v, 0, 10, 0.0)
    m.begin_stream(DT, 0.0)
    write(m, p, v, 0, 100, 0.0)
    with pytest.raises(PlcRefused, match="needs more than 252"):
        m.start(0.0)
    with pytest.raises(PlcRefused, match="Index 50 is not the write index 100") as exc:
        write(m, p, v, 50, 150, 0.0)
    assert exc.value.status == "BadOutOfRange"
    for o in range(100, 4000, 1000):
        write(m, p, v, o, min(o + 1000, 4000), 0.0)
    with pytest.raises(PlcRefused, match="the ring is full: 1 samples at 4000, 0 free"):
        write(m, p, v, 4000, 4001, 0.0)
    with pytest.raises(PlcRefused, match="FinalCount 3999 is not the 4000 samples"):
        m.end_stream(3999, 0.0)
    assert m.state == PlcState.Receiving and m.stream_state == StreamState.Filling
    m.start(0.0)
    m.advance(0.5)
    write(m, p, v, 4000, 4400, 0.5)                           # room again once played
    m.end_stream(4400, 0.5)
    with pytest.raises(PlcRefused, match="ended at 4400"):
        write(m, p, v, 4400, 4410, 0.5)
    m.advance(5.0)
    assert m.state == PlcState.Done and m.current_index == 4399


def test_a_wrong_crc_faults_before_start(pick):
    p, v = pick
    m = model()
    m.begin_stream(DT, 0.0)
    with pytest.raises(PlcRefused, match="CRC-32 mismatch at index 0") as exc:
        m.stream_write(0, p[:10].ravel(), v[:10].ravel(), 1234, 0.0)
    assert exc.value.status == "BadDataLost"
    assert m.state == PlcState.Fault and m.stream_state == StreamState.Refused
    m.abort(0.1)
    assert m.state == PlcState.Idle and m.stream_state == StreamState.Off


def test_stop_on_a_stream_is_the_feed_hold(pick):
    p, v = pick
    m = model()
    m.begin_stream(DT, 0.0)
    write(m, p, v, 0, 3000, 0.0)
    m.start(0.0)
    m.advance(1.0)
    m.stop(1.0)
    m.advance(3.0)
    assert m.state == PlcState.Stopped and m.stream_state == StreamState.Stopped
    check_within_limits(m._trace_p[:m.trace_count])
    assert_smooth_hold(m._trace_p[:m.trace_count], p, m.p.stream_stop_time, ROBOT)
    with pytest.raises(PlcRefused):
        m.start(3.0)                                          # a ring does not start again


def test_the_feed_hold_keeps_the_limits_from_every_trip_point(pick):
    """The hold of services/plc_sim/feed_hold.py from every 97th sample of the program: the
    path up to the trip and the hold, checked as executed setpoints."""
    p, v = pick
    T = PlcParams.from_robot(ROBOT).stream_stop_time

    def samples(idx):
        return p[idx], v[idx]

    steps = np.arange(1, hold_cycles(T, DT) + 3)
    for k0 in range(3, len(p) - hold_samples(T, DT), 97):
        hold, _, u = hold_setpoints(samples, k0, steps, T, DT)
        assert u[-1] == pytest.approx(k0 + T / (2 * DT)) and u[-1] <= k0 + hold_samples(T, DT) - 1
        executed = np.vstack([p[k0 - 3:k0 + 1], hold])
        assert_within_limits(executed, ROBOT)
        assert_smooth_hold(executed, p, T, ROBOT)
