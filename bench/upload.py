"""Benchmark: trajectory upload to the simulated PLC over OPC UA on loopback.

Run ``python -m bench.upload [--repeats K] [--chunk N] [--in-process]``.  Uploads a smooth
machine trajectory of 10 s and of 100 s at the 1 ms cycle (10 000 and 100 000 samples, 0.8 and
8 MB of float64) to ``python -m services.plc_sim`` running as its own process, insecure and
secure (Basic256Sha256 SignAndEncrypt, user name + password), and prints a table of the median
time and throughput (BeginUpload + all WriteChunk + Commit with its CRC check and limit
checks).  Aim: 10 000 samples in under 0.5 s.  ``run()`` returns the figures.
"""
from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import socket
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from shared.certs import write_cert_set
from shared.config import load_robot
from shared.plc_interface import DEFAULT_CHUNK_SAMPLES, machine_limits

from services.plc_gateway.client import ClientConfig, ClientSecurity, PlcClient
from services.plc_gateway.upload import smooth_test_trajectory
from services.plc_sim.model import PlcParams
from services.plc_sim.server import PlcSimServer, ServerSecurity, SimConfig

ROOT = Path(__file__).resolve().parents[1]
PASSWORD = "bench-password"
DURATIONS = (10.0, 100.0)  # s of trajectory


def endpoint() -> str:
    """A free loopback OPC UA endpoint."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"opc.tcp://127.0.0.1:{s.getsockname()[1]}"


@contextlib.contextmanager
def plc_sim_process(args: list[str], **env: str) -> Iterator[None]:
    """``python -m services.plc_sim ARGS`` as its own process (``env`` added to this one's) for
    the block; RuntimeError with its first line and its stderr when it does not say ready."""
    proc = subprocess.Popen([sys.executable, "-m", "services.plc_sim", *args], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT), **env},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stderr is not None
        line = proc.stdout.readline().strip()
        if not line.startswith("plc_sim ready"):
            raise RuntimeError(f"plc_sim did not start: {line} {proc.stderr.read()}")
        yield
    finally:
        proc.terminate()
        proc.wait(10)


def _sim_process(url: str, certs: Path | None) -> contextlib.AbstractContextManager[None]:
    args = ["--endpoint", url, "--capacity", "200000"]
    args += ["--certs", str(certs)] if certs else ["--insecure"]
    return plc_sim_process(args, DELTAPLAN_PLC_PASSWORD=PASSWORD)


async def _measure(url: str, certs: Path | None, chunk: int, repeats: int,
                   in_process: bool, robot) -> list[dict[str, float]]:
    cycle = robot.cycle
    sec = ClientSecurity.from_dir(certs, password=PASSWORD) if certs else None
    server = None
    if in_process:
        ssec = (ServerSecurity(certs / "server.der", certs / "server.key", (certs / "gateway.der",),
                               "deltaplan", PASSWORD) if certs else None)
        server = PlcSimServer(SimConfig(PlcParams.from_robot(robot), endpoint=url, security=ssec))
        await server.start()
    rows = []
    try:
        async with PlcClient(ClientConfig(url, security=sec, chunk_samples=chunk, timeout=30)) as plc:
            for duration in DURATIONS:
                n = int(round(duration / cycle))
                p, v = smooth_test_trajectory(machine_limits(robot), n, cycle)
                await plc.upload(p, v, cycle)                   # warm-up
                reports = [await plc.upload(p, v, cycle) for _ in range(repeats)]
                t = statistics.median(r.seconds for r in reports)
                rows.append({"secure": bool(certs), "samples": n, "mb": reports[0].payload_bytes / 1e6,
                             "seconds": t, "mb_per_s": reports[0].payload_bytes / 1e6 / t,
                             "chunks": reports[0].chunks, "chunk_samples": reports[0].chunk_samples})
    finally:
        if server is not None:
            await server.stop()
    return rows


def run(repeats: int = 3, chunk: int = DEFAULT_CHUNK_SAMPLES,
        in_process: bool = False) -> list[dict[str, float]]:
    """Median upload figures per (security, trajectory length)."""
    robot = load_robot()
    rows: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        certs = Path(tmp)
        write_cert_set(certs, ["server", "gateway"])
        for secure in (False, True):
            url = endpoint()
            c = certs if secure else None
            ctx = contextlib.nullcontext() if in_process else _sim_process(url, c)
            with ctx:
                rows += asyncio.run(_measure(url, c, chunk, repeats, in_process, robot))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.upload", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chunk", type=int, default=DEFAULT_CHUNK_SAMPLES, help="samples per chunk")
    ap.add_argument("--in-process", action="store_true",
                    help="run the simulated PLC in this process (client and server share a core)")
    a = ap.parse_args(argv)
    rows = run(a.repeats, a.chunk, a.in_process)
    where = "in-process" if a.in_process else "separate process"
    print(f"upload to the simulated PLC on loopback ({where}), median of {a.repeats}")
    print(f"{'security':<30} {'samples':>8} {'MB':>6} {'chunks':>6} {'seconds':>8} {'MB/s':>7}")
    for r in rows:
        label = "Basic256Sha256 SignAndEncrypt" if r["secure"] else "none (insecure)"
        print(f"{label:<30} {r['samples']:>8,} {r['mb']:>6.1f} {r['chunks']:>6} "
              f"{r['seconds']:>8.3f} {r['mb_per_s']:>7.1f}")
    small = [r for r in rows if r["samples"] == 10_000]
    ok = all(r["seconds"] < 0.5 for r in small)
    times = ", ".join(f"{r['seconds']:.3f} s" for r in small)
    print(f"aim 10,000 samples < 0.5 s: {'met' if ok else 'NOT met'} ({times})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
