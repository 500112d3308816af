"""Streaming through the real stack (docs/streaming.md): a Zenoh router, the stage services, the
recorder and the gateway as processes, the simulated PLC (ideal axes, 4x real time) on the test's
loop (the ``stream_stack`` fixture).  The windows that cross the bus are the batch plan bit for
bit and the PLC executes exactly them; a paused timescaler ends in the PLC's controlled stop,
reported by name; windows that do not follow (replayed, out of order) or are forged are refused
by the gateway, before the start (nothing moves) or during the motion (a stop along the path);
the executed setpoints keep every axis limit, checked here by finite differences."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from shared import bus, keys
from shared.client import RemoteError
from shared.csvio import read_table
from shared.errors import InputError
from shared.machine import from_machine
from shared.messages import Execute
from shared.plc_interface import PlcState
from shared.points import parse_points
from shared.segmenting import build_segments
from shared.stream_client import CommandRefused, StreamClient, StreamHandle
from shared.stream_messages import CommandKind, JointWindow
from shared.trajectory_check import check

from deltaplan.cli import main
from deltaplan.pipeline import plan_points
from services.plc_gateway.deviation import tcp_of
from services.timescaler.windows import WindowPlanner
from tests.conftest import REPO, child_env, wait_until
from tests.services.plc_gateway.conftest import STREAM_PROCS
from tests.services.plc_gateway.helpers import ROBOT, fresh
from tests.services.plc_gateway.test_service import NAME, POINTS, THESIS

ARRAYS = ("t", "q", "dq", "ddq", "dddq", "m", "dm", "e")
BATCH = plan_points(POINTS, ROBOT, THESIS)      # 10303 samples at 1 ms
CYCLE = BATCH.task.cycle


def logs(*names: str) -> str:
    """The stack's processes' log lines (for a failure's message)."""
    return "\n".join(f"{n}: {line}" for n in names for line in STREAM_PROCS[n].stderr[-40:])


def executed(sim) -> np.ndarray:
    """The setpoints the simulated PLC executed (ideal axes: its trace), as joint positions
    (N, 5) [rad]."""
    n, step = sim.model.trace_count, sim.model.p.max_chunk_samples
    m = np.concatenate([sim.model.read_trace(k, step)[0] for k in range(0, n, step)] or [np.empty((0, 5))])
    q, _ = from_machine(m, ROBOT)
    return q


def axis_excess(q: np.ndarray, cycle: float) -> dict[str, float]:
    """The largest finite-difference velocity, acceleration and jerk of each axis (A5: the shaft
    v5 = coupling * q4 + gear * q5) over its limit; above 1 breaks it.  Written here, from the
    samples alone: the n-th difference over n cycles is at most the n-th derivative's largest
    magnitude, so a trajectory within a limit has differences within it (plus rounding)."""
    x = np.array(q, dtype=float)
    x[:, 4] = ROBOT.drives.coupling_a4 * q[:, 3] + ROBOT.drives.gear_a5 * q[:, 4]
    out = {}
    for order in (1, 2, 3):
        d = np.abs(np.diff(x, n=order, axis=0)) / cycle ** order
        for i, axis in enumerate(ROBOT.axes):
            limit = (axis.velocity, axis.acceleration, axis.jerk)[order - 1]
            rounding = 2 ** order * 8 * np.finfo(float).eps * np.abs(x[:, i]).max() / cycle ** order
            out[f"A{i + 1} {'vaj'[order - 1]}"] = float(d[:, i].max(initial=0.0) / (limit + rounding))
    return out


def test_windows_through_the_stack_are_the_batch_plan_and_the_plc_runs_them(ua, stream_stack, tmp_path):
    session, sim, recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    batch = BATCH
    got: list[JointWindow] = []
    with StreamClient(session, NAME) as client:
        h = client.start(POINTS, THESIS, on_window=got.append)
        out = h.wait(timeout=30)
    assert out.ok, out.status.detail + "\n" + logs("timescaler", "kinematics", "plc_gateway")
    assert "first motion after" in out.status.detail and "samples in" in out.status.detail
    n = len(batch.joint.t)
    assert n > sim.model.p.stream_capacity               # could not be held at once
    assert [w.index for w in got] == list(range(len(got))) and got[-1].last
    assert [w.offset for w in got] == [250 * k for k in range(len(got))]
    for name in ARRAYS:
        joined = np.concatenate([getattr(w.joint, name) for w in got])
        assert np.array_equal(joined, getattr(batch.joint, name)), name
    assert sim.state == PlcState.Done and sim.model.trace_count == n
    np.testing.assert_allclose(executed(sim), batch.joint.q, rtol=0, atol=1e-12)
    assert out.first_motion_s < out.first_window_s + 2.0
    # its trace, read in parts as it ran (several at 4x: a part every 0.5 s), is the run's
    # trace in its recording: `deltaplan trace RUN` writes the PLC's executed setpoints
    detail = out.status.detail
    assert f"trace: {n} records in " in detail and "read as the run went" in detail, detail
    assert int(detail.split(f"trace: {n} records in ")[1].split()[0]) > 1, detail
    csv = tmp_path / "trace.csv"

    def traced() -> bool:
        try:
            return main(["trace", h.run, "-o", str(csv), "--recordings", str(recordings)]) == 0 and \
                len(read_table(csv).rows) == n
        except InputError:
            return False
    wait_until(traced, 10, what="the whole trace in the recording")
    cells = np.array(read_table(csv).rows, dtype=float)
    np.testing.assert_array_equal(cells[:, 0], np.arange(n) * CYCLE)
    np.testing.assert_array_equal(cells[:, 1:6], executed(sim))


def test_a_paused_timescaler_ends_in_the_plcs_controlled_stop_reported_by_name(ua, stream_stack):
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    [alive] = [a for a in bus.query_alive(session, NAME) if a.service == "timescaler"]
    with StreamClient(session, NAME) as client:
        h = client.start(POINTS, THESIS)
        wait_until(lambda: h.progress is not None and h.progress.index > 1000, 15, what="motion")
        os.kill(alive.pid, signal.SIGSTOP)
        try:
            out = h.wait(timeout=20)
        finally:
            os.kill(alive.pid, signal.SIGCONT)
    assert out.status.state == "failed", out.status.detail
    assert "stream underrun" in out.status.detail, out.status.detail
    q = executed(sim)
    assert 1000 < len(q) < len(BATCH.joint.t)
    excess = axis_excess(q, CYCLE)
    assert max(excess.values()) <= 1.0, excess
    # the robot came to rest along the path: the last setpoints stand still
    assert np.abs(np.diff(q[-3:], axis=0)).max() < 1e-9


def _windows(text: str) -> list[JointWindow]:
    """The joint windows of a small program, made in process as the stages make them."""
    points = parse_points(text)
    plan = build_segments(points, THESIS, ROBOT)
    return [JointWindow(index=w.index, offset=w.offset, stop=w.stop, last=w.last, joint=w.joint, report=w.report)
            for w in WindowPlanner(plan, ROBOT, check, 0.25)]


LINE = "name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.08,0,-1.4,0,0,0\n"


def _forge(session, run: str, windows: list[JointWindow]) -> None:
    for w in windows:
        bus.publish(session, w.with_envelope(run=run, robot=NAME, source="kinematics"), wait_matched=1.0)


@pytest.mark.parametrize("attack", ["out of order", "replayed", "forged jump"])
def test_windows_that_do_not_follow_or_are_forged_never_start_the_robot(ua, stream_stack, attack):
    """Windows put on the bus by someone else than the kinematics stage for a run nobody
    requested (no ACL on this plain bus: the gateway's own rules are what is left): each is
    refused by the gateway before the PLC starts; nothing moves."""
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    windows = _windows(LINE)
    assert len(windows) >= 4
    if attack == "out of order":
        windows = [windows[0], windows[2], windows[1], *windows[3:]]
    elif attack == "replayed":
        windows = [windows[0], windows[0], *windows[1:]]
    else:
        w = windows[1]
        m = np.array(w.joint.m)
        m[100:, 0] += 0.01                              # a 10 mm step of axis 1
        windows[1] = replace(w, joint=replace(w.joint, m=m))
    run = keys.new_run_id()
    with StreamClient(session, NAME) as client:
        h = StreamHandle(client, run, None, None)
        _forge(session, run, windows)
        bus.publish(session, Execute(run=run, robot=NAME, source="operator"), wait_matched=1.0)
        out = h.wait(timeout=15)
        h.detach()
    assert out.status.state == "failed"
    want = {"out of order": "does not follow", "replayed": "does not follow",
            "forged jump": "refused by the gate"}[attack]
    assert want in out.status.detail and "nothing was started" in out.status.detail, out.status.detail
    assert sim.model.trace_count <= 1 and sim.state != PlcState.Running


def test_a_replayed_window_during_the_motion_stops_the_robot_along_the_path(ua, stream_stack):
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    got: list[JointWindow] = []
    with StreamClient(session, NAME) as client:
        h = client.start(POINTS, THESIS, on_window=got.append)
        wait_until(lambda: h.progress is not None and h.progress.index > 1500, 15, what="motion")
        _forge(session, h.run, [got[0]])
        out = h.wait(timeout=20)
    assert out.status.state == "failed", out.status.detail
    assert "does not follow" in out.status.detail and "stopped along the path" in out.status.detail
    q = executed(sim)
    assert 1500 < len(q) < len(BATCH.joint.t)
    assert max(axis_excess(q, CYCLE).values()) <= 1.0


MORE = "name,x,y,z,rho,q4,q5\nE,-0.15,0.1,-1.46,0,-49.8,0\n"
FAR = "name,x,y,z,rho,q4,q5\nFAR,3,0,-1.46,0,-49.8,0\n"


def tcp_excess(q: np.ndarray, cycle: float) -> dict[str, float]:
    """The TCP's finite-difference speed, acceleration and jerk (of the forward kinematics of
    the executed joints) over the thesis limits; above 1 breaks one."""
    p = tcp_of(q, ROBOT)
    out = {}
    for order, limit in ((1, THESIS.v_max), (2, THESIS.a_max), (3, THESIS.j_max)):
        d = np.linalg.norm(np.diff(p, n=order, axis=0), axis=1) / cycle ** order
        rounding = 2 ** order * 8 * np.finfo(float).eps * 1.5 / cycle ** order
        out[f"tcp {'vaj'[order - 1]}"] = float(d.max(initial=0.0) / (limit + rounding))
    return out


def test_stop_resume_and_append_over_the_bus_keep_every_limit(ua, stream_stack):
    """A follow stream of the pick-and-place: stopped while moving, resumed from rest, a bad
    append refused by name while it moves on, a good one appended, closed: it ends done, and the
    setpoints the PLC executed keep every axis and TCP limit (finite differences, here)."""
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    with StreamClient(session, NAME) as client:
        h = client.start(POINTS, THESIS, follow=True)
        wait_until(lambda: h.progress is not None and h.progress.index > 1000, 15, what="motion")
        stop = h.stop()
        assert stop.sample > h.progress.index and "stop: ramp to rest" in stop.detail, stop.detail
        at_rest = stop.t + 1.5                              # the ramp is about 1.2 s
        wait_until(lambda: h.progress.index * CYCLE > at_rest, 15, what="at rest")
        resume = h.resume()
        assert resume.sample > stop.sample and "resume:" in resume.detail
        with pytest.raises(CommandRefused) as info:
            h.append(parse_points(FAR))
        assert "append 3 refused" in str(info.value) and "out of the robot's reach" in str(info.value), info.value
        assert "D-FAR" in str(info.value)
        more = h.append(parse_points(MORE))
        assert "append: 1 point after point D" in more.detail
        h.close()
        out = h.wait(timeout=30)
    assert out.ok, out.status.detail
    q = executed(sim)
    assert np.allclose(tcp_of(q[-1:], ROBOT)[0], [-0.15, 0.1, -1.46], atol=1e-6)    # at the appended E
    assert max(axis_excess(q, CYCLE).values()) <= 1.0, axis_excess(q, CYCLE)
    assert max(tcp_excess(q, CYCLE).values()) <= 1.0, tcp_excess(q, CYCLE)
    # the robot rested after the stop: some setpoints in a row stand still
    still = np.all(np.abs(np.diff(q, axis=0)) < 1e-12, axis=1)
    assert still[int(stop.sample):int(resume.sample)].sum() > 100



RETARGET = "name,x,y,z,rho,q4,q5\nR1,0.05,-0.05,-1.42,0,-49.8,0\nR2,-0.05,-0.06,-1.44,0,-49.8,0\n"


def test_a_retarget_over_the_bus_keeps_the_committed_part_and_every_limit(ua, stream_stack):
    """The pick-and-place retargeted while it moves: what was given out before the command runs
    as planned (the batch plan's samples), then the robot comes to rest on the path and goes
    through the new points, ending there; the executed setpoints keep every axis and TCP limit
    (finite differences, here) across the change."""
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    with StreamClient(session, NAME) as client:
        h = client.start(POINTS, THESIS)
        wait_until(lambda: h.progress is not None and h.progress.index > 1500, 15, what="motion")
        effect = h.retarget(parse_points(RETARGET))
        assert effect.sample > h.progress.index and effect.kind == CommandKind.RETARGET, effect
        out = h.wait(timeout=60)
    assert out.ok, out.status.detail
    q = executed(sim)
    k = int(effect.sample)
    np.testing.assert_allclose(q[:k], BATCH.joint.q[:k], rtol=0, atol=1e-9)    # the committed part
    assert not np.allclose(q[k:k + 2000], BATCH.joint.q[k:k + 2000], rtol=0, atol=1e-6)   # then changed
    assert np.allclose(tcp_of(q[-1:], ROBOT)[0], [-0.05, -0.06, -1.44], atol=1e-6)        # at R2
    assert max(axis_excess(q, CYCLE).values()) <= 1.0, axis_excess(q, CYCLE)
    assert max(tcp_excess(q, CYCLE).values()) <= 1.0, tcp_excess(q, CYCLE)


def _cli(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deltaplan", "stream", *args, "--bus", "--endpoint",
                           STREAM_PROCS["endpoint"]], cwd=str(REPO), env=child_env(), capture_output=True, text=True,
                          timeout=60, input=stdin)


def test_deltaplan_stream_bus_plans_through_the_stages_without_execute(ua, stream_stack):
    _session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    done = _cli(str(REPO / "examples" / "pick_and_place.csv"))
    assert done.returncode == 0, done.stderr
    assert "planned: 42 windows, 10303 samples through the timescaler and the kinematics" in done.stdout, done.stdout
    assert sim.state == PlcState.Idle and sim.model.trace_count == 0            # nothing moved


def test_deltaplan_stream_bus_follow_appends_rows_from_stdin_and_ends_done(ua, stream_stack, tmp_path):
    """``--follow -``: each batch of rows on stdin is appended to the running program (a bad one
    refused by name, the motion going on); the end of stdin closes it and the run ends Done."""
    _session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    start = tmp_path / "start.csv"
    start.write_text("name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nA2,0.02,0,-1.4,0,0,0\n")
    proc = subprocess.Popen([sys.executable, "-m", "deltaplan", "stream", str(start), "--execute", "--yes",
                             "--follow", "-", "--v-max", "0.05", "--a-max", "0.2", "--j-max", "0.4", "--bus",
                             "--endpoint", STREAM_PROCS["endpoint"]], cwd=str(REPO), env=child_env(),
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
    try:
        out: list[str] = []

        def said(stream, prefix: str) -> str:      # the next line of ``stream`` starting so
            while True:
                line = stream.readline()
                assert line, (out, prefix)
                out.append(line)
                if line.startswith(prefix):
                    return line

        for rows, stream, prefix in (("name,x,y,z,rho,q4,q5\nB,0.05,0,-1.4,0,0,0\n", proc.stdout, "append: "),
                                     ("FAR,3,0,-1.4,0,0,0\n", proc.stderr, "error: "),
                                     ("C,0.05,0.05,-1.4,0,0,0\n", proc.stdout, "append: ")):
            proc.stdin.write(rows)
            proc.stdin.flush()
            line = said(stream, prefix)
            if stream is proc.stderr:
                assert "append 2 refused" in line and "out of the robot's reach" in line, line
                assert line.rstrip().endswith("; the motion continues"), line
        proc.stdin.close()
        assert said(proc.stdout, "follow: end of input") and said(proc.stdout, "Done: ")
        assert proc.wait(timeout=60) == 0, out
    finally:
        if proc.poll() is None:
            proc.kill()
    q = executed(sim)
    assert np.allclose(tcp_of(q[-1:], ROBOT)[0], [0.05, 0.05, -1.4], atol=1e-6)
    assert max(axis_excess(q, CYCLE).values()) <= 1.0


def test_the_online_pick_example_picks_parts_fed_live(ua, stream_stack):
    """examples/online_pick.py against the stack: every reachable part appended while the robot
    moves, the unreachable one refused by name, the run Done at the place position."""
    _session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    done = subprocess.run([sys.executable, str(REPO / "examples" / "online_pick.py"), "--endpoint",
                           STREAM_PROCS["endpoint"], "--picks", "3", "--period", "0.2", "--unreachable", "--yes"],
                          cwd=str(REPO), env=child_env(), capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.count("append: 4 points after point") == 2, done.stdout
    assert "part 2: not picked: append 2 refused" in done.stdout and "reach" in done.stdout
    assert "ring " in done.stdout and "done: streamed in" in done.stdout
    q = executed(sim)
    assert np.allclose(tcp_of(q[-1:], ROBOT)[0], [-0.1, 0.05, -1.40], atol=1e-6)
    assert max(axis_excess(q, CYCLE).values()) <= 1.0


def test_a_refused_stream_request_is_named_and_nothing_moves(ua, stream_stack):
    """The Execute goes with the request; a request the timescaler refuses (a blend at the last
    point) is the stage's Error by name, and the gateway starts nothing."""
    session, sim, _recordings, _endpoint = stream_stack
    ua.run(fresh(sim, servo_tau=0.0))
    bad = parse_points("name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.05,0,-1.4,0.02,0,0\n")
    with StreamClient(session, NAME) as client, pytest.raises(RemoteError) as info:
        client.start(bad, THESIS)
    assert info.value.stage == "timescaler" and info.value.context["point"] == "B", info.value
    assert sim.state == PlcState.Idle and sim.model.trace_count == 0
