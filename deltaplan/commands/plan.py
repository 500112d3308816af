"""``deltaplan plan POINTS.csv -o OUTDIR``: plan in process and write the trajectory files;
``--windows SECONDS``: plan in windows (``services.timescaler.windows``), each written as it is
ready."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from shared.checks import Cause, cause_of
from shared.cli_options import add_out_option, add_robot_option, add_tool_option, robot_from_args
from shared.config import RobotConfig
from shared.csvio import table_text
from shared.errors import InputError
from shared.plan_files import (
    MACHINE_COLUMNS,
    TRAJECTORY_COLUMNS,
    machine_columns,
    summary,
    trajectory_columns,
    write_plan,
)
from shared.points import PointTable, check_robot_limits, read_points
from shared.reach import reach_fix
from shared.report import CheckName
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory import LimitsMeaning
from shared.trajectory_check import check

from deltaplan.pipeline import plan_points
from services.timescaler.windows import Window, WindowPlanner


def add_plan_options(p: argparse.ArgumentParser, *, files: bool = True) -> None:
    """The options ``plan``, ``submit`` and (``files=False``: without ``-o`` and ``--plot``)
    ``stream`` share."""
    p.add_argument("points", metavar="POINTS.csv", help="points file (name,x,y,z,rho,arc,q4,q5,v,v_blend)")
    if files:
        add_out_option(p, metavar="OUTDIR", required=True, help="folder for the output files")
    add_robot_option(p)
    add_tool_option(p)
    p.add_argument("--v-max", type=float, metavar="V",
                   help="TCP velocity limit [m/s] (default: the points file's limits line, else the robot's)")
    p.add_argument("--a-max", type=float, metavar="A",
                   help="TCP acceleration limit [m/s^2] (default: the points file's limits line, else the robot's)")
    p.add_argument("--j-max", type=float, metavar="J",
                   help="TCP jerk limit [m/s^3] (default: the points file's limits line, else the robot's)")
    p.add_argument("--cycle", type=float, metavar="DT", help="PLC cycle [s]")
    p.add_argument("--frames", metavar="FILE",
                   help="work-object frames (TOML, [frame.NAME] origin / rpy) the points' frame column may name, "
                        "beside the points file's own '# frame:' lines")
    if files:
        p.add_argument("--plot", action="store_true",
                       help="also write PNG figures (path.png, tcp.png, joints.png: the limits dashed, each "
                            "violation marked at its t and value; for a plan that breaks a limit too)")
    p.add_argument("--strict", action="store_true",
                   help="keep the given speeds and limits exactly: fail (exit 3) naming each value the planner "
                        "would have lowered to keep every limit, instead of lowering it")
    p.add_argument("--path-limits", action="store_true",
                   help="--a-max / --j-max and the points' a_max / j_max bound the motion along the path (the "
                        "thesis's meaning, normal parts neglected); the robot's own TCP and joint limits are "
                        "still checked")
    p.add_argument("--fastest", action="store_true",
                   help="accepted for compatibility, no effect: a blank speed is always as fast as every limit allows")


def settings_from_args(args: argparse.Namespace, points: PointTable | None = None,
                       robot: RobotConfig | None = None) -> PlanSettings:
    """The settings of the options, each limit left out taken from the points file's limits line;
    with ``robot``, an option or a limits line above the robot's TCP limit is refused
    (:class:`LimitError`, exit 2, naming the robot file's value)."""
    settings = PlanSettings(v_max=args.v_max, a_max=args.a_max, j_max=args.j_max, cycle=args.cycle,
                            strict=bool(getattr(args, "strict", False)),
                            path_limits=bool(getattr(args, "path_limits", False)),
                            tool=getattr(args, "tool", None))
    if robot is not None:
        settings.check_robot(robot)
        if points is not None:
            check_robot_limits(points, robot)
    return settings.with_file_limits(points.limits if points is not None else None)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan")
    add_plan_options(p)
    p.add_argument("--windows", type=float, metavar="SECONDS",
                   help="plan in windows of SECONDS each (docs/planning.md, \"Windows\"): one line a window as it "
                        "is ready, trajectory.csv and machine.csv written window by window (the batch plan's "
                        "files), no report.json; a window that breaks a limit: exit 3")
    p.set_defaults(func=run)


def finish(args: argparse.Namespace, task, joint, report, points: PointTable | None = None,
           robot: RobotConfig | None = None) -> int:
    """Write the files and the summary; exit 0 when feasible, 3 when a limit is broken (then
    without machine.csv, and with a hint on what to change: with ``points`` and ``robot`` it
    names the point to move when the root cause is reach, the work zone or a joint range).
    ``--plot`` figures are written either way: a refused plan's mark where it breaks."""
    paths = write_plan(args.out, task, joint, report)
    if args.plot:
        from deltaplan.plots import write_plots
        paths += write_plots(args.out, task, joint, report, robot if robot is not None else robot_from_args(args))
    for line in summary(report):
        print(line)
    print("wrote " + ", ".join(str(p) for p in paths))
    if not report.ok:
        print("no machine.csv: the plan breaks a limit (trajectory.csv and report.json are for diagnosis)")
        print(violation_hint(report, task, points, robot))
    return 0 if report.ok else 3


def violation_hint(report, task=None, points: PointTable | None = None,
                   robot: RobotConfig | None = None) -> str:
    """One line on what to change when a plan breaks a limit: for a root cause of reach, work
    zone or joint range, the point to move and how far (shared.reach); for values
    ``--strict`` kept, what the planner would have lowered; for a derivative limit, the segments
    and what lowers their rates."""
    if report.violations and cause_of(report.violations[0].check) is not Cause.DERIVATIVE:
        fix = (reach_fix(points, task, report, robot)
               if task is not None and points is not None and robot is not None else None)
        if fix is not None:
            return f"hint: {fix.hint()}"
        first = report.violations[0]
        return (f"hint: {first.segment} leaves the reachable zone (reach, work zone or an axis range): "
                f"move its points; the limits of speed and acceleration do not help there")
    where = list(dict.fromkeys(v.segment for v in sorted(report.violations,
                                                         key=lambda v: v.segment_index)))
    at = f" in {', '.join(where[:4])}{' ...' if len(where) > 4 else ''}" if where else ""
    if any(v.check is CheckName.STRICT for v in report.violations):
        return (f"hint: --strict keeps the given values{at}; without it the planner lowers them as "
                f"the lines 'lowered: ...' of the report say (or give those values yourself)")
    if report.limits is LimitsMeaning.PATH:
        return (f"hint: the robot's own limits are broken{at} with --path-limits: lower --a-max / --j-max "
                f"or the speeds there, or plan without --path-limits (the planner then lowers them itself)")
    return (f"hint: the limits are broken{at} although the planner lowered what it could: the path "
            f"or a given speed of 0 there cannot be planned within them; move the points or change "
            f"the limits")


def points_from_args(args: argparse.Namespace) -> PointTable:
    """The points file of the arguments, with the frames of ``--frames`` beside its own."""
    points = read_points(args.points)
    if getattr(args, "frames", None):
        from shared.frames import read_frames
        points = points.with_frames(read_frames(args.frames))
    return points


def run(args: argparse.Namespace) -> int:
    robot = robot_from_args(args)
    points = points_from_args(args)
    settings = settings_from_args(args, points, robot)
    if getattr(args, "windows", None) is not None:
        return run_windows(args, points, robot, settings)
    result = plan_points(points, robot, settings)
    return finish(args, result.task, result.joint, result.report, points, robot)


def run_windows(args: argparse.Namespace, points: PointTable, robot: RobotConfig, settings: PlanSettings) -> int:
    """``--windows SECONDS``: the windows one by one, a line each (its planning and writing
    time), appended to trajectory.csv and machine.csv (kept as ``machine.csv.part`` until the
    last window is checked: a window that breaks a limit leaves no machine.csv, its WindowError
    exits 3, and trajectory.csv holds the windows before it).  The files of an earlier plan in the
    folder are removed first; no report.json (each window's check is its line)."""
    if args.plot:
        raise InputError("--plot needs the whole plan: plan without --windows")
    windows = WindowPlanner(build_segments(points, settings, robot), robot, check, args.windows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trajectory, machine, part = out / "trajectory.csv", out / "machine.csv", out / "machine.csv.part"
    for stale in (trajectory, machine, out / "report.json"):     # of an earlier plan in the folder
        stale.unlink(missing_ok=True)
    count, duration = 0, 0.0
    t0 = time.perf_counter()
    w: Window | None = next(windows)                # no file is written before the first window is out
    try:
        with trajectory.open("w") as ft, part.open("w") as fm:
            while w is not None:
                first = w.index == 0
                ft.write(table_text(TRAJECTORY_COLUMNS, trajectory_columns(w.task, w.joint,
                                                                           w.task.segment + w.segment_offset),
                                    with_header=first))
                fm.write(table_text(MACHINE_COLUMNS, machine_columns(w.joint), with_header=first))
                t1 = time.perf_counter()
                print(f"window {w.index}: t = {w.task.t[0]:.3f}-{w.task.t[-1]:.3f} s, {w.samples} samples, limits "
                      f"kept, stop point at {w.stop:.3f} s ({(t1 - t0) * 1e3:.1f} ms)", flush=True)
                count, duration = count + 1, w.task.duration
                t0 = time.perf_counter()
                w = next(windows, None)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    part.replace(machine)
    for adj in windows.adjustments:
        print(f"lowered: {adj.message}")
    print(f"{count} windows, {duration:.3f} s; wrote {trajectory}, {machine}")
    return 0
