"""The simulated PLC's logic without OPC UA: state machine, refusals, servo model, stop, trace."""
import math

import numpy as np
import pytest

from shared.config import load_robot
from shared.plc_interface import PlcState, crc32_of, machine_limits

from services.plc_gateway.upload import smooth_test_trajectory
from services.plc_sim.model import FirstOrderServo, PlcModel, PlcParams, PlcRefused

ROBOT = load_robot()
DT = ROBOT.cycle


def params(**kw):
    return PlcParams.from_robot(ROBOT, **kw)


def loaded(n=500, **kw):
    m = PlcModel(params(**kw), now=0.0)
    p, v = smooth_test_trajectory(m.p.limits, n, DT)
    m.begin_upload(n, DT, 0.0)
    c = min(200, m.p.max_chunk_samples)
    for o in range(0, n, c):
        m.write_chunk(o, p[o:o + c].ravel(), v[o:o + c].ravel(), 0.0)
    m.commit(crc32_of(p, v), 0.0)
    assert m.state == PlcState.Loaded
    return m, p, v


def run_to_end(m, t0, ticks):
    """Advance in the given (irregular) tick lengths; returns the final time."""
    t = t0
    for d in ticks:
        t += d
        m.advance(t)
    return t


# ------------------------------------------------------------------ servo model

def test_servo_matches_fine_integration_of_the_ode():
    tau = 0.01
    servo = FirstOrderServo(tau, DT)
    rng = np.random.default_rng(1)
    r = np.cumsum(rng.normal(size=(60, 5)), axis=0)
    y0, r_prev = np.zeros(5), np.zeros(5)
    y, v = servo.run(y0, r_prev, r)
    # reference: RK4 with 200 sub-steps per cycle of dy/dt = (r(t) - y)/tau, r linear in a cycle
    sub = 100
    h = DT / sub
    yy = y0.copy()
    prev = r_prev
    ref = []
    for k in range(r.shape[0]):
        a, b = prev, r[k]
        for s in range(sub):
            def f(t, y):
                return (a + (b - a) * t / DT - y) / tau  # noqa: B023 - called within this iteration
            t = s * h
            k1 = f(t, yy)
            k2 = f(t + h / 2, yy + h / 2 * k1)
            k3 = f(t + h / 2, yy + h / 2 * k2)
            k4 = f(t + h, yy + h * k3)
            yy = yy + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ref.append(yy.copy())
        prev = b
    assert np.allclose(y, np.array(ref), atol=1e-9, rtol=0)
    assert np.allclose(v, (r - y) / tau)


def test_servo_block_split_does_not_change_the_result():
    servo = FirstOrderServo(0.004, DT, block=16)
    rng = np.random.default_rng(2)
    r = np.cumsum(rng.normal(size=(1000, 5)), axis=0)
    y_all, v_all = servo.run(np.ones(5), np.zeros(5), r)
    ys, y, prev = [], np.ones(5), np.zeros(5)
    for part in np.array_split(r, [3, 4, 100, 101, 517, 999]):
        out, _ = servo.run(y, prev, part)
        ys.append(out)
        y, prev = out[-1], part[-1]
    assert np.allclose(np.vstack(ys), y_all, atol=1e-10, rtol=1e-12)


def test_ideal_servo_is_the_reference():
    servo = FirstOrderServo(0.0, DT)
    r = np.arange(50.0).reshape(10, 5)
    v_cmd = np.full((10, 5), 3.0)
    y, v = servo.run(np.zeros(5), np.zeros(5), r, v_cmd)
    assert np.array_equal(y, r) and np.array_equal(v, v_cmd)


# ------------------------------------------------------------------ upload state machine

def test_upload_commit_start_run_done_with_irregular_ticks():
    m, p, v = loaded(600)
    m.start(1.0)
    assert m.state == PlcState.Running and m.current_index == 0
    rng = np.random.default_rng(3)
    t = run_to_end(m, 1.0, rng.uniform(0.0005, 0.02, size=40))
    assert m.state == PlcState.Running and m.current_index == math.floor((t - 1.0) / DT + 1e-9)
    run_to_end(m, t, [0.3, 0.1])
    assert m.state == PlcState.Done and m.current_index == 599 and m.trace_count == 600
    tp, tv = m.read_trace(0, 600)
    # independent of the ticks: the servo run over the whole trajectory in one block
    y, vv = m.servo.run(p[0], p[0], p[1:])
    assert np.allclose(tp[1:], y, atol=1e-9) and np.allclose(tv[1:], vv, atol=1e-6)
    assert np.array_equal(tp[0], p[0])


def test_following_error_within_the_servo_bound():
    tau = 0.01
    m, p, v = loaded(1000, servo_tau=tau)
    m.start(0.0)
    m.advance(2.0)
    tp, tv = m.read_trace(0, m.trace_count)
    err = np.abs(tp - p)
    bound = tau * np.abs(np.diff(p, axis=0)).max(axis=0) / DT
    assert (err <= bound * (1 + 1e-9) + 1e-9).all()
    assert (err.max(axis=0) > 0.5 * bound).all()          # the servo really lags


def test_start_refused_unless_committed_and_faults():
    m = PlcModel(params(), now=0.0)
    with pytest.raises(PlcRefused, match="no trajectory loaded"):
        m.start(0.0)
    assert m.state == PlcState.Fault and "no trajectory loaded" in m.fault_text
    m.begin_upload(10, DT, 0.0)                            # clears the Fault
    assert m.state == PlcState.Receiving and m.fault_text == ""
    m.write_chunk(0, np.zeros(25), np.zeros(25), 0.0)
    with pytest.raises(PlcRefused, match=r"not committed \(5 of 10"):
        m.start(0.0)
    assert m.state == PlcState.Fault


def test_incomplete_and_wrong_crc_and_corrupted_chunks_fault_at_commit():
    m = PlcModel(params(), now=0.0)
    p = np.ones((4, 5))
    m.begin_upload(4, DT, 0.0)
    m.write_chunk(0, p[:2].ravel(), p[:2].ravel(), 0.0)
    with pytest.raises(PlcRefused, match=r"incomplete upload, 2 of 4 samples written \(first missing: 2\)"):
        m.commit(crc32_of(p, p), 0.0)
    assert m.state == PlcState.Fault
    m.begin_upload(4, DT, 0.0)
    bad = p.copy()
    bad[3, 2] = 1.0000001                                  # one value corrupted in transit
    m.write_chunk(0, bad.ravel(), p.ravel(), 0.0)
    with pytest.raises(PlcRefused, match="CRC-32 mismatch") as info:
        m.commit(crc32_of(p, p), 0.0)
    assert info.value.fault and info.value.status == "BadDataLost"
    with pytest.raises(PlcRefused):
        m.start(0.0)
    assert m.state == PlcState.Fault and "CRC-32 mismatch" in m.fault_text


@pytest.mark.parametrize("what, axis, match", [
    ("position_high", 1, r"A2 position .* at sample 7 is above the upper limit"),
    ("position_low", 4, r"A5 position .* at sample 7 is below the lower limit"),
    ("velocity", 0, r"A1 velocity .* at sample 7 is beyond the limit"),
    ("step", 3, r"A4 velocity from consecutive setpoints .* at sample 7 is beyond the limit"),
    ("jerk_step", 0, r"A1 acceleration from consecutive setpoints .* at sample 6 is beyond the limit 63025"),
])
def test_values_beyond_machine_limits_fault_at_commit(what, axis, match):
    m = PlcModel(params(), now=0.0)
    lim = machine_limits(ROBOT)
    p, v = smooth_test_trajectory(lim, 20, DT)
    if what == "position_high":
        p[7, axis] = lim.position_max[axis] * 1.001 + 1
    elif what == "position_low":
        p[7, axis] = lim.position_min[axis] * 1.001 - 1
    elif what == "velocity":
        v[7, axis] = -lim.velocity_max[axis] * 1.01
    elif what == "step":
        p[7:, axis] += 2 * lim.velocity_max[axis] * DT      # a jump the velocities do not show
    else:   # a small jump: within the velocity limit, far beyond the acceleration limit
        p[7:, axis] += 0.1 * lim.velocity_max[axis] * DT
    m.begin_upload(20, DT, 0.0)
    m.write_chunk(0, p.ravel(), v.ravel(), 0.0)
    with pytest.raises(PlcRefused, match=match):
        m.commit(crc32_of(p, v), 0.0)
    assert m.state == PlcState.Fault


def test_a_trajectory_exactly_at_the_limits_is_accepted():
    lim = machine_limits(ROBOT)
    p = np.array([lim.position_min, lim.position_max])
    v = np.array([lim.velocity_max, -np.asarray(lim.velocity_max)])
    p[1] = p[0] + np.asarray(lim.velocity_max) * DT        # the largest step allowed
    m = PlcModel(params(), now=0.0)
    m.begin_upload(2, DT, 0.0)
    m.write_chunk(0, p.ravel(), v.ravel(), 0.0)
    m.commit(crc32_of(p, v), 0.0)
    assert m.state == PlcState.Loaded


def test_bad_chunks_fault():
    m = PlcModel(params(max_chunk_samples=10), now=0.0)
    cases = [
        ((0, np.zeros(7), np.zeros(7)), "not the same non-zero multiple of 5"),
        ((0, np.zeros(10), np.zeros(5)), "not the same non-zero multiple of 5"),
        ((0, np.zeros(55), np.zeros(55)), "exceed MaxChunkSamples 10"),
        ((18, np.zeros(15), np.zeros(15)), r"samples 18..20 are outside 0..19"),
        ((0, np.r_[np.zeros(4), np.nan], np.zeros(5)), "A5 position of sample 0 is not finite"),
    ]
    for args, match in cases:
        m.begin_upload(20, DT, 0.0)
        with pytest.raises(PlcRefused, match=match):
            m.write_chunk(*args, 0.0)
        assert m.state == PlcState.Fault


def test_begin_upload_checks_and_invalidates_a_loaded_trajectory():
    m, p, v = loaded(50, capacity=100)
    m.begin_upload(50, DT, 0.0)
    assert m.state == PlcState.Receiving and m.uploaded_count == 0
    with pytest.raises(PlcRefused, match="not committed"):
        m.start(0.0)
    with pytest.raises(PlcRefused, match="exceed the capacity of 100"):
        m.begin_upload(101, DT, 0.0)
    with pytest.raises(PlcRefused, match="does not match the PLC cycle"):
        m.begin_upload(10, 0.002, 0.0)
    with pytest.raises(PlcRefused, match="at least 1"):
        m.begin_upload(0, DT, 0.0)
    assert m.state == PlcState.Fault


def test_begin_upload_and_start_refused_without_fault_while_running():
    m, p, v = loaded(500)
    m.start(0.0)
    for call in (lambda: m.begin_upload(10, DT, 0.1), lambda: m.start(0.1)):
        with pytest.raises(PlcRefused, match="moving") as info:
            call()
        assert not info.value.fault
        assert m.state == PlcState.Running and m.fault_text == ""
    m.advance(1.0)
    assert m.state == PlcState.Done


def test_controlled_stop_decelerates_along_the_path():
    stop_time = 0.1
    m, p, v = loaded(2000, servo_tau=0.0, stop_time=stop_time)
    m.start(0.0)
    m.advance(0.5)
    k_stop = m.current_index
    m.stop(0.5)
    assert m.state == PlcState.Stopping
    m.advance(0.55)
    assert m.state == PlcState.Stopping
    m.advance(0.7)
    assert m.state == PlcState.Stopped
    travelled = m.current_index - k_stop
    assert abs(travelled - stop_time / 2 / DT) <= 1              # integral of the half-cosine ramp
    tp, tv = m.read_trace(0, m.trace_count)
    assert m.trace_count == k_stop + round(stop_time / DT) + 1
    assert np.allclose(tv[-1], 0.0, atol=1e-9)                   # at rest
    speed = np.abs(tv[k_stop:]).max(axis=1)
    assert (np.diff(speed) < 0.05 * speed[0]).all()              # no velocity jump
    # on the path: the stop point lies on the uploaded segment around the stop index
    u = k_stop + travelled
    assert np.allclose(tp[-1], p[u], atol=np.abs(np.diff(p, axis=0)).max() * 1.01)
    m.start(1.0)                                                 # still loaded: restart from 0
    assert m.state == PlcState.Running


def test_watchdog_stop_decelerates_along_the_path_fast_and_ends_in_fault_with_its_reason():
    m, p, v = loaded(2000, servo_tau=0.0, watchdog_stop_time=0.03)
    m.start(0.0)
    m.advance(0.5)
    k_stop = m.current_index
    reason = "watchdog: no heartbeat for 61 ms (timeout 60 ms)"
    assert m.watchdog_stop(0.5, reason)
    assert m.state == PlcState.Stopping and m.last_error == reason and m.fault_text == ""
    assert m.watchdog_trips == [(0.5, k_stop, reason)]
    m.advance(0.5 + 0.029)
    assert m.state == PlcState.Stopping
    m.advance(0.5 + 0.031)
    assert m.state == PlcState.Fault
    assert m.fault_text.startswith(reason + "; stopped along the path at sample ")
    travelled = m.current_index - k_stop
    assert abs(travelled - 0.03 / 2 / DT) <= 1                 # half of the 30 ms at full speed
    tp, tv = m.read_trace(0, m.trace_count)
    assert m.trace_count == k_stop + 30 + 1
    assert np.allclose(tv[-1], 0.0, atol=1e-9)                 # at rest, after 30 ms
    speed = np.abs(tv[k_stop:]).max(axis=1)
    assert (np.diff(speed) <= 1e-9).all()                      # decelerating all the way
    step = np.abs(np.diff(tp[k_stop:], axis=0)).max(axis=0)
    assert (step <= np.abs(np.diff(p, axis=0)).max(axis=0) * 1.001).all()   # no jump: on the path
    with pytest.raises(PlcRefused, match="PLC in Fault .watchdog"):
        m.start(1.0)
    assert not m.watchdog_stop(1.0, reason)                     # only while Running
    m.begin_upload(10, DT, 1.0)                                 # a new upload clears the Fault
    assert m.state == PlcState.Receiving and m.fault_text == ""


def test_stop_near_the_end_finishes_done_and_stop_when_idle_is_a_no_op():
    m, p, v = loaded(300, stop_time=0.5)
    m.stop(0.0)
    assert m.state == PlcState.Loaded
    m.start(0.0)
    m.advance(0.29)
    m.stop(0.29)
    m.advance(2.0)
    assert m.state == PlcState.Done and m.current_index == 299


def test_abort_is_immediate_discards_the_trajectory_and_clears_a_fault():
    m, p, v = loaded(2000)
    m.start(0.0)
    m.advance(0.4)
    k = m.current_index
    m.abort(0.4)
    assert m.state == PlcState.Idle and m.current_index == k
    m.advance(5.0)
    assert np.allclose(m.actual_positions, p[k], atol=1e-6)     # held where it was commanded
    assert m.trace_count == k + 1                               # trace of the aborted run kept
    with pytest.raises(PlcRefused, match="no trajectory loaded"):
        m.start(5.0)
    m.abort(5.0)
    assert m.state == PlcState.Idle and m.fault_text == ""


def test_a_stalled_upload_times_out_into_fault():
    m = PlcModel(params(upload_timeout=2.0), now=0.0)
    m.begin_upload(10, DT, 0.0)
    m.write_chunk(0, np.zeros(25), np.zeros(25), 1.5)
    m.advance(3.0)
    assert m.state == PlcState.Receiving
    m.advance(3.6)
    assert m.state == PlcState.Fault and "upload timed out" in m.fault_text


def test_start_tolerance_refuses_a_far_start():
    m, p, v = loaded(100, start_tolerance=1.0)
    with pytest.raises(PlcRefused, match="away from the first sample"):
        m.start(0.0)
    assert m.state == PlcState.Fault


def test_read_trace_bounds():
    m, p, v = loaded(100, max_chunk_samples=50)
    m.start(0.0)
    m.advance(1.0)
    a, b = m.read_trace(90, 50)
    assert a.shape == (10, 5) and b.shape == (10, 5)
    with pytest.raises(PlcRefused, match="exceed MaxChunkSamples"):
        m.read_trace(0, 51)
    with pytest.raises(PlcRefused, match="beyond the 100 recorded"):
        m.read_trace(101, 1)
    assert m.state == PlcState.Done
