"""Planning settings: TCP limits and cycle, from the robot config unless overridden.

The rule that no TCP limit asked for may exceed the robot's own lives here
(:func:`check_robot_limit`); :meth:`PlanSettings.resolve` applies it to the settings (so every
entry that plans, in process or in the segmenter stage, refuses them), the segmenter applies it
to each point's ``v_max`` / ``a_max`` / ``j_max`` and the front ends to the points file's
``# limits:`` line (:class:`FileLimits`) before they fill the settings from it.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import PurePath
from typing import Any

from shared.config import AXES, DEFAULT_ROBOT, RobotConfig
from shared.errors import InputError, LimitError, shorten
from shared.schema import Payload, payload

#: the TCP limits a user may set, with the robot file's key under ``[tcp]`` and the unit
TCP_LIMITS = {"v_max": ("velocity", "m/s"), "a_max": ("acceleration", "m/s^2"), "j_max": ("jerk", "m/s^3")}
#: the axis limits a session may set (five values each, A1..A5; A5 of its shaft as in the robot
#: file), with the robot file's key under ``[axes.aN]`` and the unit
AXIS_LIMITS = {"axis_v_max": ("velocity", "rad/s"), "axis_a_max": ("acceleration", "rad/s^2"),
               "axis_j_max": ("jerk", "rad/s^3")}


def axis_limits_problem(name: str, values: Any) -> str | None:
    """What is wrong with the axis limits ``values`` of the setting ``name`` (one of
    AXIS_LIMITS), or None: the rule of :class:`PlanSettings` and of the Task that carries them
    (a list of one positive finite number or None per axis, A1..A5; a shorter or longer list
    would leave axes without a limit)."""
    if isinstance(values, (list, tuple)) and len(values) == len(AXES) and all(
            v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0)
            for v in values):
        return None
    return (f"{name} must be a list of {len(AXES)} positive numbers or nulls (A1..A5; null: the robot's), "
            f"got {shorten(repr(values))}")


def option_name(name: str) -> str:
    """The command line's option of a setting: ``a_max`` -> ``--a-max``."""
    return f"--{name.replace('_', '-')}"


def robot_file(robot: RobotConfig) -> str:
    """The robot file as people know it: the shipped default by its file name, else the path."""
    src = robot.source or ""
    if not src or src.startswith("default:"):
        return src.split(":", 1)[1] if ":" in src else DEFAULT_ROBOT
    return str(PurePath(src))


def check_robot_limit(robot: RobotConfig, name: str, value: float | None, what: str, *,
                      point: str | None = None, index: int | None = None) -> None:
    """The one rule: a TCP limit ``name`` (``v_max``, ``a_max``, ``j_max``) of ``value`` [SI]
    may not exceed the robot's own (``robot.tcp``).  ``what`` starts the message (``--a-max``,
    ``a_max``, ``point B, field a_max:``).  Raises :class:`LimitError` naming the robot file's
    value, e.g. "--a-max 50 m/s^2 is above the robot's TCP limit 10 m/s^2 (tcp.acceleration
    in rl5_1450.toml)"."""
    if value is None:
        return
    attr, unit = TCP_LIMITS[name]
    limit = float(getattr(robot.tcp, attr))
    if value > limit:
        where = robot_file(robot)
        raise LimitError(f"{what} {value:g} {unit} is above the robot's TCP limit {limit:g} {unit} "
                         f"(tcp.{attr} in {where})", field=name, value=float(value), limit=limit,
                         robot_field=f"tcp.{attr}", robot_file=where, point=point, index=index)


def check_robot_axis_limits(robot: RobotConfig, name: str, values: list[float | None] | None, what: str) -> None:
    """The same rule for the axes: each of the five ``values`` of the axis limit ``name``
    (``axis_v_max``, ``axis_a_max``, ``axis_j_max``) [rad/s, rad/s^2, rad/s^3; None: the
    robot's] may not exceed the robot's (``robot.axes``); InputError for a list that is not one
    value per axis.  LimitError naming the axis and the robot file's value, e.g.
    "axis_v_max A2 9 rad/s is above the robot's limit 6 rad/s (axes.a2.velocity in rl5_1450.toml)"."""
    if values is None:
        return
    if len(values) != len(robot.axes):
        raise InputError(f"{what} must give the {len(robot.axes)} axes A1..A{len(robot.axes)} (null: the robot's), "
                         f"got {len(values)} values", column=name, value=values)
    attr, unit = AXIS_LIMITS[name]
    for axis, value, lim in zip(AXES, values, robot.axes):
        limit = float(getattr(lim, attr))
        if value is not None and value > limit:
            where = robot_file(robot)
            raise LimitError(f"{what} {axis.upper()} {value:g} {unit} is above the robot's limit {limit:g} {unit} "
                             f"(axes.{axis}.{attr} in {where})", field=name, value=float(value), limit=limit,
                             robot_field=f"axes.{axis}.{attr}", robot_file=where, index=AXES.index(axis))


@dataclass(frozen=True)
class FileLimits:
    """The TCP limits of a points file's ``# limits: v_max=0.05 a_max=0.2 j_max=0.4`` line
    [m/s, m/s^2, m/s^3] (None: not given); ``path`` and ``row`` (its line) for messages."""

    v_max: float | None = None
    a_max: float | None = None
    j_max: float | None = None
    path: str = ""
    row: int = 0

    def check_robot(self, robot: RobotConfig) -> None:
        """:func:`check_robot_limit` for each limit of the line (LimitError naming the file)."""
        where = ", ".join(p for p in (self.path, f"row {self.row}" if self.row else "") if p)
        for name in TCP_LIMITS:
            check_robot_limit(robot, name, getattr(self, name),
                              f"{where}: limits line {name}" if where else f"limits line {name}")


@payload
class PlanSettings(Payload):
    """TCP limits (m/s, m/s^2, m/s^3) and the PLC cycle (s); None = take the robot's value.
    One declaration: the planner's settings and the ``settings`` record of a ``PlanRequest``
    (docs/messages.md).

    A blank speed is always as fast as every limit allows and a given one is a cap the planner
    lowers where a limit needs it (services.timescaler.planning).  ``strict``: keep the given
    speeds and limits and fail instead of lowering them.  ``path_limits``: a_max / j_max (and the
    points' a / j) bound the motion along the path only, as in the thesis; the robot's own TCP
    and joint limits still bound the whole vector.  ``fastest``: accepted for compatibility, a
    no-op (what ``--fastest`` did is the default).  ``tool``: the name of the robot's tool whose
    TCP the points are for (None: the default tool)."""

    v_max: float | None = None
    a_max: float | None = None
    j_max: float | None = None
    cycle: float | None = None
    fastest: bool = False
    strict: bool = False
    path_limits: bool = False
    #: the robot config's tool (a ``[tool.NAME]`` table) whose TCP the points are for; None:
    #: the default tool (``geometry.tool_length``); shared/tools.py
    tool: str | None = None
    axis_v_max: list[float | None] | None = None
    axis_a_max: list[float | None] | None = None
    axis_j_max: list[float | None] | None = None

    def __post_init__(self) -> None:
        if any(isinstance(v, float) and not math.isfinite(v)
               for name in AXIS_LIMITS if isinstance(getattr(self, name), (list, tuple)) for v in getattr(self, name)):
            super().__post_init__()  # a NaN or inf: the records' rule, NonFiniteError naming the field
        for name in AXIS_LIMITS:
            values = getattr(self, name)
            if values is None:
                continue
            problem = axis_limits_problem(name, values)
            if problem:
                raise InputError(problem, column=name, value=values)
            object.__setattr__(self, name, [None if v is None else float(v) for v in values])
        names = ("v_max", "a_max", "j_max", "cycle")
        if any(isinstance(v, float) and not math.isfinite(v) for v in map(self.__getattribute__, names)):
            super().__post_init__()  # a NaN or inf: the records' rule, NonFiniteError naming the field
        for name in names:
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not value > 0 or value == float("inf")):
                raise InputError(f"{option_name(name)} must be a positive number, got {value!r}",
                                 column=name, value=value)
        super().__post_init__()  # the record's types (an int limit becomes a float)

    def resolved(self, name: str) -> float:
        """The setting ``name`` (``v_max``, ``a_max``, ``j_max``, ``cycle``) of resolved settings
        (:meth:`resolve`; a SegmentPlan's always are), as it is [SI]; a ValueError if None."""
        value = getattr(self, name)
        if value is None:
            raise ValueError(f"settings not resolved: {name} is None (resolve(robot) fills it in)")
        return value

    def check_robot(self, robot: RobotConfig, label: Callable[[str], str] = option_name) -> PlanSettings:
        """Refuse a TCP limit above the robot's (:class:`LimitError`; ``label`` names the setting
        in the message: the option by default, ``str`` for the field).  Returns ``self``."""
        for name in TCP_LIMITS:
            check_robot_limit(robot, name, getattr(self, name), label(name))
        for name in AXIS_LIMITS:
            check_robot_axis_limits(robot, name, getattr(self, name), label(name))
        return self

    def axis_limits(self) -> dict[str, Any]:
        """The session's axis limits by field name (AXIS_LIMITS: a list of five or None), as a Task
        carries them."""
        return {name: getattr(self, name) for name in AXIS_LIMITS}

    def axes_of(self, robot: RobotConfig) -> RobotConfig:
        """``robot`` with the axis limits of these settings (a None the robot's; each at most the robot's:
        :meth:`check_robot` first, LimitError above); ``robot`` itself when none is set.  Every
        stage plans and checks with it, so a session's lower axis limits bound the whole plan."""
        if all(getattr(self, n) is None for n in AXIS_LIMITS):
            return robot
        self.check_robot(robot, label=str)
        axes = list(robot.axes)
        for name, (attr, _unit) in AXIS_LIMITS.items():
            values = getattr(self, name)
            if values is not None:
                axes = [a if v is None else replace(a, velocity=v) if attr == "velocity" else
                        replace(a, acceleration=v) if attr == "acceleration" else replace(a, jerk=v)
                        for a, v in zip(axes, values)]
        return replace(robot, axes=tuple(axes))

    def with_file_limits(self, limits: FileLimits | None) -> PlanSettings:
        """Each TCP limit left None takes the points file's limits line (an explicit setting
        wins); the rest stays None = the robot's."""
        if limits is None:
            return self
        return replace(self, **{n: getattr(self, n) if getattr(self, n) is not None else getattr(limits, n)
                                for n in TCP_LIMITS})

    def resolve(self, robot: RobotConfig) -> PlanSettings:
        """Refuse limits above the robot's (:meth:`check_robot`, naming the field), then fill
        every None from the robot config."""
        self.check_robot(robot, label=str)
        return replace(self,
                       v_max=self.v_max if self.v_max is not None else robot.tcp.velocity,
                       a_max=self.a_max if self.a_max is not None else robot.tcp.acceleration,
                       j_max=self.j_max if self.j_max is not None else robot.tcp.jerk,
                       cycle=self.cycle if self.cycle is not None else robot.cycle)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlanSettings:
        return cls(**{k: data.get(k) for k in ("v_max", "a_max", "j_max", "cycle", *AXIS_LIMITS)},
                   fastest=bool(data.get("fastest", False)), strict=bool(data.get("strict", False)),
                   path_limits=bool(data.get("path_limits", False)), tool=data.get("tool"))
