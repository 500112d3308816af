"""Benchmark: the thesis trajectories against the time-optimal bound.

``python -m bench.thesis``: for the pick-and-place and both cuboids at the thesis limits (v 0.05
m/s, a 0.2 m/s^2, j 0.4 m/s^3) the duration and duration / bound with the user's speeds (the
thesis tables) and with every speed left blank (as fast as allowed, the default); the planning time of each.  The
robot config is loaded once, as the CLI and the services do (``bench.plan`` times its load).
"""
from __future__ import annotations

import time
from pathlib import Path

from shared.config import RobotConfig, load_robot
from shared.points import parse_points
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points

ROOT = Path(__file__).resolve().parent.parent
TRAJECTORIES = ("pick_and_place", "cuboid_small", "cuboid_large")
THESIS = dict(v_max=0.05, a_max=0.2, j_max=0.4)
AIM = 1.06


def blank_speeds(text: str) -> str:
    """The points file with every v and v_blend left blank."""
    out = []
    for line in text.splitlines():
        if line.startswith("#") or line.startswith("name") or not line.strip():
            out.append(line)
        else:
            cols = line.split(",")
            cols[8] = cols[9] = ""
            out.append(",".join(cols))
    return "\n".join(out) + "\n"


def _plan(text: str, settings: PlanSettings, robot: RobotConfig):
    t0 = time.perf_counter()
    r = plan_points(parse_points(text, "bench.csv"), robot, settings)
    return r, time.perf_counter() - t0


def run() -> list[dict]:
    robot = load_robot()                                      # once: not in the plan times
    warm = (ROOT / "examples" / "pick_and_place.csv").read_text()
    _plan(warm, PlanSettings(**THESIS), robot)               # warm-up (imports, caches)
    _plan(blank_speeds(warm), PlanSettings(**THESIS), robot)
    rows = []
    for name in TRAJECTORIES:
        text = (ROOT / "examples" / f"{name}.csv").read_text()
        user, t_user = _plan(text, PlanSettings(**THESIS), robot)
        fast, t_fast = _plan(blank_speeds(text), PlanSettings(**THESIS), robot)
        rows.append({"name": name, "bound": fast.report.time_optimal_bound,
                     "user": user.report.duration, "user_ratio": user.report.bound_ratio, "user_ok": user.report.ok,
                     "user_seconds": t_user,
                     "fastest": fast.report.duration, "fastest_ratio": fast.report.bound_ratio,
                     "fastest_ok": fast.report.ok, "fastest_seconds": t_fast,
                     "violations": fast.report.violation_count})
    return rows


def table(rows: list[dict]) -> list[str]:
    out = ["| trajectory | bound | user speeds | / bound | speeds blank | / bound | limits kept "
           "| plan time user / blank |",
           "|---|---:|---:|---:|---:|---:|---|---:|"]
    for r in rows:
        out.append(f"| {r['name']} | {r['bound']:.3f} s | {r['user']:.3f} s | {r['user_ratio']:.3f} | "
                   f"{r['fastest']:.3f} s | {r['fastest_ratio']:.3f} | "
                   f"{'yes' if r['user_ok'] and r['fastest_ok'] else 'NO'} | "
                   f"{r['user_seconds'] * 1000:.0f} ms / {r['fastest_seconds'] * 1000:.0f} ms |")
    worst = max(r["fastest_ratio"] for r in rows)
    out.append("")
    out.append(f"bound: least time under the TCP and joint velocity and acceleration limits, no jerk limit; "
               f"worst speeds-blank ratio {worst:.3f} (aim {AIM})")
    return out


def main(argv: list[str] | None = None) -> int:
    from bench import summary
    rows = run()
    print("\n".join(table(rows)))
    for r in rows:
        if r["name"].startswith("cuboid"):
            summary.part("fastest", r["name"], r["fastest_seconds"], 0.040)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
