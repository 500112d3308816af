"""``deltaplan status``: the services alive on the bus (liveliness tokens), their versions and
health.

One row per service; below the table, for each service that is not ``ok`` or has something to
say, one line ``<robot> <service>: <health>: <detail>`` and its counters (the recorder's:
messages recorded, lost to disk errors, dropped by its full queue, open files...).

It answers as soon as the answers are in, with no fixed wait: the router answers the liveliness
``get`` with every token it holds and then ends it, and the info query ends once every
service's queryable has replied; ``--timeout`` only bounds a router or a service that does not
answer."""
from __future__ import annotations

import argparse
import time

from shared import bus


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("status")
    bus.add_endpoint_option(p)
    p.add_argument("--timeout", type=float, default=1.0, metavar="S",
                   help="the most to wait for the router's and the services' answers (default "
                        "1 s; status prints as soon as they are in)")
    p.set_defaults(func=run)


def _age(ns: int) -> str:
    s = max(0, (time.time_ns() - ns) // 1_000_000_000)
    if s < 120:
        return f"{s}s"
    if s < 7200:
        return f"{s // 60}m"
    return f"{s // 3600}h"


def run(args: argparse.Namespace) -> int:
    endpoint = bus.resolve_endpoint(args.endpoint)
    with bus.open_session(endpoint) as session:
        alive = bus.alive_tokens(session, None, timeout=args.timeout)
        infos = {(a.robot, a.service): a for a in bus.query_alive(session, None, timeout=args.timeout)}
    if not alive:
        print(f"no service alive on {endpoint}")
        return 0
    rows = [("ROBOT", "SERVICE", "VERSION", "PID", "HOST", "SHARD", "UP", "HEALTH")]
    notes = []
    for robot, service in alive:
        a = infos.get((robot, service))
        if a is None:
            rows.append((robot, service, "?", "?", "?", "?", "?", "?"))
            continue
        rows.append((robot, service, a.version, str(a.pid), a.host, a.shard, _age(a.started_ns),
                     a.health))
        if a.detail or a.health != "ok":
            notes.append(f"{robot} {service}: {a.health}: {a.detail or '(no detail)'}")
        if a.counters:
            notes.append(f"{robot} {service}: " + " ".join(f"{k}={v}" for k, v in a.counters.items()))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    for line in notes:
        print(line)
    return 0
