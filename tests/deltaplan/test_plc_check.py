"""``deltaplan plc-check`` against the real simulated PLC (``python -m services.plc_sim`` as its own
process, OPC UA on loopback, time scale 4): every clause passes, the motion ones only with
``--allow-motion`` and a confirmation; a simulator broken on purpose (its hidden ``--break``)
fails naming the clause (exit 3); no PLC exits 4; bad arguments exit 2.  "Nothing moved" is read
back from the simulator itself: its trace count, state and actual positions."""
from __future__ import annotations

import asyncio
import json
import os
import pty
import signal
import subprocess
import sys

import numpy as np
import pytest

from shared.bus import free_port
from shared.plc_interface import PlcState

from services.plc_gateway.client import PlcClient
from services.plc_gateway.conformance import CLAUSES, MOTION_CLAUSES
from tests.conftest import REPO, Spawner, child_env

SCALE = "4"


def start_sim(spawner: Spawner, *extra: str) -> str:
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    sim = spawner.python("-m", "services.plc_sim", "--plc-endpoint", url, "--insecure",
                         "--time-scale", SCALE, *extra, name="plc_sim")
    sim.wait_line(r"^plc_sim ready", timeout=30, stream="stdout")
    return url


@pytest.fixture(scope="module")
def plc():
    spawner = Spawner()
    try:
        yield start_sim(spawner)
    finally:
        spawner.close()


def check(url: str, *args: str, stdin=subprocess.DEVNULL) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deltaplan", "plc-check", url, "--insecure", *args],
                          cwd=str(REPO), env=child_env(), capture_output=True, text=True,
                          timeout=120, stdin=stdin)


def results(proc: subprocess.CompletedProcess) -> dict[str, dict]:
    return {r["clause"]: r for r in json.loads(proc.stdout)}


def snapshot(url: str) -> tuple[PlcState, int, np.ndarray]:
    """The simulator's state, trace count and actual positions, read over OPC UA."""
    async def read():
        async with PlcClient(url) as c:
            st = await c.status()
            return st.state, st.trace_count, st.actual_positions
    return asyncio.run(read())


def test_every_clause_passes_against_the_simulator(plc):
    proc = check(plc, "--allow-motion", "--yes", "--json")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = results(proc)
    assert list(rows) == [c.name for c in CLAUSES]
    assert {c: r["verdict"] for c, r in rows.items() if r["verdict"] != "pass"} == {}
    assert rows["heartbeat-watchdog"]["detail"].startswith("Fault ")
    assert rows["trace"]["section"] == "Execution, Stop, trace: Trace"
    state, _, _ = snapshot(plc)
    assert state == PlcState.Idle                           # left Idle


def test_without_allow_motion_the_robot_never_moves(plc):
    before = snapshot(plc)
    proc = check(plc)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in MOTION_CLAUSES:
        line = next(x for x in proc.stdout.splitlines() if x.startswith(name + " "))
        assert " skip " in line and line.endswith("needs --allow-motion"), line
    after = snapshot(plc)
    assert after[0] == PlcState.Idle
    assert after[1] == before[1]                            # no run: the trace is the last one's
    np.testing.assert_array_equal(after[2], before[2])      # the axes did not move


def test_allow_motion_without_a_terminal_or_yes_is_refused_before_connecting(plc):
    before = snapshot(plc)
    proc = check(plc, "--allow-motion")
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: --allow-motion needs a terminal to type MOVE, or --yes"
    assert snapshot(plc)[1] == before[1]


def _on_a_terminal(url: str, typed: str) -> tuple[int, str]:
    """plc-check --allow-motion --only execute-abort with its stdin a pseudo-terminal on which
    ``typed`` was typed; its exit code and its output (stdout and stderr)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "deltaplan", "plc-check", url, "--insecure",
                             "--allow-motion", "--only", "execute-abort"], cwd=str(REPO),
                            env=child_env(), stdin=slave, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    os.close(slave)
    try:
        os.write(master, typed.encode() + b"\n")        # the terminal holds it until it is read
        out, _ = proc.communicate(timeout=60)
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, out


def test_on_a_terminal_motion_needs_the_typed_word(plc):
    before = snapshot(plc)
    code, text = _on_a_terminal(plc, "yes")
    assert code == 2, text
    assert "type MOVE to go on: " in text and "not confirmed (typed 'yes', not MOVE)" in text
    assert snapshot(plc)[1] == before[1]                    # nothing ran
    code, text = _on_a_terminal(plc, "MOVE")
    assert code == 0, text
    assert "execute-abort" in text and " pass " in text


@pytest.mark.parametrize("broken", ["upload-chunks-crc", "partial-upload-not-startable",
                                    "heartbeat-watchdog", "stream-underrun"])
def test_a_broken_simulator_fails_naming_the_clause(broken):
    spawner = Spawner()
    try:
        url = start_sim(spawner, "--break", broken)
        proc = check(url, "--allow-motion", "--yes")
        assert proc.returncode == 3, proc.stdout + proc.stderr
        failed = [x for x in proc.stdout.splitlines() if " FAIL " in x]
        assert len(failed) == 1 and failed[0].startswith(broken + " "), proc.stdout
        assert f"{broken}: FAIL: expected " in proc.stdout
        assert proc.stdout.rstrip().endswith(f"failed: {broken}")
        assert snapshot(url)[0] == PlcState.Idle            # aborted, left Idle
    finally:
        spawner.close()


def test_no_plc_exits_4_and_bad_arguments_exit_2():
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    proc = check(url)
    assert proc.returncode == 4
    assert proc.stderr.strip().splitlines() == [
        f"error: PLC {url} did not answer (connect: ConnectionRefusedError: [Errno 111] Connect "
        f"call failed ('127.0.0.1', {url.rsplit(':', 1)[1]})); gave up after 2 attempts"]
    proc = check(url, "--only", "nope")
    assert proc.returncode == 2 and "--only nope: unknown clause" in proc.stderr
    proc = check("http://x:1")
    assert proc.returncode == 2 and "must look like opc.tcp://HOST:PORT" in proc.stderr


def test_ctrl_c_mid_motion_aborts_and_leaves_the_plc_idle(plc):
    async def interrupt() -> tuple[int, PlcState, int]:
        async with PlcClient(plc) as c:
            proc = subprocess.Popen([sys.executable, "-m", "deltaplan", "plc-check", plc, "--insecure",
                                     "--allow-motion", "--yes", "--only", "progress-rate"],
                                    cwd=str(REPO), env=child_env(), stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
            try:
                loop = asyncio.get_running_loop()
                deadline = loop.time() + 60
                while (await c.state()) != PlcState.Running:      # the motion has started
                    assert loop.time() < deadline and proc.poll() is None, proc.communicate()
                    await asyncio.sleep(0.002)
                proc.send_signal(signal.SIGINT)
                code = await loop.run_in_executor(None, proc.wait, 60)
            finally:
                if proc.poll() is None:
                    proc.kill()
            st = await c.status()
            return code, st.state, st.current_index
    code, state, index = asyncio.run(interrupt())
    assert code == 130
    assert state == PlcState.Idle                           # aborted, not run to the end
    assert index < 1000
