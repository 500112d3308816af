"""A watcher to run on a host of a multi-host test:

    python -m tests.multihost._watch [--endpoint LOCATOR] [--every S]

One Zenoh session (``$DELTAPLAN_ENDPOINT``, TLS as ``$DELTAPLAN_IDENTITY``), held for the whole
test.  It prints

* ``up <t> <robot>/<service>`` / ``down <t> <robot>/<service>`` for every change of a liveliness
  token (the router saw a service's session come or go);
* ``answered <t0> <t1> <service>,<service>...`` every ``--every`` seconds (0.2): the services
  whose alive queryable answered a ``get`` sent at ``<t0>`` (the last reply or the timeout at
  ``<t1>``): a round trip through each service's own session, so a service listed there is
  usable, not only remembered by the router.

``<t>`` is ``time.monotonic()``, the same clock in every network namespace of the machine.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from shared import bus


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.multihost._watch")
    bus.add_endpoint_option(p)
    p.add_argument("--every", type=float, default=0.2, metavar="S")
    p.add_argument("--timeout", type=float, default=0.5, metavar="S")
    args = p.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    def on_change(robot: str, service: str, up: bool) -> None:
        print(f"{'up' if up else 'down'} {time.monotonic():.3f} {robot}/{service}", flush=True)

    with bus.open_session(args.endpoint) as session:
        watcher = bus.AliveWatcher(session, None, on_change)
        print("watching", flush=True)
        while not stop.is_set():
            t0 = time.monotonic()
            names = sorted({a.service for a in bus.query_alive(session, None, timeout=args.timeout)})
            print(f"answered {t0:.3f} {time.monotonic():.3f} {','.join(names)}", flush=True)
            stop.wait(args.every)
        watcher.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
