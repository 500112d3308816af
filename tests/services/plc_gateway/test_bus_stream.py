"""The gateway's queue of streamed windows alone (services/plc_gateway/bus_stream.py): windows
come out as they went in, None while none is there, the end after the last; a stage's Error or an
overrun queue is raised in place of the next window; the runs held are bounded."""
from __future__ import annotations

import numpy as np
import pytest

from shared.client import RemoteError
from shared.config import load_robot
from shared.messages import Error
from shared.points import parse_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.stream_messages import JointWindow
from shared.trajectory_check import check

from services.plc_gateway.bus_stream import BusStreams, StreamProblem
from services.timescaler.windows import WindowPlanner

ROBOT = load_robot()
LINE = "name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.08,0,-1.4,0,0,0\n"


@pytest.fixture(scope="module")
def windows() -> list[JointWindow]:
    plan = build_segments(parse_points(LINE), PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4), ROBOT)
    return [JointWindow(index=w.index, offset=w.offset, stop=w.stop, last=w.last, joint=w.joint, report=w.report)
            for w in WindowPlanner(plan, ROBOT, check, 0.25)]


def test_windows_come_out_in_arrival_order_until_the_last(windows):
    streams = BusStreams()
    source = streams.source("r")
    assert next(source) is None                      # nothing yet
    for w in windows[:2]:
        streams.put("r", w)
    out = [next(source), next(source), next(source)]
    assert [o.offset for o in out[:2]] == [0, 250] and out[2] is None
    assert np.array_equal(out[0].joint.m, windows[0].joint.m)
    for w in windows[2:]:
        streams.put("r", w)
    rest = list(source)
    assert [o.offset for o in rest] == [w.offset for w in windows[2:]]   # ends after the last


def test_a_stage_error_ends_the_stream_by_name(windows):
    streams = BusStreams()
    streams.put("r", windows[0])
    streams.error("r", Error(stage="kinematics", code="limits", message="window 1 (t = 0.250-0.499 s): too fast"))
    with pytest.raises(RemoteError, match="kinematics: window 1"):
        next(streams.source("r"))


def test_an_overrun_queue_is_the_runs_problem(windows):
    streams = BusStreams(max_windows=2)
    for w in windows[:3]:
        streams.put("r", w)
    with pytest.raises(StreamProblem, match="more than 2 windows queued"):
        next(streams.source("r"))


def test_the_runs_held_are_bounded_and_an_executing_run_is_kept(windows):
    streams = BusStreams(max_streams=2)
    streams.put("a", windows[0])
    next(streams.source("a"))                        # a executes
    streams.put("b", windows[0])
    streams.put("c", windows[0])                     # b (idle) makes room; a stays
    assert streams.has("a") and not streams.has("b") and streams.has("c")
