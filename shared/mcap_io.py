"""MCAP files of deltaplan runs: a crash-safe writer and a reader that tolerates truncation.

Layout of one file (``<dir>/<robot>/<run>.mcap``):

* metadata ``deltaplan``: ``robot``, ``run``, ``recorder``, ``opened_ns``, ``part``; at close a
  second metadata ``deltaplan.close`` with ``reason`` and ``closed_ns``;
* one channel per key expression (topic = the key, e.g. ``deltaplan/rl5-1450/run/<run>/task``),
  message encoding ``msgpack``, no MCAP schema (channel metadata ``deltaplan.schema`` names the
  deltaplan schema of its first message): the raw payloads in their stored form
  (:func:`shared.codec.stored_form`: the arrays of 1 KiB and more as msgpack ext values, delta
  coded and byte-shuffled, which zstd compresses about twice as well; :func:`read_recording`
  gives back the received payloads bit for bit), ``log_time`` = ``publish_time`` = receive time
  [ns since epoch], ``sequence`` = the channel's counter;
* JSON channels for Foxglove (``/task/tcp``, ``/trace/joints``, ``/plan/joints``, ...; see
  :mod:`services.recorder.views`), schema encoding ``jsonschema``, message encoding ``json``;
* Foxglove-native channels (``/tf``, ``/tcp``, ``/plan/path``, ``/workzone``...; see
  :mod:`services.recorder.foxglove`), schema encoding ``protobuf`` (a ``FileDescriptorSet`` of
  the schema package's ``.proto`` files), message encoding ``protobuf``.

* after a disk error, the next part of the run starts with a metadata ``deltaplan.gap``:
  ``lost`` (messages of this run that never reached the disk), ``error``, ``from_ns`` /
  ``to_ns`` (the outage, ns since epoch), ``previous`` (the part cut short).

Crash safety: chunks are small (64 KiB at most before compression, zstd), and the recorder calls
:meth:`RunWriter.flush` whenever its queue runs empty, which ends the chunk in progress and
hands it to the OS.  A SIGKILLed recorder thus loses at most the chunk it was filling.
:func:`read_recording` reads records in file order and stops cleanly at the first record that is
cut off or fails its CRC, returning everything before it.

Disk errors: the writer writes straight to the file descriptor (:class:`_Sink`, no Python
buffer), so it knows exactly which bytes the OS took.  An ``OSError`` (ENOSPC, EIO, EACCES...)
in any call reaches the caller; :meth:`RunWriter.abandon` then cuts the file back to the end of
its last complete record (a clean prefix: every chunk that was fully written reads back) and
closes it without a summary, like a SIGKILL would, and says how many messages were lost.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from google.protobuf.descriptor import Descriptor, FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorProto, FileDescriptorSet
from google.protobuf.message import Message as ProtoMessage
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import CompressionType, Writer

from shared import keys
from shared.codec import DecodeError, stored_form, wire_form
from shared.envelope import Message as Decoded
from shared.errors import DeltaplanError
from shared.registry import decode

MSGPACK = "msgpack"
JSON = "json"
PROTOBUF = "protobuf"
COMPRESSION = CompressionType.ZSTD
CHUNK_SIZE = 64 * 1024
LIBRARY = "deltaplan-recorder"


class _Sink:
    """The stream the MCAP writer writes to: a file descriptor with no buffer in between.
    ``write`` returns once the OS took every byte, or raises ``OSError``; ``offset`` counts the
    bytes the OS took (so after a failed write it may end inside a record)."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        self.offset = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            self.offset += n
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self.offset

    def flush(self) -> None:
        """Nothing is buffered here."""

    def fileno(self) -> int:
        return self.fd

    def truncate(self, size: int) -> None:
        os.ftruncate(self.fd, size)
        self.offset = size

    def close(self) -> None:
        if self.fd >= 0:
            fd, self.fd = self.fd, -1
            os.close(fd)


class RunWriter:
    """One MCAP file being written: channels made on first use, flush on demand.

    ``count`` msgpack messages were given to it, ``written`` of them have reached the OS (their
    chunk was written); ``good`` is the file size at the end of its last complete record.  Any
    method may raise ``OSError`` (the disk); then call :meth:`abandon`.  A constructor that
    fails removes the file it began."""

    def __init__(self, path: Path, *, robot: str, run: str, part: int = 1,
                 extra_metadata: dict[str, str] | None = None, chunk_size: int = CHUNK_SIZE,
                 gap: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _Sink(self.path)
        try:
            self._writer = Writer(self._file, chunk_size=chunk_size,  # type: ignore[arg-type]
                                  compression=COMPRESSION)
            self._writer.start(profile="", library=LIBRARY)
            meta = {"robot": robot, "run": run, "recorder": LIBRARY, "part": str(part),
                    "opened_ns": str(time.time_ns())}
            meta.update(extra_metadata or {})
            self._writer.add_metadata("deltaplan", meta)
            if gap:
                self._writer.add_metadata("deltaplan.gap", gap)
        except BaseException:
            self._file.close()
            with contextlib.suppress(OSError):
                self.path.unlink()
            raise
        self._channels: dict[tuple[str, str], int] = {}
        self._schemas: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.robot, self.run, self.part = robot, run, part
        self.count = 0            # msgpack messages given to the writer
        self.written = 0          # of them, on their way to the disk (their chunk was written)
        self.good = self._file.offset
        self.last_ns = 0
        self.closed = False
        self._dirty = False

    @property
    def unwritten(self) -> int:
        """Messages still in the chunk being filled (lost if the file is abandoned now)."""
        return self.count - self.written

    def _done(self, before: int) -> None:
        """After a successful call: a chunk reached the OS if the file grew."""
        if self._file.offset != before:
            self.written = self.count
        self.good = self._file.offset

    def _channel(self, topic: str, encoding: str, schema_id: int = 0,
                 metadata: dict[str, str] | None = None) -> int:
        cid = self._channels.get((topic, encoding))
        if cid is None:
            cid = self._writer.register_channel(topic, encoding, schema_id, metadata or {})
            self._channels[(topic, encoding)] = cid
            self._seq[cid] = 0
        return cid

    def _next_seq(self, cid: int) -> int:
        self._seq[cid] += 1
        return self._seq[cid]

    def write_raw(self, key: str, payload: bytes, log_ns: int, schema: str = "") -> None:
        """A raw msgpack payload on the channel of its key expression, in its stored form
        (:func:`shared.codec.stored_form`: the long arrays as ext values; read back as the wire
        payload by :func:`read_recording`)."""
        before = self._file.offset
        cid = self._channel(key, MSGPACK, 0, {"deltaplan.schema": schema} if schema else {})
        self.count += 1
        self._writer.add_message(cid, log_time=log_ns, data=stored_form(payload), publish_time=log_ns,
                                 sequence=self._next_seq(cid))
        self.last_ns = max(self.last_ns, log_ns)
        self._dirty = True
        self._done(before)

    def write_json(self, topic: str, schema_name: str, schema: dict, data: Any, log_ns: int) -> None:
        """A JSON message on a JSON-schema channel (for Foxglove)."""
        before = self._file.offset
        sid = self._schemas.get(schema_name)
        if sid is None:
            sid = self._writer.register_schema(schema_name, "jsonschema",
                                               json.dumps(schema, separators=(",", ":")).encode())
            self._schemas[schema_name] = sid
        cid = self._channel(topic, JSON, sid)
        body = json.dumps(data, separators=(",", ":"), allow_nan=False).encode()
        self._writer.add_message(cid, log_time=log_ns, data=body, publish_time=log_ns,
                                 sequence=self._next_seq(cid))
        self._dirty = True
        self._done(before)

    def write_protobuf(self, topic: str, message: ProtoMessage, log_ns: int) -> None:
        """A protobuf message (e.g. ``foxglove.FrameTransforms``) on a protobuf channel; its
        schema is the ``FileDescriptorSet`` of the message's ``.proto`` file and its imports."""
        before = self._file.offset
        descriptor = message.DESCRIPTOR
        name = descriptor.full_name
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._writer.register_schema(name, PROTOBUF, file_descriptor_set(descriptor))
            self._schemas[name] = sid
        cid = self._channel(topic, PROTOBUF, sid)
        self._writer.add_message(cid, log_time=log_ns, data=message.SerializeToString(),
                                 publish_time=log_ns, sequence=self._next_seq(cid))
        self._dirty = True
        self._done(before)

    def flush(self) -> None:
        """End the chunk in progress and hand it to the OS (what a crash can no longer lose)."""
        if self._dirty and not self.closed:
            self._writer.flush()
            self._dirty = False
            self.written = self.count
            self.good = self._file.offset

    def close(self, reason: str = "", *, fsync: bool = True) -> None:
        """Write the summary and close (``fsync``: and wait until it is on the disk)."""
        if self.closed:
            return
        self._writer.add_metadata("deltaplan.close", {"reason": reason,
                                                      "closed_ns": str(time.time_ns())})
        self._writer.finish()
        self.written = self.count
        self.good = self._file.offset
        if fsync:
            os.fsync(self._file.fileno())
        self._file.close()
        self.closed = True

    def abandon(self) -> int:
        """After an ``OSError``: cut the file back to its last complete record and close it
        without a summary (it reads back like a file whose recorder was killed).  Returns the
        messages lost (given to the writer, not on the disk).  Never raises."""
        lost = 0 if self.closed else self.unwritten
        if not self.closed:
            with contextlib.suppress(OSError):
                self._file.truncate(self.good)
            with contextlib.suppress(OSError):
                self._file.close()
            self.closed = True
            self.written = self.count
        return lost


def file_descriptor_set(descriptor: Descriptor) -> bytes:
    """The serialized ``FileDescriptorSet`` of a protobuf message type: its file and every file
    it imports, dependencies first (the MCAP ``protobuf`` schema encoding)."""
    out = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: FileDescriptor) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        proto = FileDescriptorProto()
        fd.CopyToProto(proto)
        out.file.append(proto)

    add(descriptor.file)
    return out.SerializeToString()


# =========================================================================== reading

@dataclass
class Recorded:
    """One message read back: its channel's topic and encoding, times and the bytes."""

    topic: str
    encoding: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    schema_name: str = ""


@dataclass
class Recording:
    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    messages: list[Recorded] = field(default_factory=list)
    complete: bool = False          # the footer was read: the file was closed properly
    problem: str | None = None      # why reading stopped early (truncated, bad CRC, ...)

    @property
    def robot(self) -> str:
        return self.metadata.get("deltaplan", {}).get("robot", "")

    @property
    def run(self) -> str:
        return self.metadata.get("deltaplan", {}).get("run", "")

    def raw(self) -> list[Recorded]:
        """The deltaplan messages (msgpack channels) in file order."""
        return [m for m in self.messages if m.encoding == MSGPACK]

    def decoded(self, kind: str) -> Iterator[Decoded]:
        """The deltaplan messages whose topic is of ``kind`` (the key's last part, shared.keys),
        decoded (shared.registry), in file order; a payload that does not decode is passed over."""
        for m in self.raw():
            parsed = keys.try_parse_key(m.topic)
            if parsed is None or parsed.kind != kind:
                continue
            try:
                msg = decode(m.data)
            except DeltaplanError:
                continue
            yield msg


def recorded_payload(data: bytes) -> bytes:
    """The wire payload of a msgpack channel's message as the file holds it (its stored form,
    :func:`shared.codec.wire_form`; a file of before the stored form holds the wire payload
    itself).  Bytes that are not msgpack are returned as they are (a reader's decode refuses
    them, as it did)."""
    try:
        return wire_form(data)
    except DecodeError:
        return data


def iter_records(data: bytes, state: dict) -> Iterator[Any]:
    """Records of an MCAP file's bytes in file order (chunks opened, CRCs checked); stops
    without raising at a truncated or corrupt record and leaves the reason in
    ``state["problem"]``.  Reading from memory, a corrupt length can never make a read allocate
    more than the file holds."""
    reader = StreamReader(io.BytesIO(data), skip_magic=False, emit_chunks=False,
                          validate_crcs=True, record_size_limit=len(data))
    it = reader.records
    while True:
        try:
            record = next(it)
        except StopIteration:
            return
        except (McapError, CRCValidationError, struct.error, EOFError, ValueError,
                IndexError, UnicodeDecodeError, MemoryError, OverflowError,
                zstandard.ZstdError) as exc:
            state["problem"] = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            return
        yield record


def read_recording(path: str | Path, data: bytes | None = None) -> Recording:
    """Everything recoverable from an MCAP file (or its bytes ``data``), complete or cut off."""
    rec = Recording(path=Path(path))
    state: dict = {}
    for record in iter_records(Path(path).read_bytes() if data is None else data, state):
        if isinstance(record, Schema):
            rec.schemas[record.id] = record
        elif isinstance(record, Channel):
            rec.channels[record.id] = record
        elif isinstance(record, Metadata):
            rec.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Message):
            ch = rec.channels.get(record.channel_id)
            if ch is None:
                continue
            sch = rec.schemas.get(ch.schema_id)
            data = bytes(record.data)
            rec.messages.append(Recorded(
                topic=ch.topic, encoding=ch.message_encoding, log_time=record.log_time,
                publish_time=record.publish_time, sequence=record.sequence,
                data=recorded_payload(data) if ch.message_encoding == MSGPACK else data,
                schema_name=sch.name if sch else
                ch.metadata.get("deltaplan.schema", "")))
        elif isinstance(record, Footer):
            rec.complete = True
    rec.problem = state.get("problem")
    if rec.problem is None and not rec.complete:
        rec.problem = "no footer (file not closed)"
    return rec


def replay_stem(run: str, replay: str) -> str:
    """The file stem of replay ``replay`` of run ``run``: ``<run>.replay-<replay>`` (the file
    has metadata ``deltaplan`` ``run`` = ``run`` and ``replay`` = ``replay``)."""
    return f"{run}.replay-{replay}"


@dataclass
class RunInfo:
    """What ``deltaplan runs`` shows of one file."""

    path: Path
    robot: str
    run: str
    part: int
    start_ns: int
    end_ns: int
    messages: int
    kinds: dict[str, int]
    complete: bool
    close_reason: str = ""
    replay: str = ""        # the replay's id when the file is a replay of ``run``, else ""
    refused: int = 0        # errors that refused a command of a run gone to the PLC already
    lost: int = 0                   # messages of the run lost to a disk error before this part
    #: what the status, error, report and trace messages say became of the run (:class:`RunEnd`)
    end: RunEnd = field(default_factory=lambda: RunEnd())

    @property
    def errors(self) -> int:
        """Errors of the run itself (refusals of later commands are not its outcome)."""
        return self.kinds.get("error", 0) - self.refused

    @property
    def duration(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9

    @property
    def outcome(self) -> str:
        """``error`` if an error of the run was recorded, else ``report`` if a report was, else
        ``-``.  A refusal of a command for a run that went to the PLC already
        (:data:`shared.messages.REFUSAL_CODES`) is not an error of the run."""
        if self.errors > 0:
            return "error"
        if self.kinds.get("report"):
            return "report"
        return "-"

    @property
    def result(self) -> str:
        """What became of the run, as ``deltaplan runs`` shows it: ``replay`` for a replay's own
        file (never the outcome of the run it replays); else the run's last terminal Status
        (``done``, ``aborted``, ``failed``); else ``refused (<code>)`` when a stage refused it
        with an Error (a refusal of a later command, :data:`shared.messages.REFUSAL_CODES`, is
        not one) or ``refused (limit)`` when its plan breaks a limit (never sent to the PLC);
        else its last Status (``uploading``, ``uploaded``, ``executing``: no end recorded in
        this file); else ``planned`` when a report was recorded, ``-`` when nothing was."""
        e = self.end
        if self.replay:
            return "replay"
        if e.state in _ENDS:
            return e.state
        if e.error_code:
            return f"refused ({e.error_code})"
        if e.plan_ok is False:
            return "refused (limit)"
        if e.state:
            return e.state
        return "planned" if self.kinds.get("report") else "-"


#: Status states that end a run (``idle`` answers a command that had nothing to do)
_ENDS = ("done", "aborted", "failed", "error")
#: the kinds whose messages say what became of a run (:func:`run_end`)
END_KINDS = ("status", "error", "report", "trace")


@dataclass(frozen=True)
class RunEnd:
    """What the recorded messages of one file say became of its run: ``state`` the last Status
    state other than ``idle`` ("" without one); ``error_code`` the code of the run's first
    Error that is not a refusal of a later command ("" without one); ``plan_ok`` whether the
    last report kept every limit (None without a report); ``deviation`` the last Deviation's
    TCP max and RMS [m] (None without one)."""

    state: str = ""
    error_code: str = ""
    plan_ok: bool | None = None
    deviation: tuple[float, float] | None = None


def run_end(messages: Iterable[tuple[str, bytes]]) -> RunEnd:
    """The :class:`RunEnd` of ``(kind, payload)`` pairs in file order (the kinds of
    :data:`END_KINDS`; others are ignored).  Payloads that do not decode are skipped; of the
    trace key only Deviation messages are decoded (a Trace's arrays are not)."""
    from shared.codec import unpack
    from shared.errors import DeltaplanError
    from shared.messages import REFUSAL_CODES, Deviation, Error, Status
    from shared.registry import decode
    state, code, ok, dev = "", "", None, None
    for kind, data in messages:
        if kind not in END_KINDS:
            continue
        try:
            if kind == "trace":
                raw = unpack(data)
                if not (isinstance(raw, dict) and str(raw.get("schema", "")).startswith("deltaplan.Deviation/")):
                    continue
            msg = decode(data)
        except DeltaplanError:
            continue
        if isinstance(msg, Status) and msg.state != "idle":
            state = msg.state
        elif isinstance(msg, Error) and msg.code not in REFUSAL_CODES:
            code = code or msg.code
        elif isinstance(msg, Deviation):
            dev = (float(msg.max), float(msg.rms))
        elif kind == "report":
            rep = getattr(msg, "report", msg)
            got = rep.get("ok") if isinstance(rep, dict) else getattr(rep, "ok", None)
            ok = bool(got) if got is not None else ok
    return RunEnd(state, code, ok, dev)


def is_refusal(data: bytes) -> bool:
    """Whether a recorded payload is an Error refusing a command for a run that had gone to
    the PLC already (:data:`shared.messages.REFUSAL_CODES`)."""
    from shared.errors import DeltaplanError
    from shared.messages import REFUSAL_CODES, Error
    from shared.registry import decode
    try:
        msg = decode(data)
    except DeltaplanError:
        return False
    return isinstance(msg, Error) and msg.code in REFUSAL_CODES


def _kind_of_topic(topic: str) -> str:
    parts = topic.split("/")
    if len(parts) == 5 and parts[0] == "deltaplan" and parts[2] == "run":
        return parts[4]
    return parts[-1]


def run_info(path: str | Path) -> RunInfo:
    """Summary of one file: from its MCAP summary when it was closed, else by a full scan."""
    path = Path(path)
    data = path.read_bytes()
    try:
        reader = make_reader(io.BytesIO(data))
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise ValueError("no summary")
        stats = summary.statistics
        meta: dict[str, dict[str, str]] = {m.name: dict(m.metadata)
                                           for m in reader.iter_metadata()}
        kinds: dict[str, int] = {}
        count = 0
        start, end = None, None
        for cid, ch in summary.channels.items():
            if ch.message_encoding != MSGPACK:
                continue
            n = stats.channel_message_counts.get(cid, 0)
            count += n
            kind = _kind_of_topic(ch.topic)
            kinds[kind] = kinds.get(kind, 0) + n
        start, end = stats.message_start_time, stats.message_end_time
        d = meta.get("deltaplan", {})
        errors = [ch.topic for ch in summary.channels.values()
                  if ch.message_encoding == MSGPACK and _kind_of_topic(ch.topic) == "error"]
        refused = sum(is_refusal(recorded_payload(m.data))
                      for _s, _c, m in reader.iter_messages(topics=errors)) \
            if errors else 0          # the chunk index: only the chunks holding errors are read
        ends = [ch.topic for ch in summary.channels.values()
                if ch.message_encoding == MSGPACK and _kind_of_topic(ch.topic) in END_KINDS]
        what = run_end((_kind_of_topic(c.topic), recorded_payload(m.data))
                       for _s, c, m in reader.iter_messages(topics=ends)) if ends else RunEnd()
        return RunInfo(path, d.get("robot", ""), d.get("run", path.stem),
                       int(d.get("part", "1") or 1), start, end, count, kinds, True,
                       meta.get("deltaplan.close", {}).get("reason", ""), d.get("replay", ""),
                       refused, _lost(meta), what)
    except Exception:  # noqa: BLE001 - truncated or odd file: scan what is there
        pass
    rec = read_recording(path, data)
    raw = rec.raw()
    kinds = {}
    for m in raw:
        k = _kind_of_topic(m.topic)
        kinds[k] = kinds.get(k, 0) + 1
    times = [m.log_time for m in rec.messages] or [0]
    d = rec.metadata.get("deltaplan", {})
    refused = sum(is_refusal(m.data) for m in raw if _kind_of_topic(m.topic) == "error")
    return RunInfo(path, d.get("robot", ""), d.get("run", path.stem), int(d.get("part", "1") or 1),
                   min(times), max(times), len(raw), kinds, rec.complete,
                   rec.metadata.get("deltaplan.close", {}).get("reason", ""), d.get("replay", ""),
                   refused, _lost(rec.metadata), run_end((_kind_of_topic(m.topic), m.data) for m in raw))


def _lost(meta: dict[str, dict[str, str]]) -> int:
    """The ``lost`` of a ``deltaplan.gap`` metadata (0 without one or if it is not a count)."""
    text = meta.get("deltaplan.gap", {}).get("lost", "0")
    return int(text) if text.isdigit() else 0


def find_recordings(root: str | Path) -> list[Path]:
    """Every ``*.mcap`` under ``root`` (one level of robot folders, or ``root`` itself)."""
    root = Path(root)
    if root.is_file():
        return [root]
    return sorted(set(root.glob("*.mcap")) | set(root.glob("*/*.mcap")))
