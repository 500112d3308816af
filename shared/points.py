"""The points file: one row per point (thesis Tables 4.1-4.2).

Columns ``name,x,y,z,rho,arc,q4,q5,v,v_blend`` in m, m, m, m, 0/1, deg, deg, m/s, m/s, plus the
optional ``p`` (the thesis's relative slow-down of a blend, 0..1: v_mid = (1 - p) v_entry, eq.
3.32; exclusive with ``v_blend``), the
optional ``v_max,a_max,j_max`` (m/s, m/s^2, m/s^3) that override the TCP limits for the segments
arriving at that point, ``frame``: the work-object frame ``x,y,z`` are given in (blank: the
base frame; shared/frames.py), defined by ``# frame:`` comment lines or a frames file,
``move``: how the robot gets to the point (:class:`MoveKind`: ``lin`` the default, ``circ`` the
arc flag, ``ptp`` a joint move), and ``axis_x,axis_y,axis_z``: the direction of the tool's axis
(in the point's frame, any length) in place of q4 / q5, solved for them by :func:`orient`
(shared/tools.py).  A comment line ``# limits: v_max=0.05 a_max=0.2 j_max=0.4``
gives the TCP limits the file is meant for (:func:`limits_line`; the command line's options
win over it, the robot's limits cap both).
Only ``x,y,z`` are required; a blank cell means "not given".  Inside, q4 / q5 are radians.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path

import numpy as np

from shared.config import RobotConfig
from shared.csvio import Table, parse_table, read_table
from shared.errors import InputError, PointError, shorten
from shared.frames import MAX_FRAMES, NAME, Frame, frame_line, merge, resolve
from shared.schema import Payload, payload
from shared.settings import TCP_LIMITS, FileLimits, check_robot_limit
from shared.tools import AxisUnreachable, solve_axis

REQUIRED = ("x", "y", "z")
#: the longest point name [characters]: a name is shown in every message about its point
MAX_POINT_NAME = 100
#: the unit of each column as the file gives it ("" for none); inside, q4 / q5 are rad
UNITS = {"name": "", "x": "m", "y": "m", "z": "m", "rho": "m", "arc": "0/1", "q4": "deg", "q5": "deg",
         "v": "m/s", "v_blend": "m/s", "p": "", "v_max": "m/s", "a_max": "m/s^2", "j_max": "m/s^3", "frame": "",
         "move": "", "axis_x": "", "axis_y": "", "axis_z": ""}
#: the columns of a tool-axis direction (all three or none; instead of q4 / q5)
AXIS = ("axis_x", "axis_y", "axis_z")


class MoveKind(StrEnum):
    """How the robot gets to a point (the ``move`` column; blank: ``lin``): ``lin`` a straight
    line (blended where the point has a radius), ``circ`` the middle point of a 3-point arc (the
    same as the arc flag), ``ptp`` a joint move from the previous point (every axis on one
    synchronised S-curve; the TCP path is the forward kinematics of a straight line in joint
    space, checked like any other)."""

    LIN = "lin"
    CIRC = "circ"
    PTP = "ptp"


@payload
class Point(Payload):
    """One user point, in the points file, the ``PlanRequest`` message and the segmenter alike
    (one declaration; a nested record on the wire, see docs/messages.md): position [m], blend
    radius [m], arc flag, wrist angles ``q4`` / ``q5`` [rad] (None: not defined here), speeds
    [m/s], ``p`` the relative slow-down of the blend (0..1, None: blank) and TCP limit
    overrides [m/s, m/s^2, m/s^3] (None: blank), ``frame`` the name of the
    work-object frame the position is given in (None: the base frame; the segmenter moves the
    point into the base frame, shared/frames.py), ``move`` how the robot gets here,
    ``axis_x`` / ``axis_y`` / ``axis_z`` the direction of the tool's axis in that frame (None: not
    given; instead of q4 / q5, which the segmenter solves from it: :func:`orient`), ``row`` the
    line of the points file (0 when not from a file).  Construction checks the types and that every
    number is finite, and makes ``arc`` and ``move`` agree (``arc`` is ``move == circ``: a point
    with the arc flag is a ``circ`` move); the cell rules (signs, q4 with q5, the tool axis, name
    length, the arc flag with a ``ptp`` move) are :func:`check_values`."""

    name: str
    x: float
    y: float
    z: float
    rho: float = 0.0
    arc: bool = False
    q4: float | None = None
    q5: float | None = None
    v: float | None = None
    v_blend: float | None = None
    p: float | None = None
    v_max: float | None = None
    a_max: float | None = None
    j_max: float | None = None
    frame: str | None = None
    move: MoveKind = MoveKind.LIN
    axis_x: float | None = None
    axis_y: float | None = None
    axis_z: float | None = None
    row: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.arc and self.move == MoveKind.LIN:
            object.__setattr__(self, "move", MoveKind.CIRC)
        elif self.move == MoveKind.CIRC and not self.arc:
            object.__setattr__(self, "arc", True)

    @property
    def position(self) -> np.ndarray:
        """(3,) [m]"""
        return np.array([self.x, self.y, self.z])

    @property
    def axis(self) -> np.ndarray | None:
        """(3,) the tool-axis direction given (not normalised), or None."""
        if self.axis_x is None or self.axis_y is None or self.axis_z is None:
            return None
        return np.array([self.axis_x, self.axis_y, self.axis_z])

    @property
    def has_orientation(self) -> bool:
        return self.orientation is not None

    @property
    def orientation(self) -> tuple[float, float] | None:
        """``(q4, q5)`` [rad] when both are defined, else None."""
        return None if self.q4 is None or self.q5 is None else (self.q4, self.q5)


#: the columns of the points file: the fields of :class:`Point` but ``row`` (in that order)
COLUMNS = tuple(name for name in Point._specs if name != "row")
OPTIONAL = tuple(name for name in COLUMNS if name not in REQUIRED)
if set(UNITS) != set(COLUMNS):  # pragma: no cover - a column added without its unit
    raise RuntimeError(f"shared.points: UNITS and the Point fields differ: {set(UNITS) ^ set(COLUMNS)}")


def _kind(name: str) -> str:
    if name == "move":
        return "choice"
    described = Point._specs[name].describe().removesuffix(" | None")
    return {"str": "text", "bool": "flag", "float": "number"}[described]


def columns() -> list[dict[str, object]]:
    """The points file's columns for a front end (the console's table and its ``/api/info``),
    in file order: ``name``; ``unit`` as the file gives it; ``optional``; ``kind`` (``text``,
    ``flag``, ``number``, from the Point field's type; ``choice`` for ``move``, with its
    ``choices``); ``limit`` (a TCP limit override, ``v_max`` / ``a_max`` / ``j_max``)."""
    out: list[dict[str, object]] = []
    for c in COLUMNS:
        col: dict[str, object] = {"name": c, "unit": UNITS[c], "optional": c not in REQUIRED, "kind": _kind(c),
                                  "limit": c in TCP_LIMITS}
        if c == "move":
            col["choices"] = [m.value for m in MoveKind]
        out.append(col)
    return out


@dataclass(frozen=True)
class PointTable:
    """The points of a file (or a message), the file's ``# limits:`` line (None: none) and the
    work-object frames its points may name (the file's ``# frame:`` lines and a frames file)."""

    points: tuple[Point, ...]
    source: str = ""
    limits: FileLimits | None = None
    frames: tuple[Frame, ...] = ()

    def with_frames(self, frames: tuple[Frame, ...]) -> PointTable:
        """The table with ``frames`` (a frames file's) defined beside its own (a name defined in
        both is an InputError)."""
        return PointTable(self.points, self.source, self.limits, merge(self.frames, frames))

    def __len__(self) -> int:
        return len(self.points)


LIMITS_LINE = re.compile(r"#\s*limits\s*:(.*)$", re.IGNORECASE)


def limits_line(table: Table) -> FileLimits | None:
    """The file's ``# limits: v_max=0.05 a_max=0.2 j_max=0.4`` comment line: TCP limits [m/s,
    m/s^2, m/s^3] the file is meant for (any of the three; pairs apart by spaces or commas).
    None when there is none; InputError naming the row and the key for a bad or second one."""
    found: FileLimits | None = None
    for row, text in table.comments:
        m = LIMITS_LINE.match(text)
        if m is None:
            continue
        if found is not None:
            raise InputError(f"a second limits line (the first is row {found.row})", path=table.path, row=row)
        values: dict[str, float] = {}
        for item in m.group(1).replace(",", " ").split():
            key, sep, raw = item.partition("=")
            key = key.strip()
            if key not in TCP_LIMITS or not sep:
                raise InputError(f"limits line: {item!r} is not one of "
                                 f"{', '.join(k + '=VALUE' for k in TCP_LIMITS)}", path=table.path, row=row)
            if key in values:
                raise InputError(f"limits line: {key} given twice", path=table.path, row=row, column=key)
            try:
                value = float(raw)
            except ValueError:
                raise InputError(f"limits line: {key}={raw!r} is not a number", path=table.path, row=row,
                                 column=key, value=raw) from None
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"limits line: {key} must be a positive number, got {raw}", path=table.path,
                                 row=row, column=key, value=raw)
            values[key] = value
        if not values:
            raise InputError("limits line: no limits (write e.g. '# limits: v_max=0.05 a_max=0.2 j_max=0.4')",
                             path=table.path, row=row)
        found = FileLimits(**values, path=table.path, row=row)
    return found


def points_from_table(table: Table) -> PointTable:
    """Validate the cells of a points table (types and signs; the planning rules are checked by
    the segmenter) and convert degrees to radians."""
    table.require(*REQUIRED)
    unknown = [c for c in table.header if c not in COLUMNS]
    if unknown:
        raise InputError(f"unknown column {shorten(unknown[0])!r} (the points file has {', '.join(COLUMNS)})",
                         path=table.path, row=1, column=unknown[0])
    if not table.rows:
        raise InputError("no points", path=table.path)
    points = []
    for i in range(len(table.rows)):
        row = table.lines[i]

        def need(col: str) -> float:
            value = table.cell_float(i, col)  # noqa: B023 - called within this iteration
            if value is None:
                raise InputError("empty cell where a number belongs", path=table.path, row=row, column=col)  # noqa: B023 - called within this iteration
            return value

        name = table.rows[i][table.header.index("name")].strip() if "name" in table.header else ""
        name = name or f"P{i + 1}"
        if len(name) > MAX_POINT_NAME:
            raise InputError(f"point name longer than {MAX_POINT_NAME} characters ({len(name)})",
                             path=table.path, row=row, column="name", value=name)
        x, y, z = need("x"), need("y"), need("z")
        rho = table.cell_float(i, "rho") or 0.0
        if rho < 0:
            raise InputError(f"blend radius must not be negative, got {rho}", path=table.path, row=row,
                             column="rho", value=rho)
        arc_v = table.cell_float(i, "arc") or 0.0
        if arc_v not in (0.0, 1.0):
            raise InputError(f"arc flag must be 0 or 1, got {arc_v:g}", path=table.path, row=row,
                             column="arc", value=arc_v)
        q4 = table.cell_float(i, "q4")
        q5 = table.cell_float(i, "q5")
        if (q4 is None) != (q5 is None):
            col = "q5" if q5 is None else "q4"
            raise InputError("q4 and q5 define the orientation together: give both or neither",
                             path=table.path, row=row, column=col)
        move = _move_cell(table, i, row, arc_v == 1.0)
        speeds = {}
        for col in ("v", "v_blend", "v_max", "a_max", "j_max"):
            value = table.cell_float(i, col)
            if value is not None and (value < 0 or (col in ("v_max", "a_max", "j_max") and value == 0)):
                raise InputError(f"must be {'positive' if col in ('v_max', 'a_max', 'j_max') else 'non-negative'},"
                                 f" got {value:g}", path=table.path, row=row, column=col, value=value)
            speeds[col] = value
        slow = table.cell_float(i, "p")
        if slow is not None and not 0.0 <= slow <= 1.0:
            raise InputError(f"the relative slow-down p must be in [0, 1], got {slow:g}", path=table.path, row=row,
                             column="p", value=slow)
        speeds["p"] = slow
        axis = [table.cell_float(i, col) for col in AXIS]
        if any(a is not None for a in axis):
            _check_axis(axis, q4 is not None,
                        lambda msg, col, row=row: InputError(msg, path=table.path, row=row, column=col))
            speeds.update(zip(AXIS, axis))
        frame = table.rows[i][table.header.index("frame")].strip() if "frame" in table.header else ""
        if frame and not NAME.fullmatch(frame):
            raise InputError(f"frame {shorten(frame)!r} is not a frame name (a letter, then letters, digits, _ or -)",
                             path=table.path, row=row, column="frame", value=frame)
        points.append(Point(name=name, x=x, y=y, z=z, rho=rho, arc=arc_v == 1.0,
                            q4=None if q4 is None else math.radians(q4),
                            q5=None if q5 is None else math.radians(q5), frame=frame or None, row=row, move=move,
                            **speeds))
    return PointTable(tuple(points), table.path, limits_line(table), frame_lines(table))


def _check_axis(axis: list[float | None], has_q45: bool, error) -> None:
    """The rules of a tool-axis direction: all three columns or none, not with q4 / q5, not the
    zero vector; ``error(message, column)`` makes the exception to raise."""
    missing = [c for c, a in zip(AXIS, axis) if a is None]
    if missing:
        raise error("axis_x, axis_y and axis_z give the tool's axis direction together: give all three or none",
                    missing[0])
    if has_q45:
        raise error("give the orientation either as q4, q5 or as the tool axis axis_x, axis_y, axis_z, not both",
                    "axis_x")
    if not any(axis):
        raise error("the tool axis (0, 0, 0) is not a direction", "axis_x")


def frame_lines(table: Table) -> tuple[Frame, ...]:
    """The frames of the file's ``# frame: NAME origin=X,Y,Z rpy=RX,RY,RZ`` comment lines
    (:func:`shared.frames.frame_line`); InputError naming the row of a bad one or of a second
    definition of a name."""
    found: list[Frame] = []
    for row, text in table.comments:
        frame = frame_line(text, path=table.path, row=row)
        if frame is None:
            continue
        if any(f.name == frame.name for f in found):
            raise InputError(f"frame {frame.name!r} is defined twice", path=table.path, row=row)
        found.append(frame)
        if len(found) > MAX_FRAMES:
            raise InputError(f"more than {MAX_FRAMES} frame lines", path=table.path, row=row)
    return tuple(found)


def _move_cell(table: Table, i: int, row: int, arc: bool) -> MoveKind:
    """The ``move`` cell of row i (blank: ``circ`` with the arc flag, else ``lin``; case and
    spaces ignored); InputError naming the row for another word or a ``ptp`` / ``lin`` move
    with the arc flag."""
    text = table.rows[i][table.header.index("move")].strip().lower() if "move" in table.header else ""
    if not text:
        return MoveKind.CIRC if arc else MoveKind.LIN
    try:
        move = MoveKind(text)
    except ValueError:
        raise InputError(f"move must be one of {', '.join(m.value for m in MoveKind)} (blank: lin), got "
                         f"{shorten(text)!r}", path=table.path, row=row, column="move", value=text) from None
    if arc and move != MoveKind.CIRC:
        raise InputError(f"the arc flag makes this point the middle of an arc (move circ), not a {move} move",
                         path=table.path, row=row, column="move", value=text)
    return move


def check_values(table: PointTable) -> PointTable:
    """The cell rules of :func:`points_from_table` for points that come from elsewhere (a
    ``PlanRequest`` message): every number finite, ``rho``, ``v``, ``v_blend`` not negative, ``p``
    in [0, 1],
    ``v_max``, ``a_max``, ``j_max`` positive, q4 and q5 given together, the name at most
    MAX_POINT_NAME characters.  Returns ``table``;
    raises :class:`PointError` naming the point and the field."""
    for i, p in enumerate(table.points):
        if len(p.name) > MAX_POINT_NAME:
            raise PointError(p.name, f"name longer than {MAX_POINT_NAME} characters ({len(p.name)})",
                             field="name", index=i)
        for col in ("x", "y", "z", "rho", "q4", "q5", "v", "v_blend", "p", "v_max", "a_max", "j_max", *AXIS):
            value = getattr(p, col)
            if value is None and col not in REQUIRED:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PointError(p.name, f"must be a finite number, got {value!r}", field=col,
                                 value=value, index=i)
            if col in ("rho", "v", "v_blend") and value < 0:
                raise PointError(p.name, f"must be non-negative, got {value:g}", field=col, value=value,
                                 index=i)
            if col == "p" and not 0.0 <= value <= 1.0:
                raise PointError(p.name, f"the relative slow-down p must be in [0, 1], got {value:g}", field=col,
                                 value=value, index=i)
            if col in ("v_max", "a_max", "j_max") and value <= 0:
                raise PointError(p.name, f"must be positive, got {value:g}", field=col, value=value,
                                 index=i)
        if (p.q4 is None) != (p.q5 is None):
            raise PointError(p.name, "q4 and q5 define the orientation together: give both or neither",
                             field="q5" if p.q5 is None else "q4", index=i)
        axis = [getattr(p, c) for c in AXIS]
        if any(a is not None for a in axis):
            _check_axis(axis, p.q4 is not None,
                        lambda msg, col, p=p, i=i: PointError(p.name, msg, field=col, index=i))
        if p.arc and p.move != MoveKind.CIRC:
            raise PointError(p.name, f"the arc flag makes this point the middle of an arc (move circ), not a "
                             f"{p.move} move", field="move", value=str(p.move), index=i)
        if p.frame is not None and not NAME.fullmatch(p.frame):
            raise PointError(p.name, f"{shorten(p.frame)!r} is not a frame name", field="frame", value=p.frame,
                             index=i)
    merge(table.frames)                     # a name defined twice, too many frames
    return table


def in_base(table: PointTable) -> PointTable:
    """The table with every point's position in the base frame (the segmenter's first step): a
    point whose ``frame`` names one of the table's frames is moved by it (its ``frame`` then None),
    a blank frame or ``base`` is already there.  PointError naming the point, field ``frame``,
    for a frame the table does not define.  q4 / q5, speeds and radii are kept (a rigid motion
    keeps lengths, and the arcs' and blends' shapes with them)."""
    if all(p.frame is None for p in table.points):
        return table
    pts = table.points
    moved = resolve([p.frame for p in pts], np.array([[p.x, p.y, p.z] for p in pts]), table.frames,
                    [p.name for p in pts])
    by_name = {f.name: f for f in table.frames}
    out = tuple(p if p.frame is None else _axis_in_base(replace(p, x=float(b[0]), y=float(b[1]), z=float(b[2]),
                                                                frame=None), p.frame, by_name)
                for p, b in zip(pts, moved))
    return PointTable(out, table.source, table.limits, table.frames)


def _axis_in_base(p: Point, name: str, frames: dict[str, Frame]) -> Point:
    """``p`` with its tool axis turned from the frame ``name`` into the base frame (``p`` itself
    when it has none, or the frame is the base)."""
    axis, frame = p.axis, frames.get(name)
    if axis is None or frame is None:
        return p
    ax, ay, az = (float(a) for a in frame.matrix @ axis)
    return replace(p, axis_x=ax, axis_y=ay, axis_z=az)


def orient(table: PointTable, robot: RobotConfig) -> PointTable:
    """The table with every tool-axis direction (base frame: after :func:`in_base`) replaced by
    the wrist angles q4 / q5 that turn the robot's selected tool to it
    (:func:`shared.tools.solve_axis`, within the A4 and A5 position ranges; of two solutions the
    one nearest the previous point's orientation, the first point's reference being (0, 0)).
    PointError naming the point, field ``axis_x``, when no q4 / q5 reaches the direction."""
    if all(p.axis is None for p in table.points):
        return table
    q4_range, q5_range = robot.axes[3].position, robot.axes[4].position
    ref = (0.0, 0.0)
    out = []
    for i, p in enumerate(table.points):
        axis = p.axis
        if axis is not None:
            try:
                q4, q5 = solve_axis(axis, robot.tool, q4_range, q5_range, ref)
            except AxisUnreachable as exc:
                tool = f"tool {robot.tool.name}" if robot.tool is not None else "the default tool"
                raise PointError(p.name, f"no q4 / q5 turns {tool} to the axis "
                                 f"({', '.join(f'{a:g}' for a in axis)}): {exc}", field="axis_x",
                                 value=tuple(float(a) for a in axis), index=i) from None
            p = replace(p, q4=q4, q5=q5, axis_x=None, axis_y=None, axis_z=None)
        if p.orientation is not None:
            ref = p.orientation
        out.append(p)
    return PointTable(tuple(out), table.source, table.limits, table.frames)


def check_robot_limits(table: PointTable, robot: RobotConfig) -> PointTable:
    """Refuse a point's ``v_max`` / ``a_max`` / ``j_max`` above the robot's TCP limit (the rule
    of :func:`shared.settings.check_robot_limit`; :class:`LimitError` naming the point and the
    robot file's value) and the points file's limits line above it.  Returns ``table``."""
    if table.limits is not None:
        table.limits.check_robot(robot)
    for i, p in enumerate(table.points):
        for name in TCP_LIMITS:
            check_robot_limit(robot, name, getattr(p, name), f"point {p.name}, field {name}:", point=p.name,
                              index=i)
    return table


def read_points(path: str | Path) -> PointTable:
    """Read and validate a points CSV file (raises :class:`InputError` naming row and column)."""
    return points_from_table(read_table(path))


def parse_points(text: str, path: str = "<points>") -> PointTable:
    return points_from_table(parse_table(text, path))
