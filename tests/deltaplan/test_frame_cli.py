"""``deltaplan frame calibrate|show`` and ``plan --frames`` (deltaplan/commands/frame.py)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shared.frames import Frame, read_frames

from deltaplan.cli import main
from tests.conftest import example


def test_calibrate_prints_the_frame_and_writes_it_into_a_frames_file(tmp_path, capsys):
    true = Frame(name="plate", x=0.05, y=-0.02, z=-1.4, rz=math.radians(30.0))
    o, px, pxy = true.to_base(np.array([[0, 0, 0], [0.1, 0, 0], [0.02, 0.1, 0.0]])).tolist()
    out = tmp_path / "frames.toml"
    def xyz(p):
        return ",".join(map(repr, p))
    args = ["frame", "calibrate", "plate", f"--origin={xyz(o)}", f"--x-point={xyz(px)}", f"--xy-point={xyz(pxy)}",
            "-o", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "[frame.plate]" in text and "# frame: plate origin=0.05,-0.02,-1.4 rpy=0,0,30" in text
    (got,) = read_frames(out)
    assert np.allclose(got.matrix, true.matrix, atol=1e-12) and np.allclose(got.origin, true.origin, atol=1e-15)
    # a second frame is added, the same name replaced
    assert main(["frame", "calibrate", "pallet", "--origin", "0,0,-1.3", "--x-point", "0,0.1,-1.3",
                 "--xy-point=-0.1,0,-1.3", "-o", str(out)]) == 0
    assert main(args) == 0
    assert [f.name for f in read_frames(out)] == ["pallet", "plate"]
    capsys.readouterr()
    assert main(["frame", "show", str(out)]) == 0
    assert "pallet: origin 0, 0, -1.3 m; rpy 0, 0, 90 deg" in capsys.readouterr().out


def test_plan_takes_the_frames_of_a_frames_file(tmp_path, capsys):
    frames = tmp_path / "frames.toml"
    frames.write_text(Frame(name="plate", x=0.05, y=-0.02, z=-1.4, rz=math.radians(30.0)).toml())
    pts = tmp_path / "p.csv"
    pts.write_text("# limits: v_max=0.05 a_max=0.2 j_max=0.4\nname,x,y,z,q4,q5,frame\nA,0,0,-0.05,0,0,plate\n"
                   "B,0.05,0,-0.05,,,plate\nC,0.05,0,-0.05,,,\n")
    assert main(["plan", str(pts), "-o", str(tmp_path / "out"), "--frames", str(frames)]) == 2
    assert "point C" in capsys.readouterr().err          # C in the base frame is far out of reach
    pts.write_text("# limits: v_max=0.05 a_max=0.2 j_max=0.4\nname,x,y,z,q4,q5,frame\nA,0,0,-0.05,0,0,plate\n"
                   "B,0.05,0,-0.05,0,0,plate\n")
    assert main(["plan", str(pts), "-o", str(tmp_path / "out"), "--frames", str(frames)]) == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["ok"] and math.isclose(report["segments"][0]["length"], 0.05, rel_tol=1e-12)


@pytest.mark.parametrize("args, words", [
    (["plan", example("fixture_frame.csv"), "-o", "OUT", "--frames", "MISSING.toml"], "cannot read the frames file"),
    (["frame", "calibrate", "base", "--origin", "0,0,0", "--x-point", "1,0,0", "--xy-point", "0,1,0"],
     "not 'base'"),
    (["frame", "calibrate", "a", "--origin", "0,0,0", "--x-point", "1,0,0", "--xy-point", "2,0,0"],
     "the xy point lies on the x axis"),
])
def test_bad_frames_input_is_a_one_line_error_and_exit_2(tmp_path, capsys, args, words):
    args = [a.replace("OUT", str(tmp_path / "out")).replace("MISSING", str(tmp_path / "missing")) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_a_frame_defined_in_the_file_and_in_a_frames_file_is_refused(tmp_path, capsys):
    frames = tmp_path / "frames.toml"
    frames.write_text(Frame(name="fixture", z=-1.4).toml())
    assert main(["plan", example("fixture_frame.csv"), "-o", str(tmp_path / "out"), "--frames", str(frames)]) == 2
    assert "frame 'fixture' is defined twice" in capsys.readouterr().err


def test_an_unknown_frame_is_named_with_its_point(tmp_path, capsys):
    pts = tmp_path / "p.csv"
    pts.write_text("name,x,y,z,q4,q5,frame\nA,0,0,-1.4,0,0,\nB,0.05,0,-1.4,,,plaet\n")
    assert main(["plan", str(pts), "-o", str(tmp_path / "out")]) == 2
    assert "point B, field frame: unknown frame 'plaet'" in capsys.readouterr().err
