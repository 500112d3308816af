"""The Zenoh router process: ``python -m shared.bus router --listen LOCATOR``; and the same
router's configuration file for the ``zenohd`` binary: ``python -m shared.bus zenohd-config``
(deploy/zenohd.json5)."""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import zenoh

from shared.bus.config import (
    DEFAULT_ENDPOINT,
    ENV_ENDPOINT,
    ENV_TLS_DIR,
    resolve_endpoint,
    router_config,
    validate_endpoint,
    zenohd_config,
)
from shared.bus.process import StopFlag
from shared.errors import DeltaplanError, InputError, TransportError


def run_router(listen: list[str], *, multicast: bool = False, connect: Iterable[str] = (),
               ready: Callable[[str], Any] | None = None, tls_dir: str | Path | None = None,
               acl: dict | bool | None = True) -> int:
    """Run a Zenoh router until SIGINT / SIGTERM (or, under ``deltaplan up``, the death of its
    parent: :func:`shared.lifetime.watch_parent`).  Prints ``router ready <endpoint>``."""
    from shared.lifetime import watch_parent
    stop = StopFlag()
    watch_parent(stop)
    conf = router_config(listen, multicast=multicast, connect=connect, tls_dir=tls_dir, acl=acl)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        first = str(exc).split(" at ")[0].strip()
        raise TransportError(f"cannot listen on {', '.join(listen)} ({first})") from None
    try:
        line = f"router ready {' '.join(listen)}"
        print(line, flush=True)
        if ready is not None:
            ready(line)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m shared.bus",
                                     description="deltaplan's Zenoh helpers")
    sub = parser.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("router", help="run a Zenoh router (the Python package in router mode)")
    r.add_argument("--listen", action="append", metavar="LOCATOR",
                   help=f"endpoint to listen on, repeatable (default: ${ENV_ENDPOINT} or "
                        f"{DEFAULT_ENDPOINT})")
    r.add_argument("--connect", action="append", default=[], metavar="LOCATOR",
                   help="another router to connect to (multi-host meshes)")
    r.add_argument("--multicast", action="store_true", help="enable multicast scouting")
    r.add_argument("--tls-dir", metavar="DIR", default=None,
                   help=f"certificates for tls/ endpoints (default ${ENV_TLS_DIR}): ca.pem, "
                        f"router.pem, router.key")
    r.add_argument("--acl", metavar="FILE", default=None,
                   help="JSON(5) file with the access_control section to enforce on tls/ "
                        "endpoints (default: the deltaplan policy, docs/security.md)")
    r.add_argument("--no-acl", action="store_true",
                   help="no access control on tls/ endpoints (every authenticated client may "
                        "do everything)")
    z = sub.add_parser("zenohd-config",
                       help="print the configuration file of the zenohd binary for the same "
                            "router: TLS and the deltaplan access policy (deploy/zenohd.json5)")
    z.add_argument("--listen", action="append", metavar="LOCATOR",
                   help="endpoint to listen on, repeatable (default: tls/0.0.0.0:7447)")
    z.add_argument("--connect", action="append", default=[], metavar="LOCATOR",
                   help="another router to connect to (multi-host meshes)")
    z.add_argument("--tls-dir", metavar="DIR", default="/certs/zenoh",
                   help="where the router will find ca.pem, router.pem, router.key "
                        "(default /certs/zenoh, as in compose.yaml; not looked for here)")
    args = parser.parse_args(argv)
    try:
        if args.cmd == "zenohd-config":
            print(zenohd_text(args.listen or ["tls/0.0.0.0:7447"], args.tls_dir, args.connect),
                  end="")
            return 0
        listen = [validate_endpoint(e) for e in (args.listen or [resolve_endpoint(None)])]
        acl: dict | bool = not args.no_acl
        if args.acl:
            try:
                import json as _json
                acl = _json.loads(Path(args.acl).read_text())
            except (OSError, ValueError) as exc:
                raise InputError(f"--acl: cannot read {args.acl}: {exc}") from None
        return run_router(listen, multicast=args.multicast, connect=args.connect,
                          tls_dir=args.tls_dir, acl=acl)
    except DeltaplanError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code


def zenohd_text(listen: list[str], tls_dir: str, connect: list[str] | None = None) -> str:
    """The text of a zenohd configuration file (JSON5; here plain JSON under a header comment
    saying how it was made): :func:`shared.bus.config.zenohd_config`."""
    listen = [validate_endpoint(e) for e in listen]
    args = " ".join([*(f"--listen {e}" for e in listen), *(f"--connect {e}" for e in connect or []),
                     f"--tls-dir {tls_dir}"])
    head = (f"// zenohd's configuration for deltaplan: mutual TLS and the access policy of\n"
            f"// shared/bus/policy.py (docs/security.md).  Made by\n"
            f"//   python -m shared.bus zenohd-config {args}\n"
            f"// do not edit: tests/test_compose.py checks that it is what that command prints.\n")
    body = json.dumps(zenohd_config(listen, tls_dir=tls_dir, connect=connect or []), indent=2)
    return head + body + "\n"
