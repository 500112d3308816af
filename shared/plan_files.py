"""Files of a plan: trajectory.csv, machine.csv (only for a feasible plan), report.json, and the
summary lines (violations root cause first, as the report orders them)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shared.csvio import write_table
from shared.joint_trajectory import JointTrajectory
from shared.plural import plural
from shared.report import CheckName, Report
from shared.segments import SegmentKind
from shared.trajectory import LimitsMeaning, TcpTrajectory

TRAJECTORY_COLUMNS = (["t", "segment", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"]
                      + [f"q{i}" for i in range(1, 6)] + [f"dq{i}" for i in range(1, 6)]
                      + [f"ddq{i}" for i in range(1, 6)])
MACHINE_COLUMNS = ["t"] + [f"m{i}" for i in range(1, 6)] + [f"dm{i}" for i in range(1, 6)]


def write_plan(outdir: str | Path, task: TcpTrajectory, joint: JointTrajectory, report: Report) -> list[Path]:
    """Write the files into ``outdir`` (created); returns their paths.  machine.csv, what a PLC
    would run, only for a plan that keeps every limit (``report.ok``): for one that does not,
    trajectory.csv and report.json are written for diagnosis and a machine.csv left in
    ``outdir`` by an earlier plan is removed."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    trajectory, machine, report_path = out / "trajectory.csv", out / "machine.csv", out / "report.json"
    write_table(trajectory, TRAJECTORY_COLUMNS, trajectory_columns(task, joint))
    paths = [trajectory]
    if report.ok:
        write_table(machine, MACHINE_COLUMNS, machine_columns(joint))
        paths.append(machine)
    else:
        machine.unlink(missing_ok=True)
    report_path.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    return paths + [report_path]


def trajectory_columns(task: TcpTrajectory, joint: JointTrajectory, segment: np.ndarray | None = None
                       ) -> list[np.ndarray]:
    """The columns of trajectory.csv (TRAJECTORY_COLUMNS), each (N,); ``segment`` the segment
    column when not ``task.segment`` (a window's, with its offset)."""
    return [task.t, task.segment if segment is None else segment] + [task.pos[:, i] for i in range(3)] \
        + [task.vel[:, i] for i in range(3)] + [task.acc[:, i] for i in range(3)] + [joint.q[:, i] for i in range(5)] \
        + [joint.dq[:, i] for i in range(5)] + [joint.ddq[:, i] for i in range(5)]


def machine_columns(joint: JointTrajectory) -> list[np.ndarray]:
    """The columns of machine.csv (MACHINE_COLUMNS), each (N,)."""
    return [joint.t] + [joint.m[:, i] for i in range(5)] + [joint.dm[:, i] for i in range(5)]


def summary(report: Report, max_violations: int = 10) -> list[str]:
    """Short human summary: duration, segments with the TCP speeds they were sampled with [m/s]
    (at the start and the end, and in the middle of a blend: the chosen ones where the file
    leaves them blank), the bound, the meaning of the limits with ``--path-limits``, every value
    the planner lowered (``lowered: ...``), peaks and checks.  The same lines in process and
    through the bus."""
    lines = [f"plan: {plural(len(report.segments), 'segment')}, {report.duration:.3f} s, "
             f"{plural(report.samples, 'sample')} "
             f"at {report.cycle * 1000:g} ms ({report.robot})"]
    for s in report.segments:
        line = f"  {s.index:3d} {s.name:<28} {s.t_start:8.3f} - {s.t_end:8.3f} s  {s.length * 1000:9.3f} mm"
        if s.v_start is not None and s.v_end is not None:
            mid = f", mid {s.v_mid:.4f}" if s.kind == SegmentKind.BLEND and s.v_mid is not None else ""
            line += f"  v {s.v_start:.4f} -> {s.v_end:.4f}{mid} m/s"
        lines.append(line)
    lower = report.time_optimal_bound
    if lower:
        lines.append(f"time-optimal bound {lower:.3f} s (same path, velocity and acceleration limits, no jerk "
                     f"limit): duration / bound = {report.duration / lower:.3f}")
    if report.limits is LimitsMeaning.PATH:
        lines.append("limits: --path-limits: a_max / j_max bound the motion along the path (the thesis's "
                     "meaning); the whole TCP vector is checked against the robot's own TCP limits")
    refused = any(v.check is CheckName.STRICT for v in report.violations)
    for adj in report.adjustments:
        lines.append(f"{'would lower (--strict)' if refused else 'lowered'}: {adj.message}")
    peaks = peaks_line(report)
    if peaks:
        lines.append(peaks)
    if report.ok:
        lines.append("checks: ok (work zone, joint limits, joint and TCP velocity / acceleration / jerk)")
    else:
        lines.append(f"checks: {report.violation_count} violation(s)")
        for v in report.violations[:max_violations]:
            lines.append(f"  {v.check}: {v.message}")
        if report.violation_count > max_violations:
            lines.append(f"  ... and {report.violation_count - max_violations} more in report.json")
    return lines


def peaks_line(report: Report) -> str | None:
    """The summary's peaks line: the TCP speed, acceleration and jerk peaks and the arm joints'
    largest share of their velocity limit, each part only where the report has its peaks (a
    report from the bus need not carry every quantity); None when it has none of them."""
    parts = []
    tcp = [(report.peak(f"tcp_{q}"), unit) for q, unit in (("velocity", "m/s"), ("acceleration", "m/s^2"),
                                                            ("jerk", "m/s^3"))]
    if any(p is not None for p, _ in tcp):
        parts.append("TCP " + ", ".join(f"{p.value:.4g} {unit}" for p, unit in tcp if p is not None))
    arms = [p.ratio for p in (report.peak(f"a{i}_velocity") for i in (1, 2, 3)) if p is not None]
    if arms:
        parts.append(f"arm joints at {max(arms) * 100:.1f} % of their velocity limit")
    return "peaks: " + "; ".join(parts) if parts else None
