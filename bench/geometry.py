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

from shared.geometry import Arc, G2Blend, Line, PHBlend


def best_time(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _g2() -> G2Blend:
    """The line-arc blend of examples/line_arc_blends.csv at B (rho 20 mm, r 50 mm)."""
    arc = Arc.through([0.1, 0.0, -1.4], [0.15, 0.05, -1.4], [0.1, 0.1, -1.4])
    return G2Blend.joining(Line([0.0, 0.0, -1.4], [0.08, 0.0, -1.4]), arc.part(0.02, arc.length),
                           [0.1, 0.0, -1.4], 0.02)


def main() -> None:
    t0 = time.perf_counter()
    for _ in range(20):
        _g2()
    print(f"G2Blend.joining (21 candidates): {(time.perf_counter() - t0) / 20 * 1e3:.2f} ms")
    blend = PHBlend.at_corner([0.1, 0.2, -0.9], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8], 0.02)
    prims = {
        "PHBlend.evaluate": (blend, blend.evaluate),
        "PHBlend.gamma (Newton only)": (blend, blend.gamma),
        "PHBlend.curvature": (blend, blend.curvature),
        "Arc.evaluate": (arc := Arc.through([0, 0, -0.9], [0.1, 0.1, -0.9], [0.2, 0, -0.85]), arc.evaluate),
        "Line.evaluate": (line := Line([0, 0, -0.9], [0.3, 0.2, -0.8]), line.evaluate),
        "G2Blend.evaluate": (g2 := _g2(), g2.evaluate),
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
    g2 = _g2()
    s = np.linspace(0.0, g2.length, 1_000_000)
    err = np.max(np.abs(g2.curve.arc_length(g2.curve.parameter(s)) - s)) / g2.length
    print(f"G2 blend: length {g2.length:.6g} m, max |S(u(s)) - s| / L = {err:.2e}")


if __name__ == "__main__":
    main()
