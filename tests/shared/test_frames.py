"""Work-object frames (shared/frames.py): the transform against scipy's, a path planned in a frame
against the base-frame path moved by it, calibration from three noisy points, and the errors."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from shared.codec import DecodeError, pack
from shared.config import load_robot
from shared.envelope import encode
from shared.errors import InputError, PointError
from shared.frames import Frame, calibrate, frame_line, merge, parse_frames, rotation, rpy
from shared.plan_messages import PlanRequest
from shared.points import PointTable, in_base, parse_points, read_points
from shared.registry import decode
from shared.settings import PlanSettings

from deltaplan.pipeline import plan
from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
ANGLE = st.floats(-math.pi, math.pi, allow_nan=False)


@given(ANGLE, st.floats(-1.5, 1.5), ANGLE)
def test_the_rotation_is_scipys_extrinsic_xyz_and_rpy_inverts_it(rx, ry, rz):
    r = rotation(rx, ry, rz)
    assert np.allclose(r, Rotation.from_euler("xyz", [rx, ry, rz]).as_matrix(), atol=1e-14)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-14) and np.linalg.det(r) > 0
    assert np.allclose(rotation(*rpy(r)), r, atol=1e-12)


def test_to_base_and_from_base_are_inverse_and_match_scipy():
    f = Frame(name="fx", x=0.1, y=-0.2, z=-1.3, rx=0.1, ry=-0.2, rz=0.7)
    p = np.random.default_rng(1).normal(size=(50, 3)) * 0.1
    expect = Rotation.from_euler("xyz", [0.1, -0.2, 0.7]).apply(p) + [0.1, -0.2, -1.3]
    assert np.allclose(f.to_base(p), expect, atol=1e-15)
    assert np.allclose(f.from_base(f.to_base(p)), p, atol=1e-15)


def test_a_path_in_a_turned_and_shifted_frame_is_the_base_path_moved_by_it():
    """The pick-and-place taught in a frame turned 25 deg about z and shifted: the planned TCP path
    is the base-frame plan moved by the frame (positions by R and the origin, velocity /
    acceleration / jerk by R), sample for sample, with the same timing and wrist motion."""
    base = read_points(example("pick_and_place.csv"))
    f = Frame(name="turned", x=0.02, y=-0.015, z=0.01, rz=math.radians(25.0))
    framed = PointTable(tuple(dataclasses.replace(p, frame="turned") for p in base.points), "framed.csv",
                        base.limits, (f,))
    a, b = plan(base, ROBOT, THESIS), plan(framed, ROBOT, THESIS)
    assert a.report.ok and b.report.ok
    assert np.array_equal(a.task.t, b.task.t) and np.array_equal(a.task.segment, b.task.segment)
    rot = Rotation.from_euler("xyz", [0.0, 0.0, math.radians(25.0)])
    assert np.abs(b.task.pos - (rot.apply(a.task.pos) + [0.02, -0.015, 0.01])).max() < 1e-12
    for name in ("vel", "acc", "jerk"):
        assert np.abs(getattr(b.task, name) - rot.apply(getattr(a.task, name))).max() < 1e-9, name
    assert np.array_equal(a.task.q45, b.task.q45)       # q4 / q5 are the wrist's own angles


def test_a_tilted_frame_moves_the_points_and_plans_within_every_limit():
    table = read_points(example("fixture_frame.csv"))
    (fixture,) = table.frames
    assert fixture.name == "fixture" and math.isclose(math.degrees(fixture.rz), 30.0)
    moved = in_base(table)
    assert all(p.frame is None for p in moved.points)
    for p, q in zip(table.points, moved.points):
        expect = fixture.to_base(p.position) if p.frame else p.position
        assert np.allclose(q.position, expect, atol=1e-15) and (q.q4, q.q5, q.rho) == (p.q4, p.q5, p.rho)
    r = plan(table, ROBOT, PlanSettings().with_file_limits(table.limits))
    assert r.report.ok, r.report.violations[:1]
    # the pocket's corners lie 5 mm above the tilted plate: their distance to it, in base coordinates
    normal = fixture.matrix[:, 2]
    for p in moved.points[1:5]:
        assert math.isclose(float(normal @ (p.position - fixture.origin)), -0.005, abs_tol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-1.5, -1.0), st.floats(-0.3, 0.3),
       st.floats(-0.3, 0.3), ANGLE, st.integers(0, 2**32 - 1))
def test_calibration_recovers_a_known_frame_from_noisy_points(x, y, z, rx, ry, rz, seed):
    """Three points touched 200 mm apart, each within 20 um of its place (a laser tracker's
    order): the frame comes back within 0.1 mm and 0.5 mrad, exactly without noise.  The bound:
    an axis through two points 0.2 m apart, each off by at most 20 um, turns by at most
    2 * 20 um / 0.2 m = 0.2 mrad; x and the xy plane together at most sqrt(2) times that."""
    true = Frame(name="fx", x=x, y=y, z=z, rx=rx, ry=ry, rz=rz)
    local = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.05, 0.2, 0.0]])
    exact = calibrate("fx", *true.to_base(local))
    assert np.allclose(exact.origin, true.origin, atol=1e-15)
    assert np.allclose(exact.matrix, true.matrix, atol=1e-12)
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=(3, 3))                 # directions, then lengths up to 20 um
    noise *= 20e-6 * rng.uniform(0.0, 1.0, (3, 1)) / np.linalg.norm(noise, axis=1, keepdims=True)
    noisy = true.to_base(local) + noise
    got = calibrate("fx", *noisy)
    assert np.linalg.norm(got.origin - true.origin) < 1e-4
    angle = Rotation.from_matrix(got.matrix.T @ true.matrix).magnitude()
    assert angle < 5e-4
    assert np.allclose(got.matrix @ got.matrix.T, np.eye(3), atol=1e-12)   # orthonormal whatever the noise


def test_calibration_refuses_points_that_do_not_fix_a_frame():
    with pytest.raises(InputError, match="the x point is 0.5 mm from the origin"):
        calibrate("fx", (0, 0, -1.4), (0.0005, 0, -1.4), (0, 0.1, -1.4))
    with pytest.raises(InputError, match="the xy point lies on the x axis"):
        calibrate("fx", (0, 0, -1.4), (0.1, 0, -1.4), (0.3, 0.0001, -1.4))


def test_frame_lines_and_files_read_back_exactly():
    f = Frame(name="pallet-2", x=0.125, y=-0.0625, z=-1.375, rx=0.01, ry=-0.02, rz=1.25)
    (back,) = parse_frames(f.toml(), "frames.toml")
    assert back == f
    line = frame_line(f.line())
    assert line is not None and np.allclose(line.matrix, f.matrix, atol=1e-8) and line.origin.tolist() == [
        0.125, -0.0625, -1.375]
    assert frame_line("# limits: v_max=1") is None
    assert frame_line("# frame: plate origin=0,0,-1.4") == Frame(name="plate", z=-1.4)


@pytest.mark.parametrize("text, words", [
    ("# frame:", "no frame"),
    ("# frame: plate", "has no origin"),
    ("# frame: plate origin=0,0", "not three finite numbers"),
    ("# frame: plate origin=0,0,x", "not three numbers"),
    ("# frame: plate origin=0,0,nan", "not three finite numbers"),
    ("# frame: plate origin=0,0,0 rpy=1,2,3 rpy=1,2,3", "rpy given twice"),
    ("# frame: plate origin=0,0,0 scale=2", "is not origin=X,Y,Z or rpy=RX,RY,RZ"),
    ("# frame: 9lives origin=0,0,0", "is not a frame name"),
    ("# frame: base origin=0,0,0", "is the robot's base frame"),
])
def test_a_bad_frame_line_is_refused_naming_the_row(text, words):
    with pytest.raises(InputError, match=words) as err:
        parse_points(f"{text}\nname,x,y,z\nA,0,0,-1.4\n", "p.csv")
    assert "p.csv, row 1" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("text, words", [
    ("frame = 1", "expected \\[frame.NAME\\] tables"),
    ("[tool.x]\n", "unknown table 'tool'"),
    ("[frame.a]\nrpy = [0, 0, 0]\n", "frame.a.origin: missing"),
    ("[frame.a]\norigin = [0, 0]\n", "frame.a.origin: expected three finite numbers"),
    ("[frame.a]\norigin = [0, 0, true]\n", "frame.a.origin: expected three finite numbers"),
    ("[frame.a]\norigin = [0, 0, 0]\nscale = 2\n", "frame.a.scale: unknown key"),
    ("[frame.a\n", "not TOML"),
])
def test_a_bad_frames_file_is_refused_naming_the_field(text, words):
    with pytest.raises(InputError, match=words) as err:
        parse_frames(text, "frames.toml")
    assert str(err.value).startswith("frames.toml: ")


def test_an_unknown_frame_names_the_point_and_the_frames_defined():
    table = parse_points("# frame: plate origin=0,0,-1.4\nname,x,y,z,frame\nA,0,0,-1.4,\nB,0.01,0,0,plaet\n")
    with pytest.raises(PointError) as err:
        in_base(table)
    assert err.value.point == "B" and err.value.field == "frame" and err.value.index == 1
    assert str(err.value) == ("point B, field frame: unknown frame 'plaet' (defined: plate; the base frame is "
                              "'base' or a blank cell)")
    with pytest.raises(InputError, match="frame 'plate' is defined twice"):
        merge(table.frames, table.frames)
    with pytest.raises(InputError, match="column 'frame'"):
        parse_points("name,x,y,z,frame\nA,0,0,-1.4,no way\n")


def test_frames_travel_in_the_plan_request_and_a_forged_one_is_refused():
    table = read_points(example("fixture_frame.csv"))
    msg = PlanRequest.of(table, THESIS, robot=ROBOT.name)
    back = decode(encode(msg))
    assert isinstance(back, PlanRequest) and back.table().frames == table.frames
    assert [p.frame for p in back.table().points] == [p.frame for p in table.points]
    body = msg.to_plain()
    for bad, words in (({"name": "base"}, "base frame"), ({"name": "a b"}, "not a frame name"),
                       ({"x": float("nan")}, "frames.0.x: nan is not finite|frames\\[0\\].x: nan is not finite")):
        forged = pack({**body, "frames": [{**body["frames"][0], **bad}]})
        with pytest.raises(DecodeError, match=words):
            decode(forged)
