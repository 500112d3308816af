"""The windows of a lazy segment plan (shared.segmenting.lazy_segments) are those of the whole
one (build_segments), bit for bit, for the windowed planner and the online program with its
commands: on every example (timed in windows and planned whole) and a long loop of the small
cuboid, where the first window builds the segments of its look-ahead only."""
import math

import numpy as np
import pytest

from shared.config import load_robot
from shared.errors import DeltaplanError
from shared.limits import STREAM_LIMITS
from shared.points import parse_points, read_points
from shared.segmenting import build_segments, lazy_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from services.timescaler.online import OnlineProgram
from services.timescaler.windows import WindowPlanner
from tests.conftest import EXAMPLES

ROBOT = load_robot()
TCP = ("t", "segment", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45")
MORE = "name,x,y,z,q4,q5\nE,0.05,0.05,-1.40,10,0\nF,0.0,0.08,-1.43,0,-5\n"
OTHER = "name,x,y,z,q4,q5\nG,-0.05,-0.05,-1.38,,\nH,0.06,0.06,-1.42,15,5\n"


def _settings(points):
    return PlanSettings().with_file_limits(points.limits)


def _loop(laps):
    """The small cuboid's points, ``laps`` times round (22.767 s a lap, a stop at A each)."""
    rows = (EXAMPLES / "cuboid_small.csv").read_text().splitlines()
    head = [r for r in rows if r.startswith("#") or r.startswith("name,")]
    body = [r for r in rows if r and not r.startswith("#") and not r.startswith("name,")]
    return parse_points("\n".join(head + body + body[1:] * (laps - 1)) + "\n", "cuboid loop")


def _same(a, b):
    """Two windows, bit for bit: numbers, segment tables, the check's joints and report."""
    assert (a.index, a.offset, a.segment_offset, a.stop, a.last) == (b.index, b.offset, b.segment_offset, b.stop,
                                                                     b.last)
    for name in TCP:
        assert np.array_equal(getattr(a.task, name), getattr(b.task, name)), name
    assert (a.task.segments, a.task.duration) == (b.task.segments, b.task.duration)
    for name in ("q", "dq", "ddq", "dddq"):
        assert np.array_equal(getattr(a.joint, name), getattr(b.joint, name)), name
    assert a.report.ok == b.report.ok


def _all(planner):
    """The windows until the end, and the refusal (its message) if one comes."""
    out = []
    try:
        for w in planner:
            out.append(w)
    except DeltaplanError as exc:
        return out, str(exc)
    return out, None


@pytest.mark.parametrize("whole", [0, 200])
@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.csv")))
def test_the_examples_windows(name, whole):
    points = read_points(EXAMPLES / name)
    a, err_a = _all(WindowPlanner(build_segments(points, _settings(points), ROBOT, STREAM_LIMITS), ROBOT, check,
                                  0.25, whole=whole))
    b, err_b = _all(WindowPlanner(lazy_segments(points, _settings(points), ROBOT, STREAM_LIMITS), ROBOT, check,
                                  0.25, whole=whole))
    assert len(a) == len(b) and err_a == err_b
    assert a or err_a
    for wa, wb in zip(a, b):
        _same(wa, wb)


def test_a_long_loop_builds_its_look_ahead_only():
    points = _loop(6)                                          # 137 s, 6 * 15 segments
    whole = build_segments(points, _settings(points), ROBOT, STREAM_LIMITS)
    lazy = lazy_segments(points, _settings(points), ROBOT, STREAM_LIMITS)
    assert lazy.count == len(whole.segments) == 6 * 15
    a = WindowPlanner(whole, ROBOT, check, 1.0, whole=0)
    b = WindowPlanner(lazy, ROBOT, check, 1.0, whole=0)
    _same(next(a), next(b))
    # the first window waits for the first lap's segments (the first stop point after it: at rest
    # at A, the lap's end) and the one after them (a line's end is a stop if no blend follows)
    assert lazy.built == 15 + 1 and b.segment_count == lazy.count
    n = 1
    for wa in a:
        _same(wa, next(b))
        assert lazy.held <= 3
        n += 1
    assert next(b, None) is None and lazy.built == lazy.count and n == math.ceil(whole_duration(a) / 1.0)


def whole_duration(planner):
    end = planner.end()
    assert end is not None
    return end


def _stream(segments, text_or_points, script, whole=0):
    """The online program's windows with ``script`` (window count -> command) applied."""
    points = text_or_points
    prog = OnlineProgram(points, _settings(points), ROBOT, check, 0.25, segments=segments, whole=whole)
    out, effects = [], []
    for k in range(10_000):
        if k in script:
            effects.append(script[k](prog))
        w = prog.next_window()
        if w is None:
            if prog.stopped:
                effects.append(prog.resume())
                continue
            prog.close()
            if (w := prog.next_window()) is None:
                break
        out.append(w)
    return out, effects


@pytest.mark.parametrize("whole", [0, 200])
def test_the_online_program_with_commands(whole):
    """stop, resume, append and retarget on a loop of two laps: the same windows and effects."""
    points = _loop(2)
    script = {6: lambda p: p.stop(), 20: lambda p: p.append(parse_points(MORE)),
              40: lambda p: p.retarget(parse_points(OTHER))}
    a, ea = _stream(build_segments, points, script, whole)
    b, eb = _stream(lazy_segments, points, script, whole)
    assert [e.detail for e in ea] == [e.detail for e in eb] and len(ea) == 4
    assert [e.kind for e in ea][:3] == [e.kind for e in eb][:3]
    assert len(a) == len(b) > 40
    for wa, wb in zip(a, b):
        _same(wa, wb)
