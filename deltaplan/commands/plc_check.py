"""``deltaplan plc-check opc.tcp://HOST:PORT``: the PLC interface's conformance suite against any
PLC (the simulated one or a real controller), one row per clause of docs/plc-interface.md
(``services.plc_gateway.conformance``).

Exit codes: 0 every clause passed (or was skipped), 3 a clause failed, 4 the PLC did not answer,
2 bad arguments.  The clauses that move the robot run only with ``--allow-motion``, and then,
on a terminal, after the operator typed ``MOVE`` (``--yes``: without asking, for tests and CI);
their motions are a few mm from where the robot is, planned by the real planner
(:mod:`deltaplan.pipeline`), and the PLC is aborted (left Idle) on any failure or Ctrl-C.
"""
from __future__ import annotations

import argparse
import asyncio
import json
from typing import TYPE_CHECKING

from shared.errors import DeltaplanError, InputError

from deltaplan.confirm import CONFIRM_WORD, confirm_motion

if TYPE_CHECKING:
    import numpy as np

    from shared.config import RobotConfig
    from shared.joint_trajectory import JointTrajectory

#: the motion clauses' move: out and back along x [m], at this TCP speed [m/s]
MOTION_MM = 3.0
MOTION_SPEED = 0.01


def register(sub: argparse._SubParsersAction) -> None:
    from shared.cli_options import add_robot_option

    from services.plc_gateway.security_options import add_security_options

    p = sub.add_parser("plc-check")
    p.add_argument("plc", metavar="opc.tcp://HOST:PORT", help="OPC UA endpoint of the PLC")
    p.add_argument("--allow-motion", action="store_true",
                   help="also run the clauses that move the robot (execute-abort, progress-rate, "
                        f"trace, heartbeat-watchdog): {MOTION_MM:g} mm out and back from where it "
                        f"is; asks to type {CONFIRM_WORD} first")
    p.add_argument("--yes", action="store_true",
                   help=f"with --allow-motion: do not ask for {CONFIRM_WORD} (tests, CI)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--only", action="append", default=None, metavar="CLAUSE",
                   help="run only this clause (repeatable)")
    p.add_argument("--node-map", metavar="FILE", default=None,
                   help="node-id mapping of a real controller (TOML, docs/plc-interface.md)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="OPC UA request timeout [s] (default %(default)s)")
    add_robot_option(p, help="robot config (TOML) for the motion's kinematics; default: RL5-1450")
    add_security_options(p)
    p.set_defaults(func=run)


def plan_motion(robot: RobotConfig):
    """The motion clauses' planner: from actual machine positions (5,) to the joint trajectory
    (with its machine ``m``, ``dm``) of the TCP out ``MOTION_MM`` along x and back, planned by
    :func:`deltaplan.pipeline.plan` at ``MOTION_SPEED``."""
    import numpy as np

    from shared.kinematics import forward
    from shared.machine import from_machine
    from shared.points import Point, PointTable
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan

    def motion(actual: np.ndarray) -> JointTrajectory:
        q, _ = from_machine(np.asarray(actual, dtype=float).reshape(1, 5), robot)
        x, y, z = (float(c) for c in forward(q, robot).tcp[0])
        q4, q5 = float(q[0, 3]), float(q[0, 4])
        d = MOTION_MM / 1000.0
        pts = PointTable(tuple(Point(name=n, x=x + dx, y=y, z=z, q4=q4, q5=q5, row=i + 1)
                               for i, (n, dx) in enumerate((("here", 0.0), ("out", d), ("back", 0.0)))),
                         source="plc-check")
        result = plan(pts, robot, PlanSettings(v_max=MOTION_SPEED, a_max=0.1, j_max=1.0))
        if not result.report.ok:
            raise DeltaplanError(f"the check's motion breaks a limit: {result.report.violations[0].message}")
        return result.joint

    return motion


def confirm(args: argparse.Namespace) -> None:
    """The typed confirmation of ``--allow-motion`` (InputError when not given)."""
    if not args.allow_motion:
        return
    confirm_motion("--allow-motion", f"plc-check will MOVE the robot at {args.plc}: {MOTION_MM:g} mm out "
                   f"and back, four times.", args.yes)


def _table(results) -> str:
    rows = [("CLAUSE", "RESULT", "SECTION (docs/plc-interface.md)", "DETAIL")]
    rows += [(r.clause, r.verdict.value, r.section, r.detail) for r in results]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  ".join([*(c.ljust(w) for c, w in zip(r[:3], widths)), r[3]]).rstrip()
                     for r in rows)


def run(args: argparse.Namespace) -> int:
    from shared.cli_options import robot_from_args
    from shared.plc_interface import load_node_map

    from services.plc_gateway.client import ClientConfig, PlcClient, RetryPolicy
    from services.plc_gateway.conformance import CLAUSES, Verdict, run_suite
    from services.plc_gateway.security_options import security_from_args

    known = [c.name for c in CLAUSES]
    for name in args.only or ():
        if name not in known:
            raise InputError(f"--only {name}: unknown clause (known: {', '.join(known)})")
    if not args.plc.startswith("opc.tcp://"):
        raise InputError(f"the PLC endpoint must look like opc.tcp://HOST:PORT, got {args.plc!r}")
    if not args.timeout > 0:
        raise InputError(f"--timeout must be positive, got {args.timeout!r}")
    robot = robot_from_args(args)
    config = ClientConfig(endpoint=args.plc, security=security_from_args(args),
                          node_map=load_node_map(args.node_map), timeout=args.timeout,
                          retry=RetryPolicy(attempts=2, initial_delay=0.2, startup_grace=0.0),
                          application_name="deltaplan plc-check")
    confirm(args)

    async def main():
        async with PlcClient(config) as plc:
            return await run_suite(plc, cycle=robot.cycle, allow_motion=args.allow_motion,
                                   plan_motion=plan_motion(robot), robot=robot, only=args.only)

    import logging
    for noisy in ("asyncua", "plc_gateway.client"):   # the one-line error says it all
        logging.getLogger(noisy).setLevel(logging.ERROR)
    results = asyncio.run(main())
    if args.json:
        print(json.dumps([r.as_dict() for r in results], indent=1))
    else:
        print(_table(results))
        for r in results:
            if r.verdict == Verdict.FAIL:
                print(f"{r.clause}: FAIL: expected {r.expected}; {r.actual}")
    failed = [r.clause for r in results if r.verdict == Verdict.FAIL]
    if not args.json:
        print(f"{len(results) - len(failed)} of {len(results)} clauses passed or skipped"
              + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 3 if failed else 0
