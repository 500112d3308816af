"""``deltaplan robot [--robot FILE] [--tool NAME] [--dump] [--urdf PATH]``: validate and summarise
a robot config (and its tools), print the default one, or write the robot's URDF (shared.urdf;
with ``--tool`` the tcp link is that tool's TCP)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shared.cli_options import add_robot_option, add_tool_option, robot_from_args
from shared.config import default_robot_text
from shared.errors import InputError
from shared.robot_model import LINKS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("robot")
    add_robot_option(p)
    add_tool_option(p)
    p.add_argument("--dump", action="store_true", help="print the default config file to copy and edit")
    p.add_argument("--urdf", metavar="PATH", default=None,
                   help="write the robot's URDF (simple shapes; '-' for standard output)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.dump:
        print(default_robot_text(), end="")
        return 0
    r = robot_from_args(args)
    if args.urdf is not None:
        from shared.urdf import urdf_text  # scipy: only for the URDF
        text = urdf_text(r)
        if args.urdf == "-":
            sys.stdout.write(text)
            return 0
        try:
            Path(args.urdf).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot write: {exc.strerror or exc}", path=args.urdf) from None
        print(f"wrote {args.urdf}: URDF of {r.name}, {len(LINKS)} links")
        return 0
    g = r.geometry
    print(f"{r.name}: {r.description} ({r.source})")
    print(f"  geometry r0={g.r0} l1={g.l1} l2={g.l2} r3={g.r3} r4={g.r4} h4={g.h4} r5={g.r5} "
          f"tool={g.tool_length} q0={g.q0:.6f} rad")
    for t in r.tools:
        mark = " (selected)" if r.tool is not None and r.tool.name == t.name else ""
        print(f"  tool {t.name}{mark}: offset={list(t.offset)} m rpy={list(t.rpy)} rad")
    print(f"  tcp limits v={r.tcp.velocity} m/s a={r.tcp.acceleration} m/s^2 j={r.tcp.jerk} m/s^3;"
          f" cycle {r.cycle * 1000:g} ms")
    return 0
