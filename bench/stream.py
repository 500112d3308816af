"""Benchmark: time to first motion, streaming against batch, and the ring's fill over a run.

Run ``python -m bench.stream [--repeats K] [--time-scale S]``.  Plans the 10 s pick-and-place
of examples/ (10 303 samples) in this process, then against ``python -m services.plc_sim`` as
its own process (loopback, insecure, ideal axes) measures from "plan ready" to the PLC's
accepted Start:

- batch: the gate on the whole trajectory, the upload (BeginUpload, WriteChunk..., Commit),
  a Heartbeat, Start (then Abort);
- streaming: :func:`services.plc_gateway.stream.stream_to_plc` with windows of 250 samples,
  from the call to the accepted Start (BeginStream, the gate and StreamWrite of the windows up
  to the low-water mark plus the lead); one streamed run goes on to its end and its fill (samples
  ahead of the commanded one, per status read) is summarised.

The plan time itself (the same for both until the planner streams windows) is printed apart.
``run()`` returns the figures.
"""
from __future__ import annotations

import argparse
import asyncio
import contextlib
import statistics
import time
from pathlib import Path

import numpy as np

from shared.config import load_robot
from shared.points import read_points
from shared.settings import PlanSettings

from bench.upload import endpoint, plc_sim_process
from deltaplan.pipeline import plan
from services.plc_gateway.client import ClientConfig, PlcClient
from services.plc_gateway.gate import trajectory_problem
from services.plc_gateway.stream import stream_to_plc, windows_of

ROOT = Path(__file__).resolve().parents[1]


def _sim_process(url: str, time_scale: float) -> contextlib.AbstractContextManager[None]:
    return plc_sim_process(["--endpoint", url, "--insecure", "--servo-tau", "0", "--time-scale", str(time_scale)])


async def _measure(url: str, joint, robot, repeats: int) -> dict[str, object]:
    cycle = robot.cycle
    batch, streamed, reports = [], [], []
    async with PlcClient(ClientConfig(url, timeout=30)) as plc:
        for _ in range(repeats + 1):                     # the first of each is a warm-up
            t0 = time.perf_counter()
            assert trajectory_problem(joint, robot, cycle) is None
            await plc.upload(joint.m, joint.dm, cycle)
            await plc.heartbeat(int(time.time_ns() // 1000) & 0xFFFFFFFF)
            await plc.start()
            batch.append(time.perf_counter() - t0)
            await plc.abort()
            report = await stream_to_plc(plc, windows_of(joint), robot, cycle)
            assert report.final is not None and report.final.state.name == "Done", report.final.fault_text
            streamed.append(report.first_motion_s)
            reports.append(report)
        limits = await plc.stream_limits()
    fill = np.array([a for r in reports[1:] for _, a in r.fill])
    last = reports[-1].fill
    # the fill of the last run at every second of the robot's time (the first read after it)
    scale = (len(joint.t) * cycle) / max(reports[-1].seconds - reports[-1].first_motion_s, 1e-9)
    series = []
    for second in range(int(len(joint.t) * cycle) + 1):
        after = [a for t, a in last if t * scale >= second]
        if after:
            series.append((second, after[0]))
    return {"batch_s": statistics.median(batch[1:]), "stream_s": statistics.median(streamed[1:]),
            "fill_min": int(fill.min()), "fill_median": float(np.median(fill)),
            "fill_max": int(fill.max()), "low_water": limits.low_water, "capacity": limits.capacity,
            "reads": len(fill), "samples": int(len(joint.t)), "series": series}


def run(repeats: int = 3, time_scale: float = 1.0) -> dict[str, object]:
    """First-motion medians [s] (batch, stream) and the ring's fill [samples ahead]."""
    robot = load_robot()
    pts = read_points(str(ROOT / "examples" / "pick_and_place.csv"))
    t0 = time.perf_counter()
    joint = plan(pts, robot, PlanSettings().with_file_limits(pts.limits)).joint
    plan_s = time.perf_counter() - t0
    url = endpoint()
    with _sim_process(url, time_scale):
        figures = asyncio.run(_measure(url, joint, robot, repeats))
    return {"plan_s": plan_s, "time_scale": time_scale, **figures}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.stream", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--time-scale", type=float, default=1.0,
                    help="the simulated PLC's clock against the wall clock (default %(default)s)")
    a = ap.parse_args(argv)
    f = run(a.repeats, a.time_scale)
    print(f"pick-and-place, {f['samples']:,} samples; plan {f['plan_s'] * 1000:.0f} ms (not included "
          f"below); simulated PLC as its own process at {f['time_scale']:g}x, median of {a.repeats}")
    print(f"plan ready -> Start accepted: batch (gate + upload + Start) {f['batch_s'] * 1000:.1f} ms, "
          f"streaming (BeginStream + first windows + Start) {f['stream_s'] * 1000:.1f} ms")
    print(f"ring fill while streaming ({f['reads']} status reads, capacity {f['capacity']}, low-water "
          f"mark {f['low_water']}): min {f['fill_min']}, median {f['fill_median']:.0f}, max "
          f"{f['fill_max']} samples ahead")
    print("fill of the last run by robot time: " + ", ".join(f"{s} s {a}" for s, a in f["series"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
