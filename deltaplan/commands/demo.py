"""``deltaplan demo [--keep] [--time-scale F]``: the main job end to end on the embedded default.

1. ``deltaplan up`` as a child process on free loopback ports: Zenoh router, recorder,
   segmenter, timescaler, kinematics, simulated PLC (insecure, loopback only) and plc_gateway;
   its log goes to ``OUT/up.log``;
2. the thesis pick-and-place (``examples/pick_and_place.csv``, v_max 0.05 m/s, a_max 0.2 m/s^2,
   j_max 0.4 m/s^3) planned through the bus; the plan's files into ``OUT``;
3. upload and execution with progress bars on stderr;
4. the deviation of the actual from the planned TCP, ``OUT/trace.csv``, and where the MCAP
   recording is;
5. the stack stopped (also on Ctrl-C, which first aborts a running execution; and if this
   process is killed, the stack gets SIGTERM from the kernel).

``--keep`` leaves the stack running after the demo until Ctrl-C (to try ``deltaplan status``,
``deltaplan trace``, Foxglove on the recording...).  ``--time-scale F`` runs the simulated PLC F
times faster than real time (the default 1 takes about 10 s of motion).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import TextIO

from shared import bus, lifetime
from shared.cli_options import add_out_option, add_time_scale_option
from shared.config import load_robot
from shared.errors import TransportError
from shared.plural import plural
from shared.settings import PlanSettings

from deltaplan.supervisor import REPO_ROOT, SERVICES

DEFAULT_POINTS = REPO_ROOT / "examples" / "pick_and_place.csv"
LIMITS = {"v_max": 0.05, "a_max": 0.2, "j_max": 0.4}   # the thesis's demo limits
#: Services of the registry the demo does not need (the web console wants a fixed port).
NOT_IN_DEMO = ("console",)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo")
    p.add_argument("--keep", action="store_true",
                   help="leave the stack running after the demo, until Ctrl-C")
    add_time_scale_option(p)
    add_out_option(p, metavar="DIR", default="out/demo",
                   help="folder for the plan, the trace, the log and the recordings "
                        "(default out/demo)")
    p.add_argument("--points", metavar="FILE", default=str(DEFAULT_POINTS),
                   help="points file (default: the thesis pick-and-place)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for any one answer (default 10)")
    p.add_argument("--ready-timeout", type=float, default=60.0, metavar="S",
                   help="seconds to wait for the stack to come up (default 60)")
    p.set_defaults(func=run)


def _say(text: str) -> None:
    print(f"demo: {text}", flush=True)


class Stack:
    """``deltaplan up`` as a child: started, waited for, stopped."""

    def __init__(self, out: Path, time_scale: float) -> None:
        self.endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
        self.plc_endpoint = f"opc.tcp://127.0.0.1:{bus.free_port()}"
        self.recordings = out / "recordings"
        self.log_path = out / "up.log"
        self.time_scale = time_scale
        self.proc: subprocess.Popen | None = None
        self.stopped = False
        self._log: TextIO | None = None
        self._ready = threading.Event()

    def start(self, timeout: float) -> float:
        known = {s.name for s in SERVICES}
        skip = [n for n in NOT_IN_DEMO if n in known]
        argv = [sys.executable, "-m", "deltaplan", "up", "--endpoint", self.endpoint,
                "--plc-endpoint", self.plc_endpoint, "--recordings", str(self.recordings.resolve()),
                "--time-scale", repr(float(self.time_scale))]
        if skip:
            argv += ["--skip", ",".join(skip)]
        env = dict(os.environ)
        env.pop("DELTAPLAN_ENDPOINT", None)
        env.pop("DELTAPLAN_PLC_ENDPOINT", None)
        env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT)] + (
            [env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        self._log = open(self.log_path, "w")  # noqa: SIM115 - open while `up` runs
        t0 = time.monotonic()
        # `up` dies with this process, however it dies (shared.lifetime)
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._log,
                                     stdin=subprocess.DEVNULL, env=lifetime.parent_env(env),
                                     cwd=str(REPO_ROOT), text=True, bufsize=1,
                                     start_new_session=True, preexec_fn=lifetime.die_with_parent())
        threading.Thread(target=self._pump, daemon=True, name="demo-up-stdout").start()
        deadline = t0 + timeout
        while not self._ready.wait(0.1):
            if self.proc.poll() is not None:
                raise TransportError(f"`deltaplan up` exited with code {self.proc.returncode} "
                                     f"before it was ready:\n{self.log_tail()}")
            if time.monotonic() > deadline:
                raise TransportError(f"the stack was not ready within {timeout:g} s:\n"
                                     f"{self.log_tail()}")
        return time.monotonic() - t0

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.strip() == "ready":
                self._ready.set()

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("  " + t for t in text[-lines:])

    def stop(self, timeout: float = 20.0) -> int | None:
        proc = self.proc
        if proc is None:
            return None
        self.stopped = True
        if proc.poll() is None:
            try:
                proc.send_signal(signal.SIGINT)
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
            except KeyboardInterrupt:           # a second Ctrl-C: do not wait any longer
                proc.kill()
                proc.wait(5)
        if self._log is not None:
            self._log.close()
            self._log = None
        return proc.returncode


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    previous = signal.signal(signal.SIGTERM, _sigterm)
    stack = Stack(out, args.time_scale)
    try:
        return _demo(args, out, stack)
    except KeyboardInterrupt:
        print("", file=sys.stderr)
        _say("interrupted")
        raise
    finally:
        if stack.proc is not None and not stack.stopped:
            _say("stopping the stack")
            t0 = time.monotonic()
            code = stack.stop()
            _say(f"stack stopped in {time.monotonic() - t0:.1f} s (exit code {code}); "
                 f"log {stack.log_path}")
        signal.signal(signal.SIGTERM, previous)


def _sigterm(_signum, _frame) -> None:
    raise KeyboardInterrupt


def _demo(args: argparse.Namespace, out: Path, stack: Stack) -> int:
    from shared.client import submit_points
    from shared.plan_files import summary, write_plan
    from shared.points import read_points

    from deltaplan.commands.trace import recording_files, write_trace_csv
    from deltaplan.execution import ExecutionError, deviation_lines, execute, upload

    robot = load_robot(None)
    points = read_points(args.points)
    scale = f"{args.time_scale:g}x real time" if args.time_scale != 1 else "real time"
    _say(f"starting the stack: router {stack.endpoint}, simulated PLC {stack.plc_endpoint} "
         f"(insecure, loopback, {scale}); log {stack.log_path}")
    took = stack.start(args.ready_timeout)
    _say(f"stack ready in {took:.1f} s")
    settings = PlanSettings(v_max=LIMITS["v_max"], a_max=LIMITS["a_max"], j_max=LIMITS["j_max"])
    with bus.open_session(stack.endpoint) as session:
        alive = sorted(s for _r, s in bus.alive_services(session, robot.name))
        _say(f"services alive: {', '.join(alive)}")
        _say(f"planning {args.points} (v_max {LIMITS['v_max']} m/s, a_max {LIMITS['a_max']} "
             f"m/s^2, j_max {LIMITS['j_max']} m/s^3) through the bus")
        for attempt in (1, 2):
            # Right after start-up the bus sometimes loses one of the first MB-sized messages
            # (Zenoh's default congestion control drops when a link's queue is full; see
            # docs/gateway.md): the first plan, or the gateway's copy of it, may go missing.
            # Then the demo plans again, once.
            last = attempt == 2
            try:
                res = submit_points(session, points, settings, robot.name,
                                    stage_timeout=args.timeout if last else min(args.timeout, 3.0))
            except TransportError as exc:
                if last:
                    raise
                _say(f"no answer ({exc}); planning again")
                continue
            _say(f"run {res.run}: planned in {res.latency * 1000:.0f} ms")
            for line in summary(res.report):
                print(line)
            paths = write_plan(out, res.task, res.joint, res.report)
            print("wrote " + ", ".join(str(p) for p in paths))
            if not res.report.ok:
                _say("the plan breaks a limit: not uploaded")
                return 3
            try:
                up = upload(session, robot.name, res.run, timeout=args.timeout)
            except ExecutionError as exc:
                if last or exc.code != "no_plan":
                    raise
                _say(f"{exc}; planning again")
                continue
            break
        _say(f"uploaded: {up.status.detail}")
        ex = execute(session, robot.name, res.run, samples=len(res.joint.t),
                     cycle=res.report.cycle, timeout=args.timeout)
        _say(f"executed: {ex.status.detail}")
        _say(f"live progress: {plural(ex.progress_count, 'message')} at {ex.progress_rate:.0f} Hz")
        if ex.deviation is not None:
            for line in deviation_lines(ex.deviation):
                print(line)
        if ex.trace is not None:
            _say(f"wrote {write_trace_csv(out / 'trace.csv', ex.trace)} (t, q1..q5, dq1..dq5, "
                 f"TCP x, y, z from forward kinematics)")
        if args.keep:
            _say(f"the stack keeps running (Ctrl-C stops it): try\n"
                 f"  deltaplan status --endpoint {stack.endpoint}\n"
                 f"  deltaplan trace {res.run} --endpoint {stack.endpoint} -o trace.csv\n"
                 f"  deltaplan runs {stack.recordings}")
            try:
                while stack.proc is not None and stack.proc.poll() is None:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                print("", file=sys.stderr)
    _say("stopping the stack")
    t0 = time.monotonic()
    code = stack.stop()
    _say(f"stack stopped in {time.monotonic() - t0:.1f} s (exit code {code})")
    files = recording_files(stack.recordings, res.run)
    if files:
        _say("recording: " + ", ".join(str(f) for f in files)
             + f"  (deltaplan trace {res.run} --recordings {stack.recordings} -o trace.csv; "
               f"open in Foxglove)")
    else:
        _say(f"no recording of run {res.run} found in {stack.recordings}")
    return 0 if code == 0 else 1
