"""A client of the running services: plan a points table through the bus.

The client makes a time-sortable run id, subscribes to ``deltaplan/<robot>/run/<run>/**``, puts
the request, then waits for each stage's answer in turn (segments, task, joint + report) or an
error.  A stage that does not answer in time is named in the error.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TypeVar

from shared import bus, keys
from shared.envelope import Message
from shared.errors import DeltaplanError, TransportError
from shared.joint_trajectory import JointTrajectory
from shared.limits import check_points, leaves_speeds_blank
from shared.messages import Error
from shared.plan_messages import PlanRequest
from shared.points import PointTable
from shared.report import Report
from shared.run_state import RETRY_CODES, USER_CODES
from shared.settings import PlanSettings
from shared.trajectory import TcpTrajectory

#: (kind awaited, the stage that produces it)
STAGES = (("segments", "segmenter"), ("task", "timescaler"), ("joint", "kinematics"), ("report", "kinematics"))


class RemoteError(DeltaplanError):
    """A stage answered with an Error message; carries its stage, code, point and segment."""

    def __init__(self, err: Error) -> None:
        where = "".join(f", {k} {v}" for k, v in (("point", err.point), ("segment", err.segment)) if v)
        # the stage's message already names the point or segment; ``where`` is for one-line logs
        super().__init__(f"{err.stage}: {err.message}", stage=err.stage, code=err.code, point=err.point,
                         segment=err.segment)
        self.code = err.code
        self.stage = err.stage
        self.exit_code = 2 if err.code in USER_CODES else 4 if err.code in RETRY_CODES else 1
        self.where = where
        self.details = dict(err.details)  # e.g. the point's index and field


class RunWatcher:
    """Collects the messages of one run as they arrive (Zenoh callback thread -> waiter)."""

    def __init__(self) -> None:
        self.messages: dict[str, Message] = {}
        self.cond = threading.Condition()

    def on_message(self, key: str, msg: Message) -> None:
        parsed = keys.try_parse_key(key)
        if parsed is None or parsed.kind is None:
            return
        with self.cond:
            self.messages.setdefault(parsed.kind, msg)
            self.cond.notify_all()

    def wait(self, kind: str, deadline: float) -> Message | None:
        """The message of ``kind``, an Error if one came first, or None at the deadline."""
        with self.cond:
            while True:
                if "error" in self.messages:
                    return self.messages["error"]
                if kind in self.messages:
                    return self.messages[kind]
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)


_M = TypeVar("_M", bound=Message)


def expect(msg: Message, cls: type[_M], stage: str, run: str) -> _M:
    """``msg`` if it is a ``cls``; a message of another type on a stage's output key is a
    TransportError naming the stage (not an AttributeError further on)."""
    if not isinstance(msg, cls):
        raise TransportError(f"the {stage} answered run {run} with a {msg.SCHEMA}, not a {cls.SCHEMA}",
                             stage=stage, run=run)
    return msg


@dataclass(frozen=True)
class SubmitResult:
    run: str
    task: TcpTrajectory
    joint: JointTrajectory
    report: Report
    latency: float  # s from request to report


def submit_points(session, points: PointTable, settings: PlanSettings, robot: str, *,
                  stage_timeout: float = 10.0, run: str | None = None) -> SubmitResult:
    """Plan through the services on an open session.  Raises RemoteError (a stage's error) or
    TransportError naming the stage that did not answer within ``stage_timeout`` seconds.  More
    points than a run may have (shared.limits) are refused here, before anything is sent
    (RunTooLargeError, exit code 2), as the segmenter would."""
    check_points(len(points), leaves_speeds_blank(points.points))
    run = run or keys.new_run_id()
    watcher = RunWatcher()
    sub = bus.subscribe(session, keys.run_prefix(robot, run), watcher.on_message)
    try:
        t0 = time.monotonic()
        req = PlanRequest.of(points, settings).with_envelope(run=run, robot=robot, source="deltaplan-submit")
        bus.publish(session, req)
        got: dict[str, Message] = {}
        for kind, stage in STAGES:
            msg = watcher.wait(kind, time.monotonic() + stage_timeout)
            if msg is None:
                raise TransportError(f"the {stage} did not answer within {stage_timeout:g} s (run {run}, robot "
                                     f"{robot}); is `deltaplan up` running? `deltaplan status` lists the services",
                                     stage=stage, run=run)
            if isinstance(msg, Error):
                raise RemoteError(msg)
            got[kind] = msg
        latency = time.monotonic() - t0
    finally:
        sub.undeclare()
    return SubmitResult(run, expect(got["task"], TcpTrajectory, "timescaler", run),
                        expect(got["joint"], JointTrajectory, "kinematics", run),
                        expect(got["report"], Report, "kinematics", run), latency)
