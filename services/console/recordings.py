"""Recorded runs for the console: the runs under the recordings folder, one run's decoded
messages (read with :mod:`shared.mcap_io`) and its replay (:mod:`shared.replay`)."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared import keys, names
from shared.envelope import Message
from shared.errors import DeltaplanError
from shared.joint_trajectory import JointTrajectory
from shared.messages import REFUSAL_CODES, Deviation, Error, Progress, Status, Trace
from shared.plan_messages import Joint, PlanRequest, Segments, Task
from shared.points import PointTable
from shared.registry import decode
from shared.report import Report
from shared.segments import SegmentPlan
from shared.settings import PlanSettings
from shared.trajectory import TcpTrajectory

from services.console.json_body import ApiError
from services.console.run_view import RingPoint, ring_point

# =========================================================================== recordings

@dataclass
class RecordedRun:
    """The decoded messages of one recorded run (every part file of it)."""

    robot: str
    run: str
    paths: list[Path]
    request: PlanRequest | None = None
    segments: Segments | None = None
    task: Task | None = None
    joint: Joint | None = None
    report: Report | None = None
    error: Error | None = None
    statuses: list[Status] = field(default_factory=list)
    trace: Trace | None = None
    deviation: Deviation | None = None
    #: the PLC ring of each Progress of a streamed run (run_view.ring_point), in file order
    rings: list[RingPoint] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def _recorder():
    try:
        from shared import mcap_io
    except ImportError as exc:  # pragma: no cover - the recorder is part of the project
        raise ApiError(503, f"the recorder's reader is not available ({exc})") from None
    return mcap_io


def _when(run: str, fallback_ns: int) -> int:
    ns = keys.run_time_ns(run)
    return ns if ns is not None else fallback_ns


def list_recordings(root: str | Path) -> list[dict[str, Any]]:
    """The recorded runs under ``root`` (``<root>/<robot>/<run>[.<part>].mcap``), newest first,
    parts of one run merged; session files (messages of no run) are left out."""
    mcap_io = _recorder()
    root = Path(root)
    if not root.exists():
        return []
    runs: dict[tuple[str, str], dict[str, Any]] = {}
    for path in mcap_io.find_recordings(root):
        try:
            info = mcap_io.run_info(path)
        except Exception as exc:  # noqa: BLE001 - one unreadable file must not hide the others
            runs[("?", path.name)] = {"robot": "?", "run": path.stem, "files": [str(path)], "messages": 0,
                                      "kinds": {}, "complete": False, "problem": str(exc),
                                      "start_ns": 0, "end_ns": 0}
            continue
        if info.run == "session" or info.replay or not keys.is_valid_name(info.robot or "x") \
                or not keys.is_valid_name(info.run):
            continue  # a replay's own file is no part of the run's outcome
        robot = info.robot or path.parent.name
        entry = runs.setdefault((robot, info.run), {
            "robot": robot, "run": info.run, "files": [], "messages": 0, "kinds": {}, "complete": True,
            "start_ns": info.start_ns, "end_ns": info.end_ns, "problem": None, "refused": 0})
        entry["files"].append(str(path.relative_to(root)) if path.is_relative_to(root) else str(path))
        entry["messages"] += info.messages
        for k, c in info.kinds.items():
            entry["kinds"][k] = entry["kinds"].get(k, 0) + c
        entry["refused"] += info.refused   # refused commands of a run gone to the PLC: not its outcome
        entry["complete"] = entry["complete"] and info.complete
        entry["start_ns"] = min(entry["start_ns"], info.start_ns) if entry["start_ns"] else info.start_ns
        entry["end_ns"] = max(entry["end_ns"], info.end_ns)
    out = []
    for entry in runs.values():
        kinds = entry["kinds"]
        if kinds.get("error", 0) > entry.get("refused", 0):
            outcome = "error"
        elif kinds.get("trace") or kinds.get("progress"):
            outcome = "executed"
        elif kinds.get("upload"):
            outcome = "uploaded"
        elif kinds.get("report"):
            outcome = "planned"
        else:
            outcome = "incomplete"
        entry["outcome"] = outcome
        entry["when_ns"] = _when(entry["run"], entry["start_ns"])
        out.append(entry)
    out.sort(key=lambda e: (e["when_ns"], e["run"]), reverse=True)
    return out


def _run_files(root: Path, robot: str, run: str) -> list[Path]:
    keys.validate_name(robot, "robot")
    keys.validate_name(run, "run")
    folder = names.contained(root, robot)  # and inside the recordings folder (shared.names)
    # the run's parts only: <run>.mcap, <run>.<n>.mcap; not a replay's <run>.replay-<id>.mcap
    parts = [(int(p.name[len(run) + 1:-5]), p) for p in folder.glob(f"{run}.*.mcap")
             if p.name.startswith(run + ".") and p.name[len(run) + 1:-5].isdigit()]
    files = [folder / f"{run}.mcap"] + [p for _n, p in sorted(parts)]
    return [p for p in files if p.is_file()]


def read_run(root: str | Path, robot: str, run: str) -> RecordedRun:
    """Decode the deltaplan messages of one recorded run (404 ApiError if there is none)."""
    mcap_io = _recorder()
    files = _run_files(Path(root), robot, run)
    if not files:
        raise ApiError(404, f"no recording of run {run} (robot {robot})")
    out = RecordedRun(robot, run, files)
    for path in files:
        rec = mcap_io.read_recording(path)
        if rec.problem and not rec.complete:
            out.problems.append(f"{path.name}: {rec.problem}")
        for m in rec.raw():
            try:
                msg = decode(m.data)
            except DeltaplanError as exc:
                out.problems.append(f"{m.topic}: {exc}")
                continue
            if msg.run and msg.run != run:
                continue
            _collect(out, msg)
    return out


def _collect(out: RecordedRun, msg: Message) -> None:
    if isinstance(msg, PlanRequest):
        out.request = msg
    elif isinstance(msg, Segments):
        out.segments = msg
    elif isinstance(msg, Task):
        out.task = msg
    elif isinstance(msg, Joint):
        out.joint = msg
    elif isinstance(msg, Report):
        out.report = msg
    elif isinstance(msg, Error) and out.error is None and msg.code not in REFUSAL_CODES:
        out.error = msg
    elif isinstance(msg, Status):
        out.statuses.append(msg)
    elif isinstance(msg, Trace):
        out.trace = msg
    elif isinstance(msg, Deviation):
        out.deviation = msg
    elif isinstance(msg, Progress):
        point = ring_point(msg)
        if point is not None:
            out.rings.append(point)


@dataclass
class DecodedRun:
    """A recorded run as core objects (what the live plans hold too)."""

    run: str
    table: PointTable | None
    settings: PlanSettings | None
    plan: SegmentPlan | None
    task: TcpTrajectory | None
    joint: JointTrajectory | None
    report: Report | None


def decode_run(rec: RecordedRun) -> DecodedRun:
    table = settings = plan = task = joint = report = None
    if rec.request is not None:
        table, settings = rec.request.table(), rec.request.settings
    if rec.segments is not None:
        plan = rec.segments.segment_plan()
    task, joint, report = rec.task, rec.joint, rec.report   # the domain types, checked at decoding
    return DecodedRun(rec.run, table, settings, plan, task, joint, report)


#: what a replay publishes: the observations of the run, never commands (upload, execute, abort
#: would move a robot) nor stage inputs (request, segments, task: live stages would plan again),
#: in the replay key space under the replay's own id (shared.replay)
REPLAY_KINDS = keys.OBSERVATION_KINDS


def replay_run(root: str | Path, robot: str, run: str, put, *, speed: float = 1.0,
               kinds: Iterable[str] = REPLAY_KINDS, replay_id: str | None = None) -> int:
    """Publish a recorded run's observations again through ``put(key, payload)`` with their
    original timing as replay ``replay_id`` (shared.replay), only the ``kinds``
    given.  Returns the number of messages."""
    try:
        from shared.replay import replay
    except ImportError as exc:  # pragma: no cover
        raise ApiError(503, f"the recorder's replay is not available ({exc})") from None
    files = _run_files(Path(root), robot, run)
    if not files:
        raise ApiError(404, f"no recording of run {run} (robot {robot})")
    replay_id = replay_id or keys.new_run_id()
    total = 0
    for path in files:
        total += replay(path, put, speed=speed, kinds=kinds, replay_id=replay_id).sent
    return total
