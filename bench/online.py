"""Online changes (services.timescaler.online; docs/planning.md, "Online changes"): the time
from the points to the first window (the program made and its first window planned and
checked: the first motion's share of the planner) for 10 s, 10 min and 1 h, its segments built
all at once (``build_segments``) or as the look-ahead reaches them (``lazy_segments``); the time
from each command (stop, resume, append, retarget) to its Effect, on the 10 s pick-and-place
(planned whole) and the 1 h loop of the small cuboid (timed in windows), each command given at
several points of the program; with what it did: the samples from the first one not yet given
to the first one it changes (a stop ramp that the path's limits refuse at its start begins
later), and for a stop the stream time to rest.  ``python -m bench.online [--repeat N]``."""
from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

from shared.config import RobotConfig, load_robot
from shared.points import PointTable, parse_points, read_points
from shared.segmenting import build_segments, lazy_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from services.timescaler.online import OnlineProgram, Segmenter

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
#: points appended, and a retarget's, near both programs' ends (within reach, the wrist given)
APPEND = "name,x,y,z,q4,q5\nE,0.05,0.05,-1.40,10,0\nF,0.0,0.08,-1.43,0,-5\n"
RETARGET = "name,x,y,z,q4,q5\nG,-0.05,-0.05,-1.38,,\nH,0.06,0.06,-1.42,15,5\n"
#: the windows given out before the commands (0.25 s each)
AT = (4, 9, 14, 22, 31)
LAP = 22.767          # [s] a lap of the small cuboid


def loop_points(seconds: float) -> PointTable:
    """The small cuboid's points repeated for at least ``seconds`` [s]."""
    rows = (EXAMPLES / "cuboid_small.csv").read_text().splitlines()
    head = [r for r in rows if r.startswith("#") or r.startswith("name,")]
    body = [r for r in rows if r and not r.startswith("#") and not r.startswith("name,")]
    laps = max(1, math.ceil(seconds / LAP))
    return parse_points("\n".join(head + body + body[1:] * (laps - 1)) + "\n", "cuboid loop")


def _take(prog: OnlineProgram, n: int) -> None:
    for _ in range(n):
        if prog.next_window() is None:
            return


def _drain(prog: OnlineProgram) -> float:
    """Windows until None; the stream time [s] of the last sample."""
    t = prog.given() * prog.cycle
    while (w := prog.next_window()) is not None:
        t = float(w.task.t[-1])
    return t


def measure(points: PointTable, robot: RobotConfig, repeat: int) -> dict[str, list[tuple[float, int, float]]]:
    """Per command: (seconds to its Effect, samples from the first not given to its Effect's
    sample, for a stop the stream seconds from the command to rest) at each of AT, ``repeat``
    times."""
    settings = PlanSettings().with_file_limits(points.limits)
    out: dict[str, list[tuple[float, int, float]]] = {k: [] for k in ("stop", "resume", "append", "retarget")}
    more, other = parse_points(APPEND), parse_points(RETARGET)
    for _ in range(repeat):
        for at in AT:
            prog = OnlineProgram(points, settings, robot, check, 0.25, segments=lazy_segments)
            _take(prog, at)
            k = prog.given()
            t0 = time.perf_counter()
            e = prog.stop()
            out["stop"].append((time.perf_counter() - t0, e.sample - k, _drain(prog) - k * prog.cycle))
            k = prog.given()
            t0 = time.perf_counter()
            e = prog.resume()
            out["resume"].append((time.perf_counter() - t0, e.sample - k, math.nan))
            _take(prog, 2)
            k = prog.given()
            t0 = time.perf_counter()
            e = prog.append(more)
            out["append"].append((time.perf_counter() - t0, e.sample - k, math.nan))
            _take(prog, 2)
            k = prog.given()
            t0 = time.perf_counter()
            e = prog.retarget(other)
            out["retarget"].append((time.perf_counter() - t0, e.sample - k, math.nan))
    return out


def first_window(points: PointTable, robot: RobotConfig, segments: Segmenter, repeat: int = 3) -> float:
    """Seconds from the points to the online program's first window, the best of ``repeat``."""
    settings = PlanSettings().with_file_limits(points.limits)
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        prog = OnlineProgram(points, settings, robot, check, 0.25, segments=segments)
        prog.next_window()
        best = min(best, time.perf_counter() - t0)
    return best


def first_windows(robot: RobotConfig) -> list[str]:
    """The table of :func:`first_window` for 10 s, 10 min and 1 h, both segmenters."""
    pick = read_points(EXAMPLES / "pick_and_place.csv")
    first_window(pick, robot, lazy_segments, 1)                     # warm-up
    lines = ["| program | points | first window, every segment built first (build_segments) | first window, "
             "the segments of its look-ahead (lazy_segments) |", "|---|---:|---:|---:|"]
    for name, points in (("pick-and-place 10.3 s", pick), ("cuboid loop 10 min", loop_points(600.0)),
                         ("cuboid loop 1 h", loop_points(3600.0))):
        whole, lazy = first_window(points, robot, build_segments), first_window(points, robot, lazy_segments)
        lines.append(f"| {name} | {len(points.points)} | {whole * 1e3:.1f} ms | {lazy * 1e3:.1f} ms |")
    return lines


def table(rows: list[tuple[str, dict[str, list[tuple[float, int, float]]]]]) -> list[str]:
    lines = ["| program | command | to its Effect: median / worst | samples to the first changed one: median / "
             "worst | stop: stream time to rest, median / worst |", "|---|---|---:|---:|---:|"]
    for name, res in rows:
        for cmd, vals in res.items():
            secs = [v[0] for v in vals]
            lag = [v[1] for v in vals]
            rest = [v[2] for v in vals if not math.isnan(v[2])]
            tail = f"{statistics.median(rest):.3f} / {max(rest):.3f} s" if rest else ""
            lines.append(f"| {name} | {cmd} | {statistics.median(secs) * 1e3:.1f} / {max(secs) * 1e3:.1f} ms | "
                         f"{statistics.median(lag):.0f} / {max(lag)} | {tail} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.online", description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=2, help="times each command is given at each point (default 2)")
    ap.add_argument("--first-only", action="store_true", help="the first windows only, not the commands")
    args = ap.parse_args(argv)
    robot = load_robot()
    print("\n".join(first_windows(robot)) + "\n")
    if args.first_only:
        return 0
    pick = read_points(EXAMPLES / "pick_and_place.csv")
    measure(pick, robot, 1)                          # warm-up: imports, caches
    rows = [("pick-and-place 10.3 s (planned whole)", measure(pick, robot, args.repeat))]
    t0 = time.perf_counter()
    loop = loop_points(3600.0)
    made = time.perf_counter() - t0
    rows.append((f"cuboid loop 1 h ({len(loop.points)} points; timed in windows)", measure(loop, robot, args.repeat)))
    print("\n".join(table(rows)))
    print(f"\ncommands given after {', '.join(str(a) for a in AT)} windows of 0.25 s, {args.repeat} times each; "
          f"the loop's points made in {made:.2f} s (not timed above).  A stop ramp the path refuses at its start "
          "(blank speeds ride the jerk limit) begins where it is accepted: the samples to the first change.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
