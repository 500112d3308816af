"""Start-up and whole-process times of the command line and the embedded stack (issue 12).

    python -m bench.startup [--runs 5] [--up-runs 3] [--submits 15]

Each row is a whole process (``python -m deltaplan ...`` started with :mod:`subprocess`, timed
with :func:`time.perf_counter` from the start to its exit, or to the line ``ready`` for ``up``),
the median of ``--runs`` runs after one untimed run (the page cache warm, as on a machine in
use; Python's cache of compiled modules on, as on a user's machine, even when
``$PYTHONDONTWRITEBYTECODE`` is set here), printed against its aim:

* ``deltaplan --help``; ``deltaplan plan examples/pick_and_place.csv -o DIR`` at the thesis limits
  (v 0.05, a 0.2, j 0.4), and the same with ``--plot``;
* the simulated PLC alone until ready, its standard address space built and from its cache;
* ``deltaplan up`` (router, recorder, segmenter, timescaler, kinematics, simulated PLC,
  plc_gateway, console on free loopback ports) until it prints ``ready`` (``--up-runs`` starts);
* on the last stack: the memory of every process of the stack (the supervisor and its
  children: RSS summed, and PSS, which counts a page shared by several processes once, from
  /proc/PID/smaps_rollup) at ready and again after the plans below; ``deltaplan status``; the
  overhead of a plan through the bus over the same plan in process (session open, as
  bench.submit); ``deltaplan trace RUN`` of an executed run from its MCAP recording and from the
  gateway over the bus.

Each time row also gives the median CPU time (user + system of the process, for ``up`` of all
its processes at ready), which the load of a shared machine moves much less than the wall time.

Linux only (/proc); nothing but the project and the Python standard library.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import re
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

if __package__ in (None, ""):  # pragma: no cover - run as a script
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench import summary

ROOT = Path(__file__).resolve().parent.parent
POINTS = ROOT / "examples" / "pick_and_place.csv"
THESIS = ["--v-max", "0.05", "--a-max", "0.2", "--j-max", "0.4"]
TIME_SCALE = "20"          # the simulated PLC runs the 10.3 s pick-and-place in about 0.5 s


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    # as on a user's machine: Python caches the compiled modules (the untimed first run writes them)
    for name in ("DELTAPLAN_ENDPOINT", "DELTAPLAN_PLC_ENDPOINT", "DELTAPLAN_TLS_DIR", "PYTHONDONTWRITEBYTECODE"):
        env.pop(name, None)
    env["DELTAPLAN_PLC_TIME_SCALE"] = TIME_SCALE
    return env


def deltaplan(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "deltaplan", *args]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(argv: list[str], ok: tuple[int, ...] = (0,)) -> tuple[tuple[float, float], str]:
    """(seconds from the start of ``argv`` to its exit, its CPU seconds) and its stdout;
    RuntimeError on a bad exit."""
    c0, t0 = _children_cpu(), time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True, env=_env(),
                       cwd=str(ROOT), stdin=subprocess.DEVNULL, timeout=120)
    took, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if p.returncode not in ok:
        raise RuntimeError(f"{' '.join(argv[2:])}: exit code {p.returncode}: {p.stderr.strip()[-500:]}")
    return (took, cpu), p.stdout


def timed(argv: list[str], runs: int) -> list[tuple[float, float]]:
    """``runs`` (wall, CPU) times of ``argv`` after one untimed run."""
    run_once(argv)
    return [run_once(argv)[0] for _ in range(runs)]


def free_port() -> int:
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Stack:
    """``deltaplan up`` with every service on free loopback ports, its log in ``tmp``."""

    def __init__(self, tmp: Path) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.plc = f"opc.tcp://127.0.0.1:{free_port()}"
        self.recordings = tmp / "recordings"
        self.log = open(tmp / "up.log", "a")  # noqa: SIM115 - open while `up` runs
        self.proc: subprocess.Popen | None = None
        self.ready_at: dict[str, float] = {}   # service -> s from the start to its "ready" log line

    def start(self, timeout: float = 120.0) -> tuple[float, float]:
        """Seconds from the start of ``deltaplan up`` to its line ``ready``, and the CPU seconds
        its processes had used by then."""
        argv = deltaplan(["up", "--endpoint", self.endpoint, "--plc-endpoint", self.plc,
                          "--recordings", str(self.recordings), "--console-port", str(free_port())])
        t0 = time.perf_counter()
        self.ready_at = {}
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                                     cwd=str(ROOT), stdin=subprocess.DEVNULL)
        assert self.proc.stdout is not None and self.proc.stderr is not None
        threading.Thread(target=self._read_log, args=(self.proc.stderr, t0), daemon=True).start()
        for line in self.proc.stdout:
            if line.strip() == "ready":
                return time.perf_counter() - t0, self.cpu()
            if time.perf_counter() - t0 > timeout:
                break
        self.stop()
        raise RuntimeError(f"deltaplan up was not ready within {timeout:g} s (log {self.log.name})")

    def _read_log(self, stream, t0: float) -> None:
        """Copy the supervisor's log into ``up.log``, noting when each service logged ``ready``."""
        for line in stream:
            m = re.match(r"(\w+)(?: ready|: ready)", line)
            if m and m.group(1) not in self.ready_at:
                self.ready_at[m.group(1)] = time.perf_counter() - t0
            with contextlib.suppress(ValueError):     # closed at the end
                self.log.write(line)

    def slowest(self) -> tuple[str, float]:
        """The service that logged ``ready`` last, and when [s from the start of ``up``]."""
        return max(self.ready_at.items(), key=lambda kv: kv[1], default=("?", float("nan")))

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def pids(self) -> list[int]:
        """The supervisor and every descendant."""
        assert self.proc is not None
        parent: dict[int, int] = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    with open(f"/proc/{d}/stat") as f:
                        parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    pass
        out, todo = [], [self.proc.pid]
        while todo:
            pid = todo.pop()
            out.append(pid)
            todo += [c for c, p in parent.items() if p == pid]
        return out

    def cpu(self) -> float:
        """CPU seconds (user + system) used so far by the supervisor and its descendants."""
        tick = os.sysconf("SC_CLK_TCK")
        total = 0
        for pid in self.pids():
            try:
                with open(f"/proc/{pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                total += int(fields[11]) + int(fields[12])
            except (OSError, IndexError, ValueError):
                pass
        return total / tick

    def memory(self) -> tuple[int, float, float]:
        """Number of processes, RSS and PSS summed over them [MB]."""
        each = self.memory_of()
        return len(each), sum(r for r, _p in each.values()), sum(p for _r, p in each.values())

    def memory_of(self) -> dict[str, tuple[float, float]]:
        """RSS and PSS [MB] of each process of the stack, by name (``up``, ``router``, the
        services: the module after ``-m``, or the program)."""
        out: dict[str, tuple[float, float]] = {}
        for pid in self.pids():
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    argv = f.read().decode(errors="replace").split("\0")
                rss = pss = 0
                with open(f"/proc/{pid}/smaps_rollup") as f:
                    for line in f:
                        if line.startswith("Rss:"):
                            rss += int(line.split()[1])
                        elif line.startswith("Pss:"):
                            pss += int(line.split()[1])
            except OSError:
                continue
            name = argv[argv.index("-m") + 1] if "-m" in argv[:-1] else Path(argv[0]).name
            name = {"deltaplan": "up"}.get(name, name.removeprefix("services."))
            if name in out:
                name = f"{name} ({pid})"
            out[name] = (rss / 1024, pss / 1024)
        return out


def submit_overhead(endpoint: str, count: int) -> tuple[float, float]:
    """Median of a plan through the bus and of the same plan in process [s] (bench.submit's way)."""
    from shared import bus
    from shared.client import submit_points
    from shared.config import load_robot
    from shared.points import read_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    robot = load_robot()
    points = read_points(POINTS)
    settings = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
    remote, local = [], []
    with bus.open_session(endpoint) as session:
        submit_points(session, points, settings, robot.name)
        plan_points(points, robot, settings)
        for _ in range(count):
            t0 = time.perf_counter()
            submit_points(session, points, settings, robot.name)
            remote.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            plan_points(points, robot, settings)
            local.append(time.perf_counter() - t0)
    return statistics.median(remote), statistics.median(local)


def _row(what: str, value: str, aim: str, met: bool | None) -> None:
    mark = "" if met is None else ("  met" if met else "  NOT met")
    print(f"| {what} | {value} | {aim} |{mark}")


def _median(runs: list[tuple[float, float]]) -> float:
    return statistics.median(w for w, _c in runs)


def _seconds(what: str, runs: list[tuple[float, float]], aim: float, key: str | None = None,
             why: str = "") -> float:
    """The median wall time against ``aim``, its range, and the median CPU time (which the
    load of a shared machine moves much less); recorded as row ``key`` of the summary."""
    xs = [w for w, _c in runs]
    m, cpu = statistics.median(xs), statistics.median(c for _w, c in runs)
    _row(what, f"{m:.3f} s (min {min(xs):.3f}, max {max(xs):.3f}, n {len(xs)}; CPU {cpu:.2f} s)",
         f"<= {aim:g} s", m <= aim)
    if key is not None:
        summary.record(key, f"{m:.2f} s (CPU {cpu:.2f} s)", m <= aim, why or _waiting(m, cpu))
    return m


def _waiting(wall: float, cpu: float) -> str:
    """Why a time is over its aim when nothing else was measured: how much of it was CPU."""
    try:
        load = f"load average {os.getloadavg()[0]:.1f}"
    except OSError:
        load = "load unknown"
    return f"{cpu:.2f} s of the {wall:.2f} s is CPU, the rest waiting (the machine: {load}; the bus)"


def python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def csv_seconds(tmp: Path, repeats: int = 3) -> float:
    """Median time [s] to write the pick-and-place plan's files (shared.plan_files), in process."""
    from shared.config import load_robot
    from shared.plan_files import write_plan
    from shared.points import read_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    r = plan_points(read_points(POINTS), load_robot(), PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
    xs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        write_plan(tmp / "csv", r.task, r.joint, r.report)
        xs.append(time.perf_counter() - t0)
    return statistics.median(xs)


def plc_sim_start(cache: str, runs: int) -> list[tuple[float, float]]:
    """(wall, CPU) [s] of ``python -m services.plc_sim --insecure`` from its start to its line
    ``plc_sim ready``, with ``$DELTAPLAN_CACHE_DIR`` = ``cache`` (``off``: the standard address
    space built at each start), after one untimed start (which builds the cache)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = []
    for i in range(runs + 1):
        env = {**_env(), "DELTAPLAN_CACHE_DIR": cache}
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "services.plc_sim", "--insecure", "--plc-endpoint",
                              f"opc.tcp://127.0.0.1:{free_port()}"], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, env=env, cwd=str(ROOT), text=True)
        try:
            assert p.stdout is not None
            line = p.stdout.readline()
            wall = time.perf_counter() - t0
            with open(f"/proc/{p.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        finally:
            p.terminate()
            p.wait(30)
        if not line.startswith("plc_sim ready"):
            raise RuntimeError(f"plc_sim did not start (cache {cache})")
        if i:
            out.append((wall, (int(fields[11]) + int(fields[12])) / tick))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.startup", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="timed runs a command (default 5)")
    ap.add_argument("--up-runs", type=int, default=3, help="timed starts of the stack (default 3)")
    ap.add_argument("--submits", type=int, default=50, help="plans through the bus (default 50)")
    ap.add_argument("--no-stack", action="store_true", help="only the commands without the stack")
    a = ap.parse_args(argv)
    try:
        load = "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    except OSError:
        load = "load average unknown"
    print(f"{load} at the start")
    print("| what (whole process, median) | now | aim |")
    print("|---|---:|---:|")
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp_name:
        tmp = Path(tmp_name)
        # the floors: the interpreter alone, and with what `deltaplan plan` / `--plot` import
        bare = _median(timed(python("pass"), a.runs))
        imports = _median(timed(python("import deltaplan.cli, deltaplan.commands.plan"), a.runs))
        mpl = _median(timed(python("import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot"), a.runs))
        csv = csv_seconds(tmp)
        _row("floor: `python -c pass`; importing what `plan` imports; matplotlib.pyplot alone",
             f"{bare:.3f} s; {imports:.3f} s; {mpl:.3f} s", "", None)
        _row("writing the plan's files in process (trajectory.csv, machine.csv, report.json)",
             f"{csv:.3f} s", "", None)
        _seconds("`deltaplan --help`", timed(deltaplan(["--help"]), a.runs), 0.15, "help",
                 f"{bare:.2f} s of it is starting the interpreter")
        plan = deltaplan(["plan", str(POINTS), "-o", str(tmp / "plan"), *THESIS])
        _seconds("`deltaplan plan examples/pick_and_place.csv -o DIR` (thesis limits)", timed(plan, a.runs), 0.4,
                 "plan_cli", f"{imports:.2f} s of it is the interpreter and the imports (numpy, the "
                             f"planner), {csv:.2f} s writing the CSV files (380,000 numbers in Python's "
                             f"shortest round-trip repr, from orjson's text: the bytes stay identical)")
        _seconds("the same with `--plot`", timed(plan + ["--plot"], a.runs), 1.5, "plot",
                 f"plus {mpl:.2f} s importing matplotlib.pyplot")
        if a.no_stack:
            return 0
        off, hit = plc_sim_start("off", a.up_runs), plc_sim_start(str(tmp / "cache"), a.up_runs)
        _row("the simulated PLC alone until ready: its OPC UA standard address space built; from "
             "the cache (services/plc_sim/aspace_cache.py)",
             f"{_median(off):.2f} s (CPU {statistics.median(c for _w, c in off):.2f} s); "
             f"{_median(hit):.2f} s (CPU {statistics.median(c for _w, c in hit):.2f} s)", "", None)
        stack = Stack(tmp)
        try:
            stack.start()      # untimed, as every row: it also builds the user's address-space cache once
            stack.stop()
            ups, slow = [], []
            for i in range(a.up_runs):
                ups.append(stack.start())
                slow.append(stack.slowest())
                if i < a.up_runs - 1:
                    stack.stop()
            name = max({n for n, _t in slow}, key=[n for n, _t in slow].count)
            at = statistics.median(t for n, t in slow if n == name)
            _seconds("`deltaplan up` until `ready` (router, 7 services; CPU: all their processes)", ups,
                     3.0, "up", f"the last service to be ready is the {name}, at {at:.2f} s (median)")
            _row("the service ready last (median of its starts)", f"{name} at {at:.2f} s", "", None)
            at_ready = stack.memory_of()
            n, rss, pss = stack.memory()
            _row(f"memory of the stack at ready ({n} processes: supervisor, router, 7 services)",
                 f"RSS {rss:.0f} MB summed, PSS {pss:.0f} MB", "<= 600 MB", rss <= 600)
            summary.record("memory", f"RSS {rss:.0f} MB (PSS {pss:.0f} MB), {n} processes", rss <= 600,
                           f"PSS, a page shared by several processes counted once: {pss:.0f} MB")
            status = timed(deltaplan(["status", "--endpoint", stack.endpoint]), a.runs)
            _seconds("`deltaplan status`", status, 0.5, "status")
            remote, local = submit_overhead(stack.endpoint, a.submits)
            _row(f"bus overhead of a plan through the bus over in process (pick-and-place, "
                 f"{a.submits} plans, with the recorder)",
                 f"{(remote - local) * 1e3:.1f} ms ({remote * 1e3:.1f} - {local * 1e3:.1f} ms)",
                 "<= 10 ms", remote - local <= 0.010)
            summary.record("bus", f"{(remote - local) * 1e3:.0f} ms (with the recorder)", remote - local <= 0.010,
                           "bench.submit has the breakdown")
            after = stack.memory_of()
            n, rss, pss = stack.memory()
            _row(f"the same after {a.submits + 1} plans", f"RSS {rss:.0f} MB summed, PSS {pss:.0f} MB",
                 "<= 600 MB", rss <= 600)
            grew = sorted(((after[k][0] - at_ready.get(k, (0.0, 0.0))[0], k) for k in after), reverse=True)
            _row("RSS grown by each process over those plans",
                 ", ".join(f"{k} {d:+.0f} MB" for d, k in grew if abs(d) >= 1) or "none", "", None)
            summary.record("memory_after", f"RSS {rss:.0f} MB (PSS {pss:.0f} MB) after {a.submits + 1} plans",
                           rss <= 600, "grown most: " + ", ".join(f"{k} {d:+.0f} MB" for d, k in grew[:3]))
            _t, out = run_once(deltaplan(["submit", str(POINTS), "-o", str(tmp / "run"), *THESIS,
                                          "--endpoint", stack.endpoint, "--execute"]))
            m = re.search(r"^run (\S+):", out, re.MULTILINE)
            if m is None:
                raise RuntimeError(f"no run id in the output of deltaplan submit:\n{out}")
            run = m.group(1)
            from_rec = deltaplan(["trace", run, "-o", str(tmp / "trace.csv"), "--recordings", str(stack.recordings)])
            deadline = time.monotonic() + 30
            while True:                  # the recorder writes the trace a moment after the run ends
                try:
                    run_once(from_rec)
                    break
                except RuntimeError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.5)
            rec_runs = timed(from_rec, a.runs)
            rec = _seconds("`deltaplan trace RUN` from the recording", rec_runs, 1.0)
            over_bus = deltaplan(["trace", run, "-o", str(tmp / "trace.csv"), "--endpoint", stack.endpoint])
            bus_s = _seconds("`deltaplan trace RUN` over the bus", timed(over_bus, a.runs), 1.0)
            summary.record("trace", f"{rec:.2f} s from the recording, {bus_s:.2f} s over the bus",
                           max(rec, bus_s) <= 1.0, _waiting(rec, statistics.median(c for _w, c in rec_runs)))
            n, rss, pss = stack.memory()
            _row(f"the same after {a.submits + 2} plans and an execution",
                 f"RSS {rss:.0f} MB summed, PSS {pss:.0f} MB", "<= 600 MB", rss <= 600)
        finally:
            stack.stop()
            stack.log.close()
    try:
        print("load average {:.2f} {:.2f} {:.2f} at the end".format(*os.getloadavg()))
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
