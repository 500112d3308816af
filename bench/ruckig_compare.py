"""Benchmark: our S-curve against ruckig on every line of the benchmark paths, rest to rest.

``python -m bench.ruckig_compare``: each line of the thesis trajectories (thesis TCP limits) and
of the Adept cycle (the robot's TCP limits) as a rest-to-rest move along its length: our
time-optimal S-curve (services.timescaler.scurve) and ruckig's duration for the same
displacement and limits, and the compute time per call of each.
"""
from __future__ import annotations

import time
from pathlib import Path

from shared.config import load_robot
from shared.points import read_points
from shared.segmenting import build_segments
from shared.segments import SegmentKind
from shared.settings import PlanSettings

from services.timescaler.scurve import plan_scurve

ROOT = Path(__file__).resolve().parent.parent
CASES = (("pick_and_place", dict(v_max=0.05, a_max=0.2, j_max=0.4)),
         ("cuboid_small", dict(v_max=0.05, a_max=0.2, j_max=0.4)),
         ("cuboid_large", dict(v_max=0.05, a_max=0.2, j_max=0.4)),
         ("adept_cycle", {}))
REPEATS = 200


def ruckig_time(h: float, v: float, a: float, j: float) -> float:
    import ruckig
    otg, inp, tr = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [h], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    otg.calculate(inp, tr)
    return tr.duration


def _per_call(fn, repeats: int = REPEATS, batches: int = 5) -> float:
    """Median over batches of the mean time per call [s]."""
    fn()
    per = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(repeats // batches):
            fn()
        per.append((time.perf_counter() - t0) / (repeats // batches))
    return sorted(per)[len(per) // 2]


def run() -> list[dict]:
    robot = load_robot()
    rows = []
    seen = set()
    for name, lim in CASES:
        plan = build_segments(read_points(ROOT / "examples" / f"{name}.csv"), PlanSettings(**lim), robot)
        for seg in plan.segments:
            if seg.kind != SegmentKind.LINE:
                continue
            key = (round(seg.length, 12), seg.v_max, seg.a_max, seg.j_max)
            if key in seen:
                continue
            seen.add(key)
            ours = plan_scurve(seg.length, 0.0, 0.0, seg.v_max, seg.a_max, seg.j_max).duration
            theirs = ruckig_time(seg.length, seg.v_max, seg.a_max, seg.j_max)
            rows.append({"path": name, "line": seg.name, "length": seg.length, "ours": ours, "ruckig": theirs,
                         "ours_us": _per_call(lambda: plan_scurve(seg.length, 0.0, 0.0, seg.v_max, seg.a_max,
                                                                  seg.j_max)) * 1e6,
                         "ruckig_us": _per_call(lambda: ruckig_time(seg.length, seg.v_max, seg.a_max,
                                                                    seg.j_max)) * 1e6})
    return rows


def table(rows: list[dict]) -> list[str]:
    out = ["| path | line (rest to rest) | length | ours | ruckig | difference | ours / call | ruckig / call |",
           "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['path']} | {r['line']} | {r['length'] * 1000:.1f} mm | {r['ours']:.6f} s | "
                   f"{r['ruckig']:.6f} s | {(r['ours'] - r['ruckig']) / r['ruckig']:+.1e} | "
                   f"{r['ours_us']:.0f} us | {r['ruckig_us']:.0f} us |")
    return out


def main(argv: list[str] | None = None) -> int:
    print("\n".join(table(run())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
