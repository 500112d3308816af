"""Encode / decode cost of trajectory-sized messages (no bus: bytes in, message out).

    python -m bench.codec [--seconds 200] [--cycle 0.001] [--repeat 15]

A ``Joint`` (8 float arrays of (N, 5) / (N, 3), t and segment: 36 doubles a sample, like the
kinematics stage's output), a ``Task`` and a ``Trace`` of a trajectory of ``--seconds`` at
``--cycle`` (200 s at 1 ms, the simulated PLC's capacity: N = 200 001, 56 MB for the Joint,
under the 64 MiB a message may have; encoding refuses more), with finite values.  Prints the median and minimum of
``--repeat`` runs of ``decode(payload)`` and ``msg.to_msgpack()``, and the part of decoding
that is the finiteness check (``np.isfinite`` over every float array).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # pragma: no cover - run as a script
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared.codec import Limits
from shared.messages import Trace
from shared.plan_messages import Joint, Task
from shared.registry import decode
from shared.trajectory import SegmentInfo

ENV = dict(robot="rl5-1450", run="20261214T000000000Z-bench1", source="bench")


def _segment(k: int, span: float) -> SegmentInfo:
    """Row k of a segment table of segments ``span`` seconds long (the Task's construction check
    wants every sample's segment in its table)."""
    return SegmentInfo(index=k, name=f"S{k}", kind="line", t_start=k * span, t_end=(k + 1) * span, length=0.1,
                       v_max=1.0, a_max=1.0, j_max=1.0)


def messages(n: int, cycle: float) -> dict[str, object]:
    rng = np.random.default_rng(1)
    t = np.arange(n) * cycle
    seg = np.repeat(np.arange(5), -(-n // 5))[:n].astype(np.int64)

    def f(k: int) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, (n, k))

    joint = Joint(t=t, segment=seg, q=f(5), dq=f(5), ddq=f(5), dddq=f(5), m=f(5), dm=f(5), e=f(3),
                  **ENV)
    task = Task(t=t, segment=seg, pos=f(3), vel=f(3), acc=f(3), jerk=f(3), q45=f(2), dq45=f(2),
                ddq45=f(2), dddq45=f(2), segments=[_segment(k, n * cycle / 5) for k in range(5)], cycle=cycle,
                duration=t[-1], **ENV)
    trace = Trace(t=t, positions=f(5), velocities=f(5), tcp=f(3), **ENV)
    return {"Joint": joint, "Task": task, "Trace": trace}


def _time(fn, repeat: int) -> tuple[float, float]:
    fn()  # warm up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.codec", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=200.0)
    p.add_argument("--cycle", type=float, default=0.001)
    p.add_argument("--repeat", type=int, default=15)
    args = p.parse_args(argv)
    n = int(round(args.seconds / args.cycle)) + 1
    limits = Limits(max_message_bytes=1 << 30)
    print(f"codec: {args.seconds:g} s at {args.cycle * 1000:g} ms = {n} samples; median (min) "
          f"of {args.repeat} runs")
    print(f"{'message':8s} {'payload':>9s} {'decode':>18s} {'encode':>18s} {'isfinite part':>14s}")
    for name, msg in messages(n, args.cycle).items():
        payload = msg.to_msgpack()
        back = decode(payload, limits)
        assert back == msg
        dec = _time(lambda: decode(payload, limits), args.repeat)
        enc = _time(msg.to_msgpack, args.repeat)
        floats = [getattr(back, k) for k in back._specs
                  if isinstance(getattr(back, k), np.ndarray) and getattr(back, k).dtype.kind == "f"]
        fin = _time(lambda: [np.isfinite(a).all() for a in floats], args.repeat)
        print(f"{name:8s} {len(payload) / 1e6:7.1f} MB {dec[0] * 1e3:8.2f} ({dec[1] * 1e3:6.2f}) ms "
              f"{enc[0] * 1e3:8.2f} ({enc[1] * 1e3:6.2f}) ms {fin[0] * 1e3:11.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
