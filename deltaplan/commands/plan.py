"""``deltaplan plan POINTS.csv -o OUTDIR``: plan in process and write the trajectory files."""
from __future__ import annotations

import argparse

from shared.config import RobotConfig
from shared.plan_files import summary, write_plan
from shared.settings import PlanSettings

from deltaplan.commands._common import add_robot_option, robot_from_args
from deltaplan.pipeline import plan_points
from services.kinematics.checks import Cause, cause_of
from services.kinematics.reach import reach_fix
from services.segmenter.points import PointTable, check_robot_limits, read_points


def add_plan_options(p: argparse.ArgumentParser) -> None:
    """The options ``plan`` and ``submit`` share."""
    p.add_argument("points", metavar="POINTS.csv", help="points file (name,x,y,z,rho,arc,q4,q5,v,v_blend)")
    p.add_argument("-o", "--out", metavar="OUTDIR", required=True, help="folder for the output files")
    add_robot_option(p)
    p.add_argument("--v-max", type=float, metavar="V",
                   help="TCP velocity limit [m/s] (default: the points file's limits line, else the robot's)")
    p.add_argument("--a-max", type=float, metavar="A",
                   help="TCP acceleration limit [m/s^2] (default: the points file's limits line, else the robot's)")
    p.add_argument("--j-max", type=float, metavar="J",
                   help="TCP jerk limit [m/s^3] (default: the points file's limits line, else the robot's)")
    p.add_argument("--cycle", type=float, metavar="DT", help="PLC cycle [s]")
    p.add_argument("--plot", action="store_true", help="also write PNG figures")
    p.add_argument("--fastest", action="store_true",
                   help="choose every speed the points file leaves blank to minimise the duration under all limits")


def settings_from_args(args: argparse.Namespace, points: PointTable | None = None,
                       robot: RobotConfig | None = None) -> PlanSettings:
    """The settings of the options, each limit left out taken from the points file's limits line;
    with ``robot``, an option or a limits line above the robot's TCP limit is refused
    (:class:`LimitError`, exit 2, naming the robot file's value)."""
    settings = PlanSettings(v_max=args.v_max, a_max=args.a_max, j_max=args.j_max, cycle=args.cycle,
                            fastest=bool(getattr(args, "fastest", False)))
    if robot is not None:
        settings.check_robot(robot)
        if points is not None:
            check_robot_limits(points, robot)
    return settings.with_file_limits(points.limits if points is not None else None)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan")
    add_plan_options(p)
    p.set_defaults(func=run)


def finish(args: argparse.Namespace, task, joint, report, points: PointTable | None = None,
           robot: RobotConfig | None = None) -> int:
    """Write the files and the summary; exit 0 when feasible, 3 when a limit is broken (then
    without machine.csv, and with a hint on what to change: with ``points`` and ``robot`` it
    names the point to move when the root cause is reach, the work zone or a joint range)."""
    paths = write_plan(args.out, task, joint, report)
    if args.plot:
        from deltaplan.plots import write_plots
        paths += write_plots(args.out, task, joint, report)
    for line in summary(report):
        print(line)
    print("wrote " + ", ".join(str(p) for p in paths))
    if not report.ok:
        print("no machine.csv: the plan breaks a limit (trajectory.csv and report.json are for diagnosis)")
        print(violation_hint(report, bool(getattr(args, "fastest", False)), task, points, robot))
    return 0 if report.ok else 3


def violation_hint(report, fastest: bool, task=None, points: PointTable | None = None,
                   robot: RobotConfig | None = None) -> str:
    """One line on what to change when a plan breaks a limit: for a root cause of reach, work
    zone or joint range, the point to move and how far (services.kinematics.reach); for a
    derivative limit, the segments and what lowers their rates."""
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
    if not fastest:
        return (f"hint: the limits are broken{at}: --fastest lowers the S-curve limits where the "
                f"joints need it and chooses the speeds left blank; or lower --a-max / --j-max, or "
                f"the speeds v / v_blend of those segments")
    return (f"hint: the limits are broken{at} even with --fastest: the speeds the points file "
            f"gives there (v / v_blend) are too high for this path; leave them blank or lower them")


def run(args: argparse.Namespace) -> int:
    robot = robot_from_args(args)
    points = read_points(args.points)
    settings = settings_from_args(args, points, robot)
    result = plan_points(points, robot, settings)
    return finish(args, result.task, result.joint, result.report, points, robot)
