"""Benchmark: streaming through the stack (docs/streaming.md): time from the request to first
motion, retarget latency, and the memory of every process for programs of 10 s, 10 min, 1 h.

Run ``python -m bench.stream_bus [--time-scale S] [--skip-hour] [--first-only]``.  The stack: a Zenoh router,
the timescaler, the kinematics stage, the recorder and the gateway as processes on free loopback
ports; the simulated PLC in this process (its model's StreamWrite timed here: when each sample
index was written to its ring), ideal axes, a ring of 30 000 samples.

- **first motion**: from ``StreamClient.start`` (the request put) to the PLC's first sample
  commanded (the first Progress seen), for each program; against it the batch way for the 10 s
  program: the plan through the bus (``submit_points``) plus the gateway's upload;
- **retarget latency** (PLC at 1x, 0.25 s windows): from ``retarget`` called to the PLC's
  StreamWrite of the first sample the retarget changed (the Effect's sample), five retargets of
  a running pick-and-place;
- **memory**: the largest RSS of each process while each program streams (sampled every
  0.25 s), and at its start; the 10 min (27 laps of the small cuboid) and 1 h (159 laps, 3.6 M
  samples) programs at ``--time-scale`` (default 20: the hour in three minutes) with 1 s windows
  and a lead of ``S`` s of program time (``$DELTAPLAN_STREAM_LEAD``: one second of wall time).
  The simulated PLC keeps every executed sample in its trace (a simulator's record, not
  deltaplan's): this process's RSS holds it.  The PLC's watchdog is 0.5 s of wall time here
  (the default 60 ms tripped once under a load average of 6 on two cores).

``--first-only``: the first motion alone, of the 10 s, 10 min and 1 h programs at 1x, three
times each in one stack (each run aborted once the robot moves; ``first_motions()``).

``run()`` returns the figures.
"""
from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from shared import bus
from shared.config import load_robot
from shared.points import PointTable, parse_points, read_points
from shared.settings import PlanSettings
from shared.stream_client import CommandRefused, StreamClient

from bench.stream import ROOT
from bench.stream_cli import loop_points
from bench.upload import endpoint as opc_endpoint

NAME = load_robot().name
SERVICES = ("timescaler", "kinematics", "recorder", "plc_gateway")
RING = 30_000
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
#: a short stream that warms each stack's processes up before it is measured
WARM = parse_points("name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.02,0,-1.4,0,0,0\n")


class Sim:
    """The simulated PLC on its own event loop thread, its clock ``scale`` times the wall clock;
    ``writes``: (wall time, first index, samples) of every StreamWrite the model took."""

    def __init__(self, scale: float) -> None:
        from services.plc_sim.model import PlcParams
        from services.plc_sim.server import PlcSimServer, SimConfig

        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.url = opc_endpoint()
        robot = load_robot()
        t0 = time.monotonic()
        self.params = PlcParams.from_robot(robot, servo_tau=0.0, stream_capacity=RING)
        # a watchdog of 0.5 s of wall time, not 60 ms: a shared, loaded bench machine delays a
        # heartbeat by more now and then (the gateway's period is 10 ms)
        self.server = PlcSimServer(SimConfig(params=self.params, endpoint=self.url, watchdog_timeout=0.5),
                                   clock=lambda: t0 + (time.monotonic() - t0) * scale)
        self.writes: list[tuple[float, int, int]] = []
        self.run(self.server.start())
        self._wrap()

    def run(self, coro: Any, timeout: float = 60.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def _wrap(self) -> None:
        model = self.server.model
        original = model.stream_write

        def timed(index, positions, velocities, crc, now):
            original(index, positions, velocities, crc, now)
            self.writes.append((time.perf_counter(), int(index), len(positions) // 5))
        model.stream_write = timed  # type: ignore[method-assign]

    def fresh(self) -> None:
        self.run(self.server.power_cycle(self.params))
        self.writes = []
        self._wrap()

    def close(self) -> None:
        self.run(self.server.stop())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


class Stack:
    """Router and services as processes (their log in ``tmp``); the PLC at ``sim``."""

    def __init__(self, tmp: Path, sim: Sim, lead_s: float, start_lead: int = 0) -> None:
        self.endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
        env = {**os.environ, "PYTHONPATH": str(ROOT), "DELTAPLAN_STREAM_LEAD": repr(lead_s),
               "DELTAPLAN_GATEWAY_EXECUTED_FILE": str(tmp / "executed")}
        self.log = open(tmp / "stack.log", "a")  # noqa: SIM115 - open while the stack runs
        self.procs: dict[str, subprocess.Popen] = {}

        def spawn(name: str, *args: str) -> None:
            self.procs[name] = subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=env,
                                                stdout=self.log, stderr=self.log, stdin=subprocess.DEVNULL)
        spawn("router", "shared.bus", "router", "--listen", self.endpoint)
        time.sleep(1.0)
        for name in ("segmenter", "timescaler", "kinematics"):
            spawn(name, f"services.{name}", "--endpoint", self.endpoint)
        spawn("recorder", "services.recorder", "--endpoint", self.endpoint, "--recordings", str(tmp / "rec"))
        spawn("plc_gateway", "services.plc_gateway", "--endpoint", self.endpoint, "--plc", sim.url, "--insecure",
              "--bus-stream-lead", str(start_lead))
        with bus.open_session(self.endpoint) as s:
            bus.wait_alive(s, NAME, ("segmenter", *SERVICES), timeout=60)

    def close(self) -> None:
        for p in reversed(list(self.procs.values())):
            p.terminate()
        for p in self.procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        self.log.close()


def rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


class Memory:
    """The largest RSS [MB] of each process while the block runs, sampled every ``period`` s,
    and the RSS at its start."""

    def __init__(self, pids: dict[str, int], period: float = 0.25) -> None:
        self.pids, self.period = pids, period
        self.start = {n: rss_mb(p) for n, p in pids.items()}
        self.peak = dict(self.start)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        while not self._stop.wait(self.period):
            for n, p in self.pids.items():
                self.peak[n] = max(self.peak[n], rss_mb(p))

    def __enter__(self) -> Memory:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def first_motion(client: StreamClient, points: PointTable, settings: PlanSettings, window_s: float,
                 timeout: float) -> tuple[float, float, Any]:
    """Seconds from the request to the first joint window and to the first Progress; the outcome."""
    h = client.start(points, settings, window_s=window_s)
    out = h.wait(timeout=timeout)
    return out.first_window_s, out.first_motion_s, out


def batch_10s(session: Any, points: PointTable) -> tuple[float, float]:
    """The batch way: plan through the bus, then the gateway's upload [s each]."""
    from shared.client import submit_points

    from deltaplan.execution import upload
    t0 = time.perf_counter()
    res = submit_points(session, points, THESIS, NAME)
    plan_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    upload(session, NAME, res.run, stream=open(os.devnull, "w"), tty=False)  # noqa: SIM115
    up_s = time.perf_counter() - t0
    from shared.messages import Abort
    bus.publish(session, Abort(run=res.run, robot=NAME, source="bench", reason="bench"))
    time.sleep(0.5)
    return plan_s, up_s


def retarget_latency(sim: Sim, client: StreamClient, points: PointTable, count: int = 5) -> list[float]:
    """Seconds from each retarget called to the StreamWrite of the first sample it changed."""
    targets = [parse_points(f"name,x,y,z,rho,q4,q5\nR{k},{0.06 * (-1) ** k:.3f},{0.01 * k:.3f},-1.40,0,-49.8,0\n")
               for k in range(count)]                        # each somewhere else
    h = client.start(points, THESIS, window_s=0.25)
    deadline = time.monotonic() + 30
    while (h.progress is None or h.progress.index < 1000) and time.monotonic() < deadline:
        time.sleep(0.01)
    out = []
    for k in range(count):
        t0 = time.perf_counter()
        try:
            effect = h.retarget(targets[k])
        except CommandRefused as exc:
            print(f"retarget {k + 1} refused: {exc}", file=sys.stderr)
            out.append(float("nan"))
            continue
        while True:
            hit = [w for w in sim.writes if w[0] >= t0 and w[1] + w[2] > effect.sample]
            if hit or time.perf_counter() - t0 > 5:
                break
            time.sleep(0.001)
        out.append(hit[0][0] - t0 if hit else float("nan"))
        time.sleep(1.0)
    h.wait(timeout=120)
    return out


def first_motions(repeat: int = 3) -> list[tuple[str, float, float]]:
    """(program, seconds to the first window, to the first motion) of the 10 s pick-and-place
    (0.25 s windows) and the 10 min and 1 h loops (1 s windows) at 1x, ``repeat`` times in
    turn in one stack, each run aborted once the robot moves."""
    from shared.messages import Abort
    out = []
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        pick = read_points(ROOT / "examples" / "pick_and_place.csv")
        programs = [("10 s pick-and-place", pick, THESIS, 0.25)]
        for name, laps in (("10 min cuboid loop", 27), ("1 h cuboid loop", 159)):
            pts = read_points(loop_points(laps, tmp / f"loop{laps}.csv"))
            programs.append((name, pts, PlanSettings().with_file_limits(pts.limits), 1.0))
        sim = Sim(1.0)
        stack = Stack(tmp, sim, lead_s=3.0)
        try:
            with bus.open_session(stack.endpoint) as session, StreamClient(session, NAME) as client:
                first_motion(client, WARM, THESIS, 1.0, 60)                  # a warm-up
                for _ in range(repeat):
                    for name, pts, settings, window_s in programs:
                        sim.fresh()
                        h = client.start(pts, settings, window_s=window_s)
                        deadline = time.monotonic() + 30
                        while h.first_motion_s != h.first_motion_s and time.monotonic() < deadline:
                            time.sleep(0.005)                               # NaN until the first Progress
                        out.append((name, h.first_window_s, h.first_motion_s))
                        bus.publish(session, Abort(run=h.run, robot=NAME, source="bench", reason="bench"))
                        time.sleep(2.0)
        finally:
            stack.close()
            sim.close()
    return out


def run(time_scale: float = 20.0, hour: bool = True) -> dict[str, Any]:
    figures: dict[str, Any] = {"time_scale": time_scale, "programs": []}
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        pick = read_points(ROOT / "examples" / "pick_and_place.csv")
        programs = [("10 s pick-and-place", pick, THESIS, 0.25, 1.0)]
        for name, laps in (("10 min cuboid loop", 27), ("1 h cuboid loop", 159))[: 2 if hour else 1]:
            pts = read_points(loop_points(laps, tmp / f"loop{laps}.csv"))
            programs.append((name, pts, PlanSettings().with_file_limits(pts.limits), 1.0, time_scale))
        # at 1x: the 10 s program, the batch way, the retargets
        sim = Sim(1.0)
        stack = Stack(tmp, sim, lead_s=3.0)
        try:
            with bus.open_session(stack.endpoint) as session, StreamClient(session, NAME) as client:
                batch_10s(session, pick)                                   # warm-ups
                sim.fresh()
                first_motion(client, pick, THESIS, 0.25, 60)
                plans, ups = zip(*[batch_10s(session, pick) for _ in range(3)])
                figures["batch_plan_s"], figures["batch_upload_s"] = statistics.median(plans), statistics.median(ups)
                sim.fresh()
                figures["retarget_s"] = retarget_latency(sim, client, pick)
        finally:
            stack.close()
            sim.close()
        # every program at its scale, memory sampled
        for name, pts, settings, window_s, scale in programs:
            sim = Sim(scale)
            # one second of wall time ahead, in the timescaler's queue and in the ring at Start
            stack = Stack(tmp, sim, lead_s=max(3.0, scale), start_lead=0 if scale == 1 else int(scale * 1000))
            try:
                with bus.open_session(stack.endpoint) as session, StreamClient(session, NAME) as client:
                    first_motion(client, WARM, THESIS, window_s, 60)          # a warm-up
                sim.fresh()
                pids = {n: p.pid for n, p in stack.procs.items() if n != "segmenter"}
                pids["bench + plc_sim"] = os.getpid()
                with bus.open_session(stack.endpoint) as session, StreamClient(session, NAME) as client, \
                        Memory(pids) as mem:
                    t0 = time.perf_counter()
                    fw, fm, out = first_motion(client, pts, settings, window_s, timeout=4000 / scale + 600)
                    wall = time.perf_counter() - t0
                figures["programs"].append({"program": name, "samples": out.samples, "windows": out.windows,
                                            "state": out.status.state, "detail": out.status.detail,
                                            "first_window_s": fw, "first_motion_s": fm, "wall_s": wall,
                                            "scale": scale, "start_mb": mem.start, "peak_mb": mem.peak})
            finally:
                stack.close()
                sim.close()
    return figures


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.stream_bus", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--time-scale", type=float, default=20.0,
                    help="the simulated PLC's clock for the 10 min and 1 h programs (default %(default)s)")
    ap.add_argument("--skip-hour", action="store_true", help="without the 1 h program")
    ap.add_argument("--first-only", action="store_true", help="the first motion alone, three times each (1x)")
    a = ap.parse_args(argv)
    if a.first_only:
        rows = first_motions()
        print("request to first window / first motion through the stack (1x; each run aborted once it moves):")
        for name in dict.fromkeys(r[0] for r in rows):
            got = [r for r in rows if r[0] == name]
            print(f"  {name:22} " + ", ".join(f"{w * 1e3:.0f} / {m * 1e3:.0f} ms" for _, w, m in got))
        return 0
    f = run(a.time_scale, hour=not a.skip_hour)
    print("streaming through the stack (router, timescaler, kinematics, recorder, gateway as processes; the "
          "simulated PLC in the bench process)")
    print(f"  batch, 10 s pick-and-place: plan through the bus {f['batch_plan_s'] * 1e3:.0f} ms + upload "
          f"{f['batch_upload_s'] * 1e3:.0f} ms = {(f['batch_plan_s'] + f['batch_upload_s']) * 1e3:.0f} ms before "
          f"the robot could start (aim for streaming: <= 100 ms)")
    r = [x * 1e3 for x in f["retarget_s"] if x == x] or [float("nan")]
    print(f"  retarget, command to the first changed sample written to the ring (1x, 0.25 s windows): median "
          f"{statistics.median(r):.1f} ms, max {max(r):.1f} ms of {len(r)} (aim <= 20 ms)")
    print(f"  {'program':22} {'samples':>9} {'windows':>8} {'1st window':>11} {'1st motion':>11} {'wall':>8}  "
          f"outcome")
    for p in f["programs"]:
        print(f"  {p['program']:22} {p['samples']:>9} {p['windows']:>8} {p['first_window_s'] * 1e3:>8.0f} ms "
              f"{p['first_motion_s'] * 1e3:>8.0f} ms {p['wall_s']:>6.0f} s  {p['state']} at {p['scale']:g}x")
        if p["state"] != "done":
            print(f"    {p['detail']}")
    names = list(f["programs"][0]["peak_mb"])
    print("  memory, RSS [MB] at the start -> the largest while streaming:")
    print(f"  {'program':22} " + " ".join(f"{n:>18}" for n in names))
    for p in f["programs"]:
        print(f"  {p['program']:22} " + " ".join(f"{p['start_mb'][n]:>7.0f} -> {p['peak_mb'][n]:>6.0f}  "
                                                 for n in names))
    return 0


if __name__ == "__main__":
    sys.exit(main())
