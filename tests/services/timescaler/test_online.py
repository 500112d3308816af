"""Online changes (services.timescaler.online): without commands the stream is the windowed
planner's windows bit for bit; stop ends at rest on the original path and resume continues it;
append extends the program; retarget reaches the new points; a bad command is refused by name
and the motion continues identically; commands at random times.  The independent truth is a
finite-difference check of the concatenated stream (the TCP and every joint: velocity,
acceleration and jerk within the limits, so C2 across every window and command; the reported
derivatives consistent with the positions) and the distance to the path sampled 100 times finer."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from shared import kinematics as kin
from shared.config import load_robot
from shared.errors import InputError, PointError, WindowError
from shared.points import parse_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from services.timescaler import core
from services.timescaler.online import CommandKind, OnlineProgram, retime, smoothstep
from services.timescaler.windows import WindowPlanner
from tests.services.timescaler.test_windows import LAP

ROBOT = load_robot()
HEAD = "# limits: v_max=0.5 a_max=5 j_max=50\nname,x,y,z,rho,arc,q4,q5,v,v_blend\n"
#: a pick and place there and back, every speed given (4.016 s; test_windows.LAP)
GIVEN = LAP
#: the same path with the blends' speeds blank: chosen over the whole plan
BLANK = HEAD + """A,0.04,-0.05,-1.46,0,0,-20,0,,
B,0.04,-0.05,-1.35,0.03,0,,,,
C,-0.1,0.1,-1.35,0.03,0,,,,
D,-0.15,0.15,-1.46,0,0,30,5,,
"""
MORE = "name,x,y,z,q4,q5\nE,0.08,0.02,-1.40,10,0\nF,0.0,0.08,-1.43,0,-5\n"
OTHER = "name,x,y,z,rho,q4,q5\nG,-0.05,-0.05,-1.38,0.02,,\nH,0.06,0.06,-1.42,0,15,5\n"
CYCLE = 0.001
TCP = ("t", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45")
JOINT = ("q", "dq", "ddq", "dddq", "m", "dm", "e")
MODES = [pytest.param(GIVEN, 0, id="timed"), pytest.param(GIVEN, 100, id="whole"),
         pytest.param(BLANK, 100, id="blank")]


def _settings(points):
    return PlanSettings().with_file_limits(points.limits)


def _program(text=GIVEN, whole=100, follow=True, seconds=0.25):
    points = parse_points(text)
    return OnlineProgram(points, _settings(points), ROBOT, check, seconds, segments=build_segments, follow=follow,
                         whole=whole)


def _drain(prog, out, most=10_000):
    """Windows until None (at rest, waiting or finished)."""
    for _ in range(most):
        w = prog.next_window()
        if w is None:
            return out
        out.append(w)
    raise AssertionError("the stream does not end")


def _take(prog, out, n):
    for _ in range(n):
        w = prog.next_window()
        if w is None:
            break
        out.append(w)
    return out


def _cat(ws, name, joint=False):
    return np.concatenate([getattr(w.joint if joint else w.task, name) for w in ws])


#: what the finite differences may exceed a limit by (relative): the check holds the limits at
#: the samples; between two samples a ramp's jerk can pass its sampled values by about the
#: change of the rate's terms over a cycle (r3 v with r3 <= 60 / T^3: 0.7 m/s^3 for 0.3 m/s and
#: a 0.3 s ramp), e.g. where the path's own jerk phase ends inside the ramp's first cycle; the
#: third difference averages that over three cycles (measured: 0.04 % of 50 m/s^3)
SLACK = (1e-6, 1e-4, 1e-2)


def _fd_check(ws, limits=(0.5, 5.0, 50.0)):
    """The stream's samples by finite differences: contiguous, at the cycle, the TCP's speed,
    acceleration and jerk (vector) and every joint's (A5: its shaft) within the limits, and the
    reported velocity and acceleration those of the positions (to O(j h^2), O(j h))."""
    assert ws[0].offset == 0
    assert all(b.offset == a.offset + a.samples for a, b in zip(ws, ws[1:]))
    assert [w.index for w in ws] == list(range(len(ws)))
    t = _cat(ws, "t")
    np.testing.assert_allclose(t, np.arange(t.shape[0]) * CYCLE, rtol=0, atol=1e-9)
    h = CYCLE
    pos = _cat(ws, "pos")
    q = _cat(ws, "q", joint=True)
    shaft = kin.shaft_v5(q[:, 3], q[:, 4], ROBOT)
    axes = np.column_stack([q[:, :4], shaft])
    v, a, j = limits
    for name, x, (lv, la, lj), vec in (
            ("TCP", pos, (v, a, j), True),
            ("axes", axes, tuple(np.array([getattr(ax, f) for ax in ROBOT.axes])
                                 for f in ("velocity", "acceleration", "jerk")), False)):
        d1, d2, d3 = (np.diff(x, n, axis=0) / h ** n for n in (1, 2, 3))
        mags = [np.linalg.norm(d, axis=1) if vec else np.abs(d) for d in (d1, d2, d3)]
        for m, lim, what, slack in zip(mags, (lv, la, lj), ("velocity", "acceleration", "jerk"), SLACK):
            over = m - lim * (1 + slack) - 1e-6
            assert (over <= 0).all(), f"{name} {what} {m.max(axis=0)} above {lim}"
    # the reported derivatives: those of the positions
    vel, acc = _cat(ws, "vel"), _cat(ws, "acc")
    central = (pos[2:] - pos[:-2]) / (2 * h)
    assert np.abs(central - vel[1:-1]).max() <= j * h * h / 6 + 1e-9
    second = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) / h ** 2
    assert np.abs(second - acc[1:-1]).max() <= j * h / 3 + 1e-6
    dq, ddq = _cat(ws, "dq", joint=True), _cat(ws, "ddq", joint=True)
    jq = np.array([ax.jerk for ax in ROBOT.axes[:4]])
    assert (np.abs((q[2:, :4] - q[:-2, :4]) / (2 * h) - dq[1:-1, :4]) <= jq * h * h / 6 + 1e-9).all()
    assert (np.abs((q[2:, :4] - 2 * q[1:-1, :4] + q[:-2, :4]) / h ** 2 - ddq[1:-1, :4]) <= jq * h / 3 + 1e-6).all()


_FINE: dict[str, cKDTree] = {}


def _path(text):
    """The path of ``text`` sampled at 0.01 ms (points 5 um apart at most: a chord 1e-10 m
    from the curve), as a KD tree of its samples and the samples."""
    if text not in _FINE:
        points = parse_points(text)
        plan = build_segments(points, _settings(points), ROBOT)
        timed = core.time_segments(plan, ROBOT)
        pos = core.sample_range(timed, (), 1e-5, 0, math.ceil(timed[-1].t_end / 1e-5) + 1, ROBOT)[2]
        _FINE[text] = (cKDTree(pos), pos)
    return _FINE[text]


def _off_path(text, pos):
    """Distance [m] of each of ``pos`` (n, 3) to the polyline of the fine samples."""
    tree, fine = _path(text)
    _, i = tree.query(pos)
    best = np.full(pos.shape[0], np.inf)
    for lo in (i - 1, i):
        lo = np.clip(lo, 0, fine.shape[0] - 2)
        a, b = fine[lo], fine[lo + 1]
        ab = b - a
        u = np.clip(np.einsum("ij,ij->i", pos - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        best = np.minimum(best, np.linalg.norm(pos - (a + u[:, None] * ab), axis=1))
    return best


_REF: dict = {}


def _windows(text, whole):
    """The windowed planner's windows of ``text`` (the stream without commands)."""
    if (text, whole) not in _REF:
        points = parse_points(text)
        _REF[text, whole] = list(WindowPlanner(build_segments(points, _settings(points), ROBOT), ROBOT, check, 0.25,
                                               whole=whole))
    return _REF[text, whole]


def _reference(text, whole):
    return _cat(_windows(text, whole), "pos")


def _vel(text, whole):
    return _cat(_windows(text, whole), "vel")


def _at_rest(w):
    assert np.array_equal(w.task.vel[-1], np.zeros(3)) and np.array_equal(w.task.acc[-1], np.zeros(3))
    assert np.array_equal(w.joint.dq[-1], np.zeros(5))


# --------------------------------------------------------------------------- the pieces
def test_the_smoothstep_and_its_integral_by_finite_differences():
    x = np.linspace(0, 1, 100_001)
    s, s1, s2, big = smoothstep(x)
    h = x[1] - x[0]
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], s1[1:-1], atol=1e-8)
    np.testing.assert_allclose(np.gradient(s1, h)[1:-1], s2[1:-1], atol=1e-7)
    np.testing.assert_allclose(np.gradient(big, h)[1:-1], s[1:-1], atol=1e-8)
    assert (s[0], s1[0], s2[0], big[0]) == (0, 0, 0, 0)
    assert (s[-1], s1[-1], s2[-1], big[-1]) == (1, 0, 0, 0.5)
    assert abs(s1.max() - 1.875) < 1e-9 and abs(np.abs(s2).max() - 10 / math.sqrt(3)) < 1e-6


def test_retime_is_the_chain_rule_of_the_path_at_tau_of_t():
    """q(tau) = (sin tau, tau^3, cos 2 tau) at tau(t) = t + t^4 / 4 (r = 1 + t^3): the re-timed
    derivatives are those of q(tau(t)) by finite differences."""
    t = np.linspace(0.0, 1.0, 20_001)
    h = t[1] - t[0]
    tau = t + t ** 4 / 4
    r, r1, r2 = 1 + t ** 3, 3 * t ** 2, 6 * t
    q = np.column_stack([np.sin(tau), tau ** 3, np.cos(2 * tau)])
    dq = np.column_stack([np.cos(tau), 3 * tau ** 2, -2 * np.sin(2 * tau)])
    ddq = np.column_stack([-np.sin(tau), 6 * tau, -4 * np.cos(2 * tau)])
    dddq = np.column_stack([-np.cos(tau), np.full_like(tau, 6.0), 8 * np.sin(2 * tau)])
    plan = build_segments(parse_points(GIVEN), PlanSettings(), ROBOT)
    task = core.time_scale(plan, ROBOT, bound=False)
    n = t.shape[0]
    fake = task.__class__(t=tau, segment=np.zeros(n, dtype=np.int64), pos=q, vel=dq, acc=ddq, jerk=dddq,
                          q45=q[:, :2], dq45=dq[:, :2], ddq45=ddq[:, :2], dddq45=dddq[:, :2],
                          segments=task.segments[:1], cycle=h, duration=float(tau[-1]))
    out = retime(fake, r, r1, r2, t)
    for got, ref in ((out.vel, np.gradient(q, h, axis=0)), (out.acc, np.gradient(out.vel, h, axis=0)),
                     (out.jerk, np.gradient(out.acc, h, axis=0))):
        np.testing.assert_allclose(got[2:-2], ref[2:-2], atol=1e-5)
    np.testing.assert_allclose(out.dq45, out.vel[:, :2], atol=0)
    assert np.array_equal(out.t, t) and np.array_equal(out.pos, q)


# --------------------------------------------------------------------------- no commands
@pytest.mark.parametrize(("text", "whole"), MODES)
def test_without_commands_the_stream_is_the_planners_windows_bit_for_bit(text, whole):
    prog = _program(text, whole, follow=False)
    got = _drain(prog, [])
    ref = _windows(text, whole)
    assert len(got) == len(ref) and prog.finished()
    for a, b in zip(got, ref):
        assert (a.index, a.offset, a.segment_offset, a.stop, a.last) == (b.index, b.offset, b.segment_offset,
                                                                          b.stop, b.last)
        for name in TCP:
            assert np.array_equal(getattr(a.task, name), getattr(b.task, name)), name
        for name in JOINT:
            assert np.array_equal(getattr(a.joint, name), getattr(b.joint, name)), name
    assert prog.next_window() is None and prog.given() == sum(w.samples for w in got)
    _fd_check(got)


def test_a_following_program_waits_at_its_end_and_finishes_when_closed():
    prog = _program()
    ws = _drain(prog, [])
    assert not ws[-1].last and not prog.finished() and prog.next_window() is None
    prog.close()
    assert prog.finished() and prog.next_window() is None
    with pytest.raises(InputError, match="closed"):
        prog.append(parse_points(MORE))


def test_a_retarget_after_a_closed_programs_end_was_given_is_refused():
    """The end of a closed program given out ends the stream (its last window): nothing is left
    to replace, so a retarget then is refused by name instead of planning a leg nobody takes;
    before the end is given it is accepted."""
    prog = _program(follow=False)
    ws = _drain(prog, [])
    assert ws[-1].last and prog.finished()
    with pytest.raises(InputError, match="retarget: the program's end was given out"):
        prog.retarget(parse_points(MORE))
    assert prog.finished() and prog.next_window() is None
    early = _program(follow=False)
    _take(early, [], 2)
    assert early.retarget(parse_points(MORE)).kind == CommandKind.RETARGET


# --------------------------------------------------------------------------- stop and resume
@pytest.mark.parametrize(("text", "whole"), MODES)
@pytest.mark.parametrize("at", [1, 3, 5, 9, 12])
def test_stop_ends_at_rest_on_the_path_and_resume_continues_it(text, whole, at):
    prog = _program(text, whole, follow=False)
    ws = _take(prog, [], at)
    k = prog.given()
    effect = prog.stop()
    assert effect.kind == CommandKind.STOP and effect.sample >= k and effect.t == effect.sample * CYCLE
    assert prog.given() == k                     # nothing given out changes
    if len(ws) < at:                             # the program given out whole before the stop
        assert "at rest already" in effect.detail and prog.finished()
        return
    _drain(prog, ws)
    # until the Effect's sample the stream is the plan's (a ramp refused where the path is at a
    # limit starts later), then it differs
    ref = _reference(text, whole)
    np.testing.assert_allclose(_cat(ws, "pos")[:effect.sample], ref[:effect.sample], rtol=0, atol=1e-12)
    later = effect.sample + 20                   # the ramp leaves 1 as 1 - 10 x^3
    if later < ref.shape[0] and "ramp" in effect.detail:
        assert np.linalg.norm(_cat(ws, "vel")[later]) < np.linalg.norm(_vel(text, whole)[later]) - 1e-9
    assert prog.stopped
    _at_rest(ws[-1])
    stop = np.concatenate([w.task.pos for w in ws if w.offset >= k])
    assert _off_path(text, stop).max() < 1e-9
    if prog.finished():          # the stop was the program's end (its next stop point)
        assert ws[-1].last and "stop point" in effect.detail
        np.testing.assert_allclose(ws[-1].task.pos[-1], ref[-1], atol=1e-12)
        _fd_check(ws)
        return
    rest = ws[-1].task.pos[-1]
    assert prog.resume().kind == CommandKind.RESUME and not prog.stopped
    _drain(prog, ws)
    assert prog.finished() and ws[-1].last
    _fd_check(ws)
    after = np.concatenate([w.task.pos for w in ws if w.offset >= k])
    assert _off_path(text, after).max() < 1e-9
    # the end is the program's end, at rest
    np.testing.assert_allclose(ws[-1].task.pos[-1], ref[-1], atol=1e-12)
    _at_rest(ws[-1])
    assert not np.allclose(rest, ws[-1].task.pos[-1]) or at >= 12


def test_stop_twice_is_one_stop_and_resume_without_a_stop_changes_nothing():
    prog = _program()
    ws = _take(prog, [], 2)
    assert "not stopped" in prog.resume().detail
    prog.stop()
    assert "already" in prog.stop().detail
    _drain(prog, ws)
    prog.resume()
    _drain(prog, ws)
    _fd_check(ws)


def test_a_stop_before_the_first_window_holds_the_program_at_its_start():
    prog = _program(follow=False)
    prog.stop()
    assert prog.next_window() is None and prog.given() == 0
    prog.resume()
    ws = _drain(prog, [])
    assert prog.finished()
    _fd_check(ws)


# --------------------------------------------------------------------------- append
@pytest.mark.parametrize(("text", "whole"), MODES)
@pytest.mark.parametrize("at", [2, None])
def test_append_extends_the_program_from_rest_at_its_last_point(text, whole, at):
    prog = _program(text, whole)
    ws = _take(prog, [], at) if at is not None else _drain(prog, [])
    end_before = len(ws)
    k = prog.given()
    effect = prog.append(parse_points(MORE))
    last = parse_points(text).points[-1].name
    assert effect.kind == CommandKind.APPEND and effect.sample == k and f"after point {last}" in effect.detail
    _drain(prog, ws)
    prog.close()
    assert prog.finished() and len(ws) > end_before
    _fd_check(ws)
    pos = _cat(ws, "pos")
    np.testing.assert_allclose(pos[-1], [0.0, 0.08, -1.43], atol=1e-12)
    np.testing.assert_allclose(ws[-1].task.q45[-1], np.radians([0, -5]), atol=1e-12)
    assert np.linalg.norm(pos - [0.08, 0.02, -1.40], axis=1).min() < 1e-6
    _at_rest(ws[-1])


# --------------------------------------------------------------------------- retarget
@pytest.mark.parametrize(("text", "whole"), MODES)
@pytest.mark.parametrize("at", [0, 3, 7])
def test_retarget_stops_on_the_path_and_reaches_the_new_points(text, whole, at):
    prog = _program(text, whole)
    ws = _take(prog, [], at)
    k = prog.given()
    prog.append(parse_points(MORE))                  # replaced too: not yet given
    effect = prog.retarget(parse_points(OTHER))
    assert effect.kind == CommandKind.RETARGET and effect.sample >= k
    _drain(prog, ws)
    prog.close()
    assert prog.finished()
    _fd_check(ws)
    pos = _cat(ws, "pos")
    np.testing.assert_allclose(pos[-1], [0.06, 0.06, -1.42], atol=1e-12)
    np.testing.assert_allclose(ws[-1].task.q45[-1], np.radians([15, 5]), atol=1e-12)
    assert np.linalg.norm(pos - [0.0, 0.08, -1.43], axis=1).min() > 1e-3      # F was replaced
    # until the rest the old path; the rest is a sample at rest
    speed = np.linalg.norm(_cat(ws, "vel"), axis=1)
    rest = effect.sample + int(np.argmax(speed[effect.sample:] == 0.0)) if k else 0
    assert _off_path(text, pos[k:rest + 1]).max() < 1e-9


# --------------------------------------------------------------------------- refusals
BAD = [
    pytest.param("name,x,y,z,q4,q5\nE,0.05,0.05,-0.60,10,0\n", (WindowError,),
                 "append 1 \\(its own times\\): .*out of the robot's reach", id="out-of-reach"),
    pytest.param("name,x,y,z,q4,q5\nE,0.05,0.05,-1.40,,\n", (PointError,), "point E, field q4", id="no-wrist"),
    pytest.param("name,x,y,z,rho,q4,q5\nE,0.05,0.05,-1.40,0.5,,\nF,0.06,0.05,-1.40,0,0,0\n", (PointError,),
                 "append 1: point E, field rho: blend radius 0.5 m reaches past", id="blend-too-large"),
]


@pytest.mark.parametrize(("text", "whole"), MODES[:2])
@pytest.mark.parametrize(("bad", "errors", "match"), BAD)
@pytest.mark.parametrize("command", ["append", "retarget"])
def test_a_bad_command_is_refused_by_name_and_the_motion_continues_identically(text, whole, bad, errors, match,
                                                                               command):
    prog, twin = _program(text, whole, follow=False), _program(text, whole, follow=False)
    if command == "append":
        prog, twin = _program(text, whole), _program(text, whole)
    ws, ref = _take(prog, [], 3), _take(twin, [], 3)
    table = parse_points(bad)
    with pytest.raises(errors, match=match.replace("append 1", f"{command} 1")):
        getattr(prog, command)(table)
    _drain(prog, ws)
    _drain(twin, ref)
    assert len(ws) == len(ref)
    for a, b in zip(ws, ref):
        assert a.offset == b.offset
        for name in TCP:
            assert np.array_equal(getattr(a.task, name), getattr(b.task, name)), name
        assert np.array_equal(a.joint.m, b.joint.m)


def test_a_nan_in_appended_points_is_refused_by_the_parser_naming_the_cell():
    with pytest.raises(InputError, match="row 2, column 'x'"):
        parse_points("name,x,y,z,q4,q5\nE,nan,0.05,-1.40,0,0\n")
    prog = _program()
    with pytest.raises(InputError, match="no points"):
        prog.append(parse_points(MORE).__class__(()))


# --------------------------------------------------------------------------- at random
COMMANDS = st.lists(st.tuples(st.integers(0, 4),
                              st.sampled_from(["stop", "resume", "append", "retarget", "hold"])),
                    min_size=1, max_size=6)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(commands=COMMANDS, mode=st.sampled_from([(GIVEN, 0), (GIVEN, 100), (BLANK, 100)]))
def test_commands_at_random_times_keep_the_stream_c2_within_the_limits(commands, mode):
    text, whole = mode
    prog = _program(text, whole)
    ws: list = []
    target = np.array([p.position for p in parse_points(text).points][-1])
    for gap, command in commands:
        _take(prog, ws, gap)
        k = prog.given()
        if command == "hold":                       # samples at rest, when the program waits
            w = prog.hold(37)
            if w is not None:
                ws.append(w)
                _at_rest(w)
            continue
        if command in ("append", "retarget"):
            try:
                effect = getattr(prog, command)(parse_points(MORE if command == "append" else OTHER))
            except PointError as exc:       # from where it stopped, G's blend may not fit (or reverse)
                assert exc.point == "G" and exc.field == "rho" and str(exc).startswith("retarget"), exc
                continue
            target = np.array([0.0, 0.08, -1.43]) if command == "append" else np.array([0.06, 0.06, -1.42])
        else:
            effect = getattr(prog, command)()
        assert effect.sample >= k and effect.t == effect.sample * CYCLE
    if prog.stopped:
        _drain(prog, ws)
        prog.resume()
    prog.close()
    _drain(prog, ws)
    assert prog.finished()
    _fd_check(ws)
    np.testing.assert_allclose(ws[-1].task.pos[-1], target, atol=1e-12)
    _at_rest(ws[-1])


def test_a_hold_keeps_the_pose_at_rest_and_the_commands_go_on_after_it():
    prog = _program()
    assert prog.hold() is None                    # nothing given yet
    ws = _take(prog, [], 2)
    assert prog.hold() is None                    # moving: a window is ready
    prog.stop()
    assert prog.hold() is None                    # stopping
    _drain(prog, ws)
    rest = ws[-1]
    ws.append(prog.hold(7))
    assert ws[-1].offset == rest.offset + rest.samples and ws[-1].samples == 7 and prog.given() == ws[-1].offset + 7
    assert np.array_equal(ws[-1].task.pos, np.repeat(rest.task.pos[-1:], 7, axis=0)) and ws[-1].report.ok
    _at_rest(ws[-1])
    prog.resume()
    _drain(prog, ws)
    ws.append(prog.hold())                        # waiting at the end for appends
    prog.append(parse_points(MORE))
    _drain(prog, ws)
    prog.close()
    assert prog.finished() and prog.hold() is None
    _fd_check(ws)
    np.testing.assert_allclose(ws[-1].task.pos[-1], [0.0, 0.08, -1.43], atol=1e-12)
    with pytest.raises(InputError, match="positive"):
        _program().hold(0)


@pytest.mark.parametrize("whole", [0, 100])
def test_a_stop_during_a_resume_and_a_resume_during_a_stop_take_effect_at_once(whole):
    prog = _program(GIVEN, whole, follow=False)
    ws = _take(prog, [], 3)
    prog.stop()
    _drain(prog, ws)
    prog.resume()
    _take(prog, ws, 1)                            # into the resume ramp
    k = prog.given()
    effect = prog.stop()
    assert effect.sample == k and "stop ramp" in effect.detail, effect
    _take(prog, ws, 1)                            # into that stop ramp
    k = prog.given()
    effect = prog.resume()
    assert effect.sample == k and effect.kind == CommandKind.RESUME, effect
    _drain(prog, ws)
    assert prog.finished()
    _fd_check(ws)
    assert _off_path(GIVEN, _cat(ws, "pos")).max() < 1e-9
    np.testing.assert_allclose(ws[-1].task.pos[-1], _reference(GIVEN, whole)[-1], atol=1e-12)


def test_a_resume_before_the_stop_changed_a_sample_calls_it_off():
    prog, twin = _program(BLANK, follow=False), _program(BLANK, follow=False)
    ws, ref = _take(prog, [], 1), _take(twin, [], 1)
    effect = prog.stop()
    assert effect.sample > prog.given()           # the path at its jerk limit: the ramp starts later
    assert "called off" in prog.resume().detail and not prog.stopped
    _drain(prog, ws)
    _drain(twin, ref)
    np.testing.assert_allclose(_cat(ws, "pos"), _cat(ref, "pos"), rtol=0, atol=1e-12)
    _fd_check(ws)


def test_an_append_planned_aside_is_planned_again_when_the_end_changed_meanwhile():
    prog = _program()
    ws = _take(prog, [], 2)
    planned = prog.plan_append(parse_points(OTHER))     # from A, the program's end
    assert prog.given() == ws[-1].offset + ws[-1].samples and "after point A" in prog.append(parse_points(MORE)).detail
    assert "after point F" in prog.take_append(planned).detail      # planned again from F
    _drain(prog, ws)
    prog.close()
    assert prog.finished()
    _fd_check(ws)
    pos = _cat(ws, "pos")
    np.testing.assert_allclose(pos[-1], [0.06, 0.06, -1.42], atol=1e-12)
    assert np.linalg.norm(pos - [0.0, 0.08, -1.43], axis=1).min() < 1e-6        # F on the way
