"""Segments: the segmenter's output and the timescaler's input.

A segment is one piece of the path with its boundary speeds and TCP limits:
``line`` (S-curve), ``arc`` (S-curve, from rest to rest unless it meets a blend), ``blend``
(quintic law with a mid speed; its geometry is a PH quintic between two lines, a straight piece
of length 2 rho at a collinear corner, or a G2 quintic Bezier where a line meets an arc or two
arcs meet),
``reorient`` (the TCP stays, the wrist turns) and ``ptp`` (a joint move from rest to rest:
a straight line in joint space, :class:`shared.joint_move.JointMove`).  Speeds in m/s, limits
in m/s, m/s^2, m/s^3, wrist angles in rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Literal, cast

import numpy as np

from shared import geometry as geo
from shared.errors import InputError
from shared.joint_move import JointMove
from shared.schema import Payload, payload
from shared.settings import PlanSettings


class SegmentKind(StrEnum):
    """What a segment is (the one list of kinds; the wire value is the lower-case string)."""

    LINE = "line"          # a straight line, S-curve speed law
    ARC = "arc"            # a 3-point circular arc, S-curve (from rest to rest unless it meets a blend)
    BLEND = "blend"        # the rounded corner at a point: PH quintic, G2 Bezier (or straight) geometry
    REORIENT = "reorient"  # the TCP stays, the wrist turns
    PTP = "ptp"            # a joint move: all five axes on one S-curve, rest to rest


KINDS = tuple(SegmentKind)
#: the kinds that run an S-curve between speeds at their ends (a line; an arc that meets a blend)
PIECES = (SegmentKind.LINE, SegmentKind.ARC)


def meets_blend(segments: tuple[Segment, ...] | list[Segment], k: int) -> bool:
    """Whether segment k (a line or an arc) meets a blend at an end, so that it runs at speed
    there: the segment before it is a blend, or the one after is the blend at its end point."""
    seg = segments[k]
    before = segments[k - 1] if k > 0 else None
    after = segments[k + 1] if k + 1 < len(segments) else None
    return (before is not None and before.kind == SegmentKind.BLEND) or (
        after is not None and after.kind == SegmentKind.BLEND and after.point == seg.point)


_GEOMETRY: dict[str, Any] = {"line": geo.Line, "arc": geo.Arc, "ph_blend": geo.PHBlend, "g2_blend": geo.G2Blend,
                             "joint": JointMove}


# --------------------------------------------------------------------------- wire records
# The typed records of a Segments message (shared.plan_messages); the fields are those of the
# geometry's ``to_dict`` and of :meth:`Segment.to_dict`, so that :meth:`SegmentRecord.segment`
# rebuilds bit for bit what the segmenter made, through the checks of :meth:`Segment.from_dict`.

@payload
class LineGeometry(Payload):
    """A :class:`shared.geometry.Line`: ``start``, ``end`` (3,) [m]."""

    type: Literal["line"] = "line"
    start: list[float]
    end: list[float]


@payload
class ArcGeometry(Payload):
    """A :class:`shared.geometry.Arc`: ``center`` (3,) [m], ``radius`` [m], ``u`` / ``v`` (3,)
    unit vectors (centre to start, tangent at the start), ``sweep`` [rad]."""

    type: Literal["arc"] = "arc"
    center: list[float]
    radius: float
    u: list[float]
    v: list[float]
    sweep: float


@payload
class PHBlendGeometry(Payload):
    """A :class:`shared.geometry.PHBlend`: ``corner`` (3,) [m], ``n_in`` / ``n_out`` (3,) unit
    directions of the arriving / leaving line, ``rho`` [m]."""

    type: Literal["ph_blend"] = "ph_blend"
    corner: list[float]
    n_in: list[float]
    n_out: list[float]
    rho: float


@payload
class G2BlendGeometry(Payload):
    """A :class:`shared.geometry.G2Blend`: the control points ``p0`` .. ``p5`` (3,) [m] of the
    quintic Bezier blend where a line meets an arc or two arcs meet."""

    type: Literal["g2_blend"] = "g2_blend"
    p0: list[float]
    p1: list[float]
    p2: list[float]
    p3: list[float]
    p4: list[float]
    p5: list[float]


@payload
class JointGeometry(Payload):
    """A :class:`shared.joint_move.JointMove`: joints ``q_start`` / ``q_end`` (5,) [rad] and
    the TCP positions ``start`` / ``end`` (3,) [m] they reach."""

    type: Literal["joint"] = "joint"
    q_start: list[float]
    q_end: list[float]
    start: list[float]
    end: list[float]


_RECORDS: dict[str, type[LineGeometry] | type[ArcGeometry] | type[PHBlendGeometry] | type[G2BlendGeometry]
               | type[JointGeometry]] = {
    "line": LineGeometry, "arc": ArcGeometry, "ph_blend": PHBlendGeometry, "g2_blend": G2BlendGeometry,
    "joint": JointGeometry}


@payload
class SegmentRecord(Payload):
    """One segment on the wire (:class:`Segment` of the segmenter): index, kind, name,
    geometry (a record per geometry kind; nil for a reorientation), the point it arrives at,
    speeds [m/s] and limits [m/s, m/s^2, m/s^3], position [m] and wrist angles [rad] of a
    reorientation, whether its speeds are fixed, and a blend's relative slow-down p (nil: none)."""

    index: int
    kind: SegmentKind
    name: str
    geometry: LineGeometry | ArcGeometry | PHBlendGeometry | G2BlendGeometry | JointGeometry | None
    point: int
    v_start: float
    v_end: float
    v_mid: float
    v_max: float
    a_max: float
    j_max: float
    position: list[float] | None = None
    q_from: list[float] | None = None
    q_to: list[float] | None = None
    fixed_speed: bool = True
    slow_down: float | None = None

    @classmethod
    def of(cls, seg: Segment) -> SegmentRecord:
        d = seg.to_dict()
        g = d.pop("geometry")
        return cls(**d, geometry=None if g is None else _RECORDS[g["type"]](**g))

    def segment(self) -> Segment:
        """The segment, through the checks of :meth:`Segment.from_dict` (InputError naming the
        segment and the field)."""
        return Segment.from_dict(self.to_plain())


def geometry_to_dict(g: Any) -> dict[str, Any] | None:
    if g is None:
        return None
    for name, cls in _GEOMETRY.items():
        if type(g) is cls:
            return {"type": name, **g.to_dict()}
    raise TypeError(f"unknown geometry {type(g).__name__}")


def geometry_from_dict(d: dict[str, Any] | None) -> Any:
    if d is None:
        return None
    if not isinstance(d, dict):
        raise InputError(f"geometry must be a map, got {type(d).__name__}")
    d = dict(d)
    kind = d.pop("type", None)
    if kind not in _GEOMETRY:
        raise InputError(f"unknown geometry type {kind!r}")
    return _GEOMETRY[kind].from_dict(d)


@dataclass(frozen=True)
class Segment:
    """One path segment.

    ``point``: index of the user point the segment arrives at (for a blend: the corner point);
    ``v_start`` / ``v_end``: TCP speed at the ends [m/s]; ``v_mid``: blend mid speed [m/s];
    ``position``: (3,) the TCP position for ``reorient``; ``q_from`` / ``q_to``: (q4, q5) [rad]
    for ``reorient``; ``slow_down``: a blend's relative slow-down p (thesis 3.32, v_mid =
    (1 - p) v_start, kept when the planner chooses the entry speed), None: none.
    """

    index: int
    kind: SegmentKind
    name: str
    geometry: Any
    point: int
    v_start: float
    v_end: float
    v_mid: float
    v_max: float
    a_max: float
    j_max: float
    position: tuple[float, float, float] | None = None
    q_from: tuple[float, float] | None = None
    q_to: tuple[float, float] | None = None
    fixed_speed: bool = True
    slow_down: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.kind, SegmentKind):  # "line" and the like: the enum member
            object.__setattr__(self, "kind", SegmentKind(self.kind))

    @property
    def length(self) -> float:
        return 0.0 if self.geometry is None else float(self.geometry.length)

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index, "kind": self.kind.value, "name": self.name,
            "geometry": geometry_to_dict(self.geometry), "point": self.point,
            "v_start": self.v_start, "v_end": self.v_end, "v_mid": self.v_mid,
            "v_max": self.v_max, "a_max": self.a_max, "j_max": self.j_max,
            "position": None if self.position is None else list(self.position),
            "q_from": None if self.q_from is None else list(self.q_from),
            "q_to": None if self.q_to is None else list(self.q_to),
            "fixed_speed": self.fixed_speed, "slow_down": self.slow_down,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Segment:
        """The segment of a plain form (a ``Segments`` message): strict, raises InputError naming
        the segment and field (a missing or mistyped field, a NaN or inf, an unknown kind, a
        reorientation without its position and angles, another kind without geometry)."""
        if not isinstance(d, dict):
            raise InputError(f"segment: must be a map, got {type(d).__name__}")
        label = f"segment {_short(d.get('index', '?'))}"
        try:
            kind = d["kind"]
            if kind not in KINDS:
                raise InputError(f"{label}: kind {_short(kind)} is not one of {', '.join(KINDS)}")
            name = d["name"]
            if not isinstance(name, str):
                raise InputError(f"{label}: name must be a str, got {type(name).__name__}")
            seg = cls(
                index=_index(d["index"], label, "index"), kind=kind, name=name,
                geometry=geometry_from_dict(d["geometry"]), point=_index(d["point"], label, "point"),
                **{k: _number(d[k], label, k) for k in ("v_start", "v_end", "v_mid", "v_max", "a_max", "j_max")},
                position=cast("tuple[float, float, float] | None",
                              _vector(d.get("position"), 3, label, "position")),
                q_from=cast("tuple[float, float] | None", _vector(d.get("q_from"), 2, label, "q_from")),
                q_to=cast("tuple[float, float] | None", _vector(d.get("q_to"), 2, label, "q_to")),
                fixed_speed=bool(d.get("fixed_speed", True)),
                slow_down=None if d.get("slow_down") is None else _number(d["slow_down"], label, "slow_down"),
            )
        except KeyError as exc:
            raise InputError(f"{label}: missing field {exc}") from None
        except InputError:
            raise
        except (TypeError, ValueError) as exc:
            raise InputError(f"{label}: bad field: {exc}") from None
        if kind == SegmentKind.REORIENT and None in (seg.position, seg.q_from, seg.q_to):
            raise InputError(f"{label}: a reorientation needs position, q_from and q_to")
        if kind != SegmentKind.REORIENT and seg.geometry is None:
            raise InputError(f"{label}: a {kind} needs its geometry")
        if (kind == SegmentKind.PTP) != isinstance(seg.geometry, JointMove):
            raise InputError(f"{label}: a {kind} {'needs' if kind == SegmentKind.PTP else 'cannot have'} a "
                             "joint geometry")
        return seg


def _short(value: Any) -> str:
    text = repr(value) if isinstance(value, (str, int, float, bool, type(None))) else type(value).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def _index(value: Any, label: str, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(f"{label}: {field} must be a non-negative int, got {_short(value)}")
    return value


def _number(value: Any, label: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{label}: {field} must be a number, got {_short(value)}")
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not math.isfinite(out):
        raise InputError(f"{label}: {field} must be finite, got {_short(value)}")
    return out


def _vector(value: Any, n: int, label: str, field: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise InputError(f"{label}: {field} must be a list of {n} numbers, got {_short(value)}")
    return tuple(_number(x, label, f"{field}[{i}]") for i, x in enumerate(value))


@payload
class Keyframe(Payload):
    """A wrist orientation the user defined at a point: index ``point``, (q4, q5) [rad]; a
    record of the Segments message as it is."""

    point: int
    q4: float
    q5: float


@dataclass(frozen=True)
class SegmentPlan:
    """The segmenter's output: segments in path order, the wrist keyframes, the resolved settings
    and the names of the points (for messages)."""

    segments: tuple[Segment, ...]
    keyframes: tuple[Keyframe, ...]
    settings: PlanSettings
    point_names: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"segments": [s.to_dict() for s in self.segments],
                "keyframes": [[k.point, k.q4, k.q5] for k in self.keyframes],
                "settings": self.settings.to_dict(), "point_names": list(self.point_names)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SegmentPlan:
        """The plan of a plain form (a ``Segments`` message): strict, raises InputError.  Besides
        each segment's own checks: at least one segment, in path order (``index`` = position),
        point indices of segments and keyframes within ``point_names``, finite keyframe angles,
        resolved settings (every limit and the cycle given)."""
        if not isinstance(d, dict):
            raise InputError(f"segment plan: must be a map, got {type(d).__name__}")
        for key, kind in (("segments", list), ("keyframes", list), ("settings", dict), ("point_names", list)):
            if key not in d:
                raise InputError(f"segment plan: missing field {key!r}")
            if not isinstance(d[key], kind):
                raise InputError(f"segment plan: {key} must be a {'map' if kind is dict else 'list'}, "
                                 f"got {type(d[key]).__name__}")
        names = d["point_names"]
        if not all(isinstance(n, str) for n in names):
            raise InputError("segment plan: point_names must be strs")
        if not d["segments"]:
            raise InputError("segment plan: no segments")
        segments = tuple(Segment.from_dict(s) for s in d["segments"])
        for i, seg in enumerate(segments):
            if seg.index != i:
                raise InputError(f"segment plan: segment {i} has index {seg.index}")
            if seg.point >= len(names):
                raise InputError(f"segment {i}: point {seg.point} is not one of the {len(names)} points")
        keyframes = []
        for i, k in enumerate(d["keyframes"]):
            label = f"keyframe {i}"
            if not isinstance(k, list) or len(k) != 3:
                raise InputError(f"segment plan: {label} must be [point, q4, q5], got {_short(k)}")
            point = _index(k[0], label, "point")
            if point >= len(names):
                raise InputError(f"segment plan: {label}: point {point} is not one of the {len(names)} points")
            keyframes.append(Keyframe(point=point, q4=_number(k[1], label, "q4"), q5=_number(k[2], label, "q5")))
        settings = PlanSettings.from_dict(d["settings"])
        if None in (settings.v_max, settings.a_max, settings.j_max, settings.cycle):
            raise InputError("segment plan: settings must give v_max, a_max, j_max and cycle")
        return cls(segments, tuple(keyframes), settings, tuple(names))

    def positions(self) -> np.ndarray:
        """(M, 3) start position of every segment [m]."""
        return np.array([s.position if s.geometry is None else s.geometry.start for s in self.segments])
