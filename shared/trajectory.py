"""The sampled TCP trajectory: the timescaler's output and the kinematics' input.

``TcpTrajectory`` holds the samples at t = k * cycle (SI units, wrist angles in rad) and the
segment table, a ``SegmentInfo`` per segment, that the report and the console show.  The
timescaler (``services.timescaler.core``) makes it; the kinematics stage, the console, the
client and the wire adapters read it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.errors import InputError


@dataclass(frozen=True)
class SegmentInfo:
    """What the report says of a segment: times [s], length [m], its TCP limits and the TCP
    speeds it was sampled with [m/s] (``v_start`` / ``v_end`` at its ends, ``v_mid`` in the middle
    of a blend; with ``--fastest`` the chosen ones; ``None`` in messages of earlier versions)."""

    index: int
    name: str
    kind: str
    t_start: float
    t_end: float
    length: float
    v_max: float
    a_max: float
    j_max: float
    v_start: float | None = None
    v_end: float | None = None
    v_mid: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: Any) -> SegmentInfo:
        """A row of the segment table of a plain form (Task and Report messages): strict, raises
        InputError naming the field (fields this version does not know are ignored)."""
        if not isinstance(d, dict):
            raise InputError(f"segment info: must be a map, got {type(d).__name__}")
        out: dict[str, Any] = {}
        optional = ("v_start", "v_end", "v_mid")  # added later: absent (or None) in older messages
        for name in cls.__dataclass_fields__:
            if name in optional and d.get(name) is None:
                continue
            if name not in d:
                raise InputError(f"segment info: missing field {name!r}")
            value = d[name]
            if name == "index":
                ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
            elif name in ("name", "kind"):
                ok = isinstance(value, str)
            else:
                ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and math.isfinite(value))
                value = float(value) if ok else value
            if not ok:
                raise InputError(f"segment info {d.get('index', '?')!r:.40}: bad {name}: {value!r:.40}")
            out[name] = value
        return cls(**out)


class LimitsMeaning:
    """What the TCP acceleration and jerk limits bound: ``VECTOR`` the whole Cartesian vector
    (normal parts included; the default), ``PATH`` the motion along the path (``--path-limits``,
    the thesis's meaning; the robot's own TCP limits still bound the vector)."""

    VECTOR = "vector"
    PATH = "path"
    ALL = (VECTOR, PATH)


@dataclass(frozen=True)
class Adjustment:
    """A value the planner lowered so that every limit holds: ``quantity`` (``v``, ``v_blend``,
    ``v_along``, ``a_along``, ``j_along`` of the segment's motion law, ``duration`` of a wrist
    span), ``given`` and ``used`` in SI units, ``reason`` (the limit that needed it) and a
    one-line ``message``; with ``--strict`` each one is a refusal instead."""

    segment: str
    segment_index: int
    quantity: str
    given: float
    used: float
    reason: str
    message: str

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: Any) -> Adjustment:
        """Strict: InputError naming the field (unknown fields ignored)."""
        if not isinstance(d, dict):
            raise InputError(f"adjustment: must be a map, got {type(d).__name__}")
        out: dict[str, Any] = {}
        for name in cls.__dataclass_fields__:
            if name not in d:
                raise InputError(f"adjustment: missing field {name!r}")
            value = d[name]
            if name == "segment_index":
                ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
            elif name in ("given", "used"):
                ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and math.isfinite(value))
                value = float(value) if ok else value
            else:
                ok = isinstance(value, str)
            if not ok:
                raise InputError(f"adjustment: bad {name}: {value!r:.40}")
            out[name] = value
        return cls(**out)


@dataclass(frozen=True)
class TcpTrajectory:
    """The sampled TCP trajectory.  N samples at t = k * cycle.

    t (N,) [s]; segment (N,) int index into ``segments``; pos, vel, acc, jerk (N, 3) [m, m/s,
    m/s^2, m/s^3]; q45, dq45, ddq45, dddq45 (N, 2) wrist angles q4, q5 and derivatives [rad, rad/s,
    ...]; duration: the continuous trajectory's duration [s] (t[-1] >= duration);
    time_optimal_bound: the least time along the same path without a jerk limit [s] (None: not
    computed); adjustments: what the planner lowered (``Adjustment``); limits: their meaning
    (``LimitsMeaning``); strict: ``--strict`` was asked (every adjustment is then a refusal and
    the trajectory keeps the given values).
    """

    t: np.ndarray
    segment: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    q45: np.ndarray
    dq45: np.ndarray
    ddq45: np.ndarray
    dddq45: np.ndarray
    segments: tuple[SegmentInfo, ...]
    cycle: float
    duration: float
    time_optimal_bound: float | None = None
    adjustments: tuple[Adjustment, ...] = ()
    limits: str = LimitsMeaning.VECTOR
    strict: bool = False

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])
