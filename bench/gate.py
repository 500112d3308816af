"""Benchmark: the gateway's gate (services/plc_gateway/gate.py, through ``plan_problem``, the
whole check an Upload runs before the PLC hears of it) against the plan time of the same
trajectory.

``python -m bench.gate [--repeats K]``: the thesis pick-and-place (10 303 samples) and the
pick-and-place there and back LEGS times (about 200 000 samples, the simulated PLC's capacity);
for each the median plan time (in process, bench.plan's measure), the median time of
``plan_problem`` with fresh scratch arrays and with the gateway's reused ones, of the gate's
recomputation alone (``trajectory_problem``, reused scratch; the rest of ``plan_problem`` is its
shape, finiteness and spacing checks), and the ratios to the plan.  Aim: the gate under 5 % of
the plan time.  ``run()`` returns the figures.
"""
from __future__ import annotations

import argparse
import statistics
import time

from shared.config import load_robot
from shared.points import parse_points
from shared.settings import PlanSettings

from bench.plan import THESIS, long_text, pick_and_place_text
from deltaplan.pipeline import plan_points
from services.plc_gateway.cache import RunEntry, plan_problem
from services.plc_gateway.gate import GateScratch, trajectory_problem

LEGS = 19
AIM = 0.05


def _median(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run(repeats: int = 5, plan_repeats: int = 3) -> list[dict[str, float]]:
    robot = load_robot()
    settings = PlanSettings(**THESIS)
    out = []
    for label, text in (("pick-and-place", pick_and_place_text()), (f"{LEGS} legs", long_text(LEGS))):
        def plan():
            return plan_points(parse_points(text), robot, settings)
        res = plan()
        assert res.report.ok
        entry = RunEntry("bench", joint=res.joint, report=res.report)
        assert plan_problem(entry, robot) is None
        n = len(res.joint.t)
        t_plan = _median(plan, plan_repeats)
        t_gate = _median(lambda: plan_problem(entry, robot), repeats)        # fresh scratch each
        work = GateScratch(n)
        t_warm = _median(lambda: plan_problem(entry, robot, work), repeats)  # the gateway's case
        t_only = _median(lambda: trajectory_problem(res.joint, robot, robot.cycle, work), repeats)
        out.append({"label": label, "samples": n, "plan_s": t_plan, "gate_s": t_gate, "warm_s": t_warm,
                    "only_s": t_only, "ratio": t_gate / t_plan, "ratio_warm": t_warm / t_plan})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.gate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    rows = run(a.repeats)
    print(f"{'trajectory':<16} {'samples':>9} {'plan [ms]':>10} {'gate [ms]':>10} {'reused [ms]':>12} "
          f"{'of it q [ms]':>13} {'gate / plan':>12} {'reused / plan':>14}")
    for r in rows:
        print(f"{r['label']:<16} {r['samples']:>9,} {r['plan_s'] * 1e3:>10.1f} {r['gate_s'] * 1e3:>10.2f} "
              f"{r['warm_s'] * 1e3:>12.2f} {r['only_s'] * 1e3:>13.2f} {100 * r['ratio']:>11.2f} % "
              f"{100 * r['ratio_warm']:>12.2f} %")
    print("gate: plan_problem, the whole check before an upload, with fresh scratch arrays; "
          "reused: with the gateway's scratch kept from the run before; of it q: the recomputation "
          "from q alone (trajectory_problem)")
    for key, what in (("ratio", "fresh scratch"), ("ratio_warm", "the gateway's reused scratch")):
        worst = max(r[key] for r in rows)
        print(f"gate ({what}): at most {100 * worst:.2f} % of the plan time (aim under {100 * AIM:.0f} %: "
              f"{'met' if worst < AIM else 'NOT met'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
