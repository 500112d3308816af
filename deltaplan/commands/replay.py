"""``deltaplan replay FILE.mcap``: publish what a recording observed again, as a replay.

Only the observations (joint, report, error, status, trace, progress) are sent, under
``deltaplan/<robot>/replay/<replay>/<run>/<kind>`` with the replay's own id and stamps
(shared.replay): no stage and no gateway takes them, the recorder writes them into a
file of their own.  ``--replan`` instead plans the recorded request again, under a new run id,
through the running services (the only thing it publishes is that request).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from shared import bus
from shared.errors import InputError
from shared.plural import plural
from shared.replay import check_kinds, replan_request, replay

#: The bus identity of an observation replay (docs/security.md): it may put only the replay
#: key space.  A re-plan puts a request, which takes the operator's.
IDENTITY = "replay"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay")
    p.add_argument("file", metavar="FILE.mcap", help="an MCAP file written by the recorder")
    bus.add_endpoint_option(p)
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="time scale: 2 = twice as fast, 0 = no waiting (default 1)")
    p.add_argument("--kinds", default="", metavar="KINDS",
                   help="replay only these kinds of joint,report,error,status,trace,progress "
                        "(default: all of them)")
    p.add_argument("--replan", action="store_true",
                   help="plan the recorded request again under a new run id (publishes only "
                        "that request) and print the new plan")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="--replan: how long to wait for each stage [s] (default 10)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"no such file {str(path)!r}", path=str(path))
    if args.speed < 0:
        raise InputError(f"--speed must be >= 0, got {args.speed:g}")
    if args.replan:
        if args.kinds:
            raise InputError("--replan publishes only the recorded request: it takes no --kinds")
        return _replan(args, path)
    kinds = check_kinds(k.strip() for k in args.kinds.split(","))
    identity = os.environ.get(bus.ENV_IDENTITY, "").strip() or IDENTITY
    with bus.open_session(args.endpoint, identity=identity) as session:
        publishers: dict[str, Any] = {}

        def put(key: str, payload: bytes) -> None:
            # one publisher a key, kept for the whole replay: a publisher undeclared right after
            # a large put can lose what is still queued (a 12.7 MB Joint, then its Report: 1 in
            # 7 lost); and a just-opened session drops a put until it knows the subscribers
            # (the recorder, a watching echo), so a key's first put waits up to 1 s for one
            pub = publishers.get(key)
            if pub is None:
                pub = publishers[key] = session.declare_publisher(
                    key, congestion_control=bus.congestion_for(key))
                deadline = time.monotonic() + 1.0
                while not bus.is_matching(pub) and time.monotonic() < deadline:
                    time.sleep(0.005)
            pub.put(payload)

        try:
            result = replay(path, put, speed=args.speed, kinds=kinds)
        finally:
            for pub in publishers.values():
                pub.undeclare()
    print(f"replay {result.replay}: replayed {plural(result.sent, 'message')} of run "
          f"{', '.join(result.runs) or '-'} from {path}", file=sys.stderr)
    return 0


def _replan(args: argparse.Namespace, path: Path) -> int:
    from shared.client import submit_points
    from shared.plan_files import summary


    req = replan_request(path)
    points, settings = req.table(), req.settings
    with bus.open_session(args.endpoint) as session:
        result = submit_points(session, points, settings, req.robot, run=req.run,
                               stage_timeout=args.timeout)
    print(f"run {result.run}: replanned from {path} through the bus in "
          f"{result.latency * 1000:.1f} ms")
    for line in summary(result.report):
        print(line)
    return 0 if result.report.ok else 3
