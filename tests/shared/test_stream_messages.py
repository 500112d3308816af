"""The streaming messages (shared/stream_messages.py): a stream request is a PlanRequest with
its window, of a program of any length (the streaming limit, not the batch plan's); a window
carries its trajectory bit for bit; a malformed one is refused naming the field."""
from __future__ import annotations

import numpy as np
import pytest

from shared.codec import DecodeError, pack
from shared.config import load_robot
from shared.errors import InputError
from shared.limits import PLAN_LIMITS, STREAM_LIMITS
from shared.plan_messages import PlanRequest
from shared.points import Point, parse_points
from shared.registry import decode
from shared.settings import PlanSettings
from shared.stream_messages import CommandKind, StreamAck, StreamCommand, StreamRequest, TaskWindow

from deltaplan.pipeline import plan_points

ROBOT = load_robot()
LINE = parse_points("name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.02,0,-1.4,0,0,0\n")


def test_a_stream_request_is_a_plan_request_with_its_window():
    req = StreamRequest.of(LINE, PlanSettings(v_max=0.05), window_s=0.5, follow=True, run="r", robot="x")
    assert isinstance(req, PlanRequest)
    back = decode(req.to_msgpack())
    assert isinstance(back, StreamRequest) and back.window_s == 0.5 and back.follow and back.paced
    assert back.points == req.points and back.settings == req.settings


def test_a_stream_request_takes_a_program_longer_than_a_batch_plan():
    n = PLAN_LIMITS.max_points + 500
    points = [Point(name=f"P{k}", x=0.001 * (k % 7), y=0.0, z=-1.4) for k in range(n)]
    req = StreamRequest(points=points, settings=PlanSettings(), run="r", robot="x")
    assert len(decode(req.to_msgpack()).points) == n
    assert STREAM_LIMITS.max_points > n
    with pytest.raises(DecodeError, match="more than the 1000 a run may have"):
        decode(PlanRequest(points=points, settings=PlanSettings(), run="r", robot="x").to_msgpack())


@pytest.mark.parametrize("window_s", [0.0, 0.001, 6.0])
def test_a_window_length_out_of_range_is_refused_by_name(window_s):
    with pytest.raises(InputError, match="window length"):
        StreamRequest(points=list(LINE.points), settings=PlanSettings(), window_s=window_s)


def test_a_task_window_carries_its_trajectory_bit_for_bit():
    task = plan_points(LINE, ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)).task
    w = TaskWindow(index=3, offset=750, segment_offset=1, stop=2.0, last=False, task=task, run="r", robot="x")
    back = decode(w.to_msgpack())
    for name in ("t", "pos", "vel", "acc", "jerk", "q45"):
        assert np.array_equal(getattr(back.task, name), getattr(task, name)), name
    assert (back.index, back.offset, back.segment_offset, back.last) == (3, 750, 1, False)


def test_commands_and_acks_decode_strictly():
    cmd = StreamCommand(kind=CommandKind.APPEND, seq=2, points=list(LINE.points), run="r", robot="x")
    assert decode(cmd.to_msgpack()).kind is CommandKind.APPEND
    raw = cmd.to_plain() | {"kind": "jump"}
    with pytest.raises(DecodeError, match="kind"):
        decode(pack(raw))
    ack = StreamAck(seq=-1, kind=None, accepted=False, code="decode", message="m", run="r", robot="x")
    assert decode(ack.to_msgpack()).kind is None
