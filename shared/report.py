"""The check report of a plan and its limit violations.

``Report`` *is* the ``Report`` message (``deltaplan.Report/2``; major 1 carried it as an untyped
map ``report``): the outcome of the checks of ``shared.trajectory_check.check``, with its
``violations`` a list of ``Violation`` records (made by ``shared.checks``), each naming its check
by :class:`CheckName`.  The gateway, the console, the client and the timescaler's fastest pass
read it; ``to_dict`` is its report.json form.
"""
from __future__ import annotations

import enum
from dataclasses import field
from typing import Any

from shared.envelope import Message, message
from shared.schema import Payload, payload
from shared.trajectory import Adjustment, LimitsMeaning, SegmentInfo, check_non_negative


class CheckName(enum.StrEnum):
    """The checks of a plan, as a violation names them (the wire value and report.json's is the
    string): the pose (``reach``, ``singular``, the joint rates ``not_evaluated`` over a stretch
    out of reach), the work zone of point E, the joint limits, the TCP limits, and ``strict``
    (a value ``--strict`` kept although the planner would have lowered it)."""

    REACH = "reach"
    SINGULAR = "singular"
    NOT_EVALUATED = "not_evaluated"
    WORKZONE = "workzone"
    JOINT_POSITION = "joint_position"
    JOINT_VELOCITY = "joint_velocity"
    JOINT_ACCELERATION = "joint_acceleration"
    JOINT_JERK = "joint_jerk"
    TCP_VELOCITY = "tcp_velocity"
    TCP_ACCELERATION = "tcp_acceleration"
    TCP_JERK = "tcp_jerk"
    STRICT = "strict"


@payload
class Violation(Payload):
    """One limit broken: ``check`` (a :class:`CheckName`), the segment (name and index), the
    worst sample (index and time [s]), the axis (``a1``..``a5``, ``tcp``, ``E``), the value and the
    limit in SI units (finite), and a one-line message; the indices are non-negative."""

    check: CheckName
    segment: str
    segment_index: int
    sample: int
    t: float
    axis: str
    value: float
    limit: float
    message: str

    def __post_init__(self) -> None:
        super().__post_init__()
        check_non_negative("Violation", "segment_index", self.segment_index)
        check_non_negative("Violation", "sample", self.sample)

    def to_dict(self) -> dict[str, Any]:
        """Its entry in report.json (every field, in order; ``check`` its string)."""
        return self.to_plain()


@payload
class Peak(Payload):
    """The largest magnitude of one checked quantity over a plan: ``value`` |x| and ``limit`` at
    that sample [the quantity's SI unit], ``ratio`` value / limit (0 where the limit is 0) and the
    sample time ``t`` [s]; every field finite and non-negative.  Its report.json form is the map
    ``{"value", "limit", "ratio", "t"}`` (the untyped map of earlier versions, the same on the
    wire)."""

    value: float
    limit: float
    ratio: float
    t: float

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("value", "limit", "ratio", "t"):
            check_non_negative("Peak", name, getattr(self, name))

    def to_dict(self) -> dict[str, float]:
        """Its entry in report.json's ``peaks``."""
        return {"value": self.value, "limit": self.limit, "ratio": self.ratio, "t": self.t}


#: an empty plan's peak (no sample: every field zero)
NO_PEAK = Peak(value=0.0, limit=0.0, ratio=0.0, t=0.0)


@message("Report", 2, kind="report")
class Report(Message):
    """The outcome of a plan, the ``Report`` message: ``ok`` when no limit is broken; the
    envelope's ``robot`` names the robot checked against; ``duration`` and ``cycle`` [s],
    ``samples`` the sample count; ``segments`` the segment table; ``violations`` the first
    violations (root cause first) of ``violation_count``; ``peaks`` maps each checked quantity
    (``tcp_velocity``, ``a1_velocity``, ...) to its :class:`Peak`; ``time_optimal_bound`` the
    least time [s] along the same path under the velocity and acceleration limits without a jerk
    limit (services.timescaler.bound) and ``bound_ratio`` duration / bound (None: unknown; else
    positive); ``adjustments`` what the planner lowered and ``limits`` their meaning."""

    ok: bool
    duration: float
    cycle: float
    samples: int
    segments: list[SegmentInfo]
    violations: list[Violation]
    peaks: dict[str, Peak] = field(default_factory=dict)
    violation_count: int = 0
    time_optimal_bound: float | None = None
    bound_ratio: float | None = None
    adjustments: list[Adjustment] = field(default_factory=list)
    limits: LimitsMeaning = LimitsMeaning.VECTOR

    def __post_init__(self) -> None:
        super().__post_init__()
        check_non_negative("Report", "samples", self.samples)
        check_non_negative("Report", "violation_count", self.violation_count)
        for name in ("time_optimal_bound", "bound_ratio"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise TypeError(f"Report.{name}: must be positive or None, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        """report.json: the fields with the robot's name second (the form of earlier versions)."""
        return {"ok": self.ok, "robot": self.robot, "duration": self.duration, "cycle": self.cycle,
                "samples": self.samples, "segments": [s.to_dict() for s in self.segments],
                "violations": [v.to_dict() for v in self.violations],
                "violation_count": self.violation_count, "peaks": self.peaks_dict(),
                "time_optimal_bound": self.time_optimal_bound, "bound_ratio": self.bound_ratio,
                "adjustments": [a.to_dict() for a in self.adjustments], "limits": str(self.limits)}

    def peaks_dict(self) -> dict[str, dict[str, float]]:
        """``peaks`` in report.json's form: quantity -> ``{"value", "limit", "ratio", "t"}``."""
        return {name: peak.to_dict() for name, peak in self.peaks.items()}

    def peak(self, name: str) -> Peak | None:
        """The peak of one quantity (``tcp_velocity``, ``a1_velocity``, ...), None when the report
        has none for it (a report of an earlier or a foreign planner need not carry every one)."""
        return self.peaks.get(name)
