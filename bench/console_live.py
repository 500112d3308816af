"""The console's live progress: Progress put on the bus -> console -> server-sent event, on loopback.

    python -m bench.console_live [--rates 100,200,500] [--count 500]

Starts a Zenoh router and the console (``python -m services.console``, no login) as processes,
opens the event stream of one run (``GET /api/plan/<run>/events``, as the page's EventSource
does) and puts ``--count`` Progress messages of that run on the bus at each rate, as the
gateway does (100 Hz by default).  Prints, per rate: the messages put and the events received
(every one must arrive, in order), the rate they arrived at, and the latency from the put to
the event read by this process (one clock: both ends are here), median, p95 and max.
"""
from __future__ import annotations

import argparse
import contextlib
import http.client
import json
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
from shared.config import load_robot
from shared.messages import Progress

ROOT = Path(__file__).resolve().parent.parent


def _start(args: list[str], ready: str, timeout: float = 30.0) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True, cwd=str(ROOT), env=env)
    end = time.monotonic() + timeout
    assert proc.stdout is not None
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.startswith(ready):
            return proc, line.strip()
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise RuntimeError(f"{' '.join(args)} did not print {ready!r}")


class Stream:
    """The event stream of ``run``, read in a thread: the arrival time [perf_counter s] of each
    progress event by its sample index."""

    def __init__(self, url: str, run: str) -> None:
        host, port = url.split("//", 1)[1].rsplit(":", 1)
        self.conn = http.client.HTTPConnection(host, int(port), timeout=60)
        self.conn.request("GET", f"/api/plan/{run}/events", headers={"Accept": "text/event-stream"})
        self.response = self.conn.getresponse()
        if self.response.status != 200:
            raise RuntimeError(f"the event stream answered {self.response.status}")
        self.arrived: dict[int, float] = {}
        self.order: list[int] = []
        self.opened = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        name = None
        with contextlib.suppress(OSError, ValueError):
            for raw in self.response.fp:
                line = raw.decode().rstrip("\n")
                if line.startswith("event: "):
                    name = line[7:]
                elif line.startswith("data: "):
                    if name == "progress":
                        index = json.loads(line[6:])["index"]
                        self.arrived[index] = time.perf_counter()
                        self.order.append(index)
                    self.opened.set()

    def close(self) -> None:
        self.conn.close()


def measure(session, url: str, robot: str, rate: float, count: int) -> dict:
    """Put ``count`` Progress of a new run at ``rate`` [Hz]; what the stream received."""
    run = keys.new_run_id()
    stream = Stream(url, run)
    try:
        if not stream.opened.wait(10):
            raise RuntimeError("the event stream sent nothing")
        key = keys.progress_key(robot)
        put: dict[int, float] = {}
        period = 1.0 / rate
        t0 = time.perf_counter()
        for i in range(count):
            while time.perf_counter() < t0 + i * period:
                time.sleep(min(0.001, max(0.0, t0 + i * period - time.perf_counter())))
            msg = Progress(index=i, t=i * 0.001, positions=np.zeros(5), tcp=np.array([0.0, 0.0, -1.3]),
                           run=run, robot=robot, source="bench")
            put[i] = time.perf_counter()
            bus.publish(session, msg, key)
        sent_s = time.perf_counter() - t0
        end = time.monotonic() + 5
        while len(stream.arrived) < count and time.monotonic() < end:
            time.sleep(0.01)
    finally:
        stream.close()
    got = sorted(stream.arrived)
    lat = np.array([(stream.arrived[i] - put[i]) * 1000 for i in got]) if got else np.zeros(1)
    span = (max(stream.arrived.values()) - min(stream.arrived.values())) if len(got) > 1 else float("nan")
    return {"rate": rate, "put": count, "put_hz": (count - 1) / sent_s, "received": len(got),
            "in_order": stream.order == sorted(stream.order), "received_hz": (len(got) - 1) / span,
            "median_ms": float(np.median(lat)), "p95_ms": float(np.percentile(lat, 95)), "max_ms": float(lat.max())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.console_live", description=__doc__.splitlines()[0])
    p.add_argument("--rates", default="100,200,500", help="Progress rates to put [Hz], comma-separated")
    p.add_argument("--count", type=int, default=500, help="Progress messages per rate")
    args = p.parse_args(argv)
    robot = load_robot(None).name
    endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
    router, _ = _start(["shared.bus", "router", "--listen", endpoint], "router ready")
    console = None
    try:
        console, line = _start(["services.console", "--endpoint", endpoint, "--port", str(bus.free_port()),
                                "--recordings", "/nonexistent"], "console ready")
        url = line.split()[-1]
        with bus.open_session(endpoint) as session:
            time.sleep(1.0)   # the console's subscription reaches the router
            print(f"{'rate':>6} {'put':>5} {'put Hz':>7} {'received':>8} {'order':>5} {'recv Hz':>7} "
                  f"{'latency median':>14} {'p95':>8} {'max':>8}")
            for rate in (float(r) for r in args.rates.split(",")):
                m = measure(session, url, robot, rate, args.count)
                print(f"{m['rate']:6.0f} {m['put']:5d} {m['put_hz']:7.1f} {m['received']:8d} "
                      f"{'yes' if m['in_order'] else 'NO':>5} {m['received_hz']:7.1f} {m['median_ms']:11.2f} ms "
                      f"{m['p95_ms']:5.2f} ms {m['max_ms']:5.2f} ms", flush=True)
    finally:
        for proc in (console, router):
            if proc is not None:
                proc.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
