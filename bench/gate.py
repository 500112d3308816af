"""Benchmark: the gateway's gate (services/plc_gateway/gate.py, through ``plan_problem``, the
whole check an Upload runs before the PLC hears of it) against the plan time of the same
trajectory.

``python -m bench.gate [--repeats K]``: the thesis pick-and-place (10 303 samples) and the
pick-and-place there and back LEGS times (about 200 000 samples, the simulated PLC's capacity);
for each the median plan time (in process, bench.plan's measure), the median gate time and
their ratio.  Aim: the gate under 5 % of the plan time.  ``run()`` returns the figures.
"""
from __future__ import annotations

import argparse
import statistics
import time

from shared.config import load_robot
from shared.settings import PlanSettings

from bench.plan import THESIS, long_text, pick_and_place_text
from deltaplan.pipeline import plan_points
from services.plc_gateway.cache import RunEntry, plan_problem
from services.plc_gateway.gate import GateScratch
from services.segmenter.points import parse_points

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
        out.append({"label": label, "samples": n, "plan_s": t_plan, "gate_s": t_gate, "warm_s": t_warm,
                    "ratio": t_gate / t_plan})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.gate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    rows = run(a.repeats)
    print(f"{'trajectory':<16} {'samples':>9} {'plan [ms]':>10} {'gate [ms]':>10} {'reused [ms]':>12} "
          f"{'gate / plan':>12}")
    for r in rows:
        print(f"{r['label']:<16} {r['samples']:>9,} {r['plan_s'] * 1e3:>10.1f} {r['gate_s'] * 1e3:>10.1f} "
              f"{r['warm_s'] * 1e3:>12.1f} {100 * r['ratio']:>11.2f} %")
    print("gate: plan_problem, the whole check before an upload, with fresh scratch arrays; "
          "reused: with the gateway's scratch kept from the run before")
    worst = max(r["ratio"] for r in rows)
    print(f"gate: at most {100 * worst:.2f} % of the plan time (aim under {100 * AIM:.0f} %: "
          f"{'met' if worst < AIM else 'NOT met'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
