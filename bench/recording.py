"""Size and recorder CPU of one run's recording (no bus: the recorder's writer in process).

    python -m bench.recording [--points examples/pick_and_place.csv] [--rate 100] [--repeat 3]
                              [--channels]

Plans the points (10.3 s for the thesis pick-and-place), then feeds the recorder what a run of
the stack publishes (:func:`run_messages`: Task, Joint, Report, Status, Execute, Progress at
``--rate`` Hz over the run with the planned joints, Trace, Status done) with simulated receive
times, and closes the file.  Four recorders: raw payloads only without compression and with
zstd (the floor), every channel without compression, and the recorder as it is (raw, JSON views,
Foxglove channels, zstd chunks), each also with the raw payloads written as received ("wire
arrays", as before the stored form of :mod:`shared.codec`).  Prints the file size and the
writer's CPU time (``time.process_time`` over ``handle`` and ``close``; median of
``--repeat``).  ``--channels``: where the bytes of the recorder's file go, per channel: the
bytes of its messages as written, and those compressed with zstd as one stream (what chunks
could do at best), and the file's chunk and index records.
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


def _measure(label: str, messages, robot, repeat: int, *, views: bool, compression,
             stored: bool = True) -> None:
    old, old_stored = mcap_io.COMPRESSION, mcap_io.stored_form
    mcap_io.COMPRESSION = compression
    if not stored:
        mcap_io.stored_form = lambda payload: payload      # type: ignore[assignment]
    try:
        sizes, cpus = [], []
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                cpus.append(record(Path(tmp), messages, robot, views=views))
                sizes.append(sum(p.stat().st_size for p in Path(tmp).rglob("*.mcap")))
    finally:
        mcap_io.COMPRESSION, mcap_io.stored_form = old, old_stored   # type: ignore[assignment]
    print(f"{label:<64} {sizes[0] / 1e6:8.2f} MB {statistics.median(cpus):8.2f} s CPU "
          f"(min {min(cpus):.2f})")


def channel_sizes(path: Path) -> tuple[dict[str, tuple[int, int, int]], dict[str, int]]:
    """Where the bytes of the file ``path`` go: per topic (messages, bytes as written, bytes of
    them zstd-compressed (level 3) as one stream), and the file's own records: ``chunks`` (the
    compressed chunk data), ``chunk headers``, ``message indexes``, ``chunk indexes``."""
    import io

    import zstandard
    from mcap.records import Channel, Chunk, ChunkIndex, Message, MessageIndex
    from mcap.stream_reader import StreamReader
    data = path.read_bytes()
    by: dict[str, list[bytes]] = {}
    records = {"chunks": 0, "chunk headers": 0, "message indexes": 0, "chunk indexes": 0}
    topics: dict[int, str] = {}
    for rec in StreamReader(io.BytesIO(data), emit_chunks=True).records:
        if isinstance(rec, Chunk):
            records["chunks"] += len(rec.data)
            records["chunk headers"] += 9 + 8 * 4 + 4 + 4 + len(rec.compression) + 8
        elif isinstance(rec, MessageIndex):
            records["message indexes"] += 9 + 2 + 4 + 16 * len(rec.records)
        elif isinstance(rec, ChunkIndex):
            records["chunk indexes"] += 9 + 8 * 5 + 4 + 10 * len(rec.message_index_offsets) + 4 \
                + len(rec.compression) + 16
    for rec in StreamReader(io.BytesIO(data)).records:        # the chunks opened
        if isinstance(rec, Channel):
            topics[rec.id] = rec.topic
        elif isinstance(rec, Message):
            by.setdefault(topics.get(rec.channel_id, str(rec.channel_id)), []).append(rec.data)
    z = zstandard.ZstdCompressor(level=3)
    out = {t: (len(v), sum(map(len, v)), len(z.compress(b"".join(v)))) for t, v in by.items()}
    return out, records


def print_channels(messages, robot) -> None:
    """The :func:`channel_sizes` of the recorder's file of ``messages``, largest first."""
    with tempfile.TemporaryDirectory() as tmp:
        record(Path(tmp), messages, robot)
        [path] = Path(tmp).rglob("*.mcap")
        per, records = channel_sizes(path)
        size = path.stat().st_size
    print(f"\n{'channel':<44} {'messages':>8} {'written':>10} {'zstd alone':>11}")
    for topic, (n, raw, packed) in sorted(per.items(), key=lambda kv: -kv[1][2]):
        name = topic if len(topic) <= 44 else "..." + topic[-41:]
        print(f"{name:<44} {n:8d} {raw / 1e6:7.3f} MB {packed / 1e6:8.3f} MB")
    print(f"{'sum':<44} {sum(n for n, _r, _p in per.values()):8d} "
          f"{sum(r for _n, r, _p in per.values()) / 1e6:7.3f} MB "
          f"{sum(p for _n, _r, p in per.values()) / 1e6:8.3f} MB")
    print(f"file {size / 1e6:.3f} MB: " + ", ".join(f"{k} {v / 1e6:.3f} MB" for k, v in records.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.recording", description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=Path, default=ROOT / "examples" / "pick_and_place.csv")
    ap.add_argument("--rate", type=float, default=100.0, help="progress messages per second")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--channels", action="store_true",
                    help="also print where the bytes of the file go, per channel")
    args = ap.parse_args(argv)
    robot = load_robot()
    run = keys.new_run_id()
    msgs = [(k, m.to_msgpack(), t) for k, m, t in run_messages(args.points, robot, run, rate=args.rate)]
    n_progress = sum(1 for k, _m, _t in msgs if k.endswith("/progress"))
    print(f"{args.points.name}: {len(msgs)} messages ({n_progress} progress at {args.rate:g} Hz), "
          f"raw payloads {sum(len(p) for _k, p, _t in msgs) / 1e6:.2f} MB")
    none, zstd = mcap_io.CompressionType.NONE, mcap_io.CompressionType.ZSTD
    _measure("raw payloads only, uncompressed", msgs, robot, args.repeat, views=False, compression=none)
    _measure("raw payloads only, zstd, wire arrays", msgs, robot, args.repeat, views=False,
             compression=zstd, stored=False)
    _measure("raw payloads only, zstd", msgs, robot, args.repeat, views=False, compression=zstd)
    _measure("raw + JSON views + Foxglove channels, uncompressed", msgs, robot, args.repeat, views=True,
             compression=none)
    _measure("raw + JSON views + Foxglove channels, zstd, wire arrays", msgs, robot, args.repeat,
             views=True, compression=zstd, stored=False)
    _measure("raw + JSON views + Foxglove channels, zstd (now)", msgs, robot, args.repeat, views=True,
             compression=zstd)
    if args.channels:
        print_channels(msgs, robot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
