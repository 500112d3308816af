"""Benchmark: the Adept cycle (25 mm up, 305 mm across, 25 mm down and back, corners blended
with rho = 20 mm; examples/adept_cycle.csv) with the RL5-1450's own TCP limits (robot config, no
overrides) and its speeds blank (as fast as allowed): cycle time, picks per minute, duration / bound, planning time.

``python -m bench.adept``
"""
from __future__ import annotations

import time
from pathlib import Path

from shared.config import load_robot
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "adept_cycle.csv"


def run() -> dict:
    robot = load_robot()
    points = read_points(EXAMPLE)
    plan_points(points, robot, PlanSettings())   # warm-up (imports, caches)
    t0 = time.perf_counter()
    r = plan_points(points, robot, PlanSettings())
    seconds = time.perf_counter() - t0
    rep = r.report
    p = rep.peaks
    arms = max(p[f"a{i}_velocity"].ratio for i in (1, 2, 3))
    return {"cycle": rep.duration, "picks_per_min": 60.0 / rep.duration, "bound": rep.time_optimal_bound,
            "ratio": rep.bound_ratio, "ok": rep.ok, "violations": rep.violation_count,
            "seconds": seconds, "tcp_speed": p["tcp_velocity"].value, "arm_velocity_ratio": arms,
            "tcp": (robot.tcp.velocity, robot.tcp.acceleration, robot.tcp.jerk)}


def table(r: dict) -> list[str]:
    v, a, j = r["tcp"]
    kept = "yes" if r["ok"] else f"NO ({r['violations']:d} violations)"
    return ["| Adept cycle (25 / 305 / 25 mm, rho 20 mm) | value |", "|---|---:|",
            f"| cycle time (speeds blank, TCP limits {v:g} m/s, {a:g} m/s^2, {j:g} m/s^3) | {r['cycle']:.3f} s |",
            f"| picks per minute | {r['picks_per_min']:.1f} |",
            f"| time-optimal bound / duration ratio | {r['bound']:.3f} s / {r['ratio']:.3f} |",
            f"| peak TCP speed, arm joints' share of their velocity limit | {r['tcp_speed']:.3f} m/s, "
            f"{r['arm_velocity_ratio'] * 100:.0f} % |",
            f"| limits kept | {kept} |",
            f"| planning time | {r['seconds'] * 1000:.0f} ms |"]


def main(argv: list[str] | None = None) -> int:
    from bench import summary
    r = run()
    print("\n".join(table(r)))
    summary.part("fastest", "Adept", r["seconds"], 0.050)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
