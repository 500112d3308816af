"""Tool frames (shared/tools.py): the TCP of a tool with offset and rotation, IK / FK with a tool
and its derivatives, the tool-axis solver, the ``[tool.NAME]`` tables of the robot config."""
from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import kinematics as kin
from shared.config import default_robot_text, load_robot, parse_robot
from shared.errors import ConfigError
from shared.tools import AxisUnreachable, Tool, flange_rotation, solve_axis, tool_axes, tool_axis

ROBOT = load_robot()
G = ROBOT.geometry
A4 = ROBOT.axes[3].position
A5 = ROBOT.axes[4].position


def with_tool(tool: Tool):
    return dataclasses.replace(ROBOT, tools=(tool,)).with_tool(tool.name)


# --------------------------------------------------------------------------- hand-checked cases

def test_a_tool_offset_gives_the_hand_computed_tcp():
    # the flange frame at q4 = 90 deg, q5 = 0: x_f = +y, y_f = +x, z_f = -z (base); the TCP of
    # offset (0.01, 0.02, 0.1) is the flange H_f = D + (0, r4, -h4 - r5) plus 0.01 y + 0.02 x - 0.1 z
    robot = with_tool(Tool("t", (0.01, 0.02, 0.1), (0.3, -0.2, 0.1)))     # the rotation moves no TCP
    w = kin.wrist_offset([[math.pi / 2, 0.0]], robot)[0]
    assert w == pytest.approx([0.02, G.r4 + 0.01, -G.h4 - G.r5 - 0.1], abs=1e-15)
    # at q4 = 0, q5 = 90 deg the flange points along +x: x_f = +z, y_f = -y, z_f = +x
    w = kin.wrist_offset([[0.0, math.pi / 2]], robot)[0]
    assert w == pytest.approx([G.r4 + G.r5 + 0.1, -0.02, -G.h4 + 0.01], abs=1e-15)


def test_the_tool_rotation_turns_the_tool_axis_by_hand():
    # rpy (0, 90 deg, 0): the tool's z is the flange's x; at q = 0 that is base +x, at q5 = 90 deg
    # (flange x turned to +z) straight up; the default tool's axis is the flange's z (down at 0)
    tool = Tool("t", (0.0, 0.0, 0.05), (0.0, math.pi / 2, 0.0))
    assert tool_axis(0.0, 0.0, tool) == pytest.approx([1.0, 0.0, 0.0], abs=1e-15)
    assert tool_axis(0.0, math.pi / 2, tool) == pytest.approx([0.0, 0.0, 1.0], abs=1e-15)
    assert tool_axis(0.0, 0.0, None) == pytest.approx([0.0, 0.0, -1.0], abs=1e-15)
    assert tool_axis(math.pi / 2, math.pi / 4, None) == pytest.approx([0.0, math.sqrt(0.5), -math.sqrt(0.5)])


def test_a_tool_along_the_arm_is_the_geometry_tool_length():
    q45 = np.array([[0.3, -0.4], [-2.0, 1.1], [0.0, 0.0]])
    along = with_tool(Tool("t", (0.0, 0.0, 0.07)))
    long_arm = dataclasses.replace(ROBOT, geometry=dataclasses.replace(G, tool_length=0.07))
    assert np.allclose(kin.wrist_offset(q45, along), kin.wrist_offset(q45, long_arm), atol=1e-15)


def test_the_default_tool_is_the_robot_without_one():
    assert ROBOT.tool is None and ROBOT.with_tool(None) is ROBOT
    robot = with_tool(Tool("t", (0.01, 0.0, 0.0)))
    assert robot.with_tool("t") is robot and robot.with_tool(None).geometry == G


# --------------------------------------------------------------------------- IK / FK with a tool

tools = st.builds(lambda o, r: Tool("t", o, r),
                  st.tuples(*[st.floats(-0.08, 0.08)] * 2, st.floats(-0.05, 0.15)),
                  st.tuples(*[st.floats(-math.pi, math.pi)] * 3))


def _flange_plus_offset(q: np.ndarray, tool: Tool) -> np.ndarray:
    """The TCP as the definition gives it, independent of the kinematics' tool code: FK of the
    bare flange plus R_f(q4, q5) t, one sample at a time."""
    flange = kin.forward(q, ROBOT).tcp
    return np.array([flange[i] + flange_rotation(q[i, 3], q[i, 4]) @ np.array(tool.offset) for i in range(len(q))])


@settings(max_examples=60, deadline=None)
@given(tool=tools, seed=st.integers(0, 2**32 - 1))
def test_fk_and_ik_with_a_tool_round_trip(tool, seed):
    rng = np.random.default_rng(seed)
    n = 8
    q = np.column_stack([rng.uniform(-0.2, 0.6, (n, 3)), rng.uniform(-3.0, 3.0, n), rng.uniform(-1.2, 1.2, n)])
    dq, ddq = rng.uniform(-2, 2, (n, 5)), rng.uniform(-10, 10, (n, 5))
    robot = with_tool(tool)
    fk = kin.forward(q, robot, dq=dq, ddq=ddq, strict=False)
    ok = fk.ok
    assert np.abs(fk.tcp[ok] - _flange_plus_offset(q, tool)[ok]).max(initial=0.0) < 1e-12
    ik = kin.inverse(fk.tcp[ok], q[ok, 3:], robot, vel=fk.tcp_vel[ok], dq45=dq[ok, 3:], acc=fk.tcp_acc[ok],
                     ddq45=ddq[ok, 3:], strict=False)
    good = ik.ok
    assert np.abs(ik.q[good] - q[ok][good]).max(initial=0.0) < 1e-9
    assert np.abs(ik.dq[good] - dq[ok][good]).max(initial=0.0) < 1e-7
    assert np.abs(ik.ddq[good] - ddq[ok][good]).max(initial=0.0) < 1e-5


def test_tcp_derivatives_with_a_tool_match_finite_differences():
    # smooth joint motion q(t) with known derivatives; FK's TCP velocity and acceleration against
    # central differences of FK positions, then IK of that TCP (its jerk by a central difference
    # of FK's acceleration) gives back dq, ddq and dddq
    tool = Tool("t", (0.04, -0.03, 0.09), (0.4, -0.6, 1.0))
    robot = with_tool(tool)
    w = np.array([1.1, 0.9, 1.3, 2.0, 3.0])
    amp = np.array([0.2, 0.25, 0.15, 1.0, 0.6])
    q0 = np.array([0.2, 0.25, 0.3, 0.3, 0.1])

    def joints(t):
        s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        return q0 + amp * s, amp * w * c, -amp * w**2 * s, -amp * w**3 * c

    t = np.linspace(0.0, 2.0, 41)
    h = 1e-4
    q, dq, ddq, dddq = joints(t)
    fk = kin.forward(q, robot, dq=dq, ddq=ddq)
    plus, minus = (kin.forward(joints(t + s)[0], robot, dq=joints(t + s)[1], ddq=joints(t + s)[2]) for s in (h, -h))
    assert np.abs(fk.tcp_vel - (plus.tcp - minus.tcp) / (2 * h)).max() < 1e-6
    assert np.abs(fk.tcp_acc - (plus.tcp_vel - minus.tcp_vel) / (2 * h)).max() < 1e-5
    jerk = (plus.tcp_acc - minus.tcp_acc) / (2 * h)
    ik = kin.inverse(fk.tcp, q[:, 3:], robot, vel=fk.tcp_vel, dq45=dq[:, 3:], acc=fk.tcp_acc, ddq45=ddq[:, 3:],
                     jerk=jerk, dddq45=dddq[:, 3:])
    assert np.abs(ik.q - q).max() < 1e-12
    assert np.abs(ik.dq - dq).max() < 1e-10
    assert np.abs(ik.ddq - ddq).max() < 1e-8
    assert np.abs(ik.dddq - dddq).max() < 1e-4


# --------------------------------------------------------------------------- the tool-axis solver

def test_solve_axis_hand_checked():
    assert solve_axis((0, 0, -1), None, A4, A5) == pytest.approx((0.0, 0.0))
    assert solve_axis((1, 0, -1), None, A4, A5) == pytest.approx((0.0, math.pi / 4))
    # (0, 1, -1): q4 = 90 deg, q5 = 45 deg or q4 = -90 deg, q5 = -45 deg: as near (0, 0), larger q5
    assert solve_axis((0, 2, -2), None, A4, A5) == pytest.approx((math.pi / 2, math.pi / 4))
    # near the previous orientation, the other one
    assert solve_axis((0, 1, -1), None, A4, A5, ref=(-1.5, -0.7)) == pytest.approx((-math.pi / 2, -math.pi / 4))
    # horizontal: on the edge of A5's range, taken
    assert solve_axis((-1, 0, 0), None, A4, A5) == pytest.approx((0.0, -math.pi / 2))
    # a tool bent by 30 deg about the flange's y: straight down needs q5 = -30 deg
    bent = Tool("bent", (0.04, 0.0, 0.08), (0.0, math.radians(30), 0.0))
    assert solve_axis((0, 0, -1), bent, A4, A5) == pytest.approx((0.0, -math.radians(30)))


@settings(max_examples=80, deadline=None)
@given(tool=st.none() | tools, q4=st.floats(-3.0, 3.0), q5=st.floats(-1.5, 1.5))
def test_solve_axis_turns_the_tool_to_every_reachable_direction(tool, q4, q5):
    d = tool_axis(q4, q5, tool)
    s4, s5 = solve_axis(d, tool, A4, A5, ref=(q4, 0.0))
    assert A4[0] <= s4 <= A4[1] and A5[0] <= s5 <= A5[1]
    assert np.abs(tool_axis(s4, s5, tool) - d).max() < 1e-9
    assert np.allclose(tool_axes(np.array([[s4, s5]]), tool)[0], tool_axis(s4, s5, tool), atol=1e-15)


def test_unreachable_directions_name_the_angle():
    with pytest.raises(AxisUnreachable, match=r"180 deg from straight down and needs q5 = 180 deg; A5 reaches "
                                              r"-90 to 90 deg"):
        solve_axis((0, 0, 1), None, A4, A5)
    # a tool turned about the flange's x by 60 deg: its axis keeps 30 deg to the A5 axis' plane
    tilted = Tool("tilted", (0.0, 0.0, 0.1), (math.radians(60), 0.0, 0.0))
    with pytest.raises(AxisUnreachable, match=r"0 deg from straight down; this tool's axis reaches only 60 to "
                                              r"120 deg from it"):
        solve_axis((0, 0, -1), tilted, A4, A5)
    with pytest.raises(AxisUnreachable, match="not a direction"):
        solve_axis((0, 0, 0), None, A4, A5)


# --------------------------------------------------------------------------- the robot config's tables

def _robot(extra: str):
    return parse_robot(tomllib.loads(default_robot_text() + extra))


def test_tool_tables_of_the_robot_config():
    robot = _robot("\n[tool.gripper]\noffset = [0.04, 0, 0.08]\nrpy = [0, 0.5, 0]\n"
                   "[tool.probe]\noffset = [0, 0, 0.1]\n")
    assert [t.name for t in robot.tools] == ["gripper", "probe"]
    assert robot.with_tool("gripper").tool == Tool("gripper", (0.04, 0.0, 0.08), (0.0, 0.5, 0.0))
    assert robot.with_tool("probe").tool.rpy == (0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match=r"^robot config: tool.gripr: unknown tool \(the robot config defines: "
                                          r"gripper, probe;"):
        robot.with_tool("gripr")


@pytest.mark.parametrize("extra, words", [
    ("[tool.g]\nrpy = [0, 0, 0]\n", "tool.g.offset: missing"),
    ("[tool.g]\noffset = [0, 0]\n", "tool.g.offset: must be a list of 3 finite numbers"),
    ("[tool.g]\noffset = [0, 0, 'a']\n", "tool.g.offset: must be a list of 3 finite numbers"),
    ("[tool.g]\noffset = [0, 0, 0]\nlength = 1\n", "tool.g.length: unknown key"),
    ("[tool.1g]\noffset = [0, 0, 0]\n", "tool.1g: not a tool name"),
    ("[tool]\ng = 1\n", "tool.g: must be a table"),
])
def test_bad_tool_tables_name_the_field(extra, words):
    with pytest.raises(ConfigError, match=f"^robot config: {words}"):
        _robot("\n" + extra)


def test_no_tool_gives_the_unknown_tool_error():
    with pytest.raises(ConfigError, match=r"tool.any: unknown tool \(the robot config defines: none;"):
        ROBOT.with_tool("any")


@settings(max_examples=40, deadline=None)
@given(rpy=st.tuples(*[st.floats(-math.pi, math.pi)] * 3), q4=st.floats(-3.0, 3.0), q5=st.floats(-1.5, 1.5))
def test_the_rotations_are_scipys(rpy, q4, q5):
    # independent truth: scipy's extrinsic "xyz" (R = Rz Ry Rx, the frames' convention) and the
    # flange frame Rz(q4) R0 Ry(q5) with R0 = Rx(180 deg)
    from scipy.spatial.transform import Rotation
    assert np.allclose(Tool("t", rpy=rpy).rotation, Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14)
    want = (Rotation.from_euler("z", q4) * Rotation.from_euler("x", math.pi) * Rotation.from_euler("y", q5))
    assert np.allclose(flange_rotation(q4, q5), want.as_matrix(), atol=1e-14)
