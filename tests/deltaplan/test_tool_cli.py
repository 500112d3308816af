"""``--tool NAME`` of ``plan``, ``fk`` and ``ik``, and the points file's tool-axis columns: the
planned joints put the tool's TCP on the planned path, bad tools and directions are one-line
errors naming the point (shared/tools.py)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from shared.config import default_robot_text, load_robot
from shared.kinematics import forward
from shared.points import read_points
from shared.settings import PlanSettings
from shared.tools import flange_rotation, tool_axes

from deltaplan.cli import main
from deltaplan.pipeline import plan
from tests.conftest import example

#: a gripper with its TCP beside and below the flange, its axis bent 30 deg about the flange's y
#: (the A5 axis); a probe straight along the swivel arm
TOOLS = """
[tool.gripper]
offset = [0.04, -0.015, 0.08]
rpy = [0.0, 0.5235987755982988, 0.0]

[tool.probe]
offset = [0.0, 0.0, 0.12]
"""


@pytest.fixture
def robot_file(tmp_path) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(default_robot_text() + TOOLS)
    return path


def _table(path: Path) -> dict[str, np.ndarray]:
    rows = list(csv.reader(path.read_text().splitlines()))
    return {name: np.array([float(r[j]) for r in rows[1:]]) for j, name in enumerate(rows[0]) if name != "name"}


def test_fk_of_the_planned_joints_gives_the_planned_tcp_of_a_tool(robot_file):
    robot = load_robot(robot_file).with_tool("gripper")
    # wrist motion along lines, arcs, blends; joint moves (ptp) whose ends are the IK of the tool's TCP
    for name in ("arc_and_wrist.csv", "pick_and_place.csv", "pick_and_place_ptp.csv"):
        result = plan(read_points(example(name)), load_robot(robot_file),
                      PlanSettings(tool="gripper").with_file_limits(read_points(example(name)).limits))
        assert result.report.ok and result.task.tool == "gripper"
        q = result.joint.q
        assert np.abs(forward(q, robot).tcp - result.task.pos).max() < 1e-9
        # independently of the kinematics' tool code: the bare flange plus R_f(q4, q5) t
        flange = forward(q, robot.with_tool(None)).tcp
        offset = np.array(robot.tool.offset)
        tcp = flange + np.einsum("nij,j->ni", np.array([flange_rotation(a, b) for a, b in q[:, 3:]]), offset)
        assert np.abs(tcp - result.task.pos).max() < 1e-9
        # the tool's TCP passes through every stop point (the ends of the joint moves too)
        for p in read_points(example(name)).points:
            if not p.rho and not p.arc:       # the robot stops there: within 1 um of a sample
                assert np.linalg.norm(result.task.pos - p.position, axis=1).min() < 1e-6, (name, p.name)
        # the tool moves the joints: the flange is at least the offset's length off the path
        assert np.linalg.norm(flange - result.task.pos, axis=1).min() > 0.08


def test_plan_with_tool_axis_directions(tmp_path, robot_file, capsys):
    pts = tmp_path / "p.csv"
    pts.write_text("name,x,y,z,rho,q4,q5,axis_x,axis_y,axis_z\n"
                   "A,0,0,-1.35,0,,,0,0,-1\n"
                   "B,0.1,0,-1.35,0.02,,,,,\n"
                   "C,0.1,0.1,-1.3,0,,,0.3,0.2,-1\n"
                   "D,0,0.1,-1.3,0,30,10,,,\n")
    out = tmp_path / "out"
    assert main(["plan", str(pts), "-o", str(out), "--robot", str(robot_file), "--tool", "gripper"]) == 0
    traj = _table(out / "trajectory.csv")
    q = np.column_stack([traj[f"q{k}"] for k in range(1, 6)])
    robot = load_robot(robot_file).with_tool("gripper")
    assert np.abs(forward(q, robot).tcp - np.column_stack([traj["x"], traj["y"], traj["z"]])).max() < 1e-9
    # the bent gripper points straight down at q5 = -30 deg
    assert q[0, 3:] == pytest.approx([0.0, -math.radians(30)], abs=1e-12)
    assert "checks: ok" in capsys.readouterr().out
    # the wrist keyframes the segmenter solved turn the tool's axis to each direction asked for
    keys = plan(read_points(pts), load_robot(robot_file), PlanSettings(tool="gripper")).plan.keyframes
    assert [k.point for k in keys] == [0, 2, 3]
    for key, direction in zip(keys, ((0, 0, -1), (0.3, 0.2, -1))):
        got = tool_axes(np.array([[key.q4, key.q5]]), robot.tool)[0]
        assert np.abs(got - np.array(direction) / np.linalg.norm(direction)).max() < 1e-12


@pytest.mark.parametrize("tool, axis, words", [
    ("probe", "0,0,1", "point B, field axis_x: no q4 / q5 turns tool probe to the axis (0, 0, 1): the direction "
                       "is 180 deg from straight down and needs q5 = 180 deg; A5 reaches -90 to 90 deg"),
    (None, "0.2,0,1", "point B, field axis_x: no q4 / q5 turns the default tool to the axis (0.2, 0, 1)"),
])
def test_a_direction_no_wrist_reaches_is_a_one_line_error_naming_the_point(tmp_path, robot_file, capsys,
                                                                          tool, axis, words):
    pts = tmp_path / "p.csv"
    pts.write_text(f"name,x,y,z,q4,q5,axis_x,axis_y,axis_z\nA,0,0,-1.35,0,0,,,\nB,0.1,0,-1.35,,,{axis}\n")
    args = ["plan", str(pts), "-o", str(tmp_path / "out"), "--robot", str(robot_file)]
    assert main(args + (["--tool", tool] if tool else [])) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("command", ["plan", "fk", "ik"])
def test_an_unknown_tool_is_a_one_line_error(tmp_path, robot_file, capsys, command):
    src = example("adept_cycle.csv") if command == "plan" else str(tmp_path / "in.csv")
    (tmp_path / "in.csv").write_text("q1,q2,q3,q4,q5,x,y,z\n0,0,0,0,0,0,0,-1.3\n")
    assert main([command, src, "-o", str(tmp_path / "out.csv"), "--robot", str(robot_file), "--tool", "grippr"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("error: robot config: tool.grippr: unknown tool (the robot config defines: gripper, probe; "
                   "a tool is a [tool.NAME] table)")


def test_ik_then_fk_with_a_tool_round_trip(tmp_path, robot_file, capsys):
    t = np.linspace(0.0, 2.0, 9)
    cols = {"x": 0.1 * np.sin(t), "y": 0.05 * np.cos(t), "z": -1.3 + 0.05 * t, "q4": np.sin(t), "q5": 0.4 * np.cos(t)}
    src = tmp_path / "tcp.csv"
    src.write_text(",".join(cols) + "\n" + "".join(",".join(repr(float(v[i])) for v in cols.values()) + "\n"
                                                  for i in range(t.size)))
    base = ["--robot", str(robot_file), "--tool", "gripper"]
    assert main(["ik", str(src), "-o", str(tmp_path / "q.csv"), *base]) == 0
    assert main(["fk", str(tmp_path / "q.csv"), "-o", str(tmp_path / "back.csv"), *base]) == 0
    back = _table(tmp_path / "back.csv")
    for c in ("x", "y", "z"):
        assert np.abs(back[c] - cols[c]).max() < 1e-12
    robot = load_robot(robot_file).with_tool("gripper")
    want = tool_axes(np.column_stack([cols["q4"], cols["q5"]]), robot.tool)
    assert np.abs(np.column_stack([back["axis_x"], back["axis_y"], back["axis_z"]]) - want).max() < 1e-15
    # the same joints without the tool: the bare flange, elsewhere
    assert main(["fk", str(tmp_path / "q.csv"), "-o", str(tmp_path / "flange.csv"), "--robot", str(robot_file)]) == 0
    flange = _table(tmp_path / "flange.csv")
    assert "axis_x" not in flange and np.abs(flange["z"] - cols["z"]).min() > 0.01
    capsys.readouterr()


def test_plan_in_windows_with_a_tool_is_the_batch_plan(tmp_path, robot_file, capsys):
    common = [example("pick_and_place_ptp.csv"), "--robot", str(robot_file), "--tool", "gripper"]
    assert main(["plan", *common, "-o", str(tmp_path / "batch")]) == 0
    assert main(["plan", *common, "-o", str(tmp_path / "win"), "--windows", "0.5"]) == 0
    capsys.readouterr()
    for name in ("trajectory.csv", "machine.csv"):
        assert (tmp_path / "win" / name).read_bytes() == (tmp_path / "batch" / name).read_bytes(), name
    # and it is the tool's plan, not the flange's
    assert main(["plan", *common[:3], "-o", str(tmp_path / "bare")]) == 0
    assert (tmp_path / "bare" / "machine.csv").read_bytes() != (tmp_path / "batch" / "machine.csv").read_bytes()


# --------------------------------------------------------------------------- a tools file

def test_a_tools_file_gives_the_same_plan_as_the_robot_configs_tool(tmp_path, robot_file, capsys):
    tools = tmp_path / "tools.toml"
    tools.write_text(TOOLS.replace("gripper", "gripper2").replace("probe", "probe2"))
    src = example("pick_and_place.csv")
    assert main(["plan", src, "-o", str(tmp_path / "config"), "--robot", str(robot_file), "--tool", "gripper"]) == 0
    assert main(["plan", src, "-o", str(tmp_path / "file"), "--tools", str(tools), "--tool", "gripper2"]) == 0
    for name in ("trajectory.csv", "machine.csv"):
        assert (tmp_path / "file" / name).read_bytes() == (tmp_path / "config" / name).read_bytes(), name
    # fk of a tools file's tool, and the summary lists a tools file's tools beside the config's
    (tmp_path / "q.csv").write_text("q1,q2,q3,q4,q5\n0.1,0.2,0.3,0.4,0.5\n")
    for args, out in (([], "a"), (["--robot", str(robot_file)], "b")):
        assert main(["fk", str(tmp_path / "q.csv"), "-o", str(tmp_path / f"{out}.csv"), "--tools", str(tools),
                     "--tool", "probe2", *args]) == 0
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert main(["robot", "--robot", str(robot_file), "--tools", str(tools)]) == 0
    listed = [line.split(":")[0].strip() for line in capsys.readouterr().out.splitlines() if "  tool " in line]
    assert listed == ["tool gripper", "tool probe", "tool gripper2", "tool probe2"]


@pytest.mark.parametrize("text, words", [
    ("[tool.g]\noffset = [0, 0]\n", "tools.toml: tool.g.offset: must be a list of 3 finite numbers"),
    ("[tool.g]\nrpy = [0, 0, 0]\n", "tools.toml: tool.g.offset: missing"),
    ("[frame.g]\norigin = [0, 0, 0]\n", "tools.toml: unknown table 'frame' (a tools file has [tool.NAME] tables)"),
    ("[tool.g\n", "tools.toml: not TOML"),
    ("[tool.gripper]\noffset = [0, 0, 0.1]\n", "robot config: tool.gripper: defined in the robot config and in the "
                                               "tools file"),
])
def test_a_bad_tools_file_is_a_one_line_error_naming_it(tmp_path, robot_file, capsys, text, words):
    tools = tmp_path / "tools.toml"
    tools.write_text(text)
    args = ["plan", example("adept_cycle.csv"), "-o", str(tmp_path / "out"), "--robot", str(robot_file),
            "--tools", str(tools)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_submit_refuses_a_tools_file_naming_where_the_tool_belongs(tmp_path, capsys):
    tools = tmp_path / "tools.toml"
    tools.write_text(TOOLS)
    args = ["submit", example("adept_cycle.csv"), "-o", str(tmp_path / "out"), "--tools", str(tools),
            "--tool", "gripper", "--endpoint", "tcp/127.0.0.1:1"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {tools}: --tools: the services resolve --tool in their own robot config")
    assert len(err.splitlines()) == 1
