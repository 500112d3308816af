"""A consumer that stops reading must cost the others a bounded delay and nothing else.

Every deltaplan put uses congestion control BLOCK, so a subscriber that stops reading (SIGSTOP,
a hung process) fills the router's queue towards it and the router stops forwarding: the
publishers block.  Zenoh closes a link whose BLOCK push waited ``wait_before_close``; with its
default (5 s) on both sides, the publisher's own link to the router was as likely to be closed
as the stalled consumer's, and what the publisher had queued was silently lost (this test fails
in 4 of 5 trials with the clients at 5 s).  shared/bus/config.py gives the clients a longer
wait than the router (ROUTER_BLOCK_CLOSE_US < CLIENT_BLOCK_CLOSE_US): the router cuts the
stalled consumer after 5 s and every other subscriber gets every message."""
import os
import signal
import threading
import time

from shared import bus

from tests.conftest import wait_until

N = 40
SIZE = 1_300_000           # about a Joint message of cuboid_large.csv (15875 samples)

SUBSCRIBER = """
import sys, time
from shared import bus
with bus.open_session(sys.argv[1]) as s:
    sub = bus.subscribe_raw(s, "deltaplan/**", lambda k, p, t: None)
    print("subscribed", flush=True)
    time.sleep(120)
"""

PUBLISHER = """
import sys, time
from shared import bus
n, size = int(sys.argv[2]), int(sys.argv[3])
with bus.open_session(sys.argv[1]) as s:
    bus.wait_matching(s, "deltaplan/load/run/r0/joint")
    t0 = time.monotonic()
    worst = 0.0
    for i in range(n):
        t = time.monotonic()
        bus.put_raw(s, f"deltaplan/load/run/r{i}/joint", bytes([i]) * size)
        worst = max(worst, time.monotonic() - t)
    print(f"published {n} in {time.monotonic() - t0:.2f} s, longest put {worst:.2f} s", flush=True)
    # stay: a put returns once queued, and a session closed while the router still holds back
    # its data (blocked by the stalled one) loses what is in flight (the test stops us)
    time.sleep(60)
"""


def test_clients_wait_longer_than_the_router_before_closing_a_blocked_link():
    client = bus.client_config("tcp/127.0.0.1:7447")
    router = bus.router_config("tcp/127.0.0.1:7447")
    key = "transport/link/tx/queue/congestion_control/block/wait_before_close"
    assert int(client.get_json(key)) == bus.CLIENT_BLOCK_CLOSE_US
    assert int(router.get_json(key)) == bus.ROUTER_BLOCK_CLOSE_US
    assert bus.CLIENT_BLOCK_CLOSE_US >= 4 * bus.ROUTER_BLOCK_CLOSE_US


def test_a_stalled_subscriber_delays_the_others_but_loses_them_nothing(own_router, spawn):
    endpoint, _ = own_router
    stalled = spawn.python("-c", SUBSCRIBER, endpoint, name="stalled subscriber")
    stalled.wait_line("^subscribed", timeout=15)
    got: dict[str, int] = {}
    sizes: set[int] = set()
    lock = threading.Lock()

    def on(key: str, payload: bytes, _t: int) -> None:
        with lock:
            got[key] = got.get(key, 0) + 1
            sizes.add(len(payload))
    with bus.open_session(endpoint) as s:
        sub = bus.subscribe_raw(s, "deltaplan/load/**", on)
        os.kill(stalled.pid, signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            pub = spawn.python("-c", PUBLISHER, endpoint, str(N), str(SIZE), name="publisher")
            line = pub.wait_line("^published", timeout=60)
            wait_until(lambda: len(got) >= N, timeout=20, what=f"{N} messages ({line})")
            took = time.monotonic() - t0
            time.sleep(0.5)
        finally:
            os.kill(stalled.pid, signal.SIGCONT)
        sub.undeclare()
    assert sorted(got) == sorted(f"deltaplan/load/run/r{i}/joint" for i in range(N))
    assert set(got.values()) == {1}, "a message arrived twice"
    assert sizes == {SIZE}
    # the stall cost one router wait (5 s), not the clients' 20 s
    assert took < bus.ROUTER_BLOCK_CLOSE_US / 1e6 + 25, line
