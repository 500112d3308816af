"""``deltaplan replay FILE.mcap``: publish a recording's messages again, bit-exact, with their
original relative timing (``--speed 2`` twice as fast, ``--speed 0`` as fast as possible)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shared import bus
from shared.errors import InputError

from services.recorder.replay import replay


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay")
    p.add_argument("file", help="an MCAP file written by the recorder")
    bus.add_endpoint_option(p)
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="time scale: 2 = twice as fast, 0 = no waiting (default 1)")
    p.add_argument("--kinds", default="", metavar="KINDS",
                   help="replay only these key kinds, e.g. trace,status,progress (default: all)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"no such file {str(path)!r}", path=str(path))
    if args.speed < 0:
        raise InputError(f"--speed must be >= 0, got {args.speed:g}")
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()] or None
    with bus.open_session(args.endpoint) as session:
        n = replay(path, lambda key, payload: bus.put_raw(session, key, payload),
                   speed=args.speed, kinds=kinds)
    print(f"replayed {n} messages from {path}", file=sys.stderr)
    return 0
