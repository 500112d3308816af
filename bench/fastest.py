"""Benchmark: the fastest plan (speeds blank, planned as fast as every limit allows), in process,
points to machine coordinates with every check and the bound (as bench.limits and bench.adept),
against the aims of issue 12: pick-and-place 20 ms, the cuboids 40 ms, the Adept cycle 50 ms.
Then ``n`` points round a 3 cm square with 5 mm blends at the robot's limits, speeds blank (the
cost that ``PLAN_LIMITS.max_fastest_points`` bounds; above the cap the bench lifts it for its
own run only, to measure).  CPU time (``time.process_time``) beside the wall time: on a shared
machine the wall time mostly measures the other processes.

``python -m bench.fastest [--repeats K] [--points N ...]`` (default: 5 repeats after one untimed
run; squares of 10 and 50 points, one run each; ``--points 200`` for the cap's figure).  The
medians of the wall times are the summary's ``fastest`` row (bench.summary), in place of the
single plans bench.plan, bench.thesis and bench.adept time.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import statistics
import time
from collections.abc import Iterator
from pathlib import Path

import shared.limits as limits_mod
from shared import segmenting as segmenter_core
from shared.config import load_robot
from shared.points import parse_points
from shared.settings import PlanSettings

from bench.thesis import blank_speeds
from deltaplan.pipeline import plan
from services.timescaler import core as timescaler_core
from services.timescaler import planning

ROOT = Path(__file__).resolve().parent.parent
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
SQUARE = ((0.0, 0.0), (0.03, 0.0), (0.03, 0.03), (0.0, 0.03))


#: the summary's names of the cases (bench.summary's ``fastest`` row: bench.plan, bench.thesis
#: and bench.adept record one plan each under these names; this bench's medians replace them)
SHORT = ("pick-and-place", "cuboid_small", "cuboid_large", "Adept")


def cases() -> list[tuple[str, str, PlanSettings, float]]:
    """(label, points text, settings, aim [s])."""
    def blank(name: str) -> str:
        return blank_speeds((ROOT / "examples" / f"{name}.csv").read_text())
    return [("pick-and-place, speeds blank, thesis limits", blank("pick_and_place"), THESIS, 0.020),
            ("cuboid_small, speeds blank, thesis limits", blank("cuboid_small"), THESIS, 0.040),
            ("cuboid_large, speeds blank, thesis limits", blank("cuboid_large"), THESIS, 0.040),
            ("Adept cycle, robot limits", (ROOT / "examples" / "adept_cycle.csv").read_text(), PlanSettings(), 0.050)]


def square(n: int) -> str:
    """``n`` points round a 3 cm square at z = -1.4 m, 5 mm blends, every speed blank."""
    rows = ["name,x,y,z,rho,q4,q5,v,v_blend"]
    for i in range(n):
        x, y = SQUARE[i % 4]
        end = i in (0, n - 1)
        rows.append(f"P{i},{x},{y},-1.4,{0 if end else 0.005},{-45 if end else ''},{0 if end else ''},,")
    return "\n".join(rows) + "\n"


@contextlib.contextmanager
def fastest_cap(points: int) -> Iterator[None]:
    """``max_fastest_points`` at least ``points`` while the block runs (this bench's own
    measurement beyond the cap; the checks take the limits as a default argument)."""
    cap = max(points, limits_mod.PLAN_LIMITS.max_fastest_points)
    big = dataclasses.replace(limits_mod.PLAN_LIMITS, max_fastest_points=cap)
    funcs = (limits_mod.check_points, segmenter_core.check_limits, segmenter_core.build_segments,
             timescaler_core.check_choice_limits)
    saved = [f.__defaults__ for f in funcs]
    saved_planning = planning.PLAN_LIMITS
    try:
        for f, d in zip(funcs, saved):
            f.__defaults__ = tuple(big if isinstance(x, limits_mod.PlanLimits) else x for x in (d or ()))
        planning.PLAN_LIMITS = big
        yield
    finally:
        for f, d in zip(funcs, saved):
            f.__defaults__ = d
        planning.PLAN_LIMITS = saved_planning


def _time(points, robot, settings, repeats: int, warmup: int) -> tuple[float, float, object]:
    r = None
    for _ in range(warmup):
        r = plan(points, robot, settings)
    cpu, wall = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        r = plan(points, robot, settings)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    return statistics.median(cpu), statistics.median(wall), r


def run(repeats: int = 5, squares: tuple[int, ...] = (10, 50)) -> list[dict]:
    robot = load_robot()
    rows = []
    for label, text, settings, aim in cases():
        cpu, wall, r = _time(parse_points(text, "bench.csv"), robot, settings, repeats, 1)
        rows.append({"case": label, "cpu": cpu, "wall": wall, "aim": aim, "duration": r.report.duration,
                     "ok": r.report.ok, "blends": sum(s.kind == "blend" for s in r.plan.segments)})
    for n in squares:
        with fastest_cap(n):
            cpu, wall, r = _time(parse_points(square(n), "square.csv"), robot, PlanSettings(), 1, 0)
        rows.append({"case": f"{n} points round a 3 cm square, speeds blank, robot limits", "cpu": cpu,
                     "wall": wall, "aim": None, "duration": r.report.duration, "ok": r.report.ok,
                     "blends": sum(s.kind == "blend" for s in r.plan.segments)})
    return rows


def table(rows: list[dict]) -> list[str]:
    out = ["| case | plan time, CPU | wall | aim | per blend (CPU) | duration | limits kept |",
           "|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        aim = "-" if r["aim"] is None else f"{r['aim'] * 1000:.0f} ms"
        per = f"{r['cpu'] / r['blends'] * 1000:.0f} ms" if r["blends"] else "-"
        out.append(f"| {r['case']} | {r['cpu'] * 1000:.0f} ms | {r['wall'] * 1000:.0f} ms | {aim} | {per} | "
                   f"{r['duration']:.3f} s | {'yes' if r['ok'] else 'NO'} |")
    out.append(f"\nmax_fastest_points: {limits_mod.PLAN_LIMITS.max_fastest_points}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fastest", description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--points", type=int, nargs="*", default=[10, 50])
    a = ap.parse_args(argv)
    rows = run(a.repeats, tuple(a.points))
    print("\n".join(table(rows)))
    from bench import summary
    for name, r in zip(SHORT, rows):
        summary.part("fastest", name, r["wall"], r["aim"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
