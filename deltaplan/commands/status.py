"""``deltaplan status``: the services alive on the bus (liveliness tokens), their hosts,
versions and health, the PLC link as the gateway reports it, and the recorder's health.

One row per service; below the table, for each gateway one line ``<robot> PLC <endpoint>:
connected|NOT connected, secure|insecure, state <State> (read <n> s ago)``, and for each service
that is not ``ok`` or has something to say, one line ``<robot> <service>: <health>: <detail>``
and its counters (the recorder's: messages recorded, lost to disk errors, dropped by its full
queue, open files...).  ``--json`` prints one JSON object instead (:func:`status_object`).

``--service NAME`` (repeatable) names services that must be alive (a sharded stage counts by
its shards' tokens ``NAME-<k>of<n>``): status asks the router again until every one is in, at
most ``--timeout`` seconds, and exits 4 naming the missing ones (the compose healthchecks).

It answers as soon as the answers are in, with no fixed wait: the router answers the liveliness
``get`` with every token it holds and then ends it, and the info query ends once every
service's queryable has replied; ``--timeout`` only bounds a router or a service that does not
answer (and, with ``--service``, a named service that is not alive yet)."""
from __future__ import annotations

import argparse
import json
import re
import time
from typing import TYPE_CHECKING, Any

from shared import bus
from shared.cli_options import positive_float
from shared.errors import TransportError
from shared.names import validate_name

if TYPE_CHECKING:
    from shared.messages import Alive

#: how often ``--service`` asks the router again while a named service is missing [s]
POLL_S = 0.1
_SHARD = re.compile(r"-\d+of\d+")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("status")
    bus.add_endpoint_option(p)
    p.add_argument("--timeout", type=positive_float, default=1.0, metavar="S",
                   help="the most to wait for the router's and the services' answers, and with "
                        "--service for the named services to be alive (default 1 s; status "
                        "prints as soon as they are in)")
    p.add_argument("--service", action="append", default=[], metavar="NAME",
                   help="a service that must be alive (repeatable; a sharded stage by its name): "
                        "exit 4 naming it when it is not (a healthcheck)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (services, PLC link, recorder health) for scripts")
    p.set_defaults(func=run)


def _age(ns: int) -> str:
    s = max(0, (time.time_ns() - ns) // 1_000_000_000)
    if s < 120:
        return f"{s}s"
    if s < 7200:
        return f"{s // 60}m"
    return f"{s // 3600}h"


def matches(name: str, token: str) -> bool:
    """Whether the liveliness token's service ``token`` is service ``name`` (itself, or one of
    its shards ``name-<k>of<n>``)."""
    return token == name or (token.startswith(name) and _SHARD.fullmatch(token[len(name):]) is not None)


def missing_services(wanted: list[str], alive: list[tuple[str, str]]) -> list[str]:
    """The names of ``wanted`` with no token among ``alive`` ``(robot, service)``, in order."""
    return [n for n in dict.fromkeys(wanted) if not any(matches(n, s) for _, s in alive)]


def status_object(endpoint: str, alive: list[tuple[str, str]], infos: dict[tuple[str, str], Alive],
                  missing: list[str]) -> dict[str, Any]:
    """What ``deltaplan status --json`` prints: ``endpoint``; ``ok`` (no named service
    missing); ``missing`` (the ``--service`` names not alive); ``services``: one object per
    token (``robot``, ``service``, and when its queryable answered ``host``, ``pid``,
    ``version``, ``shard``, ``started_ns``, ``uptime_s``, ``health``, ``detail``, ``counters``,
    ``link``; else ``answered`` false); ``plc``: per gateway its link (``robot``,
    ``endpoint``, ``connected`` / ``secure`` as booleans, ``state``, ``state_age_s``);
    ``recorder``: per recorder ``robot``, ``health``, ``detail``, ``counters``."""
    now = time.time_ns()
    services: list[dict[str, Any]] = []
    plc: list[dict[str, Any]] = []
    recorder: list[dict[str, Any]] = []
    for robot, service in alive:
        a = infos.get((robot, service))
        if a is None:
            services.append({"robot": robot, "service": service, "answered": False})
            continue
        services.append({"robot": robot, "service": service, "answered": True, "host": a.host,
                         "pid": a.pid, "version": a.version, "shard": a.shard,
                         "started_ns": a.started_ns,
                         "uptime_s": max(0, now - a.started_ns) // 1_000_000_000,
                         "health": a.health, "detail": a.detail, "counters": dict(a.counters),
                         "link": dict(a.link)})
        if matches("plc_gateway", service):
            plc.append(_plc_link(robot, a))
        if matches("recorder", service):
            recorder.append({"robot": robot, "service": service, "health": a.health,
                             "detail": a.detail, "counters": dict(a.counters)})
    return {"endpoint": endpoint, "ok": not missing, "missing": missing, "services": services,
            "plc": plc, "recorder": recorder}


def _plc_link(robot: str, a: Alive) -> dict[str, Any]:
    link = a.link
    age = link.get("state_age_s", "")
    return {"robot": robot, "service": a.service, "endpoint": link.get("endpoint", ""),
            "connected": link.get("connected") == "yes", "secure": link.get("secure") == "yes",
            "state": link.get("state", "unknown"), "state_age_s": int(age) if age.isdigit() else None}


def plc_line(p: dict[str, Any]) -> str:
    """The human line of one gateway's PLC link (:func:`_plc_link`)."""
    read = "" if p["state_age_s"] is None else f" (read {p['state_age_s']} s ago)"
    return (f"{p['robot']} PLC {p['endpoint'] or '?'}: "
            f"{'connected' if p['connected'] else 'NOT connected'}, "
            f"{'secure' if p['secure'] else 'insecure'}, state {p['state']}{read}")


def _collect(session: Any, wanted: list[str], timeout: float) -> tuple[list[tuple[str, str]], list[str]]:
    """The tokens alive and the ``wanted`` names missing: one liveliness ``get``, asked again
    every :data:`POLL_S` while a wanted one is missing, for at most ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        alive = bus.alive_tokens(session, None, timeout=max(0.05, deadline - time.monotonic()))
        missing = missing_services(wanted, alive)
        if not missing or time.monotonic() + POLL_S >= deadline:
            return alive, missing
        time.sleep(POLL_S)


def run(args: argparse.Namespace) -> int:
    for name in args.service:
        validate_name(name, "--service")
    endpoint = bus.resolve_endpoint(args.endpoint)
    with bus.open_session(endpoint) as session:
        alive, missing = _collect(session, args.service, args.timeout)
        infos = ({(a.robot, a.service): a for a in bus.query_alive(session, None, timeout=args.timeout)}
                 if alive else {})
    obj = status_object(endpoint, alive, infos, missing)
    if args.json:
        print(json.dumps(obj, sort_keys=True))
    else:
        _print_human(endpoint, alive, infos, obj)
    if missing:
        raise TransportError(f"not alive on {endpoint}: {', '.join(missing)}", endpoint=endpoint,
                             missing=missing)
    return 0


def _print_human(endpoint: str, alive: list[tuple[str, str]], infos: dict[tuple[str, str], Alive],
                 obj: dict[str, Any]) -> None:
    if not alive:
        print(f"no service alive on {endpoint}")
        return
    rows = [("ROBOT", "SERVICE", "VERSION", "PID", "HOST", "SHARD", "UP", "HEALTH")]
    notes = [plc_line(p) for p in obj["plc"]]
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
