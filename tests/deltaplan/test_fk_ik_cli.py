"""``deltaplan fk`` and ``deltaplan ik``: round trips, passthrough, bad files."""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shared.config import default_robot_text, load_robot
from shared.kinematics import forward, inverse

from deltaplan.cli import main

ROOT = Path(__file__).resolve().parents[2]
ROBOT = load_robot()


def _read(path: Path) -> tuple[list[str], list[list[str]]]:
    rows = list(csv.reader(path.read_text().splitlines()))
    return rows[0], rows[1:]


def _col(path: Path, name: str) -> np.ndarray:
    header, rows = _read(path)
    j = header.index(name)
    return np.array([float(r[j]) for r in rows])


def _task_table(n: int = 25) -> tuple[str, dict[str, np.ndarray]]:
    t = np.linspace(0.0, 3.0, n)
    cols = {
        "x": 0.1 * np.sin(t), "y": 0.08 * np.cos(1.3 * t), "z": -1.3 + 0.1 * np.sin(0.7 * t),
        "q4": np.sin(0.5 * t), "q5": 0.3 * np.cos(t),
        "vx": 0.1 * np.cos(t), "vy": -0.104 * np.sin(1.3 * t), "vz": 0.07 * np.cos(0.7 * t),
        "dq4": 0.5 * np.cos(0.5 * t), "dq5": -0.3 * np.sin(t),
        "ax": -0.1 * np.sin(t), "ay": -0.1352 * np.cos(1.3 * t), "az": -0.049 * np.sin(0.7 * t),
        "ddq4": -0.25 * np.sin(0.5 * t), "ddq5": -0.3 * np.cos(t),
    }
    lines = ["# a comment line", "name,note," + ",".join(cols)]
    for i in range(n):
        cells = ",".join(repr(float(v[i])) for v in cols.values())
        lines.append(f"P{i},\"free, text {i}\",{cells}")
    return "\n".join(lines) + "\n", cols


def test_ik_then_fk_round_trip(tmp_path, capsys):
    text, cols = _task_table()
    src, joints, back = tmp_path / "task.csv", tmp_path / "joints.csv", tmp_path / "back.csv"
    src.write_text(text)
    assert main(["ik", str(src), "-o", str(joints)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "25 rows" in out[0] and str(joints) in out[0]
    header, rows = _read(joints)
    assert header == ["name", "note", *cols, "q1", "q2", "q3", "dq1", "dq2", "dq3",
                      "ddq1", "ddq2", "ddq3"]
    # passthrough: the input cells exactly as they were, text included
    src_rows = list(csv.reader(text.splitlines()[2:]))
    assert [r[: len(src_rows[0])] for r in rows] == src_rows
    # written floats are round-trip exact
    ref = inverse(np.c_[cols["x"], cols["y"], cols["z"]], np.c_[cols["q4"], cols["q5"]], ROBOT)
    np.testing.assert_array_equal(_col(joints, "q2"), ref.q[:, 1])
    # and back: fk replaces x, y, z, vx.. az in place
    assert main(["fk", str(joints), "-o", str(back)]) == 0
    assert "replaced x, y, z, vx, vy, vz, ax, ay, az" in capsys.readouterr().out
    assert _read(back)[0] == header
    for c in ("x", "y", "z"):
        assert np.abs(_col(back, c) - cols[c]).max() < 1e-9
    for c in ("vx", "vy", "vz", "ax", "ay", "az"):
        assert np.abs(_col(back, c) - cols[c]).max() < 1e-9
    assert [r[:2] for r in _read(back)[1]] == [r[:2] for r in src_rows]


def test_fk_positions_only(tmp_path, capsys):
    src, dst = tmp_path / "q.csv", tmp_path / "o.csv"
    src.write_text("q1,q2,q3,q4,q5,extra\n0,0,0,0,0,hello\n0.1,0.2,-0.1,1.0,0.5,\n")
    assert main(["fk", str(src), "-o", str(dst)]) == 0
    assert "added x, y, z" in capsys.readouterr().out
    header, rows = _read(dst)
    assert header == ["q1", "q2", "q3", "q4", "q5", "extra", "x", "y", "z"]
    assert rows[0][:6] == ["0", "0", "0", "0", "0", "hello"] and rows[1][5] == ""
    fk = forward(np.array([[0, 0, 0, 0, 0], [0.1, 0.2, -0.1, 1.0, 0.5]], float), ROBOT)
    np.testing.assert_array_equal(np.c_[_col(dst, "x"), _col(dst, "y"), _col(dst, "z")], fk.tcp)


def test_robot_option_and_empty_table(tmp_path, capsys):
    robot = tmp_path / "tool.toml"
    robot.write_text(default_robot_text().replace("tool_length = 0.0", "tool_length = 0.1"))
    src, dst = tmp_path / "q.csv", tmp_path / "o.csv"
    src.write_text("q1,q2,q3,q4,q5\n0,0,0,0,0\n")
    assert main(["fk", str(src), "-o", str(dst), "--robot", str(robot)]) == 0
    assert _col(dst, "z")[0] == pytest.approx(-1.157 - 0.1, abs=1e-3)
    src.write_text("q1,q2,q3,q4,q5\n")
    assert main(["fk", str(src), "-o", str(dst)]) == 0
    assert "wrote 0 rows" in capsys.readouterr().out
    assert _read(dst) == (["q1", "q2", "q3", "q4", "q5", "x", "y", "z"], [])


GOOD_IK = "x,y,z,q4,q5\n0,0,-1.2,0,0\n"

BAD = [
    # command, file text, expected row, expected column (None: the message says why)
    ("ik", "x,y,q4,q5\n0,0,0,0\n", 1, "z", "missing column"),
    ("ik", "# hdr\nx,y,z,q4,q5\n0,0,-1.2,0,0\n0,0,-1.2,zero,0\n", 4, "q4", "not a number"),
    ("ik", "x,y,z,q4,q5\n0,0,-1.2,0,0\n0,,-1.2,0,0\n", 3, "y", "empty cell"),
    ("ik", "x,y,z,q4,q5\n0,0,-1.2,0,0\n0,0,-1.2,0,0\n\n5,0,-1.2,0,0\n", 5, None, "unreachable"),
    ("ik", "x,y,z,q4,q5,vx,vy,vz,dq4\n0,0,-1.2,0,0,0,0,0,0\n", 1, "dq5", "all or none"),
    ("ik", "x,y,z,q4,q5,ax,ay,az,ddq4,ddq5\n0,0,-1.2,0,0,0,0,0,0,0\n", 1, "ax", "without"),
    ("ik", "x,y,z,q4,q5\n0,0,-1.2,0,inf\n", 2, "q5", "not a finite number"),
    ("fk", "q1,q2,q3,q4,q5\n0,0,0,0,0\n-3,0,0,0,0\n", 3, None, "unreachable"),
    ("fk", "q1,q2,q4,q5\n0,0,0,0\n", 1, "q3", "missing column"),
    ("fk", "q1,q2,q3,q4,q5,ddq1,ddq2,ddq3,ddq4,ddq5\n0,0,0,0,0,0,0,0,0,0\n", 1, "ddq1", "without"),
    ("fk", "q1,q2,q3,q4,q5,dq1,dq2,dq3,dq4,dq5\n0,0,0,0,0,1,1,1,1,x\n", 2, "dq5", "not a number"),
]


@pytest.mark.parametrize("cmd, text, row, column, why", BAD)
def test_bad_file_one_line_exit_2(tmp_path, capsys, cmd, text, row, column, why):
    src, dst = tmp_path / "bad.csv", tmp_path / "out.csv"
    src.write_text(text)
    assert main([cmd, str(src), "-o", str(dst)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    assert f"row {row}" in err and why in err
    if column is not None:
        assert f"column {column!r}" in err
    assert str(src) in err
    assert not dst.exists()


def test_unreachable_row_counts_bad_rows(tmp_path, capsys):
    src = tmp_path / "bad.csv"
    src.write_text("x,y,z,q4,q5\n0,0,-1.2,0,0\n9,0,-1.2,0,0\n0,0,-1.2,0,0\n0,9,-1.2,0,0\n")
    assert main(["ik", str(src), "-o", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "row 3: unreachable" in err and "2 rows bad" in err


def test_subprocess_exit_codes(tmp_path):
    src, dst = tmp_path / "a.csv", tmp_path / "b.csv"
    src.write_text(GOOD_IK)
    ok = subprocess.run([sys.executable, "-m", "deltaplan", "ik", str(src), "-o", str(dst)],
                        cwd=ROOT, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith("ik: wrote 1 row to ")   # one row, singular (shared.plural)
    src.write_text("x,y,z,q4,q5\n0,0,-1.2,0,0\n0,0,-1.2,0,nope\n")
    bad = subprocess.run([sys.executable, "-m", "deltaplan", "ik", str(src), "-o", str(dst)],
                         cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        f"error: {src}, row 3, column 'q5': 'nope' is not a number"]
    assert "Traceback" not in bad.stderr
