"""``deltaplan runs [--recordings DIR]``: the recorded runs, one row per file: robot, run, start,
messages, duration, outcome, deviation, file.

OUTCOME is what became of the run (:attr:`shared.mcap_io.RunInfo.result`): ``done``,
``aborted``, ``failed`` (its last Status), ``refused (<code>)`` (a stage refused it, or
``refused (limit)``: its plan breaks a limit), ``uploaded`` / ``executing`` (no end in this
file), ``planned``, ``-``.  DEVIATION is the recorded Deviation's TCP max / RMS [mm] (``-``
without one).  A replay's file (``<run>.replay-<replay>.mcap``) is its own row, ``RUN (replay
<replay>)`` with OUTCOME ``replay``: it never stands for the outcome of the run it replays."""
from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

from shared.cli_options import add_recordings_option, default_recordings
from shared.errors import InputError
from shared.mcap_io import RunInfo, find_recordings, run_info


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("runs")
    add_recordings_option(p, "the recordings folder")
    # the folder as a word, the old spelling (scripts and tests use it): hidden, --recordings is its name
    p.add_argument("dir", nargs="?", default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def _time(ns: int) -> str:
    if not ns:
        return "-"
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


def _deviation(info: RunInfo) -> str:
    """``max/RMS`` of the run's recorded TCP deviation in mm, one word; ``-`` without one (and
    for a replay's file, whose messages are the run's, not its own)."""
    dev = info.end.deviation
    if dev is None or info.replay:
        return "-"
    return f"{dev[0] * 1000:.3f}/{dev[1] * 1000:.3f}mm"


def run(args: argparse.Namespace) -> int:
    if args.dir is not None and args.recordings is not None:
        raise InputError("give the recordings folder once: --recordings DIR")
    root = Path(args.recordings or args.dir or default_recordings())
    if not root.exists():
        raise InputError(f"no recordings folder {str(root)!r}", path=str(root))
    files = find_recordings(root)
    if not files:
        print(f"no recordings in {root}")
        return 0
    rows = [("ROBOT", "RUN", "START (UTC)", "MESSAGES", "DURATION", "OUTCOME", "DEVIATION", "FILE")]
    infos = [run_info(f) for f in files]
    infos.sort(key=lambda i: (i.start_ns, str(i.path)))
    for i in infos:
        # a replay's file is listed as what it is, never as the outcome of the run it replays
        end = i.result + ("" if i.complete else " (truncated)") + \
            (f" ({i.lost} lost before)" if i.lost else "")
        run_name = i.run if i.part == 1 else f"{i.run} (part {i.part})"
        if i.replay:
            run_name += f" (replay {i.replay})"
        rows.append((i.robot or "?", run_name, _time(i.start_ns), str(i.messages),
                     f"{i.duration:.3f}s", end, _deviation(i), str(i.path)))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return 0
