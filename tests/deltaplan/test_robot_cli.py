"""``deltaplan robot --urdf``: the URDF of the robot config, read back by yourdfpy (an
independent URDF parser from the registry) and its kinematic tree checked against deltaplan's
own link poses (shared.robot_model) and forward kinematics."""
from __future__ import annotations

import numpy as np
import pytest
import yourdfpy

from shared.config import default_robot_text, load_robot
from shared.kinematics import forward
from shared.robot_model import INDEX, LINK_NAMES, link_poses

from deltaplan.cli import main

ROBOT = load_robot()


def _load(path) -> yourdfpy.URDF:
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    assert urdf.validate(), urdf.errors
    return urdf


def test_urdf_validates_and_its_revolute_joints_move_the_links_as_the_kinematics(tmp_path, capsys):
    out = tmp_path / "rl5.urdf"
    assert main(["robot", "--urdf", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}: URDF of rl5-1450, {len(LINK_NAMES)} links"
    urdf = _load(out)
    assert urdf.robot.name == "rl5-1450"
    assert set(urdf.link_map) == set(LINK_NAMES)
    kinds = {j.name: j.type for j in urdf.robot.joints}
    assert {k: kinds[k] for k in ("a1", "a2", "a3", "a4", "a5")} == dict.fromkeys(
        ("a1", "a2", "a3", "a4", "a5"), "revolute")
    assert kinds["platform_float"] == kinds["forearm_2b_float"] == "floating"
    a1 = urdf.joint_map["a1"]
    assert (a1.limit.lower, a1.limit.upper) == ROBOT.axes[0].position
    rng = np.random.default_rng(7)
    for q in rng.uniform([-0.8, -0.8, -0.8, -3, -1.2], [1.0, 1.0, 1.0, 3, 1.2], (5, 5)):
        urdf.update_cfg({f"a{i + 1}": float(q[i]) for i in range(5)})
        ours = link_poses(q[None], ROBOT)
        for i in (1, 2, 3):                  # the arms hang on the base: world poses compare
            np.testing.assert_allclose(urdf.get_transform(f"upper_arm_{i}", "base"),
                                       ours.world[0, INDEX[f"upper_arm_{i}"]], atol=1e-12)
        # the wrist chain below the platform, and its end at FK's TCP
        below = np.linalg.inv(ours.world[0, INDEX["platform"]]) @ ours.world[0, INDEX["tcp"]]
        np.testing.assert_allclose(urdf.get_transform("tcp", "platform"), below, atol=1e-12)
        fk = forward(q[None], ROBOT)
        np.testing.assert_allclose(urdf.get_transform("tcp", "platform")[:3, 3] + fk.d[0], fk.tcp[0],
                                   atol=1e-9)


def test_urdf_at_home_places_the_floating_links_where_the_kinematics_does(tmp_path):
    out = tmp_path / "home.urdf"
    assert main(["robot", "--urdf", str(out)]) == 0
    urdf = _load(out)
    home = link_poses(np.zeros((1, 5)), ROBOT).world[0]
    for name in ("platform", "forearm_1a", "forearm_3b", "tcp"):
        np.testing.assert_allclose(urdf.get_transform(name, "base"), home[INDEX[name]], atol=1e-12,
                                   err_msg=name)


def test_urdf_of_a_robot_file_with_a_tool_and_to_stdout(tmp_path, capsys):
    robot = tmp_path / "tool.toml"
    robot.write_text(default_robot_text().replace("tool_length = 0.0", "tool_length = 0.05"))
    assert main(["robot", "--robot", str(robot), "--urdf", "-"]) == 0
    out = tmp_path / "tool.urdf"
    out.write_text(capsys.readouterr().out)
    urdf = _load(out)
    tool = urdf.link_map["tool"]
    assert [v.geometry.cylinder.length for v in tool.visuals] == [pytest.approx(0.05)]
    assert urdf.get_transform("tcp", "wrist_a5")[:3, 3] == pytest.approx([0, 0, -0.135 - 0.05])


def test_urdf_unwritable_path_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["robot", "--urdf", str(tmp_path / "no" / "such" / "r.urdf")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cannot write" in err and "r.urdf" in err


def test_urdf_with_a_tool_puts_the_tcp_link_at_the_tools_tcp(tmp_path, capsys):
    robot = tmp_path / "tools.toml"
    robot.write_text(default_robot_text() + "\n[tool.gripper]\noffset = [0.04, -0.015, 0.08]\n"
                     "rpy = [0.2, 0.5235987755982988, -0.4]\n")
    out = tmp_path / "gripper.urdf"
    assert main(["robot", "--robot", str(robot), "--tool", "gripper", "--urdf", str(out)]) == 0
    urdf = _load(out)
    tool = urdf.link_map["tool"]
    assert [v.geometry.cylinder.length for v in tool.visuals] == [pytest.approx(np.linalg.norm([0.04, 0.015, 0.08]))]
    gripper = load_robot(robot).with_tool("gripper")
    for q in np.random.default_rng(3).uniform([-0.5, -0.5, -0.5, -3, -1.2], [0.8, 0.8, 0.8, 3, 1.2], (4, 5)):
        urdf.update_cfg({f"a{i + 1}": float(q[i]) for i in range(5)})
        ours = link_poses(q[None], gripper)
        below = np.linalg.inv(ours.world[0, INDEX["platform"]]) @ ours.world[0, INDEX["tcp"]]
        np.testing.assert_allclose(urdf.get_transform("tcp", "platform"), below, atol=1e-12)
        fk = forward(q[None], gripper)
        np.testing.assert_allclose(urdf.get_transform("tcp", "platform")[:3, 3] + fk.d[0], fk.tcp[0], atol=1e-9)
    # the summary lists the tools
    assert main(["robot", "--robot", str(robot), "--tool", "gripper"]) == 0
    assert "tool gripper (selected): offset=[0.04, -0.015, 0.08] m" in capsys.readouterr().out
