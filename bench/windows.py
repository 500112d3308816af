"""Benchmark: the windowed planner (services.timescaler.windows) against the batch plan.

Time to the first window (0.5 s of samples, checked) for the 10 s pick-and-place, a 10 min and
a 1 h loop of the small cuboid (examples/cuboid_small.csv repeated: 27 and 159 laps of 22.767 s,
every speed given, a stop at A each lap), against the batch plan of the same; the planning time
of a window against its duration over the first ``--windows`` windows (median and worst), and
the peak memory the planner allocates over them (tracemalloc, a second pass; the segment plan
made before): the same for 10 min and 1 h, the look-ahead's, not the program's.  The
batch of the loops cannot be measured: a run holds at most 230,000 samples (230 s at 1 ms,
``shared.limits.PlanLimits.max_samples``), the loops have 0.6 M and 3.6 M; the batch's time is
then extrapolated from the one-lap batch (linear in samples, bench.plan), marked so.

``python -m bench.windows [--windows N]``
"""
from __future__ import annotations

import argparse
import math
import statistics
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

from shared.config import RobotConfig, load_robot
from shared.points import read_points
from shared.segmenting import build_segments
from shared.segments import Keyframe, SegmentPlan
from shared.settings import PlanSettings
from shared.trajectory_check import check

from deltaplan.pipeline import plan as batch_plan
from services.timescaler.windows import WindowPlanner

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SECONDS = 0.5


def repeat_plan(plan: SegmentPlan, laps: int) -> SegmentPlan:
    """``plan`` (a loop: its last point is its first, at rest) run ``laps`` times: the segments
    and keyframes of lap L with their indices and points moved on by L laps (the segmenter's own
    plan of the repeated points, without its limits of a run's size)."""
    n = len(plan.point_names) - 1                  # points a lap adds
    segs, keys = [], []
    for lap in range(laps):
        for seg in plan.segments:
            segs.append(replace(seg, index=len(segs), point=seg.point + lap * n))
        for k in plan.keyframes:
            if lap and k.point == 0:
                continue                           # the previous lap's last keyframe, the same point
            keys.append(Keyframe(point=k.point + lap * n, q4=k.q4, q5=k.q5))
    names = tuple(plan.point_names[:-1]) * laps + (plan.point_names[-1],)
    return replace(plan, segments=tuple(segs), keyframes=tuple(keys), point_names=names)


def example_plan(name: str, robot: RobotConfig) -> SegmentPlan:
    pts = read_points(EXAMPLES / name)
    return build_segments(pts, PlanSettings().with_file_limits(pts.limits), robot)


def loop_plan(seconds: float, robot: RobotConfig) -> SegmentPlan:
    """The small cuboid repeated for at least ``seconds`` [s] (22.767 s a lap)."""
    return repeat_plan(example_plan("cuboid_small.csv", robot), max(1, math.ceil(seconds / 22.767)))


def first_window(plan: SegmentPlan, robot: RobotConfig, windows: int) -> dict:
    t0 = time.perf_counter()
    wp = WindowPlanner(plan, robot, check, SECONDS)
    next(wp)
    first = time.perf_counter() - t0
    timed = wp.segments_timed
    each = []
    for _ in range(windows - 1):
        t1 = time.perf_counter()
        w = next(wp, None)
        if w is None:
            break
        each.append(time.perf_counter() - t1)
    tracemalloc.start()                          # a second pass, traced: the memory the planner allocates
    wp = WindowPlanner(plan, robot, check, SECONDS)
    for _ in range(windows):
        if next(wp, None) is None:
            break
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return {"first": first, "timed": timed, "each": each, "whole": wp.whole, "peak": peak, "held": wp.held}


def run(windows: int) -> list[dict]:
    robot = load_robot()
    pp = example_plan("pick_and_place.csv", robot)
    WindowPlanner(pp, robot, check, SECONDS).__next__()            # warm-up (imports, caches)
    rows = []
    pts = read_points(EXAMPLES / "pick_and_place.csv")
    pp_s = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        r = batch_plan(pts, robot, PlanSettings().with_file_limits(pts.limits))
        pp_s = min(pp_s, time.perf_counter() - t0)
    rows.append({"name": "pick-and-place 10.3 s", "segments": len(pp.segments), "duration": r.task.duration,
                 "batch": pp_s, "extrapolated": False, **first_window(pp, robot, windows)})
    cub = read_points(EXAMPLES / "cuboid_small.csv")
    lap_s = math.inf
    for _ in range(3):                                              # the best of three
        t0 = time.perf_counter()
        lap = batch_plan(cub, robot, PlanSettings().with_file_limits(cub.limits))
        lap_s = min(lap_s, time.perf_counter() - t0)
    for label, seconds in (("cuboid loop 10 min", 600.0), ("cuboid loop 1 h", 3600.0)):
        t0 = time.perf_counter()
        plan = loop_plan(seconds, robot)
        made = time.perf_counter() - t0
        laps = len(plan.segments) // len(lap.plan.segments)
        rows.append({"name": label, "segments": len(plan.segments), "duration": laps * lap.task.duration,
                     "batch": laps * lap_s, "extrapolated": True, "made": made,
                     **first_window(plan, robot, windows)})
    return rows


def table(rows: list[dict]) -> list[str]:
    out = [f"| program | segments | duration | batch plan | first window ({SECONDS:g} s) | segments timed "
           "for it | window planning time: median / worst (share of the window's duration) | peak memory "
           "allocated over the windows (tracemalloc) |",
           "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        batch = f"{r['batch'] * 1e3:.0f} ms" + (" (extrapolated from a lap)" if r["extrapolated"] else "")
        med = statistics.median(r["each"]) if r["each"] else math.nan
        worst = max(r["each"]) if r["each"] else math.nan
        share = f"{med * 1e3:.1f} / {worst * 1e3:.1f} ms ({med / SECONDS * 100:.1f} / {worst / SECONDS * 100:.1f} %)"
        out.append(f"| {r['name']}{' (planned whole)' if r['whole'] else ''} | {r['segments']} | "
                   f"{r['duration']:.1f} s | {batch} | {r['first'] * 1e3:.1f} ms | {r['timed']} | {share} | "
                   f"{r['peak'] / 1e6:.1f} MB |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.windows", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--windows", type=int, default=40, help="windows timed after the first (default 40)")
    a = ap.parse_args(argv)
    rows = run(a.windows)
    print("\n".join(table(rows)))
    for r in rows:
        if "made" in r:
            print(f"{r['name']}: its segment plan repeated in {r['made'] * 1e3:.0f} ms (not in the times above)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
