"""``python -m services.plc_sim``: run the simulated PLC (OPC UA server) until SIGINT / SIGTERM.

Secure (default)::

    export DELTAPLAN_PLC_PASSWORD=...            # or --password-file FILE
    python -m services.plc_sim --certs certs     # certs/server.{der,key}; trusts certs/*.der

    python -m services.plc_sim --cert certs/server.der --key certs/server.key \\
        --trust certs/gateway.der --user deltaplan --password-file /run/secrets/plc

Insecure, explicitly (loopback demo)::

    python -m services.plc_sim --insecure

Prints one line ``plc_sim ready <endpoint>`` when it listens.  Under ``deltaplan up``
(``$DELTAPLAN_PARENT_PID`` set) it also stops when that parent process is gone.

The OPC UA standard address space comes from a cache in ``$DELTAPLAN_CACHE_DIR`` (``off``: none),
else ``$XDG_CACHE_HOME/deltaplan`` or ``~/.cache/deltaplan`` (services/plc_sim/aspace_cache.py).
"""
from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

from shared.cli_options import add_plc_security_options, add_time_scale_option
from shared.config import load_robot
from shared.errors import DeltaplanError, InputError, ShortenFilter
from shared.lifetime import watch_parent
from shared.plc_interface import (
    DEFAULT_CAPACITY,
    DEFAULT_ENDPOINT,
    DEFAULT_MAX_CHUNK_SAMPLES,
    DEFAULT_STREAM_CAPACITY,
    DEFAULT_STREAM_STOP_TIME,
    PASSWORD_ENV,
    WATCHDOG_TIMEOUT,
    resolve_password,
)

from services.plc_sim.aspace_cache import default_cache_dir
from services.plc_sim.model import PlcParams
from services.plc_sim.server import PlcSimServer, ServerSecurity, SimConfig


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.plc_sim",
                                description="Simulated PLC of the Delta robot (OPC UA server).")
    p.add_argument("--plc-endpoint", dest="endpoint", metavar="URL", default=DEFAULT_ENDPOINT,
                   help="OPC UA URL to listen on (default: %(default)s)")
    # the former name (scripts, tests and bench use it); --endpoint elsewhere is the Zenoh router
    p.add_argument("--endpoint", dest="endpoint", help=argparse.SUPPRESS)
    p.add_argument("--robot", metavar="FILE", default=None,
                   help="robot config (TOML) for the cycle and machine limits; default: RL5-1450")
    p.add_argument("--servo-tau", type=float, default=0.01, metavar="S",
                   help="first-order servo lag time constant [s] (default: %(default)s; 0 = ideal)")
    p.add_argument("--stop-time", type=float, default=0.2, metavar="S",
                   help="duration of a controlled Stop [s] (default: %(default)s)")
    p.add_argument("--start-tolerance", type=float, default=None, metavar="UNITS",
                   help="refuse Start when an axis is further than this from the first sample "
                        "[machine units]; default: place the simulated axes at the first sample")
    p.add_argument("--upload-timeout", type=float, default=30.0, metavar="S",
                   help="Fault an upload idle for this long [s] (default: %(default)s; 0 = never)")
    p.add_argument("--watchdog-timeout", type=float, default=WATCHDOG_TIMEOUT, metavar="S",
                   help="stop the motion when the gateway's Heartbeat stays the same this long "
                        "[s of wall time, whatever --time-scale] (default %(default)s; 0 = no watchdog)")
    p.add_argument("--watchdog-stop-time", type=float, default=0.025, metavar="S",
                   help="duration of the watchdog's stop along the path [s] (default %(default)s)")
    p.add_argument("--capacity", type=int, default=DEFAULT_CAPACITY,
                   help="largest trajectory [samples] (default: %(default)s)")
    p.add_argument("--stream-capacity", type=int, default=DEFAULT_STREAM_CAPACITY, metavar="N",
                   help="slots of the streaming ring buffer [samples] (default: %(default)s)")
    p.add_argument("--stream-stop-time", type=float, default=DEFAULT_STREAM_STOP_TIME, metavar="S",
                   help="duration of a stream's feed hold [s]; sets StreamLowWater (default: %(default)s)")
    p.add_argument("--max-chunk-samples", type=int, default=DEFAULT_MAX_CHUNK_SAMPLES,
                   help="largest WriteChunk / ReadTrace [samples] (default: %(default)s)")
    p.add_argument("--max-message-size", type=int, default=16 * 1024 * 1024, metavar="BYTES",
                   help="largest OPC UA message accepted (default: %(default)s)")
    p.add_argument("--tick", type=float, default=0.005, metavar="S",
                   help="timer period of the simulation [s] (default: %(default)s)")
    add_time_scale_option(p)
    # deliberate non-conformances for the tests of `deltaplan plc-check` (model.BREAKS): hidden
    p.add_argument("--break", dest="breaks", action="append", default=[], metavar="CLAUSE",
                   help=argparse.SUPPRESS)
    s = p.add_argument_group("security (Basic256Sha256 SignAndEncrypt + user name / password)")
    add_plc_security_options(s, "server")
    p.add_argument("--log-level", default="WARNING", help="logging level (default: %(default)s)")
    return p


def security_from_args(args: argparse.Namespace) -> ServerSecurity | None:
    """The server's security settings, or None for an explicit --insecure."""
    if args.insecure:
        if args.certs or args.cert or args.key or args.trust:
            raise InputError("--insecure cannot be combined with certificate options")
        return None
    cert, key, trust = args.cert, args.key, list(args.trust)
    if args.certs is not None:
        d = args.certs
        cert = cert or d / "server.der"
        key = key or d / "server.key"
        if not trust:
            trust = sorted(f for f in d.glob("*.der") if f.resolve() != Path(cert).resolve())
    if cert is None or key is None:
        raise InputError("secure mode needs --cert and --key (or --certs DIR); "
                         "use --insecure for an unencrypted loopback server")
    if not trust:
        raise InputError("secure mode needs at least one --trust client certificate")
    password = resolve_password(args.password_file)
    if not password:
        raise InputError(f"no password: set ${PASSWORD_ENV} or pass --password-file FILE")
    for path in (cert, key, *trust):
        if not Path(path).exists():
            raise InputError("does not exist", path=str(path))
    return ServerSecurity(certificate=Path(cert), private_key=Path(key), trust=tuple(trust),
                          username=args.user, password=password)


def config_from_args(args: argparse.Namespace) -> SimConfig:
    robot = load_robot(args.robot)
    try:
        params = PlcParams.from_robot(
            robot, servo_tau=args.servo_tau, stop_time=args.stop_time,
            start_tolerance=args.start_tolerance, watchdog_stop_time=args.watchdog_stop_time,
            upload_timeout=args.upload_timeout if args.upload_timeout > 0 else None,
            capacity=args.capacity, max_chunk_samples=args.max_chunk_samples,
            stream_capacity=args.stream_capacity, stream_stop_time=args.stream_stop_time,
            breaks=frozenset(args.breaks))
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if not args.tick > 0:
        raise InputError(f"--tick must be positive, got {args.tick!r}")
    if args.watchdog_timeout < 0:
        raise InputError(f"--watchdog-timeout must not be negative, got {args.watchdog_timeout!r}")
    return SimConfig(params=params, endpoint=args.endpoint, security=security_from_args(args),
                     tick=args.tick, max_message_size=args.max_message_size,
                     watchdog_timeout=args.watchdog_timeout or None,
                     address_space_cache=default_cache_dir())


def scaled_clock(scale: float) -> Callable[[], float]:
    """A monotonic clock running ``scale`` times faster than the wall clock."""
    if scale == 1.0:
        return time.monotonic
    t0 = time.monotonic()
    return lambda: t0 + (time.monotonic() - t0) * scale


class _ThreadsafeSet:
    """``set()`` from another thread (the parent watch) sets an asyncio event of ``loop``."""

    def __init__(self, loop: asyncio.AbstractEventLoop, event: asyncio.Event) -> None:
        self.loop, self.event = loop, event

    def set(self) -> None:
        self.loop.call_soon_threadsafe(self.event.set)


async def serve(config: SimConfig, time_scale: float = 1.0) -> int:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    watch_parent(_ThreadsafeSet(loop, stop))
    sim = PlcSimServer(config, clock=scaled_clock(time_scale))
    try:
        await sim.start()
    except OSError as exc:
        await sim.stop()
        print(f"error: cannot listen on {config.endpoint}: {exc.strerror or exc}", file=sys.stderr)
        return 4
    mode = "insecure" if config.security is None else "Basic256Sha256 SignAndEncrypt"
    print(f"plc_sim ready {config.endpoint}", flush=True)
    logging.getLogger("plc_sim").info("serving %s (%s)", config.endpoint, mode)
    await sim.run_until(stop)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    for handler in logging.getLogger().handlers:
        handler.addFilter(ShortenFilter())  # long strings cut in the log (shared.errors)
    try:
        config = config_from_args(args)
        return asyncio.run(serve(config, args.time_scale))
    except DeltaplanError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
