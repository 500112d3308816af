"""Robot configuration: a TOML file loaded and validated into frozen dataclasses.

``load_robot(None)`` gives the shipped default, the CIIRC Autonox RL5-1450
(``shared/robots/rl5_1450.toml``).  Every error names the dotted field, e.g.
``robot config: geometry.l2: must be positive, got -1.0``.

Units: metres, radians, seconds.  Joint limits of A5 (velocity, acceleration, jerk) are of the
coupled input shaft ``v5 = coupling_a4 * q4 + gear_a5 * q5``; its position limit is of q5.
"""
from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import ConfigError, DeltaplanError, shorten
from shared.names import InvalidName, validate_name
from shared.tools import Tool, parse_tools

AXES = ("a1", "a2", "a3", "a4", "a5")
DEFAULT_ROBOT = "rl5_1450.toml"


@dataclass(frozen=True)
class Geometry:
    """Kinematic lengths [m] and the joint-zero offset q0 [rad] (thesis Fig. 2.3)."""

    r0: float
    l1: float
    l2: float
    r3: float
    r4: float
    h4: float
    r5: float
    q0: float
    tool_length: float = 0.0
    #: the tool selected (``RobotConfig.with_tool``); None: the default tool, ``tool_length``
    #: along the swivel arm.  A named tool replaces ``tool_length`` (shared/tools.py).
    tool: Tool | None = None

    @property
    def r5_tcp(self) -> float:
        """Distance of the TCP from the A5 axis in the swivel arm's plane [m]: r5 plus the tool
        length, or the selected tool's ``rho`` (:meth:`shared.tools.Tool.wrist`)."""
        if self.tool is None:
            return self.r5 + self.tool_length
        return self.tool.wrist(self.r5)[0]

    @property
    def tool_shift(self) -> tuple[float, float]:
        """``(psi, w)`` of the selected tool (:meth:`shared.tools.Tool.wrist`): the angle [rad]
        added to q5 and the offset [m] along the A5 axis; (0, 0) for the default tool."""
        if self.tool is None:
            return 0.0, 0.0
        _, psi, w = self.tool.wrist(self.r5)
        return psi, w


@dataclass(frozen=True)
class Drives:
    """Gear ratios and the A4-A5 coupling ``v5 = coupling_a4 * q4 + gear_a5 * q5``."""

    gear_arms: float
    gear_a4: float
    gear_a5: float
    coupling_a4: float = 1.0


@dataclass(frozen=True)
class AxisLimits:
    """Limits of one axis: position range [rad], |velocity| [rad/s], |acceleration| [rad/s^2],
    |jerk| [rad/s^3].  For A5 the position is of q5 and the rest of the coupled shaft v5."""

    position: tuple[float, float]
    velocity: float
    acceleration: float
    jerk: float


@dataclass(frozen=True)
class TcpLimits:
    """Cartesian limits of the TCP: speed [m/s], |acceleration| [m/s^2], |jerk| [m/s^3]."""

    velocity: float
    acceleration: float
    jerk: float


@dataclass(frozen=True)
class Box:
    """Axis-aligned blocked box [m]."""

    name: str
    min: tuple[float, float, float]
    max: tuple[float, float, float]


@dataclass(frozen=True)
class WorkZone:
    """Allowed region of point E: inside the sphere and outside every blocked box."""

    sphere_center: tuple[float, float, float]
    sphere_radius: float
    blocked: tuple[Box, ...] = ()

    def blocked_within(self, half: float) -> tuple[Box, ...]:
        """The blocked boxes as a view draws them: each cut to the cube of half side ``half``
        [m] around the sphere's centre (a wall given as 10 m deep is drawn as deep as the view),
        the ones outside that cube left out."""
        c = np.asarray(self.sphere_center, dtype=float)
        out = []
        for box in self.blocked:
            lo, hi = np.maximum(box.min, c - half), np.minimum(box.max, c + half)
            if (hi > lo).all():
                out.append(Box(box.name, tuple(map(float, lo)), tuple(map(float, hi))))  # type: ignore[arg-type]
        return tuple(out)


@dataclass(frozen=True)
class MachineAxis:
    """Affine map of one axis to machine units:
    ``m = unit_factor * (gear * q_axis + coupling * q4) + offset``; ``offset`` in machine units."""

    gear: float
    unit: str = "rad"
    offset: float = 0.0
    coupling: float = 0.0

    @property
    def unit_factor(self) -> float:
        return 180.0 / math.pi if self.unit == "deg" else 1.0


@dataclass(frozen=True)
class RobotConfig:
    name: str
    description: str
    geometry: Geometry
    drives: Drives
    axes: tuple[AxisLimits, ...]
    tcp: TcpLimits
    workzone: WorkZone
    cycle: float
    machine: tuple[MachineAxis, ...]
    source: str = ""
    #: the ``[tool.NAME]`` tables of the file (shared/tools.py); ``with_tool`` selects one
    tools: tuple[Tool, ...] = ()

    @property
    def tool(self) -> Tool | None:
        """The selected tool (None: the default, ``geometry.tool_length``)."""
        return self.geometry.tool

    def with_tools(self, tools: tuple[Tool, ...]) -> RobotConfig:
        """This robot with ``tools`` (a tools file's, shared.tools.read_tools) defined beside its
        own ``[tool.NAME]`` tables; ConfigError naming a tool defined in both, or more than
        MAX_TOOLS in all."""
        from shared.tools import MAX_TOOLS
        own = {t.name for t in self.tools}
        for tool in tools:
            if tool.name in own:
                raise ConfigError(f"tool.{tool.name}", "defined in the robot config and in the tools file", tool.name)
        if len(self.tools) + len(tools) > MAX_TOOLS:
            raise ConfigError("tool", f"{len(self.tools) + len(tools)} tools, at most {MAX_TOOLS}")
        return replace(self, tools=self.tools + tuple(tools))

    def with_tool(self, name: str | None) -> RobotConfig:
        """This robot with the tool ``name`` of its ``[tool.NAME]`` tables selected (None: the
        default tool); ConfigError naming the tool and the defined ones for an unknown name."""
        if name is None:
            return self if self.geometry.tool is None else replace(self, geometry=replace(self.geometry, tool=None))
        if self.geometry.tool is not None and self.geometry.tool.name == name:
            return self
        for tool in self.tools:
            if tool.name == name:
                return replace(self, geometry=replace(self.geometry, tool=tool))
        known = ", ".join(t.name for t in self.tools) or "none"
        raise ConfigError(f"tool.{name}", f"unknown tool (the robot config defines: {known}; a tool is a "
                          "[tool.NAME] table)", name)

    # Convenience arrays, shape (5,), for vectorised checks.
    @property
    def position_min(self) -> np.ndarray:
        return np.array([a.position[0] for a in self.axes])

    @property
    def position_max(self) -> np.ndarray:
        return np.array([a.position[1] for a in self.axes])

    @property
    def velocity_max(self) -> np.ndarray:
        return np.array([a.velocity for a in self.axes])

    @property
    def acceleration_max(self) -> np.ndarray:
        return np.array([a.acceleration for a in self.axes])

    @property
    def jerk_max(self) -> np.ndarray:
        return np.array([a.jerk for a in self.axes])


# --------------------------------------------------------------------------- known keys

_AXIS_KEYS = ("position", "velocity", "acceleration", "jerk")
_MACHINE_KEYS = ("gear", "unit", "offset", "coupling")
#: every key a robot config may hold: a tuple lists a table's keys, a dict its sub-tables, a
#: list ``[keys]`` an array of tables
SCHEMA: dict[str, Any] = {
    "robot": ("name", "description"),
    "geometry": ("r0", "l1", "l2", "r3", "r4", "h4", "r5", "q0", "tool_length"),
    "drives": ("gear_arms", "gear_a4", "gear_a5", "coupling_a4"),
    "axes": dict.fromkeys(AXES, _AXIS_KEYS),
    "tcp": ("velocity", "acceleration", "jerk"),
    "workzone": {"sphere_center": None, "sphere_radius": None, "blocked": [("name", "min", "max")]},
    "plc": ("cycle",),
    "machine": dict.fromkeys(AXES, _MACHINE_KEYS),
    "tool": None,                     # [tool.NAME] tables of any name: shared.tools.parse_tools
}


class UnknownKeyError(ConfigError):
    """A key the robot config does not know (a typo such as ``tool_lenght``): ``field`` is its
    dotted path, ``suggestion`` the nearest valid key (difflib) or ``None``."""

    def __init__(self, dotted: str, suggestion: str | None, valid: tuple[str, ...]) -> None:
        dotted = shorten(dotted)
        hint = (f"did you mean {suggestion!r}?" if suggestion
                else f"valid here: {', '.join(valid)}")
        DeltaplanError.__init__(self, f"robot config: unknown key {dotted!r} ({hint})",
                                field=dotted, value=None, suggestion=suggestion)
        self.field, self.value, self.suggestion = dotted, None, suggestion


def check_known_keys(data: Any, schema: Any = None, path: str = "") -> None:
    """Raise :class:`UnknownKeyError` for the first key of ``data`` that ``schema`` (default
    :data:`SCHEMA`) does not list; tables of the wrong type are left to :func:`parse_robot`."""
    schema = SCHEMA if schema is None else schema
    if not isinstance(data, dict):
        return
    valid = tuple(schema)
    for key, value in data.items():
        full = f"{path}.{key}" if path else str(key)
        if key not in valid:
            near = difflib.get_close_matches(str(key), valid, n=1, cutoff=0.6)
            raise UnknownKeyError(full, near[0] if near else None, valid)
        sub = schema[key] if isinstance(schema, dict) else None
        if isinstance(sub, (tuple, dict)):
            check_known_keys(value, sub if isinstance(sub, dict) else dict.fromkeys(sub), full)
        elif isinstance(sub, list) and isinstance(value, list):
            for i, item in enumerate(value):
                check_known_keys(item, dict.fromkeys(sub[0]), f"{full}[{i}]")


# --------------------------------------------------------------------------- validation helpers

def _get(table: dict[str, Any], key: str, path: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(path.rsplit(".", 1)[0], "must be a table")
    if key not in table:
        raise ConfigError(f"{path}", "missing")
    return table[key]


def _finite(value: int | float) -> float | None:
    """``float(value)``, or None when it is NaN, infinite or an int too large for a float."""
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _num(table: dict[str, Any], key: str, path: str, *, positive: bool = False,
         nonnegative: bool = False, default: float | None = None) -> float:
    full = f"{path}.{key}" if path else key
    if default is not None and key not in table:
        value: Any = default
    else:
        value = _get(table, key, full)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(full, f"must be a number, got {value!r}", value)
    number = _finite(value)
    if number is None:
        raise ConfigError(full, f"must be finite, got {value!r}", value)
    value = number
    if positive and value <= 0:
        raise ConfigError(full, f"must be positive, got {value!r}", value)
    if nonnegative and value < 0:
        raise ConfigError(full, f"must not be negative, got {value!r}", value)
    return value


def _vec3(table: dict[str, Any], key: str, path: str) -> tuple[float, float, float]:
    x, y, z = _vec(table, key, path, 3)
    return x, y, z


def _vec(table: dict[str, Any], key: str, path: str, n: int) -> tuple[float, ...]:
    full = f"{path}.{key}"
    value = _get(table, key, full)
    if not isinstance(value, list) or len(value) != n:
        raise ConfigError(full, f"must be a list of {n} numbers, got {value!r}", value)
    out = []
    for i, v in enumerate(value):
        number = None if isinstance(v, bool) or not isinstance(v, (int, float)) else _finite(v)
        if number is None:
            raise ConfigError(f"{full}[{i}]", f"must be a finite number, got {v!r}", v)
        out.append(number)
    return tuple(out)


def _table(data: dict[str, Any], key: str, path: str = "") -> dict[str, Any]:
    full = f"{path}.{key}" if path else key
    value = _get(data, key, full)
    if not isinstance(value, dict):
        raise ConfigError(full, "must be a table")
    return value


def _range(table: dict[str, Any], key: str, path: str) -> tuple[float, float]:
    lo, hi = _vec(table, key, path, 2)
    if not lo < hi:
        raise ConfigError(f"{path}.{key}", f"empty range [{lo}, {hi}]", (lo, hi))
    return lo, hi


def parse_robot(data: dict[str, Any], source: str = "") -> RobotConfig:
    """Validate a parsed TOML document into a :class:`RobotConfig` (raises :class:`ConfigError`)."""
    check_known_keys(data)
    robot = _table(data, "robot")
    name = _get(robot, "name", "robot.name")
    try:
        validate_name(name, "robot.name")
    except InvalidName as exc:  # the one name rule (shared.names), as a config error
        raise ConfigError("robot.name", exc.message.split(": ", 1)[1], exc.value) from None
    g = _table(data, "geometry")
    lengths: dict[str, Any] = {k: _num(g, k, "geometry", positive=True)
                               for k in ("r0", "l1", "l2", "r3", "r4", "h4", "r5")}
    geometry = Geometry(
        **lengths,
        q0=_num(g, "q0", "geometry"),
        tool_length=_num(g, "tool_length", "geometry", nonnegative=True, default=0.0),
    )
    d = _table(data, "drives")
    drives = Drives(
        gear_arms=_num(d, "gear_arms", "drives", positive=True),
        gear_a4=_num(d, "gear_a4", "drives", positive=True),
        gear_a5=_num(d, "gear_a5", "drives", positive=True),
        coupling_a4=_num(d, "coupling_a4", "drives", default=1.0),
    )
    axes_t = _table(data, "axes")
    axes = []
    for ax in AXES:
        t = _table(axes_t, ax, "axes")
        p = f"axes.{ax}"
        axes.append(AxisLimits(
            position=_range(t, "position", p),
            velocity=_num(t, "velocity", p, positive=True),
            acceleration=_num(t, "acceleration", p, positive=True),
            jerk=_num(t, "jerk", p, positive=True),
        ))
    t = _table(data, "tcp")
    tcp = TcpLimits(*(_num(t, k, "tcp", positive=True) for k in ("velocity", "acceleration", "jerk")))
    w = _table(data, "workzone")
    boxes = []
    blocked = w.get("blocked", [])
    if not isinstance(blocked, list):
        raise ConfigError("workzone.blocked", "must be an array of tables")
    for i, b in enumerate(blocked):
        p = f"workzone.blocked[{i}]"
        if not isinstance(b, dict):
            raise ConfigError(p, "must be a table")
        lo, hi = _vec3(b, "min", p), _vec3(b, "max", p)
        for k in range(3):
            if not lo[k] < hi[k]:
                raise ConfigError(f"{p}.min", f"empty box along {'xyz'[k]}: {lo[k]} >= {hi[k]}")
        boxes.append(Box(name=str(b.get("name", f"box {i}")), min=lo, max=hi))
    workzone = WorkZone(_vec3(w, "sphere_center", "workzone"),
                        _num(w, "sphere_radius", "workzone", positive=True), tuple(boxes))
    plc = _table(data, "plc")
    cycle = _num(plc, "cycle", "plc", positive=True)
    m = _table(data, "machine")
    machine = []
    for ax in AXES:
        t = _table(m, ax, "machine")
        p = f"machine.{ax}"
        unit = t.get("unit", "rad")
        if unit not in ("rad", "deg"):
            raise ConfigError(f"{p}.unit", f"must be 'rad' or 'deg', got {unit!r}", unit)
        gear = _num(t, "gear", p)
        if gear == 0:
            raise ConfigError(f"{p}.gear", "must not be zero", gear)
        machine.append(MachineAxis(gear=gear, unit=unit, offset=_num(t, "offset", p, default=0.0),
                                   coupling=_num(t, "coupling", p, default=0.0)))
    return RobotConfig(name=name, description=str(robot.get("description", "")), geometry=geometry,
                       drives=drives, axes=tuple(axes), tcp=tcp, workzone=workzone, cycle=cycle,
                       machine=tuple(machine), source=source, tools=parse_tools(data.get("tool", {})))


def load_robot(path: str | Path | None = None) -> RobotConfig:
    """Load a robot config; ``None`` gives the shipped default (CIIRC RL5-1450)."""
    if path is None:
        text = resources.files("shared").joinpath("robots", DEFAULT_ROBOT).read_text()
        source = f"default:{DEFAULT_ROBOT}"
    else:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError("file", f"cannot read {str(p)!r}: {exc.strerror}") from None
        except ValueError as exc:  # not UTF-8 (TOML is UTF-8), or a NUL in the path
            raise ConfigError("file", f"cannot read {str(p)!r}: {exc}") from None
        source = str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("file", f"{source}: not valid TOML: {exc}") from None
    except ValueError as exc:  # tomllib lets int()'s error out: an integer of over 4300 digits
        raise ConfigError("file", f"{source}: not valid TOML: {exc}") from None
    except RecursionError:  # arrays or inline tables nested too deeply for tomllib's recursion
        raise ConfigError("file", f"{source}: not valid TOML: arrays or tables nested too deeply") from None
    return parse_robot(data, source)


def default_robot_text() -> str:
    """The shipped default config file, as text (for ``deltaplan`` users to copy and edit)."""
    return resources.files("shared").joinpath("robots", DEFAULT_ROBOT).read_text()
