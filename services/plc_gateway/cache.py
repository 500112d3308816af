"""The gateway's bounded per-run store of what it saw on the bus (pure: no Zenoh, no OPC UA).

For each run: the joint trajectory (from ``.../joint``), the check report (``.../report``), a
note when either did not decode, and, after an execution, the trace and the deviation (so that
``deltaplan trace --endpoint`` can ask for them).  Bounded by a number of runs and by bytes;
the least recently touched run goes first, except pinned runs (the one loaded on the PLC or
being executed), which are never evicted.  Thread-safe (one lock): the Zenoh query callback
reads it while the gateway's event loop writes it.

:func:`plan_problem` is the gateway's own check before an upload: the report must say ok with
no violation, the joint trajectory must be the one the report describes (sample count, cycle,
finite values), and then the gate (:mod:`services.plc_gateway.gate`) recomputes the trajectory
from its joint positions.  The PLC checks its machine box and setpoint steps again at Commit;
three independent checks guard the robot.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.config import RobotConfig
from shared.joint_trajectory import JointTrajectory
from shared.report import Report
from shared.run_state import ErrorCode

from services.plc_gateway.gate import GateScratch, trajectory_problem

DEFAULT_MAX_RUNS = 32
DEFAULT_MAX_BYTES = 512 * 1024 * 1024


@dataclass
class RunEntry:
    """What the gateway knows of one run."""

    run: str
    joint: JointTrajectory | None = None
    report: Report | None = None
    joint_problem: str = ""       # why the joint message was not usable ("" = none seen or ok)
    report_problem: str = ""
    trace: Any = None             # shared.messages.Trace after an execution
    deviation: Any = None         # shared.messages.Deviation after an execution
    planned_tcp: np.ndarray | None = None   # FK of joint.q, computed once when executed
    nbytes: int = 0

    def size(self) -> int:
        total = 0
        for obj in (self.joint, self.trace):
            if obj is None:
                continue
            for name in ("t", "segment", "q", "dq", "ddq", "dddq", "m", "dm", "e", "positions",
                         "velocities", "tcp"):
                a = getattr(obj, name, None)
                if isinstance(a, np.ndarray):
                    total += a.nbytes
        if self.planned_tcp is not None:
            total += self.planned_tcp.nbytes
        return total


class RunCache:
    """Bounded LRU store of :class:`RunEntry` by run id."""

    def __init__(self, max_runs: int = DEFAULT_MAX_RUNS, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        if max_runs < 1 or max_bytes < 1:
            raise ValueError("the cache needs room for at least one run")
        self.max_runs = int(max_runs)
        self.max_bytes = int(max_bytes)
        self._runs: OrderedDict[str, RunEntry] = OrderedDict()
        self._pinned: set[str] = set()
        self._lock = threading.Lock()
        self.evicted = 0

    def __len__(self) -> int:
        with self._lock:
            return len(self._runs)

    def __contains__(self, run: str) -> bool:
        with self._lock:
            return run in self._runs

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(e.nbytes for e in self._runs.values())

    def get(self, run: str) -> RunEntry | None:
        with self._lock:
            entry = self._runs.get(run)
            if entry is not None:
                self._runs.move_to_end(run)
            return entry

    def update(self, run: str, **fields: Any) -> RunEntry:
        """Set fields of a run's entry (created when missing), then enforce the bounds."""
        with self._lock:
            entry = self._runs.get(run)
            if entry is None:
                entry = self._runs[run] = RunEntry(run)
            for name, value in fields.items():
                if not hasattr(entry, name) or name in ("run", "nbytes"):
                    raise AttributeError(f"RunEntry has no settable field {name!r}")
                setattr(entry, name, value)
            entry.nbytes = entry.size()
            self._runs.move_to_end(run)
            self._evict()
            return entry

    def put_joint(self, run: str, joint: JointTrajectory) -> RunEntry:
        return self.update(run, joint=joint, joint_problem="", planned_tcp=None)

    def put_report(self, run: str, report: Report) -> RunEntry:
        return self.update(run, report=report, report_problem="")

    def pin(self, run: str) -> None:
        with self._lock:
            self._pinned.add(run)

    def unpin(self, run: str) -> None:
        with self._lock:
            self._pinned.discard(run)
            self._evict()

    def _evict(self) -> None:
        total = sum(e.nbytes for e in self._runs.values())
        for run in list(self._runs):
            if len(self._runs) <= self.max_runs and total <= self.max_bytes:
                return
            if run in self._pinned:
                continue
            total -= self._runs.pop(run).nbytes
            self.evicted += 1


def plan_problem(entry: RunEntry | None, robot: RobotConfig,
                 work: GateScratch | None = None) -> tuple[str, str] | None:
    """Why a run must not be uploaded, as ``(code, one line)``; ``None`` when it may.
    ``work``: the gate's scratch arrays to reuse (:class:`~services.plc_gateway.gate.GateScratch`).

    Codes: ``no_plan`` (no joint trajectory or no report seen), ``decode`` (one did not
    decode), ``limits`` (the report has violations or is not ok, or the gate finds a limit
    broken), ``inconsistent`` (the joint trajectory is not the one the report describes, holds
    non-finite values, or a column that does not belong to q)."""
    if entry is None:
        return ErrorCode.NO_PLAN, "no joint trajectory and no report of this run were seen by the gateway"
    if entry.joint_problem:
        return ErrorCode.DECODE, f"the joint trajectory of this run was not usable: {entry.joint_problem}"
    if entry.report_problem:
        return ErrorCode.DECODE, f"the check report of this run was not usable: {entry.report_problem}"
    if entry.joint is None:
        return ErrorCode.NO_PLAN, "no joint trajectory of this run was seen by the gateway"
    if entry.report is None:
        return ErrorCode.NO_PLAN, "no check report of this run was seen by the gateway"
    rep, joint = entry.report, entry.joint
    count = max(int(rep.violation_count), len(rep.violations))
    if not rep.ok or count:
        first = rep.violations[0].message if rep.violations else "report not ok"
        more = f" (and {count - 1} more)" if count > 1 else ""
        return ErrorCode.LIMITS, f"the plan breaks {count or 'a'} limit{'s' if count != 1 else ''}: {first}{more}"
    m, dm, t, q = (np.asarray(a) for a in (joint.m, joint.dm, joint.t, joint.q))
    n = int(t.shape[0]) if t.ndim == 1 else -1
    if n < 1 or m.shape != (n, 5) or dm.shape != (n, 5) or q.shape != (n, 5):
        return ErrorCode.INCONSISTENT, (f"joint trajectory arrays have inconsistent shapes (t {t.shape}, "
                                f"m {m.shape}, dm {dm.shape}, q {q.shape})")
    if n != rep.samples:
        return ErrorCode.INCONSISTENT, f"joint trajectory has {n} samples, the report {rep.samples}"
    if not (np.isfinite(rep.cycle) and np.isclose(rep.cycle, robot.cycle, rtol=1e-9, atol=0.0)):
        return ErrorCode.INCONSISTENT, (f"the report's cycle {rep.cycle!r} s is not the robot's "
                                f"{robot.cycle:g} s")
    if n > 1:
        steps = np.diff(t)
        if not np.allclose(steps, rep.cycle, rtol=1e-6, atol=1e-12):
            k = int(np.argmax(np.abs(steps - rep.cycle)))
            return ErrorCode.INCONSISTENT, (f"sample spacing {steps[k]:.9g} s at sample {k} is not the "
                                    f"report's cycle {rep.cycle:g} s")
    arrays = (("machine position", m), ("machine velocity", dm), ("joint position", q),
              ("joint velocity", joint.dq), ("joint acceleration", joint.ddq), ("joint jerk", joint.dddq))
    for label, arr in arrays:
        arr = np.asarray(arr)
        if arr.shape != (n, 5):
            return ErrorCode.INCONSISTENT, f"{label} array has shape {arr.shape}, expected ({n}, 5)"
        if np.isfinite(np.add.reduce(arr, axis=None)):   # one pass: a NaN or inf makes the sum so
            continue
        bad = ~np.isfinite(arr)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            return ErrorCode.INCONSISTENT, f"A{j + 1} {label} of sample {k} is not finite"
    problem = trajectory_problem(joint, robot, robot.cycle, work)
    return None if problem is None else (problem.code, str(problem))
