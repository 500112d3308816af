"""A tool through the bus: the stages, started with a robot config that defines tools, plan a
request whose settings name one bit for bit as in process (tool-axis directions solved by the
segmenter service, the Task's tool used by the kinematics service); ``deltaplan submit --tool``
writes the same trajectory as ``deltaplan plan --tool``; a tool the stages' config does not
define comes back as the segmenter's named config error."""
from __future__ import annotations

import numpy as np
import pytest

from shared import bus
from shared.client import RemoteError, submit_points
from shared.config import default_robot_text, load_robot
from shared.points import parse_points
from shared.settings import PlanSettings

from deltaplan.cli import main
from deltaplan.pipeline import plan_points

TOOLS = "\n[tool.gripper]\noffset = [0.04, -0.015, 0.08]\nrpy = [0.0, 0.5235987755982988, 0.0]\n"
STAGES = ("segmenter", "timescaler", "kinematics")
POINTS = ("# limits: v_max=0.2 a_max=1 j_max=5\n"
          "name,x,y,z,rho,q4,q5,axis_x,axis_y,axis_z\n"
          "A,0,0,-1.35,0,,,0,0,-1\n"
          "B,0.1,0,-1.35,0.02,,,,,\n"
          "C,0.1,0.1,-1.3,0,,,0.3,0.2,-1\n"
          "D,0,0.1,-1.3,0,30,10,,,\n")


@pytest.fixture(scope="module")
def tooled(tmp_path_factory):
    from tests.conftest import Spawner, start_router
    path = tmp_path_factory.mktemp("tool") / "robot.toml"
    path.write_text(default_robot_text() + TOOLS)
    robot = load_robot(path)
    spawner = Spawner()
    endpoint, _ = start_router(spawner)
    for name in STAGES:
        spawner.python("-m", f"services.{name}", "--endpoint", endpoint, "--robot", str(path))
    with bus.open_session(endpoint) as s:
        bus.wait_alive(s, robot.name, STAGES, timeout=20)
    yield endpoint, path, robot
    spawner.close()


def test_a_tool_plans_the_same_through_the_bus(tooled):
    endpoint, _, robot = tooled
    points = parse_points(POINTS)
    settings = PlanSettings(tool="gripper").with_file_limits(points.limits)
    local = plan_points(points, robot, settings)
    assert local.report.ok and local.task.tool == "gripper"
    with bus.open_session(endpoint) as s:
        remote = submit_points(s, points, settings, robot.name)
    assert remote.task.tool == "gripper"
    for name in ("t", "pos", "vel", "acc", "jerk", "q45", "dq45"):
        assert np.array_equal(getattr(remote.task, name), getattr(local.task, name)), name
    for name in ("q", "dq", "ddq", "m"):
        assert np.array_equal(getattr(remote.joint, name), getattr(local.joint, name)), name
    assert remote.report.to_dict() == local.report.to_dict()


def test_submit_with_a_tool_writes_the_plans_trajectory(tooled, tmp_path, capsys):
    endpoint, path, _ = tooled
    pts = tmp_path / "p.csv"
    pts.write_text(POINTS)
    common = [str(pts), "--robot", str(path), "--tool", "gripper"]
    assert main(["plan", *common, "-o", str(tmp_path / "plan")]) == 0
    assert main(["submit", *common, "-o", str(tmp_path / "bus"), "--endpoint", endpoint]) == 0
    capsys.readouterr()
    assert (tmp_path / "bus" / "trajectory.csv").read_bytes() == (tmp_path / "plan" / "trajectory.csv").read_bytes()


def test_a_tool_the_stages_do_not_define_is_the_segmenters_config_error(tooled):
    endpoint, _, robot = tooled
    with bus.open_session(endpoint) as s, pytest.raises(RemoteError) as info:
        submit_points(s, parse_points(POINTS), PlanSettings(tool="probe"), robot.name)
    err = info.value
    assert err.stage == "segmenter" and err.code == "config" and err.exit_code == 2
    assert "tool.probe: unknown tool (the robot config defines: gripper;" in str(err)
