"""Benchmark: the time-optimal bound against TOPP-RA (toppra) on the same path.

``python -m bench.toppra_compare [--gridpoints N]``: for the thesis trajectories and the Adept
cycle, TOPP-RA's duration and compute time on the same joint path (axis space, A5 on the coupled
shaft; exact path derivatives from our IK) with the same joint velocity and acceleration limits,
no jerk limit, chain by chain from rest to rest; our bound with the same limits (TCP limits off)
and its compute time; and our bound with the TCP limits too (what the report shows).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from shared.config import load_robot
from shared.points import read_points
from shared.segmenting import build_segments
from shared.segments import SegmentKind
from shared.settings import PlanSettings

from services.timescaler import bound as B

ROOT = Path(__file__).resolve().parent.parent
CASES = (("pick_and_place", dict(v_max=0.05, a_max=0.2, j_max=0.4)),
         ("cuboid_small", dict(v_max=0.05, a_max=0.2, j_max=0.4)),
         ("cuboid_large", dict(v_max=0.05, a_max=0.2, j_max=0.4)),
         ("adept_cycle", {}))


def toppra_duration(plan, robot, gridpoints: int = 1001) -> float:
    """TOPP-RA's least time on the plan's joint path, chain by chain (rest to rest)."""
    import toppra
    from toppra import algorithm, constraint
    from toppra.interpolator import AbstractGeometricPath
    toppra.setup_logging("WARNING")

    class Path_(AbstractGeometricPath):
        def __init__(self, idx):
            self.idx = idx
            self.length = sum(plan.segments[k].length for k in idx)

        def __call__(self, ss, order=0):
            ss = np.clip(np.atleast_1d(np.asarray(ss, dtype=float)), 0.0, self.length)
            cp = B.chain_path(plan, robot, self.idx, s=ss)
            return [B.joint_positions(cp, robot), cp.qs, cp.qss][order]

        @property
        def dof(self):
            return 5

        @property
        def path_interval(self):
            return np.array([0.0, self.length])

    v = np.asarray(robot.velocity_max)
    a = np.asarray(robot.acceleration_max)
    total = 0.0
    for idx in B.chains(plan):
        if plan.segments[idx[0]].kind == SegmentKind.REORIENT:
            continue
        path = Path_(idx)
        inst = algorithm.TOPPRA([constraint.JointVelocityConstraint(np.vstack([-v, v]).T),
                                 constraint.JointAccelerationConstraint(np.vstack([-a, a]).T)],
                                path, gridpoints=np.linspace(0.0, path.length, gridpoints),
                                parametrizer="ParametrizeConstAccel")
        traj = inst.compute_trajectory(0, 0)
        if traj is None:
            raise RuntimeError(f"TOPP-RA found no parametrisation of chain {idx}")
        total += traj.duration
    return total


def _timed(fn, repeats: int = 1):
    """The result and the median time of ``repeats`` calls [s]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, sorted(times)[len(times) // 2]


def run(gridpoints: int = 1001) -> list[dict]:
    robot = load_robot()
    rows = []
    warm = build_segments(read_points(ROOT / "examples" / "pick_and_place.csv"), PlanSettings(), robot)
    toppra_duration(warm, robot, 101)                        # warm-up (imports, solver set-up)
    for name, lim in CASES:
        plan = build_segments(read_points(ROOT / "examples" / f"{name}.csv"), PlanSettings(**lim), robot)
        B.time_optimal_bound(plan, robot, tcp=False)          # warm-up
        ours, t_ours = _timed(lambda: B.time_optimal_bound(plan, robot, tcp=False), 5)
        full, t_full = _timed(lambda: B.time_optimal_bound(plan, robot), 5)
        theirs, t_theirs = _timed(lambda: toppra_duration(plan, robot, gridpoints), 3)
        rows.append({"name": name, "toppra": theirs, "toppra_seconds": t_theirs, "ours": ours,
                     "ours_seconds": t_ours, "full": full, "full_seconds": t_full,
                     "points": B.bound_details(plan, robot).points})
    return rows


def table(rows: list[dict], gridpoints: int = 1001) -> list[str]:
    out = [f"| path (joint limits only) | TOPP-RA ({gridpoints} grid points a chain) | time | our bound | time | "
           "TOPP-RA / ours | our bound with TCP limits |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['name']} | {r['toppra']:.4f} s | {r['toppra_seconds'] * 1000:.0f} ms | {r['ours']:.4f} s | "
                   f"{r['ours_seconds'] * 1000:.1f} ms | {r['toppra'] / r['ours']:.4f} | {r['full']:.4f} s |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.toppra_compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gridpoints", type=int, default=1001)
    a = ap.parse_args(argv)
    print("\n".join(table(run(a.gridpoints), a.gridpoints)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
