"""``deltaplan submit POINTS.csv -o OUTDIR [plan options] [--endpoint E] [--upload [--execute]]``:
plan through the running services and write the same files as ``deltaplan plan``; with
``--upload`` the plc_gateway then uploads the run to the PLC, with ``--execute`` also runs it
(progress bars on stderr) and the deviation of the actual from the planned TCP ends the
output; the trace goes to ``OUTDIR/trace.csv``."""
from __future__ import annotations

import argparse
import sys

from shared import bus
from shared.cli_options import robot_from_args
from shared.client import submit_points
from shared.errors import InputError
from shared.plural import plural

from deltaplan.commands.plan import add_plan_options, finish, points_from_args, settings_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("submit")
    add_plan_options(p)
    bus.add_endpoint_option(p)
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for each stage, and for the gateway between two of its "
                        "answers (default 10)")
    p.add_argument("--upload", action="store_true",
                   help="upload the planned run to the PLC through the plc_gateway")
    p.add_argument("--execute", action="store_true",
                   help="then execute it (implies --upload); writes OUTDIR/trace.csv")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if getattr(args, "tools", None):
        # the stages resolve settings.tool in their own robot config: a file here never reaches them
        raise InputError("--tools: the services resolve --tool in their own robot config; define the tool "
                         "there ([tool.NAME] of the robot file of `deltaplan up --robot FILE`)", path=args.tools)
    robot = robot_from_args(args)
    points = points_from_args(args)
    settings = settings_from_args(args, points, robot)
    with bus.open_session(args.endpoint) as session:
        result = submit_points(session, points, settings, robot.name, stage_timeout=args.timeout)
        print(f"run {result.run}: planned through the bus in {result.latency * 1000:.1f} ms")
        code = finish(args, result.task, result.joint, result.report, points, robot)
        if not (args.upload or args.execute):
            return code
        if code != 0:
            print(f"run {result.run}: not uploaded: the plan breaks a limit (see report.json)",
                  file=sys.stderr)
            return code
        from deltaplan.execution import deviation_lines, execute, upload
        up = upload(session, robot.name, result.run, timeout=args.timeout)
        print(f"uploaded: {up.status.detail}")
        if not args.execute:
            return 0
        n = len(result.joint.t)
        ex = execute(session, robot.name, result.run, samples=n, cycle=result.report.cycle,
                     timeout=args.timeout)
        print(f"executed: {ex.status.detail}")
        print(f"progress: {plural(ex.progress_count, 'message')}, {ex.progress_rate:.0f} Hz")
        if ex.trace is not None:
            from pathlib import Path

            from deltaplan.commands.trace import write_trace_csv
            path = write_trace_csv(Path(args.out) / "trace.csv", ex.trace)
            print(f"wrote {path}")
        if ex.deviation is not None:
            for line in deviation_lines(ex.deviation):
                print(line)
    return 0
