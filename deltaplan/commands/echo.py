"""``deltaplan echo [KEYEXPR]``: print the messages passing on the bus, one line each.

``<key> <schema> run=... source=... <field>=<value> ...``; arrays show as dtype and shape
(``<f8(1000,5)``).  A payload that does not decode shows ``? <n> bytes: <why>``.
"""
from __future__ import annotations

import argparse
import queue
import sys
import time

from shared import bus
from shared.errors import DeltaplanError
from shared.registry import decode


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("echo")
    p.add_argument("keyexpr", nargs="?", default="deltaplan/**",
                   help="key expression to listen to (default deltaplan/**)")
    bus.add_endpoint_option(p)
    p.add_argument("--count", type=int, default=0, metavar="N", help="stop after N messages")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="stop after S seconds (default: never)")
    p.set_defaults(func=run)


def format_sample(key: str, payload: bytes) -> str:
    try:
        msg = decode(payload)
    except DeltaplanError as exc:
        return f"{key} ? {len(payload)} bytes: {exc}"
    return f"{key} {msg.SCHEMA} {msg.summary()}"


def run(args: argparse.Namespace) -> int:
    stop = bus.StopFlag()
    q: queue.Queue = queue.Queue()
    deadline = time.monotonic() + args.timeout if args.timeout > 0 else None
    seen = 0
    with bus.open_session(args.endpoint) as session:
        sub = bus.subscribe_raw(session, args.keyexpr, lambda k, p, _t: q.put((k, p)))
        print(f"listening on {args.keyexpr}", file=sys.stderr, flush=True)
        while not stop.is_set():
            if deadline is not None and time.monotonic() >= deadline:
                break
            try:
                key, payload = q.get(timeout=0.1)
            except queue.Empty:
                continue
            print(format_sample(key, payload), flush=True)
            seen += 1
            if args.count and seen >= args.count:
                break
        sub.undeclare()
    return 0
