"""``deltaplan up``: the router and every service on this machine, each its own process.

Prints one line ``ready`` when every service is up; Ctrl-C / SIGTERM stops them all.  See
:mod:`deltaplan.supervisor` for the registry of services and how to add one.
"""
from __future__ import annotations

import argparse
import os
import re

from shared import bus
from shared.cli_options import (
    add_recordings_option,
    add_robot_option,
    add_time_scale_option,
    default_recordings,
    robot_from_args,
)

from deltaplan.supervisor import DEFAULT_PLC_ENDPOINT, ENV_PLC_ENDPOINT, SERVICES, Options, Supervisor, select


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up")
    add_robot_option(p)
    bus.add_endpoint_option(p)
    add_recordings_option(p, "where the recorder writes")
    add_time_scale_option(p)
    p.add_argument("--plc-endpoint", metavar="URL",
                   default=os.environ.get(ENV_PLC_ENDPOINT, DEFAULT_PLC_ENDPOINT),
                   help=f"OPC UA endpoint of the (simulated) PLC (default ${ENV_PLC_ENDPOINT} "
                        f"or {DEFAULT_PLC_ENDPOINT})")
    p.add_argument("--plc-secure", action="store_true",
                   help="do not pass --insecure to the PLC simulator and gateway (the default "
                        "on a loopback PLC endpoint is insecure)")
    p.add_argument("--no-router", action="store_true",
                   help="use a router already listening on the endpoint")
    p.add_argument("--only", default="", metavar="NAMES",
                   help="start only these services (comma separated)")
    p.add_argument("--skip", default="", metavar="NAMES", help="do not start these services")
    c = p.add_argument_group("the console (docs/console.md, docs/security.md)")
    c.add_argument("--console-host", metavar="ADDR", default=None,
                   help="address the console serves on (default 127.0.0.1; any other needs "
                        "--console-password-file)")
    c.add_argument("--console-port", metavar="PORT", type=int, default=None,
                   help="the console's port (default 8080)")
    c.add_argument("--console-password-file", metavar="FILE",
                   default=os.environ.get("DELTAPLAN_CONSOLE_PASSWORD_FILE") or None,
                   help="the console's users (deltaplan console --set-password; default "
                        "$DELTAPLAN_CONSOLE_PASSWORD_FILE): a login for every request")
    c.add_argument("--console-require-login", action="store_true",
                   help="require the console's login on loopback too")
    c.add_argument("--console-tls-cert", metavar="PEM", default=None,
                   help="serve the console over HTTPS with this certificate")
    c.add_argument("--console-tls-key", metavar="PEM", default=None,
                   help="the console certificate's key")
    p.set_defaults(func=run)


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def _loopback(url: str) -> bool:
    m = re.match(r"^[a-z.]+://\[?([^\]/:]+)", url)
    host = m.group(1) if m else ""
    return host == "localhost" or host.startswith("127.") or host == "::1"


def run(args: argparse.Namespace) -> int:
    robot = robot_from_args(args)
    endpoint = bus.resolve_endpoint(args.endpoint)
    try:
        services = select(SERVICES, _names(args.only), _names(args.skip))
    except ValueError as exc:
        from shared.errors import InputError
        raise InputError(str(exc)) from None
    if any(s.name == "console" for s in services):
        # a console that would refuse to start (no login off loopback, a bad file) fails `up`
        # at once, with its own one line, instead of being restarted for ever
        # (the server module only for a certificate: it loads what the console runs, ~0.2 s)
        from services.console.auth import DEFAULT_HOST, check_config
        check_config(args.console_host or DEFAULT_HOST, args.console_password_file,
                     args.console_require_login, prefix="--console-")
        if bool(args.console_tls_cert) != bool(args.console_tls_key):
            from shared.errors import InputError
            raise InputError("give both --console-tls-cert and --console-tls-key, or neither")
        if args.console_tls_cert:
            from services.console.server import tls_context
            tls_context(args.console_tls_cert, args.console_tls_key)
    options = Options(endpoint=endpoint, robot_file=args.robot, robot=robot.name,
                      recordings=os.path.abspath(args.recordings or default_recordings()),
                      plc_endpoint=args.plc_endpoint,
                      plc_insecure=not args.plc_secure and _loopback(args.plc_endpoint),
                      plc_time_scale=args.time_scale,
                      console_host=args.console_host, console_port=args.console_port,
                      console_password_file=args.console_password_file,
                      console_require_login=args.console_require_login,
                      console_tls_cert=args.console_tls_cert, console_tls_key=args.console_tls_key)
    stop = bus.StopFlag()
    return Supervisor(services, options, start_router=not args.no_router).run(stop)
