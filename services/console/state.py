"""The console's state: the plans it made or opened, what the bus told of each run's execution,
and the health the services reported.  No HTTP, no Zenoh: the bus adapter
(:mod:`.bus_link`) hands decoded messages to :class:`RunViews`; :mod:`.console` reads them.
All of it is guarded by :attr:`RunViews.lock` (the HTTP threads and the Zenoh callbacks share it).
Whoever pushes the execution to a browser (:mod:`.live`) listens (:meth:`RunViews.listen`): told
each Progress with its fields, and that something else of a run changed.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from shared.envelope import Message
from shared.joint_trajectory import JointTrajectory
from shared.messages import Alive, Deviation, Error, Progress, Status, Trace
from shared.plan_messages import Segments
from shared.points import PointTable
from shared.report import Report
from shared.run_state import RunState
from shared.segments import SegmentPlan
from shared.settings import PlanSettings
from shared.trajectory import TcpTrajectory

from services.console import run_view

MAX_PLANS = 24
MAX_HEALTH = 64      # services whose health the console keeps
#: executions kept (the oldest goes first)
MAX_EXECUTIONS = 4 * MAX_PLANS
#: Status history entries kept per run
MAX_HISTORY = 50

#: what a listener is told: (run, kind, fields); kind "progress" (fields: index, t, tcp,
#: positions, progress_count, ring) or "change" (fields None: read the execution again)
Listener = Callable[[str, str, "dict[str, Any] | None"], None]

@dataclass
class Planned:
    """A plan the console made or opened from a recording."""

    run: str
    task: TcpTrajectory
    joint: JointTrajectory
    report: Report
    plan: SegmentPlan | None
    table: PointTable | None
    settings: PlanSettings | None
    json: dict[str, Any]
    source: str = "plan"          # "plan" or "recording"


@dataclass
class Execution:
    """What the bus told of one run's execution side."""

    state: RunState | None = None
    detail: str = ""
    progress: float | None = None
    stage: str = ""
    index: int | None = None
    t: float | None = None
    tcp: list[float] | None = None
    positions: list[float] | None = None
    progress_count: int = 0
    #: the PLC ring of the last Progress (run_view.ring_json; None: none had one, a batch run)
    ring: dict[str, Any] | None = None
    history: list[dict[str, Any]] = field(default_factory=list)
    trace: Trace | None = None
    deviation: Deviation | None = None
    command: str | None = None
    command_mono: float | None = None
    updated_mono: float = field(default_factory=time.monotonic)
    asked_trace: bool = False


class RunCollector:
    """The Segments and Error messages of one run being planned (submit_points has its own
    watcher; this one keeps what it does not hand back)."""

    def __init__(self) -> None:
        self.segments: Segments | None = None
        self.error: Error | None = None
        self.cond = threading.Condition()

    def on_message(self, _key: str, msg: Message) -> None:
        with self.cond:
            if isinstance(msg, Segments) and self.segments is None:
                self.segments = msg
            elif isinstance(msg, Error) and self.error is None:
                self.error = msg
            self.cond.notify_all()

    def wait(self, attr: str, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        with self.cond:
            while getattr(self, attr) is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.cond.wait(left)
            return getattr(self, attr)


class RunViews:
    """The console's state: ``plans`` (run -> :class:`Planned`, the newest last, at most
    MAX_PLANS), ``executions`` (run -> :class:`Execution`), ``health`` (service -> its last
    health report), ``active_run`` (the run of the last upload / execute, for a Progress
    without a run).  Every method takes :attr:`lock`."""

    def __init__(self) -> None:
        self.plans: OrderedDict[str, Planned] = OrderedDict()
        self.executions: dict[str, Execution] = {}
        self.health: dict[str, dict[str, Any]] = {}
        self.active_run: str | None = None
        #: replay id -> the recorded run it replays (whose plan gives a replay's cycle)
        self.replays: OrderedDict[str, str] = OrderedDict()
        self.lock = threading.RLock()
        self.listeners: list[Listener] = []

    # ------------------------------------------------------------------ listeners

    def listen(self, fn: Listener) -> None:
        """Tell ``fn`` of every change (called under :attr:`lock`, from the bus's threads: it must
        return at once)."""
        with self.lock:
            self.listeners.append(fn)

    def unlisten(self, fn: Listener) -> None:
        with self.lock:
            if fn in self.listeners:
                self.listeners.remove(fn)

    def _tell(self, run: str, kind: str, fields: dict[str, Any] | None = None) -> None:
        for fn in self.listeners:
            fn(run, kind, fields)

    # ------------------------------------------------------------------ plans

    def keep(self, planned: Planned) -> None:
        with self.lock:
            self.plans[planned.run] = planned
            self.plans.move_to_end(planned.run)
            while len(self.plans) > MAX_PLANS:
                self.plans.popitem(last=False)

    def plan(self, run: str) -> Planned | None:
        with self.lock:
            return self.plans.get(run)

    def replaying(self, replay: str, run: str) -> None:
        """Replay ``replay`` publishes the recorded ``run``: its plan is the replay's."""
        with self.lock:
            self.replays[replay] = run
            while len(self.replays) > MAX_EXECUTIONS:
                self.replays.popitem(last=False)

    def plan_of(self, run: str) -> Planned | None:
        """The plan of ``run``, or of the run a replay ``run`` replays (the caller holds
        :attr:`lock`)."""
        return self.plans.get(run) or self.plans.get(self.replays.get(run, ""))

    # ------------------------------------------------------------------ executions

    def execution(self, run: str) -> Execution:
        """The execution view of ``run``, made when new (the caller holds :attr:`lock`)."""
        ex = self.executions.get(run)
        if ex is None:
            ex = self.executions[run] = Execution()
            if len(self.executions) > MAX_EXECUTIONS:
                self.executions.pop(next(iter(self.executions)))
        return ex

    def observed(self, run: str, msg: Message) -> None:
        """A Status, Trace or Deviation of ``run`` (anything else is not the console's)."""
        if isinstance(msg, Status):
            self.on_status(run, msg)
        elif isinstance(msg, Trace):
            with self.lock:
                self.execution(run).trace = msg
                self._tell(run, "change")
        elif isinstance(msg, Deviation):
            with self.lock:
                self.execution(run).deviation = msg
                self._tell(run, "change")

    def on_status(self, run: str, msg: Status) -> None:
        with self.lock:
            ex = self.execution(run)
            ex.state, ex.detail, ex.progress, ex.stage = msg.state, msg.detail, msg.progress, msg.stage
            ex.updated_mono = time.monotonic()
            if not ex.history or ex.history[-1]["state"] != msg.state or ex.history[-1]["detail"] != msg.detail:
                ex.history.append({"state": msg.state, "detail": msg.detail, "stamp_ns": msg.stamp_ns})
                del ex.history[:-MAX_HISTORY]
            self._tell(run, "change")

    def on_progress(self, msg: Progress) -> None:
        """Live progress: of its run, else of the active run."""
        with self.lock:
            run = msg.run or self.active_run
            if not run:
                return
            ex = self.execution(run)
            ex.index, ex.t = msg.index, msg.t
            ex.tcp = [float(x) for x in msg.tcp]
            ex.positions = [float(x) for x in msg.positions]
            ex.progress_count += 1
            p = self.plan_of(run) if msg.ring is not None else None
            ex.ring = run_view.ring_json(msg.ring, msg.streamed, p.report.cycle if p else None,
                                         p.task.samples if p else None)
            ex.updated_mono = time.monotonic()
            if self.listeners:
                self._tell(run, "progress", {"index": ex.index, "t": ex.t, "tcp": ex.tcp, "positions": ex.positions,
                                             "progress_count": ex.progress_count, "ring": ex.ring})

    def command_sent(self, run: str, what: str) -> None:
        """An Upload / Execute / Abort of ``run`` is about to be published: what the view
        forgets (an upload starts the story of the run afresh; an execute its motion)."""
        with self.lock:
            ex = self.execution(run)
            if what == "upload":
                ex.state, ex.detail, ex.progress, ex.index, ex.t, ex.tcp = None, "", None, None, None, None
                ex.trace, ex.deviation, ex.progress_count, ex.ring = None, None, 0, None
            if what == "execute":
                ex.index, ex.t, ex.tcp, ex.trace, ex.deviation, ex.progress_count = None, None, None, None, None, 0
                ex.ring = None
            ex.command, ex.command_mono = what, time.monotonic()
            if what in ("upload", "execute"):
                ex.asked_trace = False
                self.active_run = run
            self._tell(run, "change")

    # ------------------------------------------------------------------ health

    def on_health(self, service: str, msg: Message) -> None:
        """A service's health (its Alive) or the Error it published when it degraded."""
        with self.lock:
            if service not in self.health and len(self.health) >= MAX_HEALTH:
                return                   # a flood of made-up service names: keep what we have
            h = self.health.setdefault(service, {"health": "ok", "detail": "", "error": None})
            if isinstance(msg, Alive):
                h["health"], h["detail"] = msg.health, msg.detail
            elif isinstance(msg, Error):
                h["error"] = {"code": msg.code, "message": msg.message, "stamp_ns": msg.stamp_ns}

    def health_of(self, services: list[str]) -> dict[str, dict[str, Any]]:
        with self.lock:
            return {s: dict(h) for s, h in self.health.items() if s in services}
