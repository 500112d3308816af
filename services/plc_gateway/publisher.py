"""The gateway's bus output: a run's Status, Error, Progress and Trace, stamped with the
gateway's envelope, on ``deltaplan/<robot>/run/<run>/<kind>``.

Zenoh's default congestion control drops a message when a link's queue stays full (seen with
MB-sized messages right after start-up); statuses, errors and the trace must arrive, so they
block.  Live progress is stale when late: it may be dropped.  A failed put costs a log line,
never the job.
"""
from __future__ import annotations

import logging
from typing import Any

import zenoh

from shared import keys
from shared.envelope import Message
from shared.messages import Status
from shared.run_state import RunState
from shared.service import error_from_exception

log = logging.getLogger("plc_gateway")

#: states logged at INFO when published (the ends of a command)
_LOGGED = frozenset({RunState.UPLOADED, RunState.DONE, RunState.ABORTED, RunState.FAILED})


class RunPublisher:
    """Publishes for robot ``robot`` as ``source`` on ``session`` (None until the gateway has
    opened it)."""

    def __init__(self, robot: str, source: str, session: Any = None) -> None:
        self.robot = robot
        self.source = source
        self.session = session

    def envelope(self, msg: Message, run: str) -> Message:
        """``msg`` with the gateway's envelope for ``run``."""
        return msg.with_envelope(run=run, robot=self.robot, source=self.source)

    def put(self, msg: Message, run: str, kind: str) -> None:
        """``msg`` on ``.../run/<run>/<kind>`` (``progress``: may be dropped when late)."""
        msg = self.envelope(msg, run)
        cc = zenoh.CongestionControl.DROP if kind == "progress" else zenoh.CongestionControl.BLOCK
        try:
            self.session.put(keys.kind_key(self.robot, run, kind), msg.to_msgpack(), congestion_control=cc)
        except Exception:
            log.exception("publishing %s of run %s failed", kind, run)

    def status(self, run: str, state: RunState, detail: str = "", progress: float | None = None) -> None:
        """``Status state`` of ``run``."""
        if state in _LOGGED:
            log.info("run %s: %s%s", run, state, f": {detail}" if detail else "")
        self.put(Status(state=state, detail=detail, progress=progress, stage=self.source), run, "status")

    def fail(self, run: str, exc: BaseException, *, status: bool = True) -> None:
        """The Error of ``exc`` and (unless ``status`` is False) ``Status failed``."""
        err = error_from_exception(self.source, exc)
        self.put(err, run, "error")
        if status:
            self.status(run, RunState.FAILED, err.message)
        else:
            log.info("run %s: %s", run, err.message)
