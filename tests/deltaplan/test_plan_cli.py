"""`deltaplan plan` end to end: files, summary, exit codes."""
import json
import subprocess
import sys

import numpy as np
import pytest

from shared import kinematics as kin
from shared.config import load_robot
from shared.csvio import read_table

from deltaplan.cli import main
from tests.conftest import example

THESIS = ["--v-max", "0.05", "--a-max", "0.2", "--j-max", "0.4"]


@pytest.fixture(scope="module")
def pick(tmp_path_factory):
    out = tmp_path_factory.mktemp("pick")
    rc = main(["plan", example("pick_and_place.csv"), "-o", str(out), *THESIS, "--plot"])
    return rc, out


def test_pick_and_place_plans_and_writes_every_file(pick, capsys):
    rc, out = pick
    assert rc == 0
    for name in ("trajectory.csv", "machine.csv", "report.json", "path.png", "tcp.png", "joints.png"):
        assert (out / name).stat().st_size > 0
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] is True and report["violations"] == []
    assert [s["name"] for s in report["segments"]] == ["Line A-B", "Blend at B", "Line B-C", "Blend at C",
                                                       "Line C-D"]
    assert report["cycle"] == 0.001
    traj = read_table(out / "trajectory.csv")
    assert traj.header[:3] == ("t", "segment", "x") and traj.header[-1] == "ddq5"
    assert len(traj.rows) == report["samples"]
    t = traj.floats("t")
    assert np.allclose(np.diff(t), 0.001, atol=1e-12)
    machine = read_table(out / "machine.csv")
    assert machine.header == ("t", "m1", "m2", "m3", "m4", "m5", "dm1", "dm2", "dm3", "dm4", "dm5")


def test_written_joints_reproduce_the_written_tcp(pick):
    _, out = pick
    traj = read_table(out / "trajectory.csv")
    q = np.column_stack([traj.floats(f"q{i}") for i in range(1, 6)])
    xyz = np.column_stack([traj.floats(c) for c in "xyz"])
    fk = kin.forward(q, load_robot())
    assert np.abs(fk.tcp - xyz).max() < 1e-9


def test_limit_violation_exits_3_and_names_the_segment(tmp_path, capsys):
    """With --strict the arc keeps its given jerk along the path: the TCP jerk breaks 2 m/s^3
    and the value the planner would have lowered is named (without --strict: exit 0, lowered)."""
    rc = main(["plan", example("arc_and_wrist.csv"), "-o", str(tmp_path), "--v-max", "0.1", "--a-max", "0.5",
               "--j-max", "2", "--strict"])
    assert rc == 3
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["ok"] is False
    jerk = [v for v in report["violations"] if v["check"] == "tcp_jerk"]
    assert jerk and jerk[0]["segment"] == "Arc B-C-D" and jerk[0]["value"] > jerk[0]["limit"] == 2.0
    strict = [v for v in report["violations"] if v["check"] == "strict"]
    assert any(v["segment"] == "Arc B-C-D" and "jerk along the path 2 ->" in v["message"] for v in strict)
    out = capsys.readouterr().out
    assert "violation" in out
    assert out.splitlines()[-1].startswith("hint: --strict keeps the given values in ")
    assert "Arc B-C-D" in out.splitlines()[-1]
    rc = main(["plan", example("arc_and_wrist.csv"), "-o", str(tmp_path / "lowered"), "--v-max", "0.1",
               "--a-max", "0.5", "--j-max", "2"])
    assert rc == 0
    assert "lowered: Arc B-C-D: jerk along the path 2 -> " in capsys.readouterr().out


def test_work_zone_violation_is_reported(tmp_path):
    pts = tmp_path / "p.csv"
    pts.write_text("name,x,y,z,q4,q5\nA,0,0,-1.40,0,0\nB,0,0,-1.55,0,0\n")  # E goes below the conveyor
    rc = main(["plan", str(pts), "-o", str(tmp_path / "o"), *THESIS])
    assert rc == 3
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert {v["check"] for v in report["violations"]} == {"workzone"}
    assert "conveyor" in report["violations"][0]["axis"]


@pytest.mark.parametrize("body, fragment", [
    ("name,x,y,z,q4,q5\nA,0,0,-1.4,0,0\nB,0.1,0,abc,0,0\n", "row 3, column 'z'"),
    ("name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0.01,0,0\nB,0.1,0,-1.4,0,0,0\n", "point A, field rho"),
])
def test_bad_points_file_one_line_exit_2(tmp_path, body, fragment):
    pts = tmp_path / "p.csv"
    pts.write_text(body)
    proc = subprocess.run([sys.executable, "-m", "deltaplan", "plan", str(pts), "-o", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and fragment in proc.stderr and "Traceback" not in proc.stderr


def _square_laps(n: int, fastest_cols: bool = False) -> str:
    """``n`` points round a 3 cm square, a 5 mm blend at each corner: valid, n as large as asked."""
    square = [(0.0, 0.0), (0.03, 0.0), (0.03, 0.03), (0.0, 0.03)]
    rows = ["name,x,y,z,rho,q4,q5,v"]
    for i in range(n):
        x, y = square[i % 4]
        end = i in (0, n - 1)
        rows.append(f"P{i},{x},{y},-1.4,{0 if end else 0.005},{-45 if end else ''},"
                    f"{0 if end else ''},{'' if end else 0.45}")
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("body, args, fragment", [
    # one point more than a request may have: refused before any work (shared.limits)
    (_square_laps(1001), [], "1001 points, more than the 1000 a run may have (max_points)"),
    # blended points with v_blend blank: the planner optimises their speeds
    (_square_laps(51), [], "51 points with speeds left blank, more than the 50 a run may have "
                           "(max_fastest_points)"),
    # 900 points, rest to rest: 899 legs of at least cbrt(32 x 0.03 m / 20 m/s^3) = 0.363 s
    # (jerk alone) = 326 s > 230 s
    (_square_laps(900).replace(",0.005,", ",0,").replace(",0.45\n", ",\n"), ["--j-max", "20"],
     "more than the 230000 samples of 0.001 s (230 s) a run may have (max_samples)"),
])
def test_a_plan_larger_than_the_limits_one_line_exit_2(tmp_path, body, args, fragment):
    pts = tmp_path / "p.csv"
    pts.write_text(body)
    proc = subprocess.run([sys.executable, "-m", "deltaplan", "plan", str(pts), "-o",
                           str(tmp_path / "o"), *args], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and fragment in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "o").exists()


def test_bad_limit_option_exit_2(tmp_path):
    assert main(["plan", example("pick_and_place.csv"), "-o", str(tmp_path), "--v-max", "-1"]) == 2


def test_a_ptp_move_whose_tcp_leaves_the_work_zone_exits_3_naming_the_move(tmp_path, capsys):
    """Both ends are in the work zone and the straight line between them is too (as lin it
    plans); the joint move's TCP path sags and point E enters the conveyor's blocked zone."""
    rows = "name,x,y,z,q4,q5,move\nA,0,0.25,-1.5,0,0,\nB,0,-0.25,-1.5,0,0,{}\n"
    (tmp_path / "lin.csv").write_text(rows.format(""))
    (tmp_path / "ptp.csv").write_text(rows.format("ptp"))
    assert main(["plan", str(tmp_path / "lin.csv"), "-o", str(tmp_path / "lin")]) == 0
    capsys.readouterr()
    assert main(["plan", str(tmp_path / "ptp.csv"), "-o", str(tmp_path / "ptp")]) == 3
    out = capsys.readouterr().out.splitlines()
    zone = [line.strip() for line in out if line.strip().startswith("workzone:")]
    assert len(zone) == 1 and "enters the blocked zone 'conveyor'" in zone[0] and "in PTP A-B" in zone[0]
    assert out[-1].startswith("hint: the joint move PTP A-B leaves the reachable zone at (")
    assert out[-1].endswith("add a point between its ends or make it a lin move")
