"""``deltaplan stream`` against the real simulated PLC (``python -m services.plc_sim`` as its own
process, OPC UA on loopback, ideal axes, its clock at 8x): a streamed run executes exactly the
batch plan's machine setpoints; the dry run writes nothing; a point out of reach is one line
naming it before any motion; Ctrl-C is a path Stop and exit 130; the exit codes; the memory
the streaming allocates does not grow with the program's length.  What moved is read back from
the simulator itself (its trace, state, stream counters)."""
from __future__ import annotations

import asyncio
import contextlib
import io
import signal
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest

from shared.bus import free_port
from shared.config import load_robot
from shared.plc_interface import PlcState, StreamState
from shared.points import read_points
from shared.settings import PlanSettings
from shared.trajectory_check import check

from bench.windows import example_plan, repeat_plan
from deltaplan.commands.stream import _dry_run
from deltaplan.pipeline import plan
from services.plc_gateway.client import ClientConfig, PlcClient
from services.timescaler.windows import WindowPlanner
from tests.conftest import REPO, Spawner, child_env

SCALE = "8"
ROBOT = load_robot()
PICK = "examples/pick_and_place.csv"


@pytest.fixture(scope="module")
def plc():
    spawner = Spawner()
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    try:
        sim = spawner.python("-m", "services.plc_sim", "--plc-endpoint", url, "--insecure", "--servo-tau", "0",
                             "--time-scale", SCALE, name="plc_sim")
        sim.wait_line(r"^plc_sim ready", timeout=30, stream="stdout")
        yield url
    finally:
        spawner.close()


def stream(url: str, points: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deltaplan", "stream", points, "--plc", url, "--insecure", *args],
                          cwd=str(REPO), env=child_env(), capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)


def snapshot(url: str) -> dict:
    """The simulator's state, trace count, stream counters and actual positions, over OPC UA."""
    async def read():
        async with PlcClient(url) as c:
            st = await c.stream_status()
            return {"state": st.state, "stream": st.stream_state, "write": st.write_index, "read": st.read_index,
                    "trace": (await c.status()).trace_count, "actual": st.actual_positions.tolist()}
    return asyncio.run(read())


def trace(url: str) -> np.ndarray:
    async def read():
        async with PlcClient(url) as c:
            return (await c.read_trace())[0]
    return asyncio.run(read())


def test_a_streamed_run_executes_the_batch_plans_machine_setpoints(plc):
    pts = read_points(PICK)
    batch = plan(pts, ROBOT, PlanSettings().with_file_limits(pts.limits)).joint
    proc = stream(plc, PICK, "--execute", "--yes", "--windows", "0.5")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    n = len(batch.t)
    windows = [x for x in lines if x.startswith("window ")]
    assert len(windows) == -(-n // 500)                     # 0.5 s windows at 1 ms
    assert windows[0].startswith("window 0: t = 0.000-0.499 s, 500 samples, planned in ")
    assert windows[0].endswith(" ms, ring 0 of 4000 samples before it")
    assert lines[-1].startswith(f"Done: {n} samples in {len(windows)} windows, first motion after ")
    st = snapshot(plc)
    assert st["state"] == PlcState.Done and st["stream"] == StreamState.Ended and st["write"] == n
    np.testing.assert_array_equal(trace(plc), batch.m)      # ideal axes: the trace is the setpoints, bit for bit


def test_the_dry_run_checks_every_window_and_writes_nothing(plc):
    before = snapshot(plc)
    proc = stream(plc, PICK)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert len([x for x in lines if x.endswith("gate passed (dry run: not written)")]) == 42   # 10 303 / 250
    assert lines[-1].startswith("dry run: 42 windows, 10303 samples, 10.302 s planned and checked against the "
                                "gate; nothing written to the PLC ")
    assert snapshot(plc) == before


def _far(tmp_path) -> str:
    path = tmp_path / "far.csv"
    path.write_text("name,x,y,z,rho,arc,q4,q5,v,v_blend\n"
                    "A,0.08,-0.08,-1.45,0,0,-49.8,0,,\n"
                    "FAR,0.9,-0.08,-1.45,0,0,-49.8,0,,\n")
    return str(path)


def test_a_point_out_of_reach_is_one_line_naming_it_before_any_motion(plc, tmp_path):
    far = _far(tmp_path)
    before = snapshot(plc)
    for extra in ((), ("--execute", "--yes")):
        proc = stream(plc, far, *extra)
        # the path stops at FAR with its wrist given: its pose is checked up front (lazy_segments),
        # before the PLC is asked for anything
        assert proc.returncode == 2, proc.stdout + proc.stderr
        err = proc.stderr.strip()
        assert err == ("error: point FAR, field x: the pose at the end of line A-FAR (the path stops here, the "
                       "wrist as given) is out of the robot's reach")
        after = snapshot(plc)
        assert after["trace"] == before["trace"] and after["actual"] == before["actual"]   # nothing moved
        assert after["state"] == before["state"]            # nor was the PLC asked for anything


def test_exit_codes(plc, tmp_path):
    nobody = stream(f"opc.tcp://127.0.0.1:{free_port()}", PICK)
    assert nobody.returncode == 4 and nobody.stderr.startswith("error: "), nobody.stderr
    bad = stream("http://x", PICK)
    assert bad.returncode == 2 and "opc.tcp://HOST:PORT" in bad.stderr
    unasked = stream(plc, PICK, "--execute")                 # no terminal, no --yes: refused before any work
    assert unasked.returncode == 2
    assert unasked.stderr.strip() == "error: --execute needs a terminal to type MOVE, or --yes"
    above = stream(plc, PICK, "--v-max", "100")
    assert above.returncode == 2 and above.stderr.count("\n") == 1, above.stderr


def _moving(plc: str, tmp_path) -> subprocess.Popen:
    """``deltaplan stream --execute`` of two laps of the small cuboid (45 s), returned once it
    printed window 20 (5 s of program: past the Start, at about 1 s)."""
    loop = tmp_path / "loop.csv"
    rows = (REPO / "examples/cuboid_small.csv").read_text().splitlines()
    header = [r for r in rows if r.startswith("#") or r.startswith("name,")]
    body = [r for r in rows if r and not r.startswith("#") and not r.startswith("name,")]
    loop.write_text("\n".join(header + body + body[1:]) + "\n")
    proc = subprocess.Popen([sys.executable, "-m", "deltaplan", "stream", str(loop), "--plc", plc, "--insecure",
                             "--execute", "--yes"], cwd=str(REPO), env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("window 20:"):
            break
    return proc


def test_ctrl_c_is_a_path_stop_and_exit_130(plc, tmp_path):
    proc = _moving(plc, tmp_path)
    try:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().startswith("interrupted: path Stop (feed hold): the robot at rest at sample "), err
    st = snapshot(plc)
    assert st["state"] == PlcState.Stopped and st["stream"] == StreamState.Stopped
    assert 0 < st["read"] < st["write"]                      # stopped along the path, before its end


def test_a_plc_fault_while_streaming_is_one_line_and_exit_4(plc, tmp_path):
    proc = _moving(plc, tmp_path)
    try:
        proc.send_signal(signal.SIGSTOP)                 # no Heartbeat for 0.5 s: the PLC's watchdog trips
        time.sleep(0.5)
        proc.send_signal(signal.SIGCONT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 4, err
    assert err.count("\n") == 1 and err.startswith("error: Fault at sample "), err
    assert "watchdog" in err.lower(), err
    assert snapshot(plc)["state"] == PlcState.Fault


def _peak(url: str, laps: int) -> int:
    """Peak memory [bytes] allocated (tracemalloc) while the dry run streams ``laps`` laps of the
    small cuboid (15 segments, 22.8 s a lap) in 4 s windows, the segment plan already built."""
    planner = WindowPlanner(repeat_plan(example_plan("cuboid_small.csv", ROBOT), laps), ROBOT, check, 4.0)
    tracemalloc.start()
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            assert asyncio.run(_dry_run(ClientConfig(url), planner, ROBOT)) == 0
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_the_memory_does_not_grow_with_the_program(plc):
    _peak(plc, 7)                                          # a warm-up: the first OPC UA session's caches
    short, long = _peak(plc, 7), _peak(plc, 21)            # 105 and 315 segments: timed, not planned whole
    whole = 21 * 22_767 * 8 * 5 * 8                         # the long program's 8 arrays of (n, 5) floats
    assert long < 1.25 * short + 200_000, (short, long)     # 3x the program, not 3x the memory
    assert long < whole / 20, (long, whole)


class _Lines:
    """The lines of a child's pipe, read in a thread; :meth:`wait` for one that starts so."""

    def __init__(self, pipe) -> None:
        import threading
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, args=(pipe,), daemon=True).start()

    def _read(self, pipe) -> None:
        for line in pipe:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def wait(self, prefix: str, timeout: float = 30.0) -> str:
        with self._cond:
            assert self._cond.wait_for(lambda: any(x.startswith(prefix) for x in self.lines), timeout), (
                prefix, self.lines[-3:])
            return next(x for x in self.lines if x.startswith(prefix))


def _axes_fd_check(q: np.ndarray, cycle: float = 0.001) -> None:
    """Finite differences of joint samples (N, 5) within every axis's limits (A5: its shaft),
    the jerk by 1 % (between samples a ramp's jerk passes its sampled values a little:
    tests/services/timescaler/test_online.py, SLACK)."""
    from shared import kinematics as kin
    axes = np.column_stack([q[:, :4], kin.shaft_v5(q[:, 3], q[:, 4], ROBOT)])
    for n, field, slack in ((1, "velocity", 1e-6), (2, "acceleration", 1e-4), (3, "jerk", 1e-2)):
        d = np.abs(np.diff(axes, n, axis=0)) / cycle ** n
        lim = np.array([getattr(ax, field) for ax in ROBOT.axes])
        assert (d <= lim * (1 + slack) + 1e-6).all(), (field, d.max(axis=0), lim)


def test_follow_appends_points_while_it_moves_and_refuses_a_bad_line(plc, tmp_path):
    """``--follow FILE``: points written to the file while the robot moves are appended (a line
    with the effect); a point out of reach and a NaN are one-line errors and the motion goes on;
    ``end`` ends the program after its last point.  The executed setpoints (the simulator's
    trace) keep every axis limit by finite differences and end at the appended point."""
    from shared import kinematics as kin
    from shared.machine import from_machine
    more = tmp_path / "more.csv"
    more.write_text("name,x,y,z,q4,q5\n")
    proc = subprocess.Popen([sys.executable, "-m", "deltaplan", "stream", PICK, "--plc", plc, "--insecure", "--execute",
                             "--yes", "--follow", str(more)], cwd=str(REPO), env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        out, err = _Lines(proc.stdout), _Lines(proc.stderr)
        out.wait("window 24:")                  # 6 s of program, the ring holds 4 s: the robot moves
        with more.open("a") as f:
            f.write("E,0.05,0.05,-1.40,10,0\nF,0.0,0.08,-1.43,0,-5\n")
        line = out.wait("append: ")
        assert line.startswith("append: 2 points after point D (from rest there), 2 segments; the program now "
                               "ends at point F (at sample "), line
        with more.open("a") as f:
            f.write("G,0.9,0.0,-1.45,0,0\n")
        reach = err.wait("error: ")
        with more.open("a") as f:
            f.write("H,nan,0,-1.4,0,0\n")
        nan = err.wait(f"error: {more}, row 5")
        with more.open("a") as f:
            f.write("end\n")
        assert proc.wait(timeout=60) == 0, (out.lines[-4:], err.lines)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert reach == ("error: append 2: point G, field x: the pose at the end of line F-G (the path stops here, "
                     "the wrist as given) is out of the robot's reach; the motion continues")
    assert nan == f"error: {more}, row 5, column 'x': 'nan' is not a finite number; the motion continues"
    assert len([x for x in err.lines if x]) == 2, err.lines
    assert out.lines[-1].startswith("Done: ")
    assert "follow: end of input: the program ends at its last point" in out.lines
    st = snapshot(plc)
    assert st["state"] == PlcState.Done and st["stream"] == StreamState.Ended
    q, _ = from_machine(trace(plc), ROBOT)
    assert q.shape[0] == st["write"]
    _axes_fd_check(q)
    target = kin.inverse(np.array([[0.0, 0.08, -1.43]]), np.radians([[0.0, -5.0]]), ROBOT).q
    np.testing.assert_allclose(q[-1], target[0], atol=1e-9)


def test_follow_stdin_in_a_dry_run_appends_and_ends_at_eof(plc):
    before = snapshot(plc)
    proc = subprocess.run([sys.executable, "-m", "deltaplan", "stream", PICK, "--plc", plc, "--insecure", "--follow",
                           "-"], cwd=str(REPO), env=child_env(), capture_output=True, text=True, timeout=120,
                          input="# more points\nname,x,y,z,q4,q5\nE,0.05,0.05,-1.40,10,0\nF,0.0,0.08,-1.43,0,-5\n")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert any(x.startswith("append: 2 points after point D (from rest there)") for x in lines), lines
    assert "follow: end of input: the program ends at its last point" in lines
    windows = [x for x in lines if x.endswith("gate passed (dry run: not written)")]
    assert len(windows) > 42 and lines[-1].startswith(f"dry run: {len(windows)} windows, ")
    assert snapshot(plc) == before
