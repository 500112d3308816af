"""Limits above the robot's are refused; an infeasible plan says its root cause first.

Issue 17 items 4 and 5, through the command line as a user runs it (subprocesses where the exit
code and the one line on stderr are the point)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from shared import kinematics as kin
from shared.config import load_robot

from deltaplan.cli import main
from tests.conftest import REPO

ROBOT = load_robot()
PICK = str(REPO / "examples" / "pick_and_place.csv")
OUT_OF_REACH = str(REPO / "tests" / "data" / "out_of_reach.csv")


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "deltaplan", *args], capture_output=True, text=True, cwd=REPO)


@pytest.mark.parametrize("option, value, words", [
    ("--a-max", "50", "--a-max 50 m/s^2 is above the robot's TCP limit 10 m/s^2 (tcp.acceleration in rl5_1450.toml)"),
    ("--v-max", "1.6", "--v-max 1.6 m/s is above the robot's TCP limit 1.5 m/s (tcp.velocity in rl5_1450.toml)"),
    ("--j-max", "200.5", "--j-max 200.5 m/s^3 is above the robot's TCP limit 200 m/s^3 (tcp.jerk in rl5_1450.toml)"),
])
def test_an_option_above_the_robots_limit_exits_2_naming_the_robot_files_value(tmp_path, option, value, words):
    proc = _cli("plan", PICK, "-o", str(tmp_path / "o"), option, value)
    assert proc.returncode == 2
    assert proc.stderr == f"error: {words}\n" and proc.stdout == ""
    assert not (tmp_path / "o").exists()                   # refused before anything is written


def test_the_robots_own_limit_is_allowed(tmp_path):
    assert main(["plan", PICK, "-o", str(tmp_path), "--v-max", "0.05", "--a-max", "0.2", "--j-max", "0.4"]) == 0
    # exactly the robot's value is not above it (the plan may break joint limits, but is planned)
    assert main(["plan", PICK, "-o", str(tmp_path / "r"), "--a-max", "10"]) in (0, 3)


def test_a_robot_file_given_is_named_by_its_path(tmp_path):
    robot = tmp_path / "slow.toml"
    robot.write_text((REPO / "shared" / "robots" / "rl5_1450.toml").read_text()
                     .replace("acceleration = 10.0      # m/s^2", "acceleration = 0.1      # m/s^2"))
    proc = _cli("plan", PICK, "-o", str(tmp_path / "o"), "--robot", str(robot))
    assert proc.returncode == 2
    # the file's limits line (a_max 0.2) is above this robot's 0.1
    assert proc.stderr.count("\n") == 1 and "row 2: limits line a_max 0.2 m/s^2 is above the robot's TCP " \
        f"limit 0.1 m/s^2 (tcp.acceleration in {robot})" in proc.stderr


def test_a_points_limit_above_the_robots_exits_2_naming_the_point(tmp_path):
    pts = tmp_path / "p.csv"
    pts.write_text("name,x,y,z,q4,q5,a_max\nA,0,0,-1.40,0,0,\nB,0.1,0,-1.40,0,0,12\n")
    proc = _cli("plan", str(pts), "-o", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert proc.stderr == ("error: point B, field a_max: 12 m/s^2 is above the robot's TCP limit 10 m/s^2 "
                           "(tcp.acceleration in rl5_1450.toml)\n")


def test_the_limits_line_is_used_and_options_override_it(tmp_path):
    assert main(["plan", PICK, "-o", str(tmp_path / "file")]) == 0
    report = json.loads((tmp_path / "file" / "report.json").read_text())
    assert {(s["v_max"], s["a_max"], s["j_max"]) for s in report["segments"]} == {(0.05, 0.2, 0.4)}
    assert report["duration"] == pytest.approx(10.3014, abs=5e-4)           # the thesis's plan
    assert main(["plan", PICK, "-o", str(tmp_path / "opt"), "--j-max", "0.3"]) == 0
    report = json.loads((tmp_path / "opt" / "report.json").read_text())
    assert {(s["v_max"], s["a_max"], s["j_max"]) for s in report["segments"]} == {(0.05, 0.2, 0.3)}


@pytest.mark.parametrize("line, fragment", [
    ("# limits: v_max=0.05 a_max=fast", "row 1, column 'a_max': limits line: a_max='fast' is not a number"),
    ("# limits: v_max=0.05 v_max=0.04", "row 1, column 'v_max': limits line: v_max given twice"),
    ("# limits: speed=0.05", "row 1: limits line: 'speed=0.05' is not one of v_max=VALUE, a_max=VALUE, j_max=VALUE"),
    ("# limits: a_max=-1", "row 1, column 'a_max': limits line: a_max must be a positive number, got -1"),
    ("# limits:", "row 1: limits line: no limits"),
    ("# limits: v_max=0.05\n# limits: a_max=0.1", "row 2: a second limits line (the first is row 1)"),
])
def test_a_bad_limits_line_exits_2_naming_its_row(tmp_path, line, fragment):
    pts = tmp_path / "p.csv"
    pts.write_text(f"{line}\nname,x,y,z,q4,q5\nA,0,0,-1.40,0,0\nB,0.1,0,-1.40,0,0\n")
    proc = _cli("plan", str(pts), "-o", str(tmp_path / "o"))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and fragment in proc.stderr, proc.stderr


# ---------------------------------------------------------------------------------- root cause

@pytest.fixture(scope="module")
def unreachable(tmp_path_factory):
    out = tmp_path_factory.mktemp("oor")
    (out / "machine.csv").write_text("t,m1\n0,0\n")           # a stale file of an earlier plan
    proc = _cli("plan", OUT_OF_REACH, "-o", str(out))
    return proc, out, json.loads((out / "report.json").read_text())


def test_an_unreachable_point_exits_3_without_machine_csv(unreachable):
    proc, out, report = unreachable
    assert proc.returncode == 3 and proc.stderr == ""
    assert not (out / "machine.csv").exists()                 # the stale one is gone too
    assert (out / "trajectory.csv").stat().st_size > 0 and report["ok"] is False
    assert "no machine.csv: the plan breaks a limit" in proc.stdout


def test_reach_comes_first_then_work_zone_positions_and_derivatives(unreachable):
    _, _, report = unreachable
    checks = [v["check"] for v in report["violations"]]
    assert checks[0] == "reach"
    rank = {"reach": 0, "singular": 0, "not_evaluated": 0, "workzone": 1, "joint_position": 2}
    ranks = [rank.get(c, 3) for c in checks]
    assert ranks == sorted(ranks)


def test_the_joint_rates_of_the_unreachable_stretch_are_one_line(unreachable):
    proc, out, report = unreachable
    summary = [v for v in report["violations"] if v["check"] == "not_evaluated"]
    assert len(summary) == 1
    s = summary[0]
    t0, t1 = s["t"], s["t"] + s["value"]
    # the stretch holds every unreachable sample of the path, by an independent IK of trajectory.csv
    traj = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    pos = np.column_stack([traj["x"], traj["y"], traj["z"]])
    q45 = np.column_stack([traj["q4"], traj["q5"]])
    ik = kin.inverse(pos, q45, ROBOT, strict=False)
    bad_t = traj["t"][~ik.ok]
    assert bad_t.size > 1000 and t0 <= bad_t.min() and bad_t.max() <= t1 + 1e-9
    assert s["message"] == (f"A1..A3 velocity, acceleration and jerk not evaluated over the unreachable stretch "
                            f"t = {t0:.3f}-{t1:.3f} s (Line A-B, Blend at B, Line B-C)")
    # no joint rate is listed inside it (before: 289443 rad/s^2 and the like)
    assert not [v for v in report["violations"] if v["check"].startswith("joint_") and v["check"] != "joint_position"
                and t0 <= v["t"] <= t1]
    lines = proc.stdout.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("checks: "))
    assert lines[i + 1].startswith("  reach: the pose is out of the robot's reach")
    assert any(ln.startswith("  not_evaluated: A1..A3 velocity") for ln in lines)


def test_the_hint_names_the_point_to_move_and_how_far(unreachable):
    proc, _, _ = unreachable
    hint = proc.stdout.splitlines()[-1]
    # independent truth: E is h4 + r5 cos q5 above the TCP (q5 = 0) and may not be above the
    # 'shaft stroke' box's floor z_E = -0.75 m; B is at z = -0.70 m
    g = ROBOT.geometry
    edge = -0.75 - g.h4 - g.r5_tcp * math.cos(0.0)
    assert edge == pytest.approx(-1.017)
    assert hint == (f"hint: move point B: its z is {-0.70 - edge:.3f} m above the reachable zone (z at most "
                    f"{edge:.3f} m there; beyond it point E enters the blocked zone 'shaft stroke')")
    # and just below the edge the pose is reachable, E in the zone, every axis in range
    ik = kin.inverse(np.array([[0.0408, -0.0483, edge - 1e-4]]), np.array([[math.radians(-49.8), 0.0]]),
                     ROBOT, strict=False)
    assert ik.ok[0] and np.all(ik.q[0, :3] <= ROBOT.position_max[:3]) and ik.e[0, 2] < -0.75
