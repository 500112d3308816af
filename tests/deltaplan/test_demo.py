"""``deltaplan demo`` as a process: the whole main job on the embedded default (deltaplan up with
router, services, recorder, simulated PLC -- 10x faster than real time -- and gateway), then the
trace from the MCAP recording; and Ctrl-C in the middle of the execution."""
from __future__ import annotations

import re
import signal
import socket

import numpy as np

from shared.csvio import read_table

from tests.conftest import wait_until


def _ports(lines: list[str]) -> tuple[int, int]:
    line = next(x for x in lines if "starting the stack" in x)
    m = re.search(r"router tcp/127\.0\.0\.1:(\d+), simulated PLC opc\.tcp://127\.0\.0\.1:(\d+)", line)
    return int(m.group(1)), int(m.group(2))


def _free(port: int) -> bool:
    """Nothing listens on the port (a connection is refused)."""
    with socket.socket() as s:
        s.settimeout(1.0)
        try:
            s.connect(("127.0.0.1", port))
            return False
        except OSError:
            return True


def test_demo_runs_the_main_job_and_leaves_a_recording_with_the_trace(spawn, tmp_path):
    out = tmp_path / "demo"
    demo = spawn.python("-m", "deltaplan", "demo", "--time-scale", "10", "--out", str(out),
                        name="demo")
    assert demo.wait(90) == 0, "\n".join(demo.stdout + demo.stderr)
    text = "\n".join(demo.stdout)
    for needle in ("stack ready", "services alive: kinematics, plc_gateway, recorder, segmenter, "
                   "timescaler", "checks: ok", "uploaded: 10303 samples", "executed: 10303 samples",
                   "deviation (actual vs planned TCP)", "stack stopped", "recording: "):
        assert needle in text, needle
    # 10.3 s of motion at 10x: about a second; progress at 50 Hz or more
    wall = float(re.search(r"executed: 10303 samples in ([\d.]+) s", text).group(1))
    assert 0.9 < wall < 3.0
    # (the 50 Hz requirement is tested in tests/services/plc_gateway; here seven processes
    # share the machine with the test run, and a starved OPC UA round trip bounds the rate)
    rate = float(re.search(r"live progress: \d+ messages at (\d+) Hz", text).group(1))
    assert rate >= 25
    dev = float(re.search(r"max ([\d.]+) mm, RMS", text).group(1))
    assert 0.4 < dev < 0.52           # the 10 ms servo lag at 0.05 m/s: 0.5 mm
    # bars on stderr, plain lines (not a terminal)
    bars = "\n".join(demo.stderr)
    assert "upload   [" in bars and "execute  [" in bars and "\r" not in bars
    # files: the plan, the trace, the recording; the trace again from the recording
    trace = read_table(out / "trace.csv")
    plan = read_table(out / "trajectory.csv")
    assert len(trace.rows) == len(plan.rows) == 10303
    e = np.linalg.norm(np.column_stack([trace.floats(c) - plan.floats(c) for c in "xyz"]), axis=1)
    assert abs(e.max() * 1000 - dev) < 1e-3
    run = re.search(r"run (\S+): planned", text).group(1)
    rec = out / "recordings" / "rl5-1450" / f"{run}.mcap"
    assert rec.is_file() and str(rec) in text
    again = tmp_path / "again.csv"
    cli = spawn.python("-m", "deltaplan", "trace", run, "--recordings", str(out / "recordings"),
                       "-o", str(again), name="trace")
    assert cli.wait(30) == 0, "\n".join(cli.stderr)
    assert (again.read_text() == (out / "trace.csv").read_text())
    assert any("deviation (actual vs planned TCP): max" in x for x in cli.stdout)
    # nothing left listening
    zport, pport = _ports(demo.stdout)
    assert _free(zport) and _free(pport)


def test_ctrl_c_during_the_execution_aborts_the_run_and_stops_the_stack(spawn, tmp_path):
    demo = spawn.python("-m", "deltaplan", "demo", "--time-scale", "2", "--out",
                        str(tmp_path / "demo"), name="demo")
    demo.wait_line(r"^execute  \[", timeout=60, stream="stderr")
    demo.popen.send_signal(signal.SIGINT)
    assert demo.wait(30) == 130
    err = "\n".join(demo.stderr)
    assert "sent Abort for run" in err and ": aborted: interrupted (Ctrl-C)" in err
    out = "\n".join(demo.stdout)
    assert "demo: interrupted" in out and "stack stopped" in out
    zport, pport = _ports(demo.stdout)
    wait_until(lambda: _free(zport) and _free(pport), timeout=10, what="the ports to be free")


def test_progress_bar_redraws_in_place_on_a_terminal_and_prints_quarters_elsewhere():
    import io

    from deltaplan.execution import ProgressBar
    tty = io.StringIO()
    bar = ProgressBar("upload", tty, tty=True, interval=0.0, width=10)
    for k in range(11):
        bar.update(k / 10, f"{k} of 10")
    bar.message("connection lost")
    bar.close("done")
    text = tty.getvalue()
    assert text.count("\r") >= 11 and text.endswith("\n") and text.count("\n") == 2
    assert text.rstrip().endswith("upload   [##########] 100.0%  done")
    assert "\rconnection lost\n\rupload   [" in text      # the line, then the bar again
    plain = io.StringIO()
    bar = ProgressBar("execute", plain, tty=False, width=10)
    for k in range(101):
        bar.update(k / 100)
    bar.close("t = 10.30 s")
    lines = plain.getvalue().splitlines()
    assert "\r" not in plain.getvalue()
    assert [ln.split("]")[1].split("%")[0].strip() for ln in lines] == ["0.0", "25.0", "50.0",
                                                                        "75.0", "100.0"]


def test_a_sigkilled_demo_leaves_no_process_of_its_stack(spawn, tmp_path):
    """Issue 11, item 7: the demo's own ``up`` and everything below it stop when the demo is
    SIGKILLed (shared.lifetime: the kernel's SIGTERM, the parent watches)."""
    import os

    from tests.deltaplan.test_supervisor import _descendants, _gone
    demo = spawn.python("-m", "deltaplan", "demo", "--time-scale", "2", "--out",
                        str(tmp_path / "demo"), name="demo")
    demo.wait_line(r"^demo: stack ready", timeout=90, stream="stdout")
    stack = _descendants(demo.pid)
    assert len(stack) >= 7, stack          # up, router, recorder, 3 stages, PLC, gateway
    os.kill(demo.pid, signal.SIGKILL)
    demo.wait(10)
    wait_until(lambda: all(_gone(p) for p in stack), timeout=10, interval=0.05,
               what=f"the demo's processes {stack} gone")
    zport, pport = _ports(demo.stdout)
    assert _free(zport) and _free(pport)
