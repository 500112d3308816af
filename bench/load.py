"""Load: many runs at once through the running planning stack, none lost, none answered twice.

    python -m bench.load [--runs 50] [--sessions 2] [--points examples/pick_and_place.csv]
                         [--endpoint tcp/...]  (default: start `deltaplan up` on a free port)

Without ``--endpoint`` it starts ``deltaplan up --only recorder,segmenter,timescaler,kinematics``
on a free loopback port with a temporary recordings folder, waits for ``ready``, then submits
``--runs`` runs at the same moment from as many threads (sharing ``--sessions`` Zenoh sessions)
through :func:`shared.client.submit_points`.  A separate monitor session counts every message
on ``deltaplan/<robot>/run/**`` per run and kind.  Then it checks:

* every run ended in a result or a named error (``RemoteError`` / ``TransportError``);
* no run was lost or answered twice: exactly one request, segments, task, joint and report per
  good run, one error and nothing after it per failed one;
* every run was recorded: ``<recordings>/<robot>/<run>.mcap`` reads back (the tolerant reader),
  with its report and the same message counts as the monitor saw.

Prints the latency percentiles (request to report: p50, p95, max) and the verdict; exit code 1
when a check failed.  :func:`run_load` and :func:`check_recordings` are what tests/load uses.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # pragma: no cover - run as a script
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared import bus, keys
from shared.config import load_robot
from shared.errors import DeltaplanError, TransportError
from shared.settings import PlanSettings

ROOT = Path(__file__).resolve().parent.parent
STACK = ("recorder", "segmenter", "timescaler", "kinematics")
#: what one good run puts on the bus, kind -> count
GOOD_RUN = {"request": 1, "segments": 1, "task": 1, "joint": 1, "report": 1}


# =========================================================================== counting

class RunCounter:
    """Counts every message under ``deltaplan/<robot>/run/**`` per (run, kind), in arrival
    order (Zenoh callback thread; only counts)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.counts: dict[str, Counter] = defaultdict(Counter)
        self.order: dict[str, list[str]] = defaultdict(list)

    def on_raw(self, key: str, _payload: bytes, _t: int) -> None:
        p = keys.try_parse_key(key)
        if p is None or p.run is None:
            return
        with self.lock:
            self.counts[p.run][p.kind] += 1
            self.order[p.run].append(p.kind)

    def of(self, run: str) -> dict[str, int]:
        with self.lock:
            return dict(self.counts.get(run, {}))

    def sequence(self, run: str) -> list[str]:
        with self.lock:
            return list(self.order.get(run, []))


@dataclass
class Outcome:
    """One submitted run: ``kind`` is ``ok``, ``remote`` (a stage's Error), ``transport`` (a
    stage did not answer, named) or ``other`` (anything else: a bug)."""

    run: str
    kind: str
    latency: float                 # s from submit to the result or the error
    stage: str = ""
    detail: str = ""


@dataclass
class LoadResult:
    outcomes: list[Outcome]
    counts: dict[str, dict[str, int]]
    sequences: dict[str, list[str]]
    wall: float                    # s from the first submit to the last answer
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.kind == "ok"]

    def latencies(self) -> np.ndarray:
        return np.array([o.latency for o in self.ok])

    def percentiles(self) -> dict[str, float]:
        lat = self.latencies()
        if lat.size == 0:
            return {"p50": float("nan"), "p95": float("nan"), "max": float("nan")}
        return {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)),
                "max": float(lat.max())}


def check_counts(outcome: Outcome, counts: dict[str, int], sequence: Sequence[str]) -> list[str]:
    """Why the messages of one run are not what its outcome says (empty list: they are)."""
    run = outcome.run
    if outcome.kind == "ok":
        if counts != GOOD_RUN:
            return [f"run {run}: succeeded but the bus carried {counts} (want {GOOD_RUN})"]
        return []
    if outcome.kind == "remote":
        errors = counts.get("error", 0)
        out = []
        if errors != 1:
            out.append(f"run {run}: {errors} error messages (want 1)")
        if counts.get("request", 0) != 1:
            out.append(f"run {run}: {counts.get('request', 0)} requests")
        if "error" in sequence and sequence.index("error") != len(sequence) - 1:
            out.append(f"run {run}: messages after its error: {sequence}")
        return out
    if outcome.kind == "transport":
        return []            # a stage was down or stalled: what came before it is fine
    return [f"run {run}: unexpected outcome {outcome.kind}: {outcome.detail}"]


# =========================================================================== the load

def _submit(session, points, settings, robot: str, run: str, stage_timeout: float) -> Outcome:
    from shared.client import RemoteError, submit_points
    t0 = time.monotonic()
    try:
        submit_points(session, points, settings, robot, run=run, stage_timeout=stage_timeout)
        return Outcome(run, "ok", time.monotonic() - t0)
    except RemoteError as exc:
        return Outcome(run, "remote", time.monotonic() - t0, exc.stage, str(exc))
    except TransportError as exc:
        return Outcome(run, "transport", time.monotonic() - t0,
                       str(exc.context.get("stage", "")), str(exc))
    except Exception as exc:  # noqa: BLE001 - reported as a failed check, never raised
        return Outcome(run, "other", time.monotonic() - t0, "", f"{type(exc).__name__}: {exc}")


def run_load(endpoint: str, *, runs: int = 50, sessions: int = 2, points=None,
             settings: PlanSettings | None = None, robot: str | None = None,
             stage_timeout: float = 60.0, settle: float = 1.0,
             monitor: RunCounter | None = None) -> LoadResult:
    """Submit ``runs`` runs at the same moment (one thread each, ``sessions`` Zenoh sessions
    shared round robin) and collect every outcome and the per-run message counts seen by a
    separate monitor session (``settle`` s after the last answer, for late duplicates).
    ``points``: one points table for every run, or a list of them (run i gets table
    i mod len); default examples/pick_and_place.csv."""
    from shared.points import read_points
    if points is None:
        points = read_points(ROOT / "examples" / "pick_and_place.csv")
    tables = list(points) if isinstance(points, (list, tuple)) else [points]
    settings = settings or PlanSettings()
    robot = robot or load_robot().name
    counter = monitor or RunCounter()
    run_ids = [keys.new_run_id() for _ in range(runs)]
    assert len(set(run_ids)) == runs
    with ExitStack() as stack:
        mon = stack.enter_context(bus.open_session(endpoint))
        sub = bus.subscribe_raw(mon, f"{keys.ROOT}/{robot}/run/**", counter.on_raw)
        stack.callback(sub.undeclare)
        pool = [stack.enter_context(bus.open_session(endpoint)) for _ in range(max(1, sessions))]
        # the monitor's subscriber must be known to every client session before the first put
        for s in pool:
            bus.wait_matching(s, keys.run_key(robot, run_ids[0], "request"), timeout=5.0)
        start = threading.Barrier(runs)

        def one(i: int) -> Outcome:
            start.wait(timeout=30)
            return _submit(pool[i % len(pool)], tables[i % len(tables)], settings, robot,
                           run_ids[i], stage_timeout)

        t0 = time.monotonic()
        with ThreadPoolExecutor(max_workers=runs, thread_name_prefix="load") as ex:
            outcomes = list(ex.map(one, range(runs)))
        wall = time.monotonic() - t0
        time.sleep(settle)
    result = LoadResult(outcomes, {r: counter.of(r) for r in run_ids},
                        {r: counter.sequence(r) for r in run_ids}, wall)
    for o in outcomes:
        result.problems += check_counts(o, result.counts[o.run], result.sequences[o.run])
    return result


# =========================================================================== recordings

def check_recordings(root: str | Path, robot: str, result: LoadResult,
                     timeout: float = 20.0) -> list[str]:
    """Every run of ``result`` recorded: its file reads back (tolerant reader), holds the run's
    report (or error) and the same number of messages per kind as the monitor counted.  Waits
    up to ``timeout`` s for the recorder to write them."""
    from shared.mcap_io import read_recording
    folder = Path(root) / robot
    deadline = time.monotonic() + timeout
    problems: list[str] = []
    for o in result.outcomes:
        path = folder / f"{o.run}.mcap"
        want = dict(result.counts[o.run].items())
        while True:
            why = None
            if not path.exists():
                why = f"run {o.run}: no recording {path}"
            else:
                rec = read_recording(path)
                got = Counter(m.topic.rsplit("/", 1)[-1] for m in rec.raw())
                if o.kind == "ok" and "report" not in got:
                    why = f"run {o.run}: the recording has no report ({rec.problem})"
                elif dict(got) != want:
                    why = f"run {o.run}: recorded {dict(got)}, the bus carried {want}"
            if why is None or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        if why is not None:
            problems.append(why)
    return problems


# =========================================================================== the stack

def child_env(**extra: str) -> dict[str, str]:
    """This environment without DELTAPLAN_* (nothing leaks in from a shell), the repository
    importable, unbuffered output, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DELTAPLAN_")}
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


@contextmanager
def stack(recordings: str | Path, *, services: Sequence[str] = STACK, endpoint: str | None = None,
          timeout: float = 60.0, log: Path | None = None, args: Sequence[str] = (),
          env: dict[str, str] | None = None) -> Iterator[tuple[str, subprocess.Popen]]:
    """``deltaplan up --only <services> [args]`` on a free loopback port: ``(endpoint,
    process)`` once it printed ``ready``; stopped (SIGTERM, then SIGKILL of its group) on exit.
    ``env``: extra environment variables; ``log``: where its stderr goes."""
    endpoint = endpoint or f"tcp/127.0.0.1:{bus.free_port()}"
    err = open(log, "w") if log is not None else subprocess.DEVNULL  # noqa: SIM115 - the child's stderr
    proc = subprocess.Popen([sys.executable, "-m", "deltaplan", "up", "--endpoint", endpoint,
                             "--recordings", str(recordings), "--only", ",".join(services),
                             *args],
                            stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL,
                            env=child_env(**(env or {})), cwd=str(ROOT), text=True,
                            start_new_session=True)
    try:
        ready = threading.Event()

        def pump() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                if line.strip() == "ready":
                    ready.set()
        threading.Thread(target=pump, daemon=True).start()
        deadline = time.monotonic() + timeout
        while not ready.wait(0.1):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"deltaplan up did not get ready within {timeout:g} s "
                                   f"(exit code {proc.poll()})")
        yield endpoint, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(proc.pid, 9)
        except (ProcessLookupError, PermissionError):
            pass
        proc.wait(5)
        if log is not None:
            err.close()


# =========================================================================== main

def report_lines(result: LoadResult, rec_problems: Sequence[str]) -> list[str]:
    kinds = Counter(o.kind for o in result.outcomes)
    pc = result.percentiles()
    lines = [f"runs: {len(result.outcomes)} submitted at once; {kinds.get('ok', 0)} planned, "
             f"{kinds.get('remote', 0)} named remote errors, {kinds.get('transport', 0)} named "
             f"transport errors, {kinds.get('other', 0)} other; wall {result.wall:.2f} s "
             f"({len(result.outcomes) / result.wall:.1f} runs/s)",
             f"latency request -> report: p50 {pc['p50'] * 1000:.0f} ms, "
             f"p95 {pc['p95'] * 1000:.0f} ms, max {pc['max'] * 1000:.0f} ms"]
    dup = sum(1 for c in result.counts.values() if any(v > 1 for v in c.values()))
    lines.append(f"messages: {sum(sum(c.values()) for c in result.counts.values())} on "
                 f"deltaplan/<robot>/run/**; runs with a message twice: {dup}; runs lost: "
                 f"{sum(1 for o in result.outcomes if o.kind not in ('ok', 'remote', 'transport'))}")
    problems = list(result.problems) + list(rec_problems)
    lines.append("recordings: every run recorded and readable, with its report"
                 if not rec_problems else f"recordings: {len(rec_problems)} problems")
    lines += [f"  problem: {p}" for p in problems[:20]]
    lines.append("verdict: " + ("ok" if not problems else f"FAILED ({len(problems)} problems)"))
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.load", description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=50, help="runs submitted at once (default 50)")
    ap.add_argument("--sessions", type=int, default=2, help="client sessions shared by the threads")
    ap.add_argument("--points", default=str(ROOT / "examples" / "pick_and_place.csv"))
    ap.add_argument("--endpoint", default=None,
                    help="use a stack already running there (its recordings are not checked "
                         "unless --recordings names them)")
    ap.add_argument("--recordings", default=None, help="recordings folder of that stack")
    ap.add_argument("--stage-timeout", type=float, default=60.0)
    ap.add_argument("--tls", action="store_true",
                    help="the stack over mutual TLS with access control (fresh certificates)")
    a = ap.parse_args(argv)
    if a.runs < 1 or a.sessions < 1:
        ap.error("--runs and --sessions must be positive")
    from shared.points import read_points
    points = read_points(a.points)
    robot = load_robot().name
    tmp = None
    try:
        with ExitStack() as es:
            if a.endpoint is None:
                tmp = tempfile.mkdtemp(prefix="deltaplan-load-")
                rec_root = Path(tmp) / "rec"
                env, ep = {}, None
                if a.tls:
                    from shared.certs import write_zenoh_set
                    write_zenoh_set(Path(tmp) / "tls", hosts=["localhost", "127.0.0.1"])
                    env = {bus.ENV_TLS_DIR: str(Path(tmp) / "tls")}
                    os.environ.update(env)          # this process's sessions: operator
                    ep = f"tls/127.0.0.1:{bus.free_port()}"
                endpoint, _ = es.enter_context(stack(rec_root, endpoint=ep, env=env,
                                                     log=Path(tmp) / "up.log"))
            else:
                endpoint = bus.validate_endpoint(a.endpoint)
                rec_root = Path(a.recordings) if a.recordings else None
            print(f"stack: {', '.join(STACK)} on {endpoint}; {a.runs} runs of {Path(a.points).name}, "
                  f"{a.sessions} client sessions; machine {os.cpu_count()} CPUs, load average "
                  + " ".join(f"{x:.2f}" for x in os.getloadavg()))
            result = run_load(endpoint, runs=a.runs, sessions=a.sessions, points=points,
                              robot=robot, stage_timeout=a.stage_timeout)
            rec = check_recordings(rec_root, robot, result) if rec_root is not None else []
    except (DeltaplanError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 4
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    lines = report_lines(result, rec)
    for line in lines:
        print(line)
    return 0 if lines[-1] == "verdict: ok" else 1


if __name__ == "__main__":
    sys.exit(main())
