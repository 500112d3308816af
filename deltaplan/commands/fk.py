"""``deltaplan fk IN.csv -o OUT.csv [--robot FILE] [--tool NAME]``: forward kinematics of a joint table.

IN has columns q1..q5 [rad], optionally dq1..dq5 [rad/s] and ddq1..ddq5 [rad/s^2] (each group
all or none; ddq needs dq).  OUT has every input column unchanged (unknown ones passed through
as text) plus the TCP x, y, z [m] and, where given, vx, vy, vz [m/s] and ax, ay, az [m/s^2].
A computed column that is already in IN (e.g. ``x`` of a file written by ``deltaplan ik``) is
replaced in place.  Floats are written round-trip exact.  With ``--tool`` the TCP is that tool's
(a ``[tool.NAME]`` table of the robot config) and OUT also has its axis direction axis_x,
axis_y, axis_z (unit, base frame; the points file's columns).

Also holds the table helpers that ``deltaplan ik`` shares.
"""
from __future__ import annotations

import argparse

import numpy as np

from shared.cli_options import add_out_option, add_robot_option, add_tool_option, robot_from_args
from shared.csvio import Table, read_table, write_table
from shared.errors import InputError, KinematicsError
from shared.kinematics import forward
from shared.plural import plural
from shared.tools import tool_axes

JOINTS = ("q1", "q2", "q3", "q4", "q5")
GROUPS = (JOINTS, tuple(f"d{c}" for c in JOINTS), tuple(f"dd{c}" for c in JOINTS))
OUT_GROUPS = (("x", "y", "z"), ("vx", "vy", "vz"), ("ax", "ay", "az"))
#: the columns of the tool's axis direction (with --tool)
TOOL_AXIS = ("axis_x", "axis_y", "axis_z")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fk", description=__doc__.split("\n\nAlso")[0],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", metavar="IN.csv", help="joint table (rad, rad/s, rad/s^2)")
    add_out_option(p, metavar="OUT.csv", required=True, help="table to write")
    add_robot_option(p)
    add_tool_option(p)
    p.set_defaults(func=run)


# --------------------------------------------------------------------------- shared helpers

def read_groups(table: Table, groups: tuple[tuple[str, ...], ...]) -> list[np.ndarray]:
    """Float columns of each group present in ``table``, shape (N, len(group)) each.

    The first group is required; each further group is all-or-none and needs the one before
    it.  Raises :class:`InputError` naming the file row and column."""
    out: list[np.ndarray] = []
    for k, group in enumerate(groups):
        present = [c for c in group if table.has(c)]
        if k == 0:
            table.require(*group)
        elif not present:
            break
        missing = [c for c in group if not table.has(c)]
        if missing:
            raise InputError(f"missing column {missing[0]!r}: columns {', '.join(group)} come "
                             f"all or none", path=table.path, row=1, column=missing[0])
        out.append(np.column_stack([table.floats(c) for c in group]) if table.rows
                   else np.zeros((0, len(group))))
    for group in groups[len(out) + 1:]:
        present = [c for c in group if table.has(c)]
        if present:
            raise InputError(f"{', '.join(group)} given without {', '.join(groups[len(out)])}",
                             path=table.path, row=1, column=present[0])
    return out


def kinematics_input_error(table: Table, err: KinematicsError, what: str) -> InputError:
    """The first bad sample of ``err`` as an :class:`InputError` naming its file row."""
    i = err.indices[0]
    n = len(err.indices)
    more = f" ({plural(n, 'row')} bad)" if n > 1 else ""
    return InputError(f"{err.reason} {what}{more}", path=table.path, row=table.lines[i])


def write_result(table: Table, path: str, computed: dict[str, np.ndarray]) -> str:
    """Write the input columns (as text, unchanged) plus ``computed`` (float (N,) each); a
    computed column of the same name as an input column replaces it in place.  Returns the
    one-line summary of what was written."""
    header = list(table.header)
    columns: list = [computed[c] if c in computed else table.text(c) for c in header]
    for name, values in computed.items():
        if name not in table.header:
            header.append(name)
            columns.append(values)
    try:
        write_table(path, header, columns)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", path=str(path)) from None
    added = [c for c in computed if c not in table.header]
    replaced = [c for c in computed if c in table.header]
    what = []
    if added:
        what.append(f"added {', '.join(added)}")
    if replaced:
        what.append(f"replaced {', '.join(replaced)}")
    return f"wrote {plural(len(table.rows), 'row')} to {path} ({'; '.join(what)})"


# --------------------------------------------------------------------------- command

def run(args: argparse.Namespace) -> int:
    robot = robot_from_args(args)
    table = read_table(args.input)
    groups = read_groups(table, GROUPS)
    try:
        res = forward(groups[0], robot, dq=groups[1] if len(groups) > 1 else None,
                      ddq=groups[2] if len(groups) > 2 else None, strict=True)
    except KinematicsError as err:
        what = "joints (no forward solution)" if err.reason == "unreachable" else \
            "joints (forearms coplanar: parallel singularity)"
        raise kinematics_input_error(table, err, what) from None
    computed: dict[str, np.ndarray] = {}
    for names, arr in zip(OUT_GROUPS, (res.tcp, res.tcp_vel, res.tcp_acc)):
        if arr is not None:
            computed.update({c: arr[:, j] for j, c in enumerate(names)})
    if robot.tool is not None:
        axes = tool_axes(groups[0][:, 3:], robot.tool)
        computed.update({c: axes[:, j] for j, c in enumerate(TOOL_AXIS)})
    print(f"fk: {write_result(table, args.out, computed)}")
    return 0
