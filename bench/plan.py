"""Benchmark: in-process plan time, points to machine coordinates (parsing the points text,
segmenter, timescaler with the time-optimal bound, IK and every check, machine map; file reading
and writing excluded).  The robot config is loaded once, as the CLI and the services do (its
load, TOML parse and validation, is timed on its own).

``python -m bench.plan [--repeats K] [--profile]``: the median of K runs (after WARMUP untimed
ones) for the thesis pick-and-place at its 1 ms cycle and for a path LONG = 22 times longer (the pick-and-place there
and back, 22 legs: 226,632 samples, the longest multiple under the cap of a run,
``shared.limits.Limits.max_samples`` = 230,000, which 23 legs would pass), samples per second, its aim
(``AIM_MS`` x LONG x 1.04: linear), and the pick-and-place with its speeds blank (as fast as allowed);
with ``--profile`` (and whenever the pick-and-place takes over 10 ms) the hot spots from
cProfile.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import time
from pathlib import Path

from shared.config import load_robot
from shared.points import parse_points
from shared.settings import PlanSettings

from bench.thesis import blank_speeds
from deltaplan.pipeline import plan_points
from services.timescaler.bound import time_optimal_bound

THESIS = dict(v_max=0.05, a_max=0.2, j_max=0.4)
EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "pick_and_place.csv"
AIM_MS = 5.0
#: the longest multiple of the pick-and-place whose plan fits a run (226,632 samples <= 230,000)
LONG = 22
#: the long path's aim: linear in its length, with 4 % slack
LONG_SLACK = 1.04


def pick_and_place_text(blank: bool = False) -> str:
    text = EXAMPLE.read_text()
    return blank_speeds(text) if blank else text


def long_text(times: int = LONG) -> str:
    """The pick-and-place ``times`` times: there and back (A B C D C B A ...), same blends and
    speeds; the path is ``times`` times as long."""
    rows = [line for line in EXAMPLE.read_text().splitlines() if line and not line.startswith("#")]
    header, pts = rows[0], rows[1:]
    seq = []
    for k in range(times):
        leg = pts if k % 2 == 0 else pts[::-1]
        seq.extend(leg if k == 0 else leg[1:])
    out = [header]
    for i, row in enumerate(seq):
        cols = row.split(",")
        cols[0] = f"{cols[0]}{i}"
        if 0 < i < len(seq) - 1 and cols[6] != "":
            cols[6] = cols[7] = ""                # orientation only at the ends (it never changes)
        out.append(",".join(cols))
    return "\n".join(out) + "\n"


#: untimed runs before the timed ones: imports and caches, and the allocator's heap, which grows
#: over the first two or three plans of a process (their page faults add ~1800, 1150, 800 pages,
#: 3-13 ms, to the first three pick-and-place plans); a service plans in this steady state
WARMUP = 3


def _median(fn, repeats: int, warmup: int = WARMUP) -> tuple[float, object]:
    """Median wall time [s] of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones, and the
    last result (kept alive while the next call runs, as a caller holding a plan would)."""
    out = None
    for _ in range(max(1, warmup)):
        out = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def plan_once(text: str, settings: PlanSettings, robot=None):
    """One in-process plan of a points text (``robot``: a loaded config, default the shipped one,
    loaded here)."""
    robot = load_robot() if robot is None else robot
    return plan_points(parse_points(text, "bench.csv"), robot, settings)


def worker_effect(text: str, settings: PlanSettings, robot, repeats: int) -> dict[str, float]:
    """Median wall time and main-thread CPU time [s] of a plan with the worker thread
    (shared.worker) on and off, interleaved (on, off, on, ...) after WARMUP untimed plans each:
    the main thread's CPU time is what the plan costs the caller's core, the rest ran beside it."""
    from shared import worker
    was = worker.ENABLED
    times: dict[str, list[float]] = {}
    try:
        for k in range(WARMUP + repeats):
            for mode in (True, False):
                worker.ENABLED = mode
                w0, c0 = time.perf_counter(), time.thread_time()
                plan_once(text, settings, robot)
                if k >= WARMUP:
                    key = "on" if mode else "off"
                    times.setdefault(f"{key}_wall", []).append(time.perf_counter() - w0)
                    times.setdefault(f"{key}_main_cpu", []).append(time.thread_time() - c0)
    finally:
        worker.ENABLED = was
    return {k: statistics.median(v) for k, v in times.items()}


def hot_spots(text: str, settings: PlanSettings, top: int = 8) -> list[str]:
    """The functions with the most own time in one plan (cProfile), the worker thread off (the
    profile sees one thread: with it on, the work beside shows as waits for the worker)."""
    from shared import worker
    robot = load_robot()
    points = parse_points(text, "bench.csv")
    was, worker.ENABLED = worker.ENABLED, False
    try:
        plan_points(points, robot, settings)       # warm-up: the profile is of a plan like the timed ones
        prof = cProfile.Profile()
        prof.enable()
        plan_points(points, robot, settings)
        prof.disable()
    finally:
        worker.ENABLED = was
    buf = io.StringIO()
    stats = pstats.Stats(prof, stream=buf).sort_stats("tottime")
    rows = []
    total = sum(v[2] for v in stats.stats.values())
    for (fname, line, func), (_cc, _nc, tt, _ct, _) in sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]:
        short = "/".join(Path(fname).parts[-2:]) if "/" in fname else fname
        rows.append(f"{tt * 1000:7.2f} ms own ({tt / total * 100:4.1f} %)  {short}:{line} {func}")
    return rows


def run(repeats: int = 7, profile: bool = False) -> dict:
    """Rows of (case, median seconds, samples, samples per second) and the hot spots."""
    robot = load_robot()
    cases = [("pick-and-place, 1 ms", pick_and_place_text(), PlanSettings(**THESIS)),
             (f"{LONG}x longer path, 1 ms", long_text(LONG), PlanSettings(**THESIS)),
             ("pick-and-place, speeds blank", pick_and_place_text(True),
              PlanSettings(**THESIS))]
    rows = []
    for name, text, settings in cases:
        long = "longer" in name                    # each of its plans allocates ~0.5 GB afresh anyway
        reps = max(3, repeats // 2) if long else repeats
        sec, result = _median(lambda: plan_once(text, settings, robot), reps, warmup=1 if long else WARMUP)
        rows.append({"case": name, "seconds": sec, "samples": result.report.samples,
                     "samples_per_s": result.report.samples / sec, "duration": result.report.duration,
                     "ok": result.report.ok})
    # the bound alone, on the pick-and-place plan
    from shared.segmenting import build_segments
    plan = build_segments(parse_points(pick_and_place_text(), "b.csv"), PlanSettings(**THESIS), robot)
    sec, _ = _median(lambda: time_optimal_bound(plan, robot), repeats)
    robot_sec, _ = _median(load_robot, repeats)
    effect = worker_effect(pick_and_place_text(), PlanSettings(**THESIS), robot, repeats)
    out = {"worker": effect, "rows": rows, "bound_seconds": sec, "robot_seconds": robot_sec,
           "growth": rows[1]["seconds"] / rows[0]["seconds"] / LONG,
           "aims_ms": [AIM_MS, AIM_MS * LONG * LONG_SLACK, None]}
    if profile or rows[0]["seconds"] * 1000 > AIM_MS:
        out["hot_spots"] = hot_spots(pick_and_place_text(), PlanSettings(**THESIS))
    return out


def table(r: dict) -> list[str]:
    lines = ["| case | plan time (median) | aim | samples | samples / s |", "|---|---:|---:|---:|---:|"]
    for row, aim in zip(r["rows"], r["aims_ms"], strict=True):
        verdict = "" if aim is None else f"<= {aim:.0f} ms ({'met' if row['seconds'] * 1000 <= aim else 'not met'})"
        lines.append(f"| {row['case']} | {row['seconds'] * 1000:.1f} ms | {verdict} | {row['samples']:,} | "
                     f"{row['samples_per_s']:,.0f} |")
    lines.append(f"| time-optimal bound alone (pick-and-place) | {r['bound_seconds'] * 1000:.2f} ms | | |")
    lines.append(f"| robot config load (once a process; not in the plan times) "
                 f"| {r['robot_seconds'] * 1000:.2f} ms | | |")
    w = r["worker"]
    lines.append(f"| pick-and-place, worker thread on / off (DELTAPLAN_WORKER=1 / 0), interleaved | "
                 f"{w['on_wall'] * 1000:.1f} / {w['off_wall'] * 1000:.1f} ms | | | |")
    lines.append(f"| the same, CPU time of the calling thread on / off | "
                 f"{w['on_main_cpu'] * 1000:.1f} / {w['off_main_cpu'] * 1000:.1f} ms | | | |")
    lines.append("")
    lines.append(f"growth: the {LONG}x path takes {r['growth']:.2f} x {LONG} the time of the pick-and-place "
                 "(1.00 = linear)")
    if "hot_spots" in r:
        lines.append(f"hot spots of one pick-and-place plan (cProfile, own time; aim {AIM_MS:g} ms):")
        lines += ["    " + h for h in r["hot_spots"]]
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.plan", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    r = run(a.repeats, a.profile)
    print("\n".join(table(r)))
    summarise(r)
    return 0


def summarise(r: dict) -> None:
    """Rows ``plan``, ``long`` and the pick-and-place of ``fastest`` of the summary (bench.summary)."""
    from bench import summary
    pp, long, blank = r["rows"]
    why = ""
    if "hot_spots" in r:
        why = "the most own time: " + r["hot_spots"][0].split("  ", 1)[-1].strip()
    summary.record("plan", f"{pp['seconds'] * 1e3:.1f} ms ({pp['samples_per_s'] / 1e6:.2f} M samples/s)",
                   pp["seconds"] <= 0.005, why)
    long_aim = AIM_MS * LONG * LONG_SLACK / 1000
    summary.record("long", f"{long['seconds']:.2f} s ({r['growth']:.2f} x linear)", long["seconds"] <= long_aim,
                   f"{long['seconds'] / long_aim:.1f}x the aim; {long['samples']:,} samples at "
                   f"{long['samples_per_s'] / 1e6:.2f} M samples/s")
    summary.part("fastest", "pick-and-place", blank["seconds"], 0.020)


if __name__ == "__main__":
    raise SystemExit(main())
