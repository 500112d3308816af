"""`deltaplan plan --windows SECONDS`: the windowed planner on the command line; its files are
the batch plan's byte for byte, a window that breaks a limit exits 3 leaving no machine.csv."""
from __future__ import annotations

import pytest

from deltaplan.cli import main
from tests.conftest import example
from tests.services.timescaler.test_windows import LAP


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line]


@pytest.mark.parametrize("name", ["pick_and_place.csv", "arc_and_wrist.csv"])
def test_the_windows_write_the_batch_plans_files_byte_for_byte(name, tmp_path, capsys):
    batch, win = tmp_path / "batch", tmp_path / "win"
    assert main(["plan", example(name), "-o", str(batch)]) == 0
    capsys.readouterr()
    (win).mkdir()
    (win / "report.json").write_text("{}")                     # an earlier plan's: removed
    assert main(["plan", example(name), "-o", str(win), "--windows", "0.75"]) == 0
    out = _lines(capsys.readouterr().out)
    for f in ("trajectory.csv", "machine.csv"):
        assert (win / f).read_bytes() == (batch / f).read_bytes(), f
    assert sorted(p.name for p in win.iterdir()) == ["machine.csv", "trajectory.csv"]
    rows = len((batch / "trajectory.csv").read_text().splitlines()) - 1
    windows = [line for line in out if line.startswith("window ")]
    assert len(windows) == -(-rows // 750)
    assert windows[0].startswith("window 0: t = 0.000-0.749 s, 750 samples, limits kept, stop point at ")
    assert out[-1].startswith(f"{len(windows)} windows, ") and out[-1].endswith("machine.csv")
    if name == "arc_and_wrist.csv":                            # planned whole: what the batch lowered
        assert any(line.startswith("lowered: Arc B-C-D: ") for line in out)


def test_a_window_that_breaks_a_limit_exits_3_and_leaves_no_machine_csv(tmp_path, capsys):
    """11 laps (110 segments: timed in windows, as the batch keeps every given speed of so large a
    plan), the last lap's blends too fast for the TCP jerk: the windows before it are written to
    trajectory.csv, the refused one is named, no machine.csv (nor its part)."""
    head, *rows = LAP.strip().splitlines()[1:]
    lap = rows[1:]
    fast = [r.replace("0.15,0.1", "0.3,0.2") for r in lap]
    body = "\n".join([LAP.splitlines()[0], head, rows[0], *(lap * 10), *fast]) + "\n"
    points = tmp_path / "laps.csv"
    points.write_text(body)
    out = tmp_path / "out"
    out.mkdir()
    (out / "machine.csv").write_text("stale\n")
    rc = main(["plan", str(points), "-o", str(out), "--windows", "1"])
    assert rc == 3
    cap = capsys.readouterr()
    err = _lines(cap.err)
    assert len(err) == 1 and err[0].startswith("error: window 40 (t = 40.000-40.999 s): TCP acceleration ")
    assert "exceeds 5 m/s^2 in Blend at B at t = 40." in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["trajectory.csv"]
    assert len((out / "trajectory.csv").read_text().splitlines()) == 1 + 40 * 1000
    assert len([line for line in _lines(cap.out) if line.startswith("window ")]) == 40


@pytest.mark.parametrize("args, fragment", [(["--windows", "0"], "window length must be a positive"),
                                            (["--windows", "0.5", "--plot"], "--plot needs the whole plan")])
def test_a_bad_windows_option_is_one_line_exit_2(args, fragment, tmp_path, capsys):
    assert main(["plan", example("pick_and_place.csv"), "-o", str(tmp_path), *args]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and fragment in err[0]
