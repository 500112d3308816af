"""``python -m services.plc_gateway``: the PLC gateway service (bus <-> OPC UA) until SIGINT /
SIGTERM.

Secure (default: Basic256Sha256 SignAndEncrypt, user name + password)::

    export DELTAPLAN_PLC_PASSWORD=...                  # or --password-file FILE
    python -m services.plc_gateway --plc opc.tcp://plc:4840 --certs certs
    python -m services.plc_gateway --plc opc.tcp://plc:4840 --cert certs/gateway.der \\
        --key certs/gateway.key --trust certs/server.der --user deltaplan --password-file F

Insecure, explicitly (the simulated PLC on loopback)::

    python -m services.plc_gateway --plc opc.tcp://127.0.0.1:4840 --insecure

Exit codes: 0 clean stop, 2 bad configuration, 4 the Zenoh router cannot be reached.
"""
from __future__ import annotations

import argparse
import logging
import os
import re
import sys
from pathlib import Path

from shared.config import load_robot
from shared.errors import DeltaplanError, InputError
from shared.plc_interface import (
    DEFAULT_CHUNK_SAMPLES,
    DEFAULT_ENDPOINT,
    HEARTBEAT_PERIOD,
    load_node_map,
)
from shared.service import add_service_options, setup_logging

from services.plc_gateway.cache import DEFAULT_MAX_BYTES, DEFAULT_MAX_RUNS, RunCache
from services.plc_gateway.client import ClientConfig, RetryPolicy
from services.plc_gateway.executed import DEFAULT_MAX_RUNS as EXECUTED_RUNS
from services.plc_gateway.executed import ENV_EXECUTED_FILE, ExecutedRuns, default_path
from services.plc_gateway.gate import START_TOLERANCE
from services.plc_gateway.security_options import add_security_options, security_from_args
from services.plc_gateway.service import NAME, Gateway, GatewayOptions
from services.plc_gateway.stream import WINDOW_SAMPLES

ENV_PLC_ENDPOINT = "DELTAPLAN_PLC_ENDPOINT"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.plc_gateway",
                                description="deltaplan PLC gateway: uploads planned runs to the "
                                            "PLC over OPC UA, executes them, reports progress, "
                                            "trace and deviation on the bus")
    add_service_options(p, shard=False)
    p.add_argument("--plc", "--plc-endpoint", dest="plc", metavar="URL",
                   default=os.environ.get(ENV_PLC_ENDPOINT, DEFAULT_ENDPOINT),
                   help=f"OPC UA endpoint of the PLC (default ${ENV_PLC_ENDPOINT} or "
                        f"{DEFAULT_ENDPOINT})")
    p.add_argument("--node-map", metavar="FILE", default=None,
                   help="node-id mapping of a real controller (TOML, docs/plc-interface.md)")
    p.add_argument("--chunk-samples", type=int, default=DEFAULT_CHUNK_SAMPLES, metavar="N",
                   help="samples per WriteChunk (default %(default)s; reduced to the PLC's limits)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="OPC UA request timeout [s] (default %(default)s)")
    p.add_argument("--attempts", type=int, default=5, metavar="N",
                   help="connection attempts before giving up on the PLC (default %(default)s)")
    p.add_argument("--progress-rate", type=float, default=100.0, metavar="HZ",
                   help="live progress messages per second while executing (default %(default)s)")
    p.add_argument("--command-max-age", type=float, default=60.0, metavar="S",
                   help="refuse upload / execute commands stamped longer ago than this, e.g. "
                        "replayed ones (default %(default)s; 0 = no check)")
    p.add_argument("--plan-wait", type=float, default=2.0, metavar="S",
                   help="how long an upload waits for the run's joint trajectory and report "
                        "to arrive [s] (default %(default)s)")
    p.add_argument("--stall-timeout", type=float, default=5.0, metavar="S",
                   help="a running PLC whose sample index stands still this long fails the run "
                        "[s] (default %(default)s)")
    p.add_argument("--executed-file", metavar="FILE", type=Path, default=None,
                   help=f"the memory of executed / aborted runs, which are never uploaded or "
                        f"executed again (default ${ENV_EXECUTED_FILE} or "
                        f"~/.local/state/deltaplan/plc_gateway-<robot>.executed)")
    p.add_argument("--executed-runs", type=int, default=EXECUTED_RUNS, metavar="N",
                   help="executed runs remembered (default %(default)s; the file stays under "
                        "2 N lines)")
    p.add_argument("--start-tolerance", type=float, default=START_TOLERANCE, metavar="UNITS",
                   help="the first sample must be this close to where the robot is on every axis "
                        "[machine units] (default %(default)s; not checked when the PLC moves to "
                        "the start itself)")
    p.add_argument("--heartbeat-period", type=float, default=HEARTBEAT_PERIOD, metavar="S",
                   help="a new Heartbeat to the PLC's watchdog this often while a run executes "
                        "[s] (default %(default)s)")
    p.add_argument("--stream", action="store_true",
                   help="use the PLC's streaming mode: Upload checks and stages a run, Execute "
                        "streams it in windows into the PLC's ring while the robot moves "
                        "(docs/gateway.md, Streaming)")
    p.add_argument("--bus-stream-lead", type=int, default=0, metavar="N",
                   help="a run streamed from the bus starts once the ring holds its low-water mark plus "
                        "N samples (default 0: at once; a PLC clock faster than the wall clock needs more)")
    p.add_argument("--stream-window", type=int, default=WINDOW_SAMPLES, metavar="N",
                   help="samples per streamed window (default %(default)s)")
    p.add_argument("--cache-runs", type=int, default=DEFAULT_MAX_RUNS, metavar="N",
                   help="runs kept in memory (default %(default)s)")
    p.add_argument("--cache-mb", type=float, default=DEFAULT_MAX_BYTES / 2**20, metavar="MB",
                   help="memory for kept runs [MiB] (default %(default)g)")
    add_security_options(p)
    return p


def _loopback(url: str) -> bool:
    m = re.match(r"^[a-z.]+://\[?([^\]/:]+)", url)
    host = m.group(1) if m else ""
    return host == "localhost" or host.startswith("127.") or host == "::1"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(NAME, args.log_level)
    # asyncua narrates every connection step at INFO; its warnings and errors are what matter.
    logging.getLogger("asyncua").setLevel(logging.WARNING)
    try:
        robot = load_robot(args.robot)
        security = security_from_args(args)
        if security is None and not _loopback(args.plc):
            logging.getLogger(NAME).warning("insecure connection to a PLC that is not on "
                                            "loopback (%s)", args.plc)
        if args.attempts < 1 or args.chunk_samples < 1 or args.cache_runs < 1 \
                or args.executed_runs < 1 \
                or not args.cache_mb > 0 or not args.timeout > 0:
            raise InputError("--attempts, --chunk-samples, --cache-runs, --executed-runs, "
                             "--cache-mb and --timeout must be positive")
        plc = ClientConfig(endpoint=args.plc, security=security,
                           node_map=load_node_map(args.node_map), chunk_samples=args.chunk_samples,
                           timeout=args.timeout, retry=RetryPolicy(attempts=args.attempts))
        try:
            options = GatewayOptions(progress_rate=args.progress_rate,
                                     command_max_age=args.command_max_age,
                                     plan_wait=args.plan_wait, stall_timeout=args.stall_timeout,
                                     start_tolerance=args.start_tolerance,
                                     heartbeat_period=args.heartbeat_period,
                                     stream=args.stream, stream_window=args.stream_window,
                                     bus_stream_lead=args.bus_stream_lead)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        cache = RunCache(args.cache_runs, int(args.cache_mb * 2**20))
        executed = ExecutedRuns(args.executed_file or default_path(robot.name),
                                max_runs=args.executed_runs)
        return Gateway(robot, plc, endpoint=args.endpoint, options=options, cache=cache,
                       executed=executed).run()
    except DeltaplanError as exc:
        print(f"{NAME}: error: {exc}", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
