"""Inputs the fuzz tests found that raised an undocumented exception, kept as plain tests.

Each names the fuzz test that found it; the fix is in the module under test.
"""
from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from shared.codec import NonFiniteError
from shared.config import default_robot_text, load_robot, parse_robot
from shared.errors import ConfigError

from tests.conftest import example


def _changed(msg, **changes):
    """``dataclasses.replace(msg, **changes)``; a NaN or inf, which the message layer refuses
    since the finiteness rule (construction, hence decoding: NonFiniteError), is set past the
    construction instead, so that the stage's own reader -- the defence in depth -- is what is
    tested."""
    try:
        return dataclasses.replace(msg, **changes)
    except NonFiniteError:
        pass
    out = dataclasses.replace(msg)
    for name, value in changes.items():
        object.__setattr__(out, name, value)
    return out


# --------------------------------------------------------------------------- shared.config
# found by tests/fuzz/test_config_fuzz.py

@pytest.mark.parametrize("data", [
    "\ufeff[robot]\n".encode("utf-16"),   # not UTF-8: was UnicodeDecodeError
    b"\x80",
])
def test_config_file_not_utf8_is_a_config_error(tmp_path, data):
    path = tmp_path / "robot.toml"
    path.write_bytes(data)
    with pytest.raises(ConfigError, match="cannot read"):
        load_robot(path)


def test_config_path_with_nul_is_a_config_error():
    with pytest.raises(ConfigError, match="cannot read"):   # was ValueError: embedded null byte
        load_robot("robot\0.toml")


@pytest.mark.parametrize("old, new, field", [
    ("r0 = 0.330", "r0 = 1" + "0" * 400, "geometry.r0"),            # was OverflowError
    ("sphere_radius = 0.6", "sphere_radius = -1" + "0" * 400, "workzone.sphere_radius"),
    ("sphere_center = [0.0, 0.0, -0.95]", "sphere_center = [0, 0, 1" + "0" * 400 + "]",
     "workzone.sphere_center[2]"),
])
def test_config_integer_too_large_for_a_float_is_a_config_error(tmp_path, old, new, field):
    text = default_robot_text()
    assert old in text
    path = tmp_path / "robot.toml"
    path.write_text(text.replace(old, new))
    with pytest.raises(ConfigError, match="must be( a)? finite") as info:
        load_robot(path)
    assert info.value.field == field


def test_parse_robot_integer_too_large_for_a_float_is_a_config_error():
    data = tomllib.loads(default_robot_text())
    data["geometry"]["r0"] = 10 ** 400
    with pytest.raises(ConfigError, match="geometry.r0: must be finite"):
        parse_robot(data)


@pytest.mark.parametrize("text", [
    "a = 1" + "0" * 5000 + "\n",                        # was ValueError (int() digit limit)
    "a = " + "[" * 100_000 + "]" * 100_000 + "\n",      # was RecursionError
    "a = " + "{b=" * 100_000 + "1" + "}" * 100_000 + "\n",
])
def test_config_toml_that_tomllib_cannot_take_is_a_config_error(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_robot(path)


# --------------------------------------------------------------------------- segmenter: PlanRequest
# found by tests/fuzz/test_messages_fuzz.py: a PlanRequest skipped the points file's cell rules,
# so a NaN v_max reached the Segments output and a negative rho was planned

def _request(**changes):
    from shared.plan_messages import PlanRequest
    from shared.points import read_points
    from shared.settings import PlanSettings
    req = PlanRequest.of(read_points(example("pick_and_place.csv")), PlanSettings())
    points = list(req.points)
    points[1] = _changed(points[1], **changes)
    return dataclasses.replace(req, points=points)


@pytest.mark.parametrize("changes, field", [
    (dict(v_max=float("nan")), "v_max"),          # was: NaN in the Segments output
    (dict(v=float("nan")), "v"),
    (dict(x=float("inf")), "x"),
    (dict(rho=-0.01), "rho"),                     # was: planned
    (dict(a_max=0.0), "a_max"),
    (dict(q5=None), "q5"),
])
def test_plan_request_points_follow_the_points_file_rules(changes, field):
    from shared.config import load_robot
    from shared.errors import PointError

    from services.segmenter.service import handle
    with pytest.raises(PointError) as info:
        handle(_request(**changes), load_robot())
    assert info.value.point == "B" and info.value.field == field


# --------------------------------------------------------------------------- shared.segments
# found by tests/fuzz/test_messages_fuzz.py: SegmentPlan.from_dict (the timescaler's reading of
# a Segments message) let through what the timescaler then failed on with ValueError,
# TypeError, IndexError, AttributeError or OverflowError, or sampled into NaN

def _plan():
    from shared.config import load_robot
    from shared.points import read_points
    from shared.segmenting import build_segments
    from shared.settings import PlanSettings
    return build_segments(read_points(example("arc_and_wrist.csv")), PlanSettings(), load_robot())


def _plan_dict():
    return _plan().to_dict()


def _set(path, value):
    def go(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return go


@pytest.mark.parametrize("mutate, words", [
    (_set(("segments", 0, "v_start"), 10 ** 400), "must be finite"),        # was OverflowError
    (_set(("segments", 0, "v_max"), float("nan")), "must be finite"),
    (_set(("settings",), "x"), "settings must be a map"),                   # was AttributeError
    (_set(("segments", 0, "kind"), "zzz"), "is not one of"),                # was ValueError
    (_set(("segments", 2, "q_from"), None), "needs position, q_from and q_to"),  # was TypeError
    (_set(("segments", 2, "q_to"), [0.1]), "q_to must be a list of 2"),     # was IndexError
    (_set(("segments", 0, "geometry"), None), "needs its geometry"),
    (_set(("segments", 0, "geometry"), [1, 2]), "geometry must be a map"),
    (_set(("keyframes", 0, 1), float("nan")), "must be finite"),            # was NaN in the Task
    (_set(("keyframes", 0, 0), 99), "is not one of the"),                   # was IndexError
    (_set(("segments", 0, "point"), 2 ** 62), "is not one of the"),
    (_set(("segments", 0, "index"), 5), "has index 5"),
    (_set(("segments",), []), "no segments"),                               # was IndexError
    (_set(("settings", "cycle"), None), "settings must give"),              # was TypeError
    (_set(("point_names", 0), 7), "point_names must be strs"),
])
def test_segment_plan_from_dict_raises_input_error(mutate, words):
    from shared.errors import InputError
    from shared.segments import SegmentPlan
    d = _plan_dict()
    assert d["segments"][2]["kind"] == "reorient"
    mutate(d)
    with pytest.raises(InputError, match=words):
        SegmentPlan.from_dict(d)


def test_segment_plan_from_dict_takes_back_to_dict():
    from shared.segments import SegmentPlan
    d = _plan_dict()
    assert SegmentPlan.from_dict(d).to_dict() == d


# --------------------------------------------------------------------------- timescaler: sampling
# found by tests/fuzz/test_pipeline_fuzz.py and test_messages_fuzz.py

HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend,v_max,a_max,j_max\n"


@pytest.mark.parametrize("rows, error, words", [
    # a line of 1000 km: was MemoryError (2.5 GB arrays of 333 million samples); now refused
    # before any work by the segmenter's bound on the duration (shared.limits)
    ("A,0,0,-1.4,0,0,0,0,,,,,\nB,1000000,0,-1.4,0,0,0,0,,,,,\n", "RunTooLargeError",
     "point B: .* more than the 230000 samples"),
    # a speed limit of 1e-300 m/s: was ValueError (maximum allowed size exceeded) / OverflowError
    ("A,0,0,-1.4,0,0,0,0,,,,,\nB,0.1,0,-1.4,0,0,0,0,,,1e-300,,\n", "RunTooLargeError",
     "point B: .* more than the 230000 samples"),
    # a wrist angle of 1e308 degrees: was ValueError (ddq45 not finite) in the kinematics, then a
    # SegmentError (not finite); now the TCP waits for the wrist, which would take 1e17 s
    ("A,0.2065,0,-1.5,0,0,62.9,4.7,,,0.1,,1.0\nB,-0.213,0.203,-1.27,0,0,1e308,-0,,,,1.0,5.0\n",
     "RunTooLargeError", "segment Line A-B: the trajectory would last .* more than 230000 samples"),
])
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the overflow that the check catches
def test_extreme_points_are_a_segment_error(rows, error, words):
    from shared import errors
    from shared.config import load_robot
    from shared.points import parse_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    with pytest.raises(getattr(errors, error), match=words):
        plan_points(parse_points(HEADER + rows), load_robot(), PlanSettings(cycle=0.002))


def test_segments_with_a_tiny_cycle_are_refused_as_too_large():
    """A Segments message whose settings.cycle is 5e-324 s: was OverflowError (ceil of inf); now
    refused before any work by the timescaler's bound on the duration (shared.limits)."""
    from shared.config import load_robot
    from shared.errors import RunTooLargeError
    from shared.plan_messages import Segments

    from services.timescaler.service import handle
    plan = _plan()
    plan = dataclasses.replace(plan, settings=dataclasses.replace(plan.settings, cycle=5e-324))
    with pytest.raises(RunTooLargeError, match="more than the 230000 samples"):
        handle(Segments.of(plan), load_robot())


# --------------------------------------------------------------------------- Task, Joint, Report readers
# found by tests/fuzz/test_messages_fuzz.py: the readers of Task (kinematics stage), Joint and
# Report (the client) raised KeyError / TypeError / IndexError / ValueError on well-typed
# messages that are not a trajectory or a report, or passed NaN on.  The messages are the domain
# types since; their decoding (the construction check) is the reader, and a forgery on the wire
# is refused there with a DecodeError naming the field.

def _planned():
    from shared.config import load_robot
    from shared.plan_messages import PlanRequest
    from shared.points import read_points
    from shared.settings import PlanSettings

    from services.kinematics.service import handle as kinematics
    from services.segmenter.service import handle as segmenter
    from services.timescaler.service import handle as timescaler
    robot = load_robot()
    req = PlanRequest.of(read_points(example("arc_and_wrist.csv")), PlanSettings(cycle=0.01, strict=True))
    task = timescaler(segmenter(req, robot), robot)
    joint, report = kinematics(task, robot)
    return robot, task, joint, report


def _forged(msg, **changes):
    """The wire bytes of ``msg`` with body fields replaced (arrays as array maps, records as
    maps, ``KeyError``: the field removed), forged past every check of the sender."""
    import msgpack

    from shared.codec import array_to_map, pack
    raw = msgpack.unpackb(msg.with_envelope(robot="rl5-1450", only_missing=True).to_msgpack())
    for name, value in changes.items():
        if value is KeyError:
            raw.pop(name)
        else:
            raw[name] = array_to_map(value) if isinstance(value, np.ndarray) else value
    return pack(raw)


@pytest.mark.parametrize("change, words", [
    (lambda t: dict(segment=t.segment + 100), "Task.segment: .* not all in the segment table"),   # IndexError
    (lambda t: dict(segments=[]), "Task.segment: .* not all in the segment table"),              # IndexError
    (lambda t: dict(segments=[{"a": 1}]), r"segments\[0\].index: missing"),                    # TypeError
    (lambda t: dict(segments=[{**t.segments[0].to_plain(), "v_max": [1.0]}]), r"segments\[0\].v_max: expected float"),
    (lambda t: dict(segments=[{**t.segments[0].to_plain(), "index": -1}]), "SegmentInfo.index: must be non-neg"),
    (lambda t: dict(segments=[{**t.segments[0].to_plain(), "j_max": float("nan")}]),
     r"segments\[0\].j_max: nan is not finite"),                           # NaN limit: checked nothing
    (lambda t: dict(pos=t.pos.copy() * float("nan")), r"pos\[0, 0\]: nan is not finite"),     # ValueError
    (lambda t: dict(duration=float("inf")), "duration: inf is not finite"),                  # inf report
    (lambda t: dict(duration=-1.0), "Task.duration: must be non-negative"),
    (lambda t: dict(cycle=0.0), "Task.cycle: must be positive"),
    (lambda t: dict(time_optimal_bound=-1.0), "Task.time_optimal_bound: must be non-negative"),
    (lambda t: dict(time_optimal_bound="soon"), "time_optimal_bound: expected float"),
    (lambda t: dict(adjustments="x"), "adjustments: expected list"),
    (lambda t: dict(adjustments=[{"segment": "A"}]), r"adjustments\[0\].segment_index: missing"),
    (lambda t: dict(adjustments=[{**t.adjustments[0].to_plain(), "given": "fast"}]),
     r"adjustments\[0\].given: expected float"),
    (lambda t: dict(adjustments=[{**t.adjustments[0].to_plain(), "segment_index": -1}]),
     "Adjustment.segment_index: must be non-negative"),
    (lambda t: dict(limits="sideways"), r"limits: expected one of \['vector', 'path'\]"),
    (lambda t: dict(strict=1), "strict: expected bool"),
    (lambda t: dict(cycle=KeyError), "cycle: missing"),
])
def test_a_forged_task_is_refused_naming_the_field(change, words):
    from shared.codec import DecodeError
    from shared.registry import decode
    _, task, _, _ = _planned()
    assert task.adjustments and task.strict
    with pytest.raises(DecodeError, match=words) as info:
        decode(_forged(task, **change(task)))
    assert type(info.value).__name__ in ("DecodeError", "NonFiniteError")


def test_joint_reader_refuses_nan():
    from shared.codec import NonFiniteError
    from shared.registry import decode
    _, _, joint, _ = _planned()
    with pytest.raises(NonFiniteError, match=r"decode: deltaplan.Joint/1 q\[0, 0\]: nan is not finite"):
        decode(_forged(joint, q=joint.q * float("nan")))
    with pytest.raises(NonFiniteError, match=r"dm\[0, 0\]: nan is not finite"):
        _changed(joint, dm=joint.dm * float("nan")).with_envelope(robot="rl5-1450").to_msgpack()


@pytest.mark.parametrize("change, words", [
    (lambda r: dict(ok=KeyError), "ok: missing"),                                              # KeyError
    (lambda r: dict(segments=[1]), r"segments\[0\]: expected a map"),                          # TypeError
    (lambda r: dict(violations=[{}]), r"violations\[0\].check: missing"),                       # KeyError
    (lambda r: dict(violations=[[1]]), r"violations\[0\]: expected a map"),                     # TypeError
    (lambda r: dict(violations=[{**r.violations[0].to_plain(), "message": float("nan")}]),
     r"violations\[0\].message: expected str"),
    (lambda r: dict(violations=[{**r.violations[0].to_plain(), "value": float("nan")}]),
     r"violations\[0\].value: nan is not finite"),
    (lambda r: dict(violations=[{**r.violations[0].to_plain(), "check": "vibes"}]),
     r"violations\[0\].check: expected one of \['reach'"),
    (lambda r: dict(violations=[{**r.violations[0].to_plain(), "sample": -3}]),
     "Violation.sample: must be non-negative"),
    (lambda r: dict(duration=float("nan")), "duration: nan is not finite"),
    (lambda r: dict(peaks={"tcp_jerk": {**r.peaks["tcp_jerk"].to_dict(), "t": float("inf")}}),
     r"peaks.tcp_jerk.t: inf is not finite"),
    # a peak without its ratio used to decode, then break the summary with a KeyError
    (lambda r: dict(peaks={"tcp_jerk": {"value": 1.0, "limit": 2.0, "t": 0.5}}), r"peaks.tcp_jerk.ratio: missing"),
    (lambda r: dict(peaks={"tcp_jerk": {**r.peaks["tcp_jerk"].to_dict(), "value": -1.0}}),
     "Peak.value: must be non-negative"),
    (lambda r: dict(peaks={"tcp_jerk": [1.0]}), r"peaks.tcp_jerk: expected a map"),
    (lambda r: dict(samples=-1), "Report.samples: must be non-negative"),
    (lambda r: dict(bound_ratio=0.0), "Report.bound_ratio: must be positive or None"),
    (lambda r: dict(limits="both"), r"limits: expected one of \['vector', 'path'\]"),
    (lambda r: dict(dict.fromkeys(r._specs, KeyError), report=r.to_dict()), "ok: missing"),  # the old body form
])
def test_a_forged_report_is_refused_naming_the_field(change, words):
    from shared.codec import DecodeError
    from shared.registry import decode
    _, _, _, report = _planned()
    assert report.violations
    with pytest.raises(DecodeError, match=words):
        decode(_forged(report, **change(report)))


def test_readers_take_back_what_the_stages_wrote():
    from shared.joint_trajectory import JointTrajectory
    from shared.registry import decode
    from shared.report import CheckName, Report
    from shared.trajectory import LimitsMeaning, TcpTrajectory
    _, task, joint, report = _planned()
    back_task, back_joint, back_report = (decode(_forged(m)) for m in (task, joint, report))
    assert isinstance(back_task, TcpTrajectory) and back_task == task.with_envelope(robot="rl5-1450")
    assert isinstance(back_joint, JointTrajectory) and np.array_equal(back_joint.q, joint.q)
    assert isinstance(back_report, Report) and back_report.to_dict() == report.to_dict()
    assert back_task.limits is LimitsMeaning.VECTOR and back_task.adjustments == task.adjustments
    assert all(isinstance(v.check, CheckName) for v in back_report.violations)


# --------------------------------------------------------------------------- shared.geometry
# found by tests/fuzz/test_pipeline_fuzz.py: a line between finite points 1e308 m apart had
# length inf (np.linalg.norm overflows); with --fastest its evaluation raised ValueError ('arc
# lengths must be finite') and the time-optimal bound OverflowError (ceil of inf)

@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow, which the check turns into the error
@pytest.mark.parametrize("fastest", [False, True])
def test_a_line_whose_length_overflows_is_a_geometry_error(fastest):
    from shared.config import load_robot
    from shared.errors import GeometryError, PointError
    from shared.geometry import Line
    from shared.points import parse_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    with pytest.raises(GeometryError, match="too long"):
        Line([0.0, 0.0, -1.5], [1e308, 0.0, -1.5])
    rows = "P0,0,0,-1.5,0,0,0,0,,,,,\nP1,1e+308,0,-1.5,0,0,0,0,,,,,\n"
    with pytest.raises(PointError, match="too long") as info:  # the segmenter names the point
        plan_points(parse_points(HEADER + rows), load_robot(), PlanSettings(cycle=0.002, fastest=fastest))
    assert info.value.point == "P1"


# --------------------------------------------------------------------------- shared.codec
# found while measuring memory for tests/fuzz/test_messages_fuzz.py: every msgpack container was
# bounded in length but not their number, so a payload of one-byte empty maps or arrays became
# about 70 bytes of Python objects per byte (8 MiB -> 540 MB in 7.6 s; 64 MiB allowed)

@pytest.mark.parametrize("item", [b"\x90", b"\x80", b"\xc0"], ids=["arrays", "maps", "nils"])
def test_many_small_containers_are_refused_before_they_fill_the_memory(item):
    import struct
    import tracemalloc

    from shared.codec import DecodeError, Limits, unpack
    k = (2 << 20) // 8
    payload = b"\x98" + (b"\xdd" + struct.pack(">I", k) + item * k) * 8   # 8 arrays of 262144
    limits = Limits(max_items=100_000)
    tracemalloc.start()
    try:
        with pytest.raises(DecodeError, match="more than 100000 arrays, maps and their elements"):
            unpack(payload, limits)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 40 << 20          # was about 150 MB for this 2 MiB payload
    # each array and map counts 1 plus its elements: [[], {}] is 5 items
    assert unpack(b"\x92\x90\x80", Limits(max_items=5)) == [[], {}]
    with pytest.raises(DecodeError):
        unpack(b"\x92\x90\x80", Limits(max_items=4))


# --------------------------------------------------------------------------- shared.errors
# found by tests/fuzz/test_messages_fuzz.py (a longer campaign): a point named "\n" in a
# PlanRequest gave a PointError of two lines, against the one-line promise of shared.errors; a
# name from a file or a message could so forge a line of a service's log

@pytest.mark.parametrize("name", ["\n", "A\r\nB", "a\u2028b", "x\x00\x1b[2J", "\x85"])
def test_error_messages_are_one_line_whatever_the_names(name):
    from shared.errors import InputError, PointError
    for err in (PointError(name, "must be positive", field="j_max"),
                InputError("bad", path=name, row=2, column="x")):
        assert len(str(err).splitlines()) == 1 and "\x1b" not in str(err)
    assert PointError(name, "bad").point == name          # the context keeps the name as it is


def test_a_plan_request_point_named_newline_gives_a_one_line_error():
    from shared.config import load_robot
    from shared.errors import PointError

    from services.segmenter.service import handle
    with pytest.raises(PointError) as info:
        handle(_request(name="\n", j_max=0.0), load_robot())
    assert str(info.value) == "point \\n, field j_max: must be positive, got 0"


# --------------------------------------------------------------------------- timescaler --fastest
# found by tests/fuzz/test_pipeline_fuzz.py (a longer campaign): a wrist move of 1e6 degrees
# left the blend speeds that the joint limits allow below the spline NLP's floor (2 % of its
# reference speed), and scipy refused the empty bounds with ValueError ('An upper bound is less
# than the corresponding lower bound')

@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_fastest_with_a_huge_wrist_move_plans():
    from shared.config import load_robot
    from shared.points import parse_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    rows = ("P0,-0.25,0.0712,-1.25,0.0,0,-0.0,1000000.0,,,,,\nP1,0.028,0.0,-1.5,0.01,0,,,0.05,,,,5.0\n"
            "P2,-0.095,-0.0,-1.4577,0.0,0,0.0005,0.6,,,,1.0,\n")
    from shared.errors import RunTooLargeError
    # the TCP waits for the wrist: a million degrees take longer than a plan may last, which
    # is said in one line naming the segment whose wrist span takes that long (the line out of
    # P0, where the wrist starts its million degrees), with no overflow, NaN or other exception
    with pytest.raises(RunTooLargeError,
                       match=r"segment Line P0-P1: the trajectory would last .*max_samples.*this segment takes"):
        plan_points(parse_points(HEADER + rows), load_robot(), PlanSettings(cycle=0.002))


# found by tests/fuzz/test_pipeline_fuzz.py (a longer campaign): with --fastest, lines of 1000 km
# and a wrist move of 1e308 degrees gave S-curves of about 1e306 s, and the local check's sample
# count overflowed math.ceil (OverflowError)

@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_fastest_with_an_endless_law_is_refused_as_too_large():
    from shared.config import load_robot
    from shared.errors import RunTooLargeError
    from shared.points import parse_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    rows = ("P0,0.0,0.0,-1.5,0.0,0,0.0,0.0,,,,,\nP1,1000000.0,0.0,-1.5,0.0,0,,,,,,,\n"
            "P2,0.0,0.0,-1.5,0.0,1,,,,,,,\nP3,1000000.0,0.0,-1.5,0.0,0,1e+308,0.0,,,,,\n")
    with pytest.raises(RunTooLargeError, match="more than the 230000 samples"):
        plan_points(parse_points(HEADER + rows), load_robot(), PlanSettings(cycle=0.002, fastest=True))


# --------------------------------------------------------------------------- S-curve, kinematics
# found by tests/fuzz/test_pipeline_fuzz.py (a longer campaign)

@pytest.mark.parametrize("column", ["a_max", "j_max", "v_max"])
def test_a_subnormal_limit_is_a_segment_error(column):
    """a_max = 5e-324 m/s^2 (a subnormal float): the S-curve's products underflowed to 0 and
    _solve_excess divided 0 by 0 (ZeroDivisionError)."""
    from shared.config import load_robot
    from shared.errors import SegmentError
    from shared.points import parse_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    cells = {"v_max": "", "a_max": "", "j_max": "", column: "5e-324"}
    rows = ("P0,0.0,0.25,-1.5,0.0,0,0.0,0.0,,,,,\n"
            f"P1,0.0,0.0,-1.5,0.0,0,0.0,0.0,,,{cells['v_max']},{cells['a_max']},{cells['j_max']}\n")
    with pytest.raises(SegmentError, match=f"{column} = 5e-324 is too small to plan with"):
        plan_points(parse_points(HEADER + rows), load_robot(), PlanSettings(cycle=0.002))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_joint_values_that_overflow_are_a_kinematics_error():
    """A reorientation at x = 1e308 m: the inverse kinematics' squares overflowed, the joints
    came out NaN, and the report named only the work zone."""
    from shared.config import load_robot
    from shared.errors import KinematicsError
    from shared.points import parse_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    rows = "P0,1e+308,0.0,-1.5,0.0,0,0.0,0.0,,,,,\nP1,1e+308,0.0,-1.5,0.0,0,0.0,1.0,,,,,\n"
    with pytest.raises(KinematicsError, match="q is not finite at 53 samples"):
        plan_points(parse_points(HEADER + rows), load_robot(), PlanSettings(cycle=0.002))
