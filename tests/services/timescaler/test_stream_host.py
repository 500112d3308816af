"""The timescaler's streamed runs alone (services/timescaler/stream_host.py): the windows are
given out only while the ring needs them (given - read < lead + window), are the windowed
planner's (so the batch plan's), and commands are refused by name for a run not streaming or a
sequence number already taken."""
from __future__ import annotations

import numpy as np
import pytest

from shared.config import load_robot
from shared.errors import BusyError, InputError
from shared.points import read_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.stream_messages import CommandKind, StreamCommand, StreamRequest
from shared.trajectory_check import check

from deltaplan.pipeline import plan_points
from services.timescaler.stream_host import StreamHost
from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
POINTS = read_points(example("pick_and_place.csv"))


def _segment(msg, robot):
    return build_segments(msg.table(), msg.settings, robot)


def _host(**kw) -> StreamHost:
    return StreamHost(ROBOT, check, _segment, **kw)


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
    host.command(cmd)
    again = host.command(cmd)
    assert not again.accepted and again.code == "stale" and "command 1 is not newer than command 1" in again.message
