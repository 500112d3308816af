"""The check report of a plan and its limit violations.

``Report`` is the outcome of the kinematics stage's checks (``shared.trajectory_check.check``),
``Violation`` one limit broken (made by ``shared.checks``).  Their plain forms
(``to_dict`` / ``from_dict``) are the body of a Report message; the gateway, the console, the
client and the timescaler's fastest pass read them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from shared.errors import InputError
from shared.trajectory import Adjustment, LimitsMeaning, SegmentInfo


@dataclass(frozen=True)
class Violation:
    """One limit broken: ``check`` (e.g. ``joint_velocity``), the segment (name and index), the
    worst sample (index and time [s]), the axis (``a1``..``a5``, ``tcp``, ``E``), the value and the
    limit in SI units, and a one-line message."""

    check: str
    segment: str
    segment_index: int
    sample: int
    t: float
    axis: str
    value: float
    limit: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Violation:
        """A violation of a plain form (a Report message): strict, raises InputError naming the
        field (fields this version does not know are ignored)."""
        if not isinstance(d, dict):
            raise InputError(f"violation: must be a map, got {type(d).__name__}")
        out: dict[str, Any] = {}
        for name in cls.__dataclass_fields__:
            if name not in d:
                raise InputError(f"violation: missing field {name!r}")
            value = d[name]
            if name in ("segment_index", "sample"):
                ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
            elif name in ("t", "value", "limit"):
                ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and math.isfinite(value))
                value = float(value) if ok else value
            else:
                ok = isinstance(value, str)
            if not ok:
                raise InputError(f"violation: bad {name}: {value!r:.40}")
            out[name] = value
        return cls(**out)


@dataclass(frozen=True)
class Report:
    """The outcome of a plan: ``ok`` when no limit is broken; ``peaks`` maps each checked
    quantity to its largest magnitude, the limit and the time; ``time_optimal_bound`` the least
    time [s] along the same path under the velocity and acceleration limits without a jerk
    limit (services.timescaler.bound) and ``bound_ratio`` duration / bound (None: unknown)."""

    ok: bool
    robot: str
    duration: float
    cycle: float
    samples: int
    segments: tuple[SegmentInfo, ...]
    violations: tuple[Violation, ...]
    peaks: dict[str, dict[str, float]] = field(default_factory=dict)
    violation_count: int = 0
    time_optimal_bound: float | None = None
    bound_ratio: float | None = None
    adjustments: tuple[Adjustment, ...] = ()
    limits: str = LimitsMeaning.VECTOR

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "robot": self.robot, "duration": self.duration, "cycle": self.cycle,
                "samples": self.samples, "segments": [s.to_dict() for s in self.segments],
                "violations": [v.to_dict() for v in self.violations],
                "violation_count": self.violation_count, "peaks": self.peaks,
                "time_optimal_bound": self.time_optimal_bound, "bound_ratio": self.bound_ratio,
                "adjustments": [a.to_dict() for a in self.adjustments], "limits": self.limits}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Report:
        """The report of a plain form (a Report message): strict, raises InputError naming the
        field (a missing or mistyped field, a NaN or inf)."""
        if not isinstance(d, dict):
            raise InputError(f"report: must be a map, got {type(d).__name__}")
        want = {"ok": bool, "robot": str, "duration": float, "cycle": float, "samples": int,
                "segments": list, "violations": list, "peaks": dict, "violation_count": int}
        got: dict[str, Any] = {"peaks": {}, "violation_count": 0}
        for name, kind in want.items():
            if name not in d:
                if name in got:
                    continue
                raise InputError(f"report: missing field {name!r}")
            value = d[name]
            if kind is float:
                ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and math.isfinite(value))
                value = float(value) if ok else value
            elif kind is int:
                ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
            else:
                ok = isinstance(value, kind)
            if not ok:
                raise InputError(f"report: bad {name}: {value!r:.40}")
            got[name] = value
        peaks = {}
        for key, peak in got["peaks"].items():
            if not (isinstance(key, str) and isinstance(peak, dict) and all(
                    isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) for k, v in peak.items())):
                raise InputError(f"report: bad peaks entry {key!r:.40}: a map of finite numbers expected")
            peaks[key] = {k: float(v) for k, v in peak.items()}
        return cls(ok=got["ok"], robot=got["robot"], duration=got["duration"], cycle=got["cycle"],
                   samples=got["samples"], segments=tuple(SegmentInfo.from_dict(s) for s in got["segments"]),
                   violations=tuple(Violation.from_dict(v) for v in got["violations"]), peaks=peaks,
                   violation_count=got["violation_count"], **_bound_fields(d), **_limit_fields(d))


def _limit_fields(d: dict[str, Any]) -> dict[str, Any]:
    """The optional adjustments (a list of Adjustment maps) and limits meaning of a report's
    plain form (absent in reports of earlier versions; InputError when malformed)."""
    adjustments = d.get("adjustments", [])
    if not isinstance(adjustments, list):
        raise InputError(f"report: bad adjustments: {adjustments!r:.40}")
    limits = d.get("limits", LimitsMeaning.VECTOR)
    if limits not in LimitsMeaning.ALL:
        raise InputError(f"report: bad limits: {limits!r:.40}")
    return {"adjustments": tuple(Adjustment.from_dict(a) for a in adjustments), "limits": limits}


def _bound_fields(d: dict[str, Any]) -> dict[str, Any]:
    """The optional time_optimal_bound and bound_ratio of a report's plain form (None or a
    finite positive number; InputError otherwise)."""
    out: dict[str, float | None] = {}
    for name in ("time_optimal_bound", "bound_ratio"):
        value = d.get(name)
        if value is not None:
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value > 0):
                raise InputError(f"report: bad {name}: {value!r:.40}")
            value = float(value)
        out[name] = value
    return out
