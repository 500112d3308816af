"""Benchmark: plans that keep every limit, in the default mode (no flags), against the bound.

``python -m bench.limits``: for the thesis paths with every speed blank (as fast as every limit
allows), arcs and a full circle at the thesis limits, an arc and a circle at the robot's own limits, and
wrist-heavy moves (the TCP waits for the wrist), the duration, the time-optimal bound (the least
time along the same path under the velocity and acceleration limits, no jerk limit), their
ratio against its aim (1.06 on the thesis paths, 1.10 elsewhere), whether every limit is kept,
how many values the planner lowered, and the plan time (in process, points to machine
coordinates with every check; median of 3 after one untimed run).
"""
from __future__ import annotations

import statistics
import time
from pathlib import Path

from shared.config import load_robot
from shared.points import parse_points
from shared.settings import PlanSettings

from bench.thesis import blank_speeds
from deltaplan.pipeline import plan

ROOT = Path(__file__).resolve().parent.parent
HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend"
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
ROBOT_LIMITS = PlanSettings()


def _example(name: str) -> str:
    return (ROOT / "examples" / f"{name}.csv").read_text()


def cases() -> list[tuple[str, str, PlanSettings, float | None]]:
    """(label, points text, settings, aim of duration / bound; None: a reference row)."""
    arc = "\n".join([HEADER, "A,0.05,0,-1.40,0,0,0,0,,", "B,0,0.05,-1.40,0,1,,,,", "C,-0.05,0,-1.40,0,0,0,0,,"])
    circle = "\n".join([HEADER, "A,0.05,0,-1.40,0,0,0,0,,", "B,-0.05,0,-1.40,0,1,,,,", "C,0.05,0,-1.40,0,0,0,0,,"])
    big_arc = "\n".join([HEADER, "A,0.1,0,-1.40,0,0,0,0,,", "B,0,0.1,-1.40,0,1,,,,", "C,-0.1,0,-1.40,0,0,0,0,,"])
    wrist = "\n".join([HEADER, "A,0,0,-1.40,0,0,0,0,,", "B,0.02,0,-1.40,0,0,180,0,,"])
    wrist_thesis = "\n".join([HEADER, "A,0,0,-1.40,0,0,0,0,,", "B,0.002,0,-1.40,0,0,180,30,,"])
    return [
        ("pick-and-place, speeds blank, thesis limits", blank_speeds(_example("pick_and_place")), THESIS, 1.06),
        ("cuboid_small, speeds blank, thesis limits", blank_speeds(_example("cuboid_small")), THESIS, 1.06),
        ("cuboid_large, speeds blank, thesis limits", blank_speeds(_example("cuboid_large")), THESIS, 1.06),
        # the thesis's own speeds are kept bit for bit (nothing needs lowering): a reference, no aim
        ("pick-and-place, thesis speeds (v_blend 0.03), thesis limits", _example("pick_and_place"), THESIS, None),
        ("half arc r 50 mm, thesis limits", arc, THESIS, 1.10),
        ("full circle r 50 mm, thesis limits", circle, THESIS, 1.10),
        ("half arc r 100 mm, robot limits", big_arc, ROBOT_LIMITS, 1.10),
        ("full circle r 50 mm, robot limits", circle, ROBOT_LIMITS, 1.10),
        ("wrist 180 deg over 20 mm, robot limits", wrist, ROBOT_LIMITS, 1.10),
        ("wrist 180 / 30 deg over 2 mm, thesis limits", wrist_thesis, THESIS, 1.10),
    ]


def run(repeats: int = 3) -> list[dict]:
    robot = load_robot()                                  # once: not in the plan times
    rows = []
    for label, text, settings, aim in cases():
        points = parse_points(text, "bench.csv")
        r = plan(points, robot, settings)                 # untimed (imports, caches)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = plan(points, robot, settings)
            times.append(time.perf_counter() - t0)
        rep = r.report
        rows.append({"case": label, "duration": rep.duration, "bound": rep.time_optimal_bound,
                     "ratio": rep.bound_ratio, "aim": aim, "ok": rep.ok, "lowered": len(rep.adjustments),
                     "seconds": statistics.median(times)})
    return rows


def table(rows: list[dict]) -> list[str]:
    out = ["| case | duration | bound | duration / bound | aim | limits kept | values lowered | plan time |",
           "|---|---:|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        out.append(f"| {r['case']} | {r['duration']:.3f} s | {r['bound']:.3f} s | {r['ratio']:.3f} | "
                   f"{'-' if r['aim'] is None else format(r['aim'], '.2f')} | {'yes' if r['ok'] else 'NO'} | "
                   f"{r['lowered']} | "
                   f"{r['seconds'] * 1000:.0f} ms |")
    over = [r["case"] for r in rows if r["aim"] is not None and r["ratio"] > r["aim"]]
    out.append("")
    out.append("above the aim: " + (", ".join(over) if over else "none"))
    return out


def main(argv: list[str] | None = None) -> int:
    for line in table(run()):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
