"""``deltaplan ik IN.csv -o OUT.csv [--robot FILE] [--tool NAME]``: inverse kinematics of a TCP table.

IN has columns x, y, z [m], q4, q5 [rad], optionally vx, vy, vz [m/s] with dq4, dq5 [rad/s] and
ax, ay, az [m/s^2] with ddq4, ddq5 [rad/s^2] (each group all or none; acceleration needs
velocity).  OUT has every input column unchanged (unknown ones passed through as text) plus
q1, q2, q3 [rad] and, where given, dq1..dq3 [rad/s] and ddq1..ddq3 [rad/s^2].  A computed
column that is already in IN is replaced in place.  Floats are written round-trip exact.  An
unreachable or singular row is an error naming its line.  With ``--tool`` x, y, z are the TCP
of that tool (a ``[tool.NAME]`` table of the robot config).
"""
from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from shared.cli_options import add_out_option, add_robot_option, add_tool_option, robot_from_args
from shared.csvio import read_table
from shared.errors import KinematicsError
from shared.kinematics import inverse

from deltaplan.commands.fk import kinematics_input_error, read_groups, write_result

GROUPS = (("x", "y", "z", "q4", "q5"), ("vx", "vy", "vz", "dq4", "dq5"),
          ("ax", "ay", "az", "ddq4", "ddq5"))
OUT_GROUPS = (("q1", "q2", "q3"), ("dq1", "dq2", "dq3"), ("ddq1", "ddq2", "ddq3"))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ik", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", metavar="IN.csv", help="TCP table (m, rad; m/s, rad/s; m/s^2, rad/s^2)")
    add_out_option(p, metavar="OUT.csv", required=True, help="table to write")
    add_robot_option(p)
    add_tool_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    robot = robot_from_args(args)
    table = read_table(args.input)
    groups = read_groups(table, GROUPS)
    kw: dict[str, Any] = {}
    if len(groups) > 1:
        kw.update(vel=groups[1][:, :3], dq45=groups[1][:, 3:])
    if len(groups) > 2:
        kw.update(acc=groups[2][:, :3], ddq45=groups[2][:, 3:])
    try:
        res = inverse(groups[0][:, :3], groups[0][:, 3:], robot, strict=True, **kw)
    except KinematicsError as err:
        what = "pose (out of reach of an arm)" if err.reason == "unreachable" else \
            "pose (arm and forearm aligned, or forearms coplanar)"
        raise kinematics_input_error(table, err, what) from None
    computed: dict[str, np.ndarray] = {}
    for names, arr in zip(OUT_GROUPS, (res.q, res.dq, res.ddq)):
        if arr is not None:
            computed.update({c: arr[:, j] for j, c in enumerate(names)})
    print(f"ik: {write_result(table, args.out, computed)}")
    return 0
