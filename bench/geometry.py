"""Benchmark of the path primitives: evaluate(s) throughput, including the PH blend's Newton inverse.

Run:  .venv/bin/python -m bench.geometry   (or .venv/bin/python bench/geometry.py)
Prints samples/s (best of a few repeats) for 1e5 and 1e6 arc-length values.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.geometry import Arc, Line, PHBlend


def best_time(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    blend = PHBlend.at_corner([0.1, 0.2, -0.9], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8], 0.02)
    prims = {
        "PHBlend.evaluate": (blend, blend.evaluate),
        "PHBlend.gamma (Newton only)": (blend, blend.gamma),
        "PHBlend.curvature": (blend, blend.curvature),
        "Arc.evaluate": (arc := Arc.through([0, 0, -0.9], [0.1, 0.1, -0.9], [0.2, 0, -0.85]), arc.evaluate),
        "Line.evaluate": (line := Line([0, 0, -0.9], [0.3, 0.2, -0.8]), line.evaluate),
    }
    print(f"numpy {np.__version__}, python {sys.version.split()[0]}")
    for n in (100_000, 1_000_000):
        print(f"\nN = {n:,}")
        for name, (prim, fn) in prims.items():
            s = np.linspace(0.0, prim.length, n)
            fn(s)  # warm up
            dt = best_time(lambda: fn(s), repeats=5 if n <= 100_000 else 3)
            print(f"  {name:<30} {dt * 1e3:9.2f} ms   {n / dt / 1e6:7.2f} M samples/s")
    # accuracy of the inverse on the benchmark grid
    s = np.linspace(0.0, blend.length, 1_000_000)
    err = np.max(np.abs(blend.curve.arc_length(blend.gamma(s)) - s)) / blend.length
    print(f"\nPH blend: length {blend.length:.6g} m, max |s(gamma(s)) - s| / L = {err:.2e}")


if __name__ == "__main__":
    main()
