"""What ``zenohd -c FILE`` does, with the Zenoh of this environment (the zenohd image's 1.10.2):

    python -m tests.multihost._zenohd FILE

A router configured from ``FILE`` alone (the file ``python -m shared.bus zenohd-config``
writes, deploy/zenohd.json5), nothing of deltaplan's own configuration added; prints
``router ready`` once it listens and runs until SIGTERM / SIGINT.
"""
from __future__ import annotations

import signal
import sys
import threading

import zenoh


def main(argv: list[str]) -> int:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    router = zenoh.open(zenoh.Config.from_file(argv[0]))
    try:
        print("router ready", flush=True)
        stop.wait()
    finally:
        router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
