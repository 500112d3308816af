"""``deltaplan up``: router + services as processes, ready line, restart with back-off, stop."""
import os
import signal
import time

import pytest

from shared import bus

from deltaplan.supervisor import SERVICES, Service, select
from tests.conftest import wait_until

ROBOT = "rl5-1450"


def _gone(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # A zombie still answers kill(0): look at its state.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] == "Z"
    except FileNotFoundError:
        return True


def test_registry_skips_missing_modules_and_filters():
    assert Service("ghost", "services.no_such_service").available() is False
    assert Service("recorder", "services.recorder").available() is True
    names = [s.name for s in SERVICES]
    assert names[0] == "recorder" and {"segmenter", "timescaler", "kinematics", "plc_sim",
                                       "plc_gateway", "console"} <= set(names)
    assert [s.name for s in select(SERVICES, only=["recorder"])] == ["recorder"]
    assert "recorder" not in [s.name for s in select(SERVICES, skip=["recorder"])]
    with pytest.raises(ValueError, match="unknown service 'nope'"):
        select(SERVICES, only=["nope"])


def test_up_prints_ready_restarts_a_killed_service_and_stops_everything(spawn, tmp_path):
    ep = f"tcp/127.0.0.1:{bus.free_port()}"
    up = spawn.python("-m", "deltaplan", "up", "--endpoint", ep, "--recordings",
                      str(tmp_path / "rec"), "--only", "recorder", name="up")
    up.wait_line(r"^ready$", timeout=30, stream="stdout")
    with bus.open_session(ep) as s:
        [info] = [a for a in bus.query_alive(s, ROBOT) if a.service == "recorder"]
        old = info.pid
        os.kill(old, signal.SIGKILL)
        up.wait_line(r"^up: recorder exited with code -9; restarting in 0.5 s$", timeout=10)
        up.wait_line(r"^up: restarted recorder", timeout=10)

        def new_pid():
            pids = [a.pid for a in bus.query_alive(s, ROBOT, timeout=0.5) if a.service == "recorder"]
            return [p for p in pids if p != old]
        [new] = wait_until(new_pid, timeout=15, what="a new recorder")
    router_line = up.wait_line(r"^router ready", timeout=1)
    assert router_line == f"router ready {ep}"
    assert up.stop(signal.SIGINT, timeout=20) == 0
    assert up.stdout == ["ready"]                      # exactly one line on stdout
    assert not any("Traceback" in l for l in up.stderr), up.stderr
    wait_until(lambda: _gone(new), timeout=5, what="recorder gone")
    assert up.stderr[-1] == "up: stopped"


def test_up_fails_with_exit_4_when_the_port_is_taken(spawn, router):
    up = spawn.python("-m", "deltaplan", "up", "--endpoint", router, "--only", "recorder")
    assert up.wait(30) == 4
    assert up.stderr[-1].startswith(f"error: cannot start the Zenoh router on {router}")
    assert up.stdout == []


def test_supervisor_skips_a_module_not_written_yet(tmp_path, capsys):
    import io
    import threading

    from deltaplan.supervisor import Options, Supervisor, recorder_args
    ep = f"tcp/127.0.0.1:{bus.free_port()}"
    opts = Options(endpoint=ep, robot_file=None, robot=ROBOT, recordings=str(tmp_path),
                   plc_endpoint="opc.tcp://127.0.0.1:4840")
    out = io.StringIO()
    sup = Supervisor([Service("ghost", "services.no_such_service"),
                      Service("recorder", "services.recorder", args=recorder_args)], opts, out=out)
    stop = threading.Event()
    t = threading.Thread(target=lambda: sup.run(stop))
    t.start()
    try:
        wait_until(lambda: out.getvalue() == "ready\n", timeout=30, what="ready")
    finally:
        stop.set()
        t.join(30)
    assert not t.is_alive()
    err = capsys.readouterr().err
    assert "up: warning: ghost: no module services.no_such_service.__main__ yet: skipped" in err
    assert [c.name for c in sup.children] == ["recorder"] and not sup.children[0].running()


def _descendants(pid):
    """Every process below ``pid`` (its children's children too), from /proc."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in os.listdir(f"/proc/{p}/task") if os.path.isdir(f"/proc/{p}/task") else ():
            try:
                with open(f"/proc/{p}/task/{task}/children") as f:
                    kids = [int(k) for k in f.read().split()]
            except FileNotFoundError:
                continue
            out += kids
            todo += kids
    return out


def _port_free(port):
    """Nothing listens on the loopback port: it can be bound again."""
    import socket
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
            return True
        except OSError:
            return False


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")
def test_a_sigkilled_up_leaves_no_process_and_frees_its_port(spawn, tmp_path):
    """Issue 11, item 7: SIGKILL a real ``deltaplan up``; its router and services are gone within
    2 s (by pid, and the router's port is free), and a new ``up`` on the same port is ready."""
    port = bus.free_port()
    ep = f"tcp/127.0.0.1:{port}"
    args = ("-m", "deltaplan", "up", "--endpoint", ep, "--recordings", str(tmp_path / "rec"),
            "--only", "recorder,segmenter,timescaler")
    up = spawn.python(*args, name="up")
    up.wait_line(r"^ready$", timeout=60, stream="stdout")
    stack = _descendants(up.pid)
    assert len(stack) == 4, stack               # router, recorder, segmenter, timescaler
    assert not _port_free(port)
    os.kill(up.pid, signal.SIGKILL)
    assert up.wait(10) == -signal.SIGKILL
    t0 = time.monotonic()
    wait_until(lambda: all(_gone(p) for p in stack), timeout=2.0, interval=0.02,
               what=f"the stack's processes {stack} gone")
    wait_until(lambda: _port_free(port), timeout=2.0 - (time.monotonic() - t0), interval=0.02,
               what=f"port {port} free")
    again = spawn.python(*args, name="up again")
    again.wait_line(r"^ready$", timeout=60, stream="stdout")
    assert again.stop(signal.SIGINT, timeout=20) == 0
    assert not any("Address already in use" in line for line in again.stderr), again.stderr


def test_the_simulated_plc_starts_before_the_router_and_goes_when_the_router_fails(spawn, router):
    """plc_sim needs no router (router=False): it starts first; when the router then cannot
    start (its port is taken), up exits 4 and leaves no simulated PLC behind."""
    assert [s.name for s in SERVICES if not s.router] == ["plc_sim"]
    plc = f"opc.tcp://127.0.0.1:{bus.free_port()}"
    up = spawn.python("-m", "deltaplan", "up", "--endpoint", router, "--only", "plc_sim",
                      "--plc-endpoint", plc)
    assert up.wait(60) == 4
    assert up.stderr[-1].startswith(f"error: cannot start the Zenoh router on {router}")
    [started] = [l for l in up.stderr if l.startswith("up: started plc_sim (pid ")]
    pid = int(started.rsplit(" ", 1)[1].rstrip(")"))
    wait_until(lambda: _gone(pid), timeout=10, what="plc_sim gone")
    assert up.stdout == []
