"""Size and recorder CPU of one run's recording (no bus: the recorder's writer in process).

    python -m bench.recording [--points examples/pick_and_place.csv] [--rate 100] [--repeat 3]

Plans the points (10.3 s for the thesis pick-and-place), then feeds the recorder what a run of
the stack publishes (:func:`run_messages`: Task, Joint, Report, Status, Execute, Progress at
``--rate`` Hz over the run with the planned joints, Trace, Status done) with simulated receive
times, and closes the file.  Four recorders: raw payloads only without compression and with
zstd (the floor), every channel without compression, and the recorder as it is (raw, JSON views,
Foxglove channels, zstd chunks).  Prints the file size
and the writer's CPU time (``time.process_time`` over ``handle`` and ``close``; median of
``--repeat``).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # pragma: no cover - run as a script
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared import keys, mcap_io
from shared.config import RobotConfig, load_robot
from shared.envelope import Message
from shared.kinematics import forward
from shared.messages import Execute, Progress, Status, Trace
from shared.points import read_points

from deltaplan.pipeline import plan
from services.recorder.recorder import Recorder

ROOT = Path(__file__).resolve().parent.parent


def run_messages(points: Path, robot: RobotConfig, run: str, *, rate: float = 100.0,
                 t0_ns: int = 1_800_000_000_000_000_000) -> Iterator[tuple[str, Message, int]]:
    """``(key, message, receive time [ns])`` of one planned and executed run, in order."""
    planned = plan(read_points(points), robot)
    env = {"robot": robot.name, "run": run}
    joint = planned.joint.with_envelope(source="kinematics", **env)
    yield keys.kind_key(robot.name, run, "task"), planned.task.with_envelope(source="timescaler", **env), t0_ns
    yield keys.kind_key(robot.name, run, "joint"), joint, t0_ns + 1_000_000
    yield keys.kind_key(robot.name, run, "report"), planned.report.with_envelope(source="kinematics", **env), \
        t0_ns + 2_000_000
    yield keys.kind_key(robot.name, run, "status"), Status(state="uploaded", source="gateway", **env), \
        t0_ns + 500_000_000
    yield keys.kind_key(robot.name, run, "execute"), Execute(source="client", **env), t0_ns + 600_000_000
    start = t0_ns + 1_000_000_000
    step = max(1, int(round(1.0 / (rate * robot.cycle))))
    idx = np.arange(0, len(joint.t), step)
    tcp = forward(joint.q[idx], robot, strict=False).tcp
    for k, i in enumerate(idx.tolist()):
        yield keys.progress_key(robot.name), Progress(
            index=i, t=float(joint.t[i]), positions=joint.q[i], tcp=tcp[k], source="gateway", **env), \
            start + int(round(float(joint.t[i]) * 1e9))
    end = start + int(round(float(joint.t[-1]) * 1e9))
    trace = Trace(t=joint.t, positions=joint.q, velocities=joint.dq, tcp=planned.task.pos,
                  source="gateway", **env)
    yield keys.kind_key(robot.name, run, "trace"), trace, end + 100_000_000
    yield keys.kind_key(robot.name, run, "status"), Status(state="done", source="gateway", **env), end + 200_000_000


def record(folder: Path, messages: list[tuple[str, bytes, int]], robot: RobotConfig, *,
           views: bool = True) -> float:
    """Write ``messages`` (key, payload, receive time) into a run's file; the CPU seconds."""
    # views_backlog -1: the writer counts as behind (more than -1 bytes wait): raw payloads only
    rec = Recorder(folder, linger=0, idle=3600, model=robot, views_backlog=-1 if not views else 1 << 62)
    cpu = time.process_time()
    for key, payload, recv in messages:
        rec.handle(key, payload, recv)
        rec.flush()
    rec.close_all()
    return time.process_time() - cpu


def _measure(label: str, messages, robot, repeat: int, *, views: bool, compression) -> None:
    old = mcap_io.COMPRESSION
    mcap_io.COMPRESSION = compression
    try:
        sizes, cpus = [], []
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                cpus.append(record(Path(tmp), messages, robot, views=views))
                sizes.append(sum(p.stat().st_size for p in Path(tmp).rglob("*.mcap")))
    finally:
        mcap_io.COMPRESSION = old
    print(f"{label:<52} {sizes[0] / 1e6:8.2f} MB {statistics.median(cpus):8.2f} s CPU "
          f"(min {min(cpus):.2f})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.recording", description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=Path, default=ROOT / "examples" / "pick_and_place.csv")
    ap.add_argument("--rate", type=float, default=100.0, help="progress messages per second")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    robot = load_robot()
    run = keys.new_run_id()
    msgs = [(k, m.to_msgpack(), t) for k, m, t in run_messages(args.points, robot, run, rate=args.rate)]
    n_progress = sum(1 for k, _m, _t in msgs if k.endswith("/progress"))
    print(f"{args.points.name}: {len(msgs)} messages ({n_progress} progress at {args.rate:g} Hz), "
          f"raw payloads {sum(len(p) for _k, p, _t in msgs) / 1e6:.2f} MB")
    none, zstd = mcap_io.CompressionType.NONE, mcap_io.CompressionType.ZSTD
    _measure("raw payloads only, uncompressed", msgs, robot, args.repeat, views=False, compression=none)
    _measure("raw payloads only, zstd", msgs, robot, args.repeat, views=False, compression=zstd)
    _measure("raw + JSON views + Foxglove channels, uncompressed", msgs, robot, args.repeat, views=True,
             compression=none)
    _measure("raw + JSON views + Foxglove channels, zstd (now)", msgs, robot, args.repeat, views=True,
             compression=zstd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
