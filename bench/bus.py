"""Bus round-trip latency: put -> router -> stage service -> router -> reply, on loopback.

    python -m bench.bus [--count 300] [--samples 10000]

Starts a Zenoh router and a toy stage (a real :class:`shared.service.StageService` process that
echoes its input arrays back), then times request -> answer round trips from a client process:
a small message, and one carrying a trajectory-sized array (``--samples`` x 5 doubles, like a
Joint's ``q``).  A direct put -> subscriber hop through the router is timed for reference.
Prints median and p95 in milliseconds.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # pragma: no cover - run as a script
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared import bus, keys
from shared.envelope import Message, message
from shared.registry import register
from shared.schema import Array

ROBOT = "bench"
ROOT = Path(__file__).resolve().parent.parent


@register
@message("BenchPing", 1, kind="request")
class BenchPing(Message):
    n: int
    data: Array("<f8", (None, 5))


@register
@message("BenchPong", 1)
class BenchPong(Message):
    n: int
    data: Array("<f8", (None, 5))


def handle(msg: BenchPing, robot) -> BenchPong:
    return BenchPong(n=msg.n, data=msg.data)


def _serve(argv: list[str]) -> int:
    import dataclasses

    from shared.config import load_robot
    from shared.service import StageService, setup_logging
    p = argparse.ArgumentParser()
    bus.add_endpoint_option(p)
    args = p.parse_args(argv)
    setup_logging("bench-stage", "WARNING")
    robot = dataclasses.replace(load_robot(None), name=ROBOT)
    return StageService("bench-stage", "request", "segments", handle, robot=robot,
                        endpoint=args.endpoint, input_types=[BenchPing]).run()


def _stats(ms: list[float]) -> str:
    a = np.asarray(ms)
    return f"median {np.median(a):7.3f} ms   p95 {np.percentile(a, 95):7.3f} ms   (n={len(a)})"


class _Waiter:
    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.got: dict[str, int] = {}

    def on(self, key: str, payload: bytes, _t: int) -> None:
        with self.cond:
            self.got[key] = time.perf_counter_ns()
            self.cond.notify_all()

    def wait(self, key: str, timeout: float = 10.0) -> int:
        deadline = time.monotonic() + timeout
        with self.cond:
            while key not in self.got:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(key)
                self.cond.wait(left)
            return self.got.pop(key)


def _round_trips(session, waiter: _Waiter, count: int, data: np.ndarray) -> list[float]:
    out = []
    for i in range(count):
        run = keys.new_run_id()
        payload = BenchPing(n=i, data=data, robot=ROBOT, run=run, source="bench").to_msgpack()
        t0 = time.perf_counter_ns()
        bus.put_raw(session, keys.run_key(ROBOT, run, "request"), payload)
        t1 = waiter.wait(keys.run_key(ROBOT, run, "segments"))
        out.append((t1 - t0) / 1e6)
    return out


def _one_hop(session, waiter: _Waiter, count: int) -> list[float]:
    out = []
    payload = b"x" * 128
    for i in range(count):
        key = f"deltaplan/{ROBOT}/run/hop{i}/status"
        t0 = time.perf_counter_ns()
        bus.put_raw(session, key, payload)
        out.append((waiter.wait(key) - t0) / 1e6)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--serve"]:
        return _serve(argv[1:])
    p = argparse.ArgumentParser(prog="python -m bench.bus", description=__doc__.split("\n")[0])
    p.add_argument("--count", type=int, default=300, help="round trips of the small message")
    p.add_argument("--samples", type=int, default=10_000, help="rows of the large array")
    args = p.parse_args(argv)
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
    procs = []
    try:
        router = subprocess.Popen([sys.executable, "-m", "shared.bus", "router", "--listen",
                                   endpoint], stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
        procs.append(router)
        assert router.stdout is not None and router.stdout.readline().startswith("router ready")
        stage = subprocess.Popen([sys.executable, "-m", "bench.bus", "--serve", "--endpoint",
                                  endpoint], env=env, cwd=ROOT)
        procs.append(stage)
        with bus.open_session(endpoint) as session, bus.open_session(endpoint) as listener:
            bus.wait_alive(session, ROBOT, ["bench-stage"], timeout=20)
            waiter = _Waiter()
            sub = bus.subscribe_raw(session, f"deltaplan/{ROBOT}/run/*/segments", waiter.on)
            # The direct hop: put from one session, received by another through the router.
            hop_sub = bus.subscribe_raw(listener, f"deltaplan/{ROBOT}/run/*/status", waiter.on)
            time.sleep(0.2)
            small = np.zeros((1, 5))
            large = np.random.default_rng(0).normal(size=(args.samples, 5))
            _round_trips(session, waiter, 30, small)  # warm up
            hop = _one_hop(session, waiter, args.count)
            rt_small = _round_trips(session, waiter, args.count, small)
            rt_large = _round_trips(session, waiter, max(20, args.count // 10), large)
            sub.undeclare()
            hop_sub.undeclare()
        size_small = len(BenchPing(n=0, data=small, robot=ROBOT, run="r").to_msgpack())
        size_large = len(BenchPing(n=0, data=large, robot=ROBOT, run="r").to_msgpack())
        print(f"bus latency on loopback, router {endpoint}, {os.cpu_count()} cores")
        print(f"  put -> router -> subscriber       (128 B)      {_stats(hop)}")
        print(f"  round trip via a stage service    ({size_small} B)      {_stats(rt_small)}")
        print(f"  round trip via a stage service    ({size_large / 1e6:.1f} MB, "
              f"{args.samples}x5 f8) {_stats(rt_large)}")
    finally:
        for proc in reversed(procs):
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())
