"""The timescaler's streamed runs alone (services/timescaler/stream_host.py): the windows are
given out only while the ring needs them (given - read < lead + window), are the windowed
planner's (so the batch plan's), and commands are refused by name for a run not streaming or a
sequence number already taken."""
from __future__ import annotations

import numpy as np
import pytest

from shared.config import load_robot
from shared.errors import BusyError, InputError
from shared.points import parse_points, read_points
from shared.settings import PlanSettings
from shared.stream_messages import CommandKind, StreamCommand, StreamRequest
from shared.trajectory_check import check

from deltaplan.pipeline import plan_points
from services.timescaler.stream_host import StreamHost
from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
POINTS = read_points(example("pick_and_place.csv"))


def _host(**kw) -> StreamHost:
    return StreamHost(ROBOT, check, **kw)


def _request(run: str = "r1", **kw) -> StreamRequest:
    return StreamRequest.of(POINTS, THESIS, run=run, robot=ROBOT.name, **kw)


def _drain(host: StreamHost, run: str) -> list:
    out = []
    while (w := host.due(run)) is not None:
        out.append(w)
    return out


def test_windows_are_given_only_while_the_ring_needs_them():
    host = _host(lead_s=0.5)
    host.start(_request())
    first = _drain(host, "r1")
    # lead 500 + window 250 samples at 1 ms: windows until 750 samples are out
    assert [w.offset for w in first] == [0, 250, 500] and host.runs["r1"].given == 750
    host.progress("r1", 200)            # 750 - 200 = 550 < 750: one more
    assert [w.offset for w in _drain(host, "r1")] == [750]
    host.progress("r1", 100)            # an older progress does not move the read index back
    assert host.runs["r1"].read == 200 and host.due("r1") is None


def test_the_lead_is_at_most_the_ring_less_two_windows():
    host = _host(lead_s=2.0)
    host.start(_request())
    sr = host.runs["r1"]
    assert host.lead(sr) == 2000
    host.progress("r1", 0, capacity=1500)
    assert host.lead(sr) == 1000
    assert [w.offset for w in _drain(host, "r1")] == [0, 250, 500, 750, 1000]   # until 1250 = 1000 + 250


def test_the_windows_of_a_paced_run_are_the_batch_plan():
    host = _host(lead_s=0.5)
    host.start(_request())
    windows, read = [], 0
    while not host.runs["r1"].done:
        got = _drain(host, "r1")
        windows += got
        read += 250
        host.progress("r1", read)
    batch = plan_points(POINTS, ROBOT, THESIS).task
    assert windows[-1].last and [w.index for w in windows] == list(range(len(windows)))
    for name in ("t", "pos", "vel", "acc", "jerk", "q45"):
        assert np.array_equal(np.concatenate([getattr(w.task, name) for w in windows]), getattr(batch, name)), name


def test_an_unpaced_run_is_given_out_whole():
    host = _host(lead_s=0.5)
    host.start(_request(paced=False))
    windows = _drain(host, "r1")
    assert windows[-1].last and windows[-1].offset + windows[-1].task.samples == 10303


def test_a_run_is_taken_once_and_streams_are_bounded():
    host = _host(max_streams=2)
    host.start(_request("a"))
    with pytest.raises(InputError, match="streaming already"):
        host.start(_request("a"))
    host.start(_request("b"))
    with pytest.raises(BusyError, match="at most 2"):
        host.start(_request("c"))
    host.finish("a")
    host.start(_request("c"))
    assert set(host.runs) == {"b", "c"}


def test_idle_runs_are_dropped():
    host = _host(idle_s=10.0)
    host.start(_request("a"))
    t = host.runs["a"].touched
    assert host.drop_idle(t + 5.0) == [] and host.drop_idle(t + 11.0) == ["a"] and not host.runs


def test_commands_are_refused_by_name_for_no_stream_and_a_replayed_seq():
    host = _host()
    cmd = StreamCommand(kind=CommandKind.STOP, seq=1, points=[], run="x", robot=ROBOT.name)
    ack = host.command(cmd)
    assert not ack.accepted and ack.code == "no_stream" and "run x is not streaming" in ack.message
    host.start(_request("x"))
    _drain(host, "x")
    assert host.command(cmd).accepted
    again = host.command(cmd)
    assert not again.accepted and again.code == "stale" and "command 1 is not newer than command 1" in again.message


def _cmd(kind, seq, text=""):
    points = list(parse_points(text).points) if text else []
    return StreamCommand(kind=kind, seq=seq, points=points, run="f", robot=ROBOT.name)


LINE = "name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.05,0,-1.4,0,0,0\n"
MORE = "name,x,y,z,rho,q4,q5\nC,0.05,0.05,-1.4,0,0,0\n"
FAR = "name,x,y,z,rho,q4,q5\nFAR,3,0,-1.4,0,0,0\n"


def _stream(host, run="f"):
    """Every window of ``run`` with the PLC keeping up (read = given)."""
    out = []
    for _ in range(10_000):
        w = host.due(run)
        if w is None:
            break
        out.append(w)
        host.progress(run, w.offset + w.task.samples)
    return out


def test_a_follow_stream_holds_at_rest_takes_an_append_and_ends_at_close():
    host = _host(lead_s=0.25)
    host.start(StreamRequest.of(parse_points(LINE), THESIS, run="f", robot=ROBOT.name, follow=True))
    out = []
    for _ in range(12):                # the line, then rest windows: never None, never last
        out.append(host.due("f"))
        assert out[-1] is not None and not out[-1].last
        host.progress("f", out[-1].offset)
    rest = out[-1].task
    assert np.all(rest.vel == 0) and np.all(rest.pos == rest.pos[0])
    host.progress("f", out[-1].offset)
    ack = host.command(_cmd(CommandKind.APPEND, 1, MORE))
    assert ack.accepted and "append: 1 point after point B" in ack.detail
    assert ack.sample == out[-1].offset + out[-1].task.samples      # the first sample not yet given
    nxt = host.due("f")                                            # at once, whatever the pacing
    assert nxt.offset == ack.sample and np.linalg.norm(nxt.task.pos[-1] - rest.pos[0]) > 0
    assert host.command(_cmd(CommandKind.CLOSE, 2)).accepted
    tail = _stream(host)
    assert tail[-1].last and np.allclose(tail[-1].task.pos[-1], [0.05, 0.05, -1.4], atol=1e-9)
    # the stream is continuous: every window starts where the last ended
    ws = [*out, nxt, *tail]
    assert all(b.offset == a.offset + a.task.samples for a, b in zip(ws, ws[1:]))


def test_a_bad_append_is_refused_by_name_and_the_program_goes_on():
    host = _host(lead_s=0.25)
    host.start(StreamRequest.of(parse_points(LINE), THESIS, run="f", robot=ROBOT.name, follow=True))
    first = host.due("f")
    ack = host.command(_cmd(CommandKind.APPEND, 1, FAR))
    assert not ack.accepted and ack.sample == -1
    assert "append 1 refused" in ack.message and "FAR" in ack.message, ack.message
    assert host.due("f").offset == first.offset + first.task.samples   # unchanged


def test_stop_and_resume_keep_the_stream_continuous_and_at_rest_between():
    host = _host(lead_s=0.25)
    host.start(_request("f"))
    ws = []
    while not ws or ws[-1].offset < 1000:
        ws.append(host.due("f"))
        host.progress("f", ws[-1].offset)
    stop = host.command(_cmd(CommandKind.STOP, 1))
    assert stop.accepted and stop.sample == 1250 and "stop: ramp to rest" in stop.detail, stop.detail
    for _ in range(40):                                          # the ramp to rest, then held
        ws.append(host.due("f"))
        host.progress("f", ws[-1].offset)
        if np.all(ws[-1].task.vel == 0):
            break
    assert np.all(ws[-1].task.vel == 0) and ws[-1].task.samples == 250 and not ws[-1].last
    resume = host.command(_cmd(CommandKind.RESUME, 2))
    assert resume.accepted and resume.sample == ws[-1].offset + ws[-1].task.samples
    ws += _stream(host)
    assert ws[-1].last
    assert all(b.offset == a.offset + a.task.samples for a, b in zip(ws, ws[1:]))
    pos = np.concatenate([w.task.pos for w in ws])
    vel = np.concatenate([w.task.vel for w in ws])
    dt = ws[0].task.cycle
    # C2 across every window and both commands: finite-difference velocity and acceleration
    # follow the sampled ones (independent of the planner)
    fd_v = np.diff(pos, axis=0) / dt
    assert np.abs(fd_v - 0.5 * (vel[1:] + vel[:-1])).max() < 1e-4
    assert np.abs(np.diff(pos, n=2, axis=0) / dt**2).max() <= THESIS.a_max * (1 + 1e-6) + 1e-6


def test_after_a_retarget_the_windows_up_to_its_first_changed_sample_go_out_at_once():
    """A retarget near the program's end whose plan rests sooner than a stop ramp: its first
    changed sample is the program's end (10302), three windows beyond the next one; those
    go out at once, whatever the pacing (a lead of 0.25 s), then the pacing holds again."""
    host = _host(lead_s=0.25)
    host.start(StreamRequest.of(POINTS, THESIS, run="f", robot=ROBOT.name))
    sr = host.runs["f"]
    while sr.given < 9250:
        host.progress("f", max(sr.given - 250, 0))
        assert host.due("f") is not None
    host.progress("f", sr.given - 250)
    assert host.due("f") is not None and host.due("f") is None      # paced: the ring is full
    assert sr.given == 9500
    ack = host.command(_cmd(CommandKind.RETARGET, 1, "name,x,y,z,rho,q4,q5\nR,0.06,0,-1.40,0,-49.8,0\n"))
    assert ack.accepted and "the planned motion to its stop point" in ack.detail, ack.detail
    assert ack.sample >= sr.given + 2 * sr.size                      # beyond the next window
    out = []
    while (w := host.due("f")) is not None:                          # no progress meanwhile
        out.append(w)
    assert [w.offset for w in out] == [9500, 9750, 10000, 10250]
    assert out[-1].offset <= ack.sample < out[-1].offset + out[-1].task.samples
