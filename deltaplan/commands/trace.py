"""``deltaplan trace RUN -o trace.csv [--recordings DIR | --endpoint E]``: the actual motion of
an executed run as CSV: t, q1..q5, dq1..dq5 (actual joints from the PLC's trace, converted
back from machine units) and x, y, z (the TCP from forward kinematics).

Where the trace comes from:

* by default from the run's MCAP recording (``DIR/<robot>/<run>.mcap`` and its further parts
  ``<run>.2.mcap``...; DIR = ``--recordings``, ``$DELTAPLAN_RECORDINGS`` or ``./recordings``).
  The recording is durable, survives every restart and is what an audit looks at, so it is the
  primary source.  RUN may also be the path of an ``.mcap`` file;
* with ``--endpoint``, from the bus: the plc_gateway answers a ``get`` on
  ``deltaplan/<robot>/run/<run>/trace`` from its memory while it still holds the run (bounded
  cache, lost when it restarts); for when no recorder runs.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from shared import bus, keys
from shared.cli_options import (
    add_out_option,
    add_recordings_option,
    add_robot_option,
    default_recordings,
    robot_from_args,
)
from shared.csvio import write_table
from shared.errors import InputError, TransportError
from shared.mcap_io import find_recordings, read_recording
from shared.messages import Deviation, Trace
from shared.plural import plural

TRACE_COLUMNS = (["t"] + [f"q{i}" for i in range(1, 6)] + [f"dq{i}" for i in range(1, 6)]
                 + ["x", "y", "z"])


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trace")
    p.add_argument("run", metavar="RUN", help="run id (or the path of a recording .mcap)")
    add_out_option(p, metavar="FILE", required=True, help="CSV file to write")
    src = p.add_mutually_exclusive_group()
    add_recordings_option(src, "read the run's MCAP recording from DIR, the default source")
    src.add_argument("--endpoint", metavar="LOCATOR", default=None,
                     help="ask the plc_gateway on the bus at this Zenoh router instead")
    add_robot_option(p)
    p.add_argument("--timeout", type=float, default=3.0, metavar="S",
                   help="seconds to wait for the gateway's answer with --endpoint (default 3)")
    p.set_defaults(func=run)


def write_trace_csv(path: str | Path, trace: Trace) -> Path:
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    q, dq, tcp = (np.asarray(a, dtype=float) for a in (trace.positions, trace.velocities, trace.tcp))
    write_table(p, TRACE_COLUMNS, [np.asarray(trace.t, dtype=float)] + [q[:, i] for i in range(5)]
                + [dq[:, i] for i in range(5)] + [tcp[:, i] for i in range(3)])
    return p


def recording_files(root: str | Path, run: str) -> list[Path]:
    """The recording parts of ``run`` under ``root``, in part order."""
    p = Path(run)
    if p.suffix == ".mcap" and p.is_file():
        return [p]
    keys.validate_name(run, "run")  # a run id, not a path: '..' or '*' never reach a file name
    files = [f for f in find_recordings(root)
             if f.name == f"{run}.mcap" or (f.name.startswith(f"{run}.") and f.name.endswith(".mcap")
                                            and f.name[len(run) + 1:-5].isdigit())]

    def part(f: Path) -> int:
        middle = f.name[len(run) + 1:-5]
        return int(middle) if middle.isdigit() else 1
    return sorted(files, key=part)


def trace_from_recordings(root: str | Path, run: str) -> tuple[Trace, Deviation | None, list[Path]]:
    """The last Trace (and Deviation) recorded for ``run``; a run streamed from the bus has
    its trace in parts (``Trace.offset``), joined here: a part that follows the trace so far
    (its offset the records before it) extends it, any other Trace starts a new one.
    InputError when there is none."""
    files = recording_files(root, run)
    if not files:
        raise InputError(f"no recording of run {run} in {str(root)!r} (see deltaplan runs "
                         f"--recordings {root})", path=str(root))
    parts: list[Trace] = []
    dev: Deviation | None = None
    for f in files:
        for msg in read_recording(f).decoded("trace"):
            if isinstance(msg, Trace):
                if not (parts and msg.offset > 0 and msg.offset == sum(len(p.t) for p in parts)):
                    parts, dev = [], None
                parts.append(msg)
            elif isinstance(msg, Deviation):
                dev = msg
    trace = parts[0] if len(parts) == 1 else join_parts(parts) if parts else None
    if trace is None:
        raise InputError(f"the recording of run {run} holds no trace (was the run executed to "
                         f"the end? {', '.join(str(f) for f in files)})", path=str(files[0]))
    return trace, dev, files


def join_parts(parts: list[Trace]) -> Trace:
    """Consecutive parts of one run's trace as one Trace (the first's envelope)."""
    return replace(parts[0], t=np.concatenate([p.t for p in parts]),
                   positions=np.concatenate([p.positions for p in parts]),
                   velocities=np.concatenate([p.velocities for p in parts]),
                   tcp=np.concatenate([p.tcp for p in parts]), offset=0)


def trace_from_bus(endpoint: str | None, robot: str, run: str,
                   timeout: float = 3.0) -> tuple[Trace, Deviation | None]:
    keys.validate_name(run, "run")
    with bus.open_session(endpoint) as session:
        trace, dev = bus.ask_trace(session, robot, run, timeout)
    if trace is None:
        raise TransportError(f"no plc_gateway on {bus.resolve_endpoint(endpoint)} holds a trace "
                             f"of run {run} (robot {robot}); read the recording instead "
                             f"(--recordings DIR)", run=run)
    return trace, dev


def run(args: argparse.Namespace) -> int:
    if args.endpoint is not None:
        robot = robot_from_args(args)
        trace, dev = trace_from_bus(args.endpoint, robot.name, args.run, args.timeout)
        source = f"the plc_gateway on {args.endpoint}"
    else:
        root = args.recordings or default_recordings()
        trace, dev, files = trace_from_recordings(root, args.run)
        source = ", ".join(str(f) for f in files)
    path = write_trace_csv(args.out, trace)
    n = len(trace.t)
    span = float(trace.t[-1]) if n else 0.0
    print(f"run {trace.run}: {plural(n, 'trace sample')}, {span:.3f} s, from {source}")
    if dev is not None:
        from deltaplan.execution import deviation_lines
        for line in deviation_lines(dev):
            print(line)
    print(f"wrote {path}")
    return 0
