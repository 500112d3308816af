"""Benchmark of the S-curve planner: plan_scurve, and evaluate sampled at 1 ms.

Run: ``.venv/bin/python bench/scurve.py`` (or ``python -m bench.scurve``).
Prints microseconds per plan and samples per second of evaluate for a few profiles.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.timescaler.scurve import plan_scurve

CYCLE = 1e-3
PROFILES = {
    # name: (h, v0, v1, v_max, a_max, j_max)
    "rest-to-rest, cruise (thesis limits)": (0.11, 0.0, 0.0, 0.05, 0.2, 0.4),
    "rest-to-rest, no cruise, a_max reached": (1.0, 0.0, 0.0, 1.0, 1.0, 2.0),
    "v0 > v1, no cruise (Newton)": (0.02, 0.04, 0.01, 0.05, 0.2, 0.4),
    "v0 < v1, cruise": (0.3, 0.02, 0.04, 0.05, 0.2, 0.4),
    "long line, 1 m at 0.5 m/s": (1.0, 0.0, 0.0, 0.5, 2.0, 20.0),
}


def _best_of(fn, repeat: int, number: int) -> float:
    """Best mean time per call [s] over `repeat` runs of `number` calls."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def main() -> None:
    print(f"{'profile':42s} {'plan [us]':>10s} {'duration [s]':>13s} {'samples':>8s} "
          f"{'eval 1 ms [us]':>15s} {'evaluate [samples/s]':>21s}")
    for name, args in PROFILES.items():
        t_plan = _best_of(lambda: plan_scurve(*args), repeat=5, number=2000)
        prof = plan_scurve(*args)
        t = np.arange(int(np.ceil(prof.duration / CYCLE)) + 1) * CYCLE
        # a longer array too, so that the per-call overhead does not dominate
        t_long = np.tile(t, max(1, 200_000 // len(t)))
        t_once = _best_of(lambda: prof.evaluate(t), repeat=5, number=50)
        t_eval = _best_of(lambda: prof.evaluate(t_long), repeat=5, number=3)
        print(f"{name:42s} {t_plan * 1e6:10.2f} {prof.duration:13.4f} {len(t):8d} "
              f"{t_once * 1e6:15.1f} {len(t_long) / t_eval:21.3e}")


if __name__ == "__main__":
    main()
