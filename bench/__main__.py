"""The benchmark suite: ``python -m bench`` (or ``make bench``) prints one table after another.

Ours: plan time (bench.plan), the windowed planner against the batch plan (bench.windows), the
online changes' commands to their effects (bench.online), the
thesis trajectories against the time-optimal bound
(bench.thesis), arcs and wrist-heavy moves in the default mode (bench.limits), the Adept cycle
(bench.adept), TOPP-RA on the same paths (bench.toppra_compare), ruckig on every line
(bench.ruckig_compare) and the start-up of the command line and the stack as whole processes
(bench.startup).  Then the other benchmarks of the project
(bench.kinematics, bench.codec, bench.bus, bench.submit, bench.upload, bench.gate, bench.fastest,
bench.recording, bench.stream, bench.stream_cli, bench.stream_bus, bench.console_live) when they
exist and expose main(); each one missing is a line saying so.  ``--only NAME`` (repeatable)
runs just those; ``--no-external`` skips the others' benchmarks.  Last, the summary
(bench.summary): every row of issue 12's table, as the benchmarks that ran recorded it, against
its aim, with "met" or how far and why.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import os
import platform
import sys
import time
import traceback

OURS = ("plan", "thesis", "limits", "adept", "toppra_compare", "ruckig_compare", "startup", "windows", "online")
EXTERNAL = ("kinematics", "codec", "bus", "submit", "upload", "gate", "fastest", "recording", "stream",
            "stream_cli", "stream_bus", "console_live")
TITLES = {"plan": "Plan time (in process, points to machine coordinates, checks and bound included, no files)",
          "windows": "Windowed planning: time to the first window against the batch plan (bench.windows)",
          "online": "Online changes: stop, resume, append, retarget, the time to each one's Effect (bench.online)",
          "thesis": "Thesis trajectories: duration / time-optimal bound, user speeds and speeds blank",
          "limits": "Every limit kept, default mode: thesis paths, arcs, wrist-heavy moves against the bound",
          "adept": "Adept cycle with the robot's TCP limits, speeds blank",
          "toppra_compare": "Time-optimal bound against TOPP-RA on the same joint path",
          "ruckig_compare": "S-curve against ruckig, every line rest to rest",
          "startup": "Start-up and whole processes: the command line and the stack (bench.startup)",
          "kinematics": "Kinematics (bench.kinematics)", "codec": "Message encode / decode (bench.codec)",
          "bus": "Bus (bench.bus)", "submit": "submit against in-process (bench.submit)",
          "upload": "Upload (bench.upload)",
          "stream": "Streaming to the PLC's ring: first motion against batch, the fill (bench.stream)",
          "stream_cli": "deltaplan stream: the command's start to the PLC's Start, 10 s / 10 min / 1 h, "
                        "and its memory (bench.stream_cli)",
          "stream_bus": "Streaming through the stack: request to first motion, retarget latency, memory of "
                        "every process for 10 s / 10 min / 1 h (bench.stream_bus)",
          "gate": "The gateway's gate against the plan time (bench.gate)",
          "fastest": "The fastest plan against its aims, and the cost the fastest-points cap bounds (bench.fastest)",
          "recording": "A run's recording: size and the recorder's CPU (bench.recording)",
          "console_live": "The console's live progress: bus to server-sent event, rate, latency (bench.console_live)"}


def machine() -> list[str]:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    except OSError:
        load = "load average unknown"
    import numpy
    import scipy
    return [f"machine: {os.cpu_count()} CPUs (nproc), {cpu}, {load}",
            f"python {platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}, "
            f"{platform.system()} {platform.release()}"]


def _run_ours(name: str) -> None:
    mod = importlib.import_module(f"bench.{name}")
    mod.main([])


def _run_external(name: str) -> str | None:
    """Run bench.<name>.main if it exists; the reason it was skipped otherwise."""
    try:
        mod = importlib.import_module(f"bench.{name}")
    except ModuleNotFoundError as exc:
        if exc.name in (f"bench.{name}",):
            return f"bench.{name}: not there, skipped"
        return f"bench.{name}: cannot be imported ({exc}), skipped"
    main = getattr(mod, "main", None)
    if not callable(main):
        return f"bench.{name}: has no main(), skipped"
    params = inspect.signature(main).parameters
    rc = main([]) if params else main()
    if isinstance(rc, int) and rc != 0:
        return f"bench.{name}: main() returned {rc}"
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", action="append", choices=OURS + EXTERNAL, help="run only this benchmark")
    ap.add_argument("--no-external", action="store_true", help="skip bench.kinematics, bench.bus, bench.upload")
    a = ap.parse_args(argv)
    names = a.only or list(OURS) + ([] if a.no_external else list(EXTERNAL))
    for line in machine():
        print(line)
    failed = 0
    for name in names:
        print()
        print(f"## {TITLES[name]}")
        t0 = time.perf_counter()
        try:
            if name in OURS:
                _run_ours(name)
            else:
                note = _run_external(name)
                if note:
                    print(note)
        except Exception:  # noqa: BLE001 - one benchmark failing must not hide the others
            failed += 1
            print(f"bench.{name} failed:")
            traceback.print_exc(file=sys.stdout)
        print(f"({time.perf_counter() - t0:.1f} s)")
    from bench import summary
    print()
    print("## Summary: issue 12's table, every row against its aim (measured above, in this run)")
    for line in machine()[:1] + summary.table():
        print(line)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
