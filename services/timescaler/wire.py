"""Messages <-> core objects of the timescaler (thin adapter; no Zenoh here)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.codec import DecodeError
from shared.errors import InputError
from shared.plan_messages import Task
from shared.trajectory import Adjustment, LimitsMeaning, SegmentInfo, TcpTrajectory

_ARRAYS = ("t", "segment", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45")


def task_message(task: TcpTrajectory) -> Task:
    extra: dict = {} if task.time_optimal_bound is None else {"time_optimal_bound": task.time_optimal_bound}
    if task.adjustments:
        extra["adjustments"] = [a.to_dict() for a in task.adjustments]
    if task.limits != LimitsMeaning.VECTOR:
        extra["limits"] = task.limits
    if task.strict:
        extra["strict"] = True
    return Task(**{k: getattr(task, k) for k in _ARRAYS}, segments=[s.to_dict() for s in task.segments],
                cycle=task.cycle, duration=task.duration, extra=extra)


def task_from_message(msg: Task) -> TcpTrajectory:
    """The trajectory of a Task message, checked for what the kinematics relies on: finite
    samples, segment indices within the segment table, a positive cycle (DecodeError), and each
    segment table row (InputError, :meth:`SegmentInfo.from_dict`)."""
    arrays: dict[str, Any] = {k: np.asarray(getattr(msg, k)) for k in _ARRAYS}
    for k, a in arrays.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise DecodeError(k, "holds NaN or inf")
    segments = tuple(SegmentInfo.from_dict(s) for s in msg.segments)
    seg = arrays["segment"]
    if seg.size and (int(seg.min()) < 0 or int(seg.max()) >= len(segments)):
        raise DecodeError("segment", f"indices {int(seg.min())}..{int(seg.max())} are not all in the "
                                     f"segment table of {len(segments)}")
    if not (math.isfinite(msg.cycle) and msg.cycle > 0):
        raise DecodeError("cycle", f"must be positive and finite, got {msg.cycle!r}")
    if not (math.isfinite(msg.duration) and msg.duration >= 0):
        raise DecodeError("duration", f"must be non-negative and finite, got {msg.duration!r}")
    return TcpTrajectory(**arrays, segments=segments, cycle=msg.cycle, duration=msg.duration,
                         time_optimal_bound=_bound(msg.extra), **_limit_extra(msg.extra))


def _limit_extra(extra: dict) -> dict:
    """The adjustments, the limits' meaning and the strict flag of a Task's ``extra`` (absent:
    none, the vector meaning, not strict); DecodeError when malformed."""
    adjustments = extra.get("adjustments", [])
    if not isinstance(adjustments, list):
        raise DecodeError("extra.adjustments", f"must be a list, got {type(adjustments).__name__}")
    try:
        parsed = tuple(Adjustment.from_dict(a) for a in adjustments)
    except InputError as exc:
        raise DecodeError("extra.adjustments", str(exc)) from None
    limits = extra.get("limits", LimitsMeaning.VECTOR)
    if limits not in LimitsMeaning.ALL:
        raise DecodeError("extra.limits", f"must be one of {', '.join(LimitsMeaning.ALL)}, got {limits!r:.40}")
    strict = extra.get("strict", False)
    if not isinstance(strict, bool):
        raise DecodeError("extra.strict", f"must be a bool, got {strict!r:.40}")
    return {"adjustments": parsed, "limits": limits, "strict": strict}


def _bound(extra: dict) -> float | None:
    value = extra.get("time_optimal_bound")
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise DecodeError("extra.time_optimal_bound", f"must be a non-negative finite number, got {value!r}")
    return float(value)
