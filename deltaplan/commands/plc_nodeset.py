"""``deltaplan plc-nodeset [-o FILE]``: write the PLC interface as OPC UA NodeSet2 XML, exported
from the simulated PLC's address space (:mod:`services.plc_sim.nodeset`), for OPC UA modelling
tools and servers that read NodeSet2 (tested with node-opcua).

The shipped copy is docs/deltaplan.NodeSet2.xml (``deltaplan plc-nodeset -o
docs/deltaplan.NodeSet2.xml``).  Exit codes: 0 written, 2 bad arguments or the file cannot be
written."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shared.cli_options import add_out_option, add_robot_option
from shared.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plc-nodeset")
    add_out_option(p, metavar="FILE", default="-",
                   help="where to write the XML (default: standard output)")
    add_robot_option(p, help="robot config (TOML) for the variables' power-up values (cycle, "
                             "machine limits); default: RL5-1450")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import asyncio
    import logging

    from shared.cli_options import robot_from_args

    from services.plc_sim.nodeset import export_nodeset

    robot = robot_from_args(args)
    out = Path(args.out) if args.out != "-" else None
    if out is not None and not out.parent.is_dir():
        raise InputError("directory does not exist", path=str(out.parent))
    logging.getLogger("asyncua").setLevel(logging.ERROR)
    xml = asyncio.run(export_nodeset(robot))
    if out is None:
        sys.stdout.buffer.write(xml)
        sys.stdout.flush()
        return 0
    try:
        out.write_bytes(xml)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", path=str(out)) from None
    print(f"wrote {out} ({len(xml)} bytes, NodeSet2 of namespace urn:deltaplan:plc)", file=sys.stderr)
    return 0
