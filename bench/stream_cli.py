"""Benchmark: ``deltaplan stream`` from the command's start to the PLC's accepted Start for
programs of 10 s, 10 min and 1 h, and the memory it allocates.

Run ``python -m bench.stream_cli [--repeats K]``.  Against ``python -m services.plc_sim`` as
its own process (loopback, insecure, ideal axes, its clock at 1x):

- to Start: ``deltaplan.cli.main(["stream", POINTS, "--plc", URL, "--execute", "--yes"])`` in
  this process (its imports already loaded: the process's own start-up is bench.startup's),
  from the call to the return of the PLC's accepted Start; then a SIGINT, the command's Ctrl-C
  path (a path Stop, exit 130).  Reading and segmenting the points file, planning the first
  windows up to the PLC's low-water mark plus the lead, the gate on each and their StreamWrite
  are in it.  The median of ``repeats`` after a warm-up;
- memory: the peak of what the command allocates (tracemalloc) over a dry run of the whole
  program (every window planned and through the gate, 1 s windows), the points file and its
  segment plan included: what grows with the program is its points, not its samples.

Programs: the 10 s pick-and-place of examples/, and the small cuboid (22.8 s a lap) as a loop
for 10 min (27 laps) and 1 h (159 laps), written as points files.  ``run()`` returns the
figures.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import signal
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

from bench.stream import ROOT, _sim_process
from bench.upload import endpoint

#: (name, laps of the small cuboid, or None for the pick-and-place)
PROGRAMS = (("10 s pick-and-place", None), ("10 min cuboid loop", 27), ("1 h cuboid loop", 159))


def loop_points(laps: int, path: Path) -> Path:
    """The small cuboid's points file with its loop ``laps`` times (its last point is its first)."""
    rows = (ROOT / "examples" / "cuboid_small.csv").read_text().splitlines()
    head = [r for r in rows if r.startswith("#") or r.startswith("name,")]
    body = [r for r in rows if r and not r.startswith("#") and not r.startswith("name,")]
    path.write_text("\n".join(head + body + body[1:] * (laps - 1)) + "\n")
    return path


def to_start(url: str, points: Path) -> float:
    """Seconds from ``deltaplan stream --execute`` called to the PLC's accepted Start."""
    from deltaplan import cli
    from services.plc_gateway.client import PlcClient

    original = PlcClient.start
    mark: dict[str, float] = {}

    async def start(self: PlcClient) -> None:
        await original(self)
        mark["t"] = time.perf_counter()
        signal.raise_signal(signal.SIGINT)           # the command's Ctrl-C: a path Stop, exit 130

    PlcClient.start = start  # type: ignore[method-assign]
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
            t0 = time.perf_counter()
            code = cli.main(["stream", str(points), "--plc", url, "--insecure", "--execute", "--yes"])
    finally:
        PlcClient.start = original  # type: ignore[method-assign]
    if code != 130 or "t" not in mark:
        raise RuntimeError(f"deltaplan stream {points.name}: exit {code}: {err.getvalue().strip()}")
    return mark["t"] - t0


def dry_run_peak(url: str, points: Path) -> tuple[int, float]:
    """Peak bytes allocated (tracemalloc) and seconds of a dry run of the whole program."""
    from deltaplan import cli

    tracemalloc.start()
    try:
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            code = cli.main(["stream", str(points), "--plc", url, "--insecure", "--windows", "1"])
        seconds = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    if code != 0:
        raise RuntimeError(f"deltaplan stream {points.name} (dry run): exit {code}")
    return peak, seconds


def run(repeats: int = 3) -> list[dict[str, object]]:
    """Per program: its name, points, median seconds to Start, dry-run peak [bytes] and seconds."""
    url = endpoint()
    rows = []
    with tempfile.TemporaryDirectory() as tmp, _sim_process(url, 1.0):
        programs = [(name, ROOT / "examples" / "pick_and_place.csv" if laps is None
                     else loop_points(laps, Path(tmp) / f"loop{laps}.csv")) for name, laps in PROGRAMS]
        to_start(url, programs[0][1])                 # warm-ups: the first OPC UA session's caches
        dry_run_peak(url, programs[0][1])
        for name, points in programs:
            starts = [to_start(url, points) for _ in range(repeats)]
            peak, dry = dry_run_peak(url, points)
            n = sum(1 for r in points.read_text().splitlines() if r and not r.startswith("#")) - 1
            rows.append({"program": name, "points": n, "to_start_s": statistics.median(starts),
                         "to_start_max_s": max(starts), "peak_bytes": peak, "dry_run_s": dry})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.stream_cli", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    rows = run(a.repeats)
    print(f"deltaplan stream: the call to the PLC's accepted Start (median of {a.repeats}, in process), and the "
          f"peak memory of a dry run of the whole program (tracemalloc)")
    print(f"{'program':22} {'points':>7} {'to Start':>10} {'(max)':>8} {'peak memory':>12} {'dry run':>9}")
    for r in rows:
        print(f"{r['program']:22} {r['points']:>7} {r['to_start_s'] * 1e3:>7.0f} ms "
              f"{r['to_start_max_s'] * 1e3:>5.0f} ms {r['peak_bytes'] / 1e6:>9.2f} MB {r['dry_run_s']:>7.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
