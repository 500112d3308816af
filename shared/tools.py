"""Tool frames: a tool mounted on the flange (A5), its TCP and its axis direction.

The **flange frame** sits at the flange centre (the end of the swivel arm, ``r5`` from the A5
axis).  At ``q4 = q5 = 0`` its axes in base coordinates are ``x_f = (1, 0, 0)``,
``y_f = (0, -1, 0)`` and ``z_f = (0, 0, -1)`` (z out of the flange, along the swivel arm from the
A5 axis: straight down); :data:`FLANGE_AT_ZERO` is that matrix.  The wrist turns it about the
vertical by q4 and about its own ``y_f`` (the A5 axis) by q5:
``R_f(q4, q5) = Rz(q4) R0 Ry(q5) = Rz(q4) Ry(-q5) R0`` (thesis eq. 2.2: q5 > 0 swings the flange
towards ``(cos q4, sin q4, 0)``).

A :class:`Tool` is an ``offset`` t [m] and a rotation (roll-pitch-yaw ``rpy`` [rad], the
convention of :mod:`shared.frames`: ``R_t = Rz Ry Rx``) of the tool frame in the flange frame.
Its TCP is ``p_tcp = p_flange + R_f(q4, q5) t``; the tool's axis is its frame's z axis,
``R_f R_t (0, 0, 1)`` in base coordinates.  A tool of offset ``(0, 0, L)`` is the geometry's
``tool_length = L`` (the TCP on the swivel arm's line).  The kinematics (shared/kinematics.py)
see a tool only through :meth:`Tool.wrist`: the TCP's wrist offset is eq. 2.2 with ``r5``
replaced by ``rho``, q5 by ``q5 + psi`` and a constant sideways term ``w`` along the A5 axis.

Tools are ``[tool.NAME]`` tables of the robot config (``offset = [x, y, z]`` in m, ``rpy = [rx,
ry, rz]`` in rad, :func:`parse_tools`) or of a tools file of such tables only (:func:`read_tools`,
added by ``RobotConfig.with_tools``); ``RobotConfig.with_tool(NAME)`` selects one.
:func:`solve_axis` gives q4 / q5 for a desired tool-axis direction (closed form).
"""
from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import ConfigError, InputError, shorten
from shared.frames import kind_tables, rotation

#: a tool's name: a letter, then letters, digits, ``_`` or ``-`` (at most 64)
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")
#: the flange frame's axes (columns) in base coordinates at q4 = q5 = 0
FLANGE_AT_ZERO = np.diag([1.0, -1.0, -1.0])
#: the most tools one robot config may define
MAX_TOOLS = 64
#: [rad] how far a solved q4 / q5 may lie outside the axis range and still be taken (clipped
#: into it): the rounding of acos / atan2 at a direction on the range's edge
RANGE_SLACK = 1e-9


@dataclass(frozen=True)
class Tool:
    """A tool on the flange: ``offset`` (3,) [m] of its TCP and ``rpy`` (3,) [rad] of its frame,
    both in the flange frame (see the module)."""

    name: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) the tool frame's axes (columns) in the flange frame."""
        return rotation(*self.rpy)

    @property
    def axis(self) -> np.ndarray:
        """(3,) the tool's axis (its frame's z) in the flange frame, unit."""
        return self.rotation[:, 2]

    def link(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP frame in the robot model's ``tool`` link frame (shared/robot_model.py: origin
        the flange, R = Rz(q4) Ry(-q5), the swivel arm along its -z; that is the flange frame
        times R0): translation ``R0 t`` (3,) [m] and rotation ``R0 R_t R0`` (3, 3), so that the
        ``tcp`` link's origin is the TCP and its -z the tool's axis (the default tool's: the
        swivel arm's, as before)."""
        return FLANGE_AT_ZERO @ np.array(self.offset), FLANGE_AT_ZERO @ self.rotation @ FLANGE_AT_ZERO

    def wrist(self, r5: float) -> tuple[float, float, float]:
        """``(rho, psi, w)`` of the TCP for a swivel arm ``r5`` [m]: the TCP seen from the A5
        axis point F at q4 = q5 = 0 is ``b = (0, 0, -r5) + R0 t = (t_x, -t_y, -r5 - t_z)``;
        ``rho = |(b_x, b_z)|`` [m], ``psi = atan2(b_x, -b_z)`` [rad], ``w = b_y`` [m], so that
        ``H - F = (u cos q4 - w sin q4, u sin q4 + w cos q4, -rho cos(q5 + psi))`` with
        ``u = rho sin(q5 + psi)`` (the proof is in docs/kinematics.md, "Tools")."""
        bx, by, bz = self.offset[0], -self.offset[1], -r5 - self.offset[2]
        return math.hypot(bx, bz), math.atan2(bx, -bz), by


def flange_rotation(q4: float, q5: float) -> np.ndarray:
    """``R_f(q4, q5)`` (3, 3): the flange frame's axes (columns) in base coordinates [rad in]."""
    c4, s4, c5, s5 = math.cos(q4), math.sin(q4), math.cos(q5), math.sin(q5)
    rz = np.array([[c4, -s4, 0.0], [s4, c4, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[c5, 0.0, -s5], [0.0, 1.0, 0.0], [s5, 0.0, c5]])      # Ry(-q5)
    return rz @ ry @ FLANGE_AT_ZERO


def tool_axis(q4: float, q5: float, tool: Tool | None) -> np.ndarray:
    """(3,) the tool's axis in base coordinates at wrist angles q4, q5 [rad] (``None``: the
    default tool, whose axis is the flange's z)."""
    axis = np.array([0.0, 0.0, 1.0]) if tool is None else tool.axis
    return flange_rotation(q4, q5) @ axis


def tool_axes(q45: np.ndarray, tool: Tool | None) -> np.ndarray:
    """:func:`tool_axis` of N samples: ``q45`` (N, 2) [rad] -> (N, 3) unit directions."""
    q45 = np.asarray(q45, dtype=float).reshape(-1, 2)
    ax, ay, az = (0.0, 0.0, 1.0) if tool is None else (float(a) for a in tool.axis)
    vx, vy, vz = ax, -ay, -az                         # FLANGE_AT_ZERO @ axis
    c4, s4, c5, s5 = np.cos(q45[:, 0]), np.sin(q45[:, 0]), np.cos(q45[:, 1]), np.sin(q45[:, 1])
    hx = c5 * vx - s5 * vz                            # Ry(-q5)
    out = np.empty((q45.shape[0], 3))
    out[:, 0] = c4 * hx - s4 * vy                     # Rz(q4)
    out[:, 1] = s4 * hx + c4 * vy
    out[:, 2] = s5 * vx + c5 * vz
    return out


class AxisUnreachable(ValueError):
    """No q4 / q5 in the axis ranges turns the tool's axis to the direction asked for; the
    message says why (the angle that would be needed and the range)."""


def _wrap_near(angle: float, ref: float) -> float:
    """``angle + 2 pi k`` nearest to ``ref``."""
    return angle + 2.0 * math.pi * round((ref - angle) / (2.0 * math.pi))


def _in_range(angle: float, lo: float, hi: float) -> float | None:
    """``angle`` (clipped) when within [lo, hi] up to RANGE_SLACK, else None."""
    if lo - RANGE_SLACK <= angle <= hi + RANGE_SLACK:
        return min(max(angle, lo), hi)
    return None


def solve_axis(direction: Sequence[float] | np.ndarray, tool: Tool | None, q4_range: tuple[float, float],
               q5_range: tuple[float, float], ref: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float]:
    """Wrist angles ``(q4, q5)`` [rad] that turn the tool's axis to ``direction`` (3,) (any
    length > 0, base coordinates), within ``q4_range`` / ``q5_range`` [rad]; of several, the one
    nearest ``ref`` (the previous orientation: least ``|dq4| + |dq5|``; of two as near, the one
    of larger q5).

    Closed form: with ``u = R0 a`` (the tool axis at q4 = q5 = 0) and ``d`` the unit direction,
    ``Rz(q4) Ry(-q5) u = d``.  The z component does not depend on q4:
    ``d_z = u_x sin q5 + u_z cos q5 = r cos(q5 - phi)`` with ``r = |(u_x, u_z)|``,
    ``phi = atan2(u_x, u_z)``, so ``q5 = phi +- acos(d_z / r)``; then q4 turns the horizontal
    part ``(u_x cos q5 - u_z sin q5, u_y)`` onto ``(d_x, d_y)``.  Where both are vertical q4 is
    free and stays ``ref[0]``.  Raises :class:`AxisUnreachable` (its message names the angle)
    when ``|d_z| > r`` (no q5 at all) or every root lies outside the ranges."""
    d = np.asarray(direction, dtype=float).reshape(3)
    norm = float(np.linalg.norm(d))
    if not (math.isfinite(norm) and norm > 0.0):
        raise AxisUnreachable(f"the direction {d.tolist()} is not a direction (zero or not finite)")
    d = d / norm
    u = FLANGE_AT_ZERO @ (np.array([0.0, 0.0, 1.0]) if tool is None else tool.axis)
    ux, uy, uz = float(u[0]), float(u[1]), float(u[2])
    r = math.hypot(ux, uz)
    tilt = math.degrees(math.acos(min(1.0, max(-1.0, -float(d[2])))))   # from straight down
    if r < 1e-12:           # the tool's axis lies along the A5 axis: always horizontal
        if abs(float(d[2])) > 1e-9:
            raise AxisUnreachable(f"this tool's axis is along the A5 axis and always horizontal; the direction "
                                  f"is {tilt:.6g} deg from straight down (90 needed)")
        q5_roots = [ref[1]]
    else:
        c = float(d[2]) / r
        if abs(c) > 1.0 + 1e-12:
            lo, hi = math.degrees(math.acos(r)), math.degrees(math.acos(-r))
            raise AxisUnreachable(f"the direction is {tilt:.6g} deg from straight down; this tool's axis "
                                  f"reaches only {180 - hi:.6g} to {180 - lo:.6g} deg from it")
        alpha = math.acos(min(1.0, max(-1.0, c)))
        phi = math.atan2(ux, uz)
        q5_roots = [phi + alpha, phi - alpha]
    found: list[tuple[float, float]] = []
    needed: list[float] = []
    for root in q5_roots:
        for q5_try in (_wrap_near(root, 0.0) + k * 2.0 * math.pi for k in (-1, 0, 1)):
            q5 = _in_range(q5_try, *q5_range)
            if q5 is None:
                if -math.pi < q5_try <= math.pi:
                    needed.append(q5_try)
                continue
            c5, s5 = math.cos(q5), math.sin(q5)
            vx, vy = c5 * ux - s5 * uz, uy
            if math.hypot(vx, vy) < 1e-9 or math.hypot(float(d[0]), float(d[1])) < 1e-9:
                q4_try = ref[0]
            else:
                q4_try = _wrap_near(math.atan2(float(d[1]), float(d[0])) - math.atan2(vy, vx), ref[0])
            for q4_k in (q4_try, q4_try - 2.0 * math.pi, q4_try + 2.0 * math.pi):
                q4 = _in_range(q4_k, *q4_range)
                if q4 is not None:
                    found.append((q4, q5))
                    break
    if not found:
        need = " or ".join(f"{math.degrees(a):.6g}" for a in sorted(set(needed))) or "?"
        raise AxisUnreachable(f"the direction is {tilt:.6g} deg from straight down and needs q5 = {need} deg; "
                              f"A5 reaches {math.degrees(q5_range[0]):.6g} to {math.degrees(q5_range[1]):.6g} deg")
    # nearest ref; of two as near (a straight tool: (q4, q5) and (q4 + pi, -q5)) the larger q5
    return min(found, key=lambda qq: (round(abs(qq[0] - ref[0]) + abs(qq[1] - ref[1]), 9), -qq[1]))


# --------------------------------------------------------------------------- the robot config's tables

def _triple(body: dict[str, Any], key: str, field: str,
            default: tuple[float, float, float]) -> tuple[float, float, float]:
    raw = body.get(key, default)
    ok = isinstance(raw, (list, tuple)) and len(raw) == 3 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in raw)
    if not ok:
        raise ConfigError(f"{field}.{key}", f"must be a list of 3 finite numbers, got {raw!r}", raw)
    return float(raw[0]), float(raw[1]), float(raw[2])


def parse_tools(tables: Any) -> tuple[Tool, ...]:
    """The tools of a robot config's ``[tool.NAME]`` tables (``tables``: the parsed ``tool``
    table), each ``offset = [x, y, z]`` [m] and optionally ``rpy = [rx, ry, rz]`` [rad] in the
    flange frame.  ConfigError naming the dotted field for anything else."""
    if not isinstance(tables, dict):
        raise ConfigError("tool", "must be a table of [tool.NAME] tables")
    if len(tables) > MAX_TOOLS:
        raise ConfigError("tool", f"{len(tables)} tools, at most {MAX_TOOLS}")
    out = []
    for name, body in tables.items():
        field = f"tool.{shorten(name)}"
        if not NAME.fullmatch(name):
            raise ConfigError(field, "not a tool name (a letter, then letters, digits, _ or -, at most 64)", name)
        if not isinstance(body, dict):
            raise ConfigError(field, "must be a table with offset and rpy")
        extra = [k for k in body if k not in ("offset", "rpy")]
        if extra:
            raise ConfigError(f"{field}.{shorten(extra[0])}", "unknown key (a tool has offset, rpy)")
        if "offset" not in body:
            raise ConfigError(f"{field}.offset", "missing (offset = [x, y, z] in m, in the flange frame)")
        out.append(Tool(name=name, offset=_triple(body, "offset", field, (0.0, 0.0, 0.0)),
                        rpy=_triple(body, "rpy", field, (0.0, 0.0, 0.0))))
    return tuple(out)


def parse_tools_file(text: str, path: str = "<tools>") -> tuple[Tool, ...]:
    """The tools of a tools file's text: TOML of ``[tool.NAME]`` tables only, each as in the robot
    config (:func:`parse_tools`: ``offset`` [m], ``rpy`` [rad]).  InputError naming the file and
    the dotted field for anything else."""
    tables = kind_tables(text, path, "tool")
    try:
        return parse_tools(tables)
    except ConfigError as exc:      # the same rules as the robot config's, named in this file
        raise InputError(exc.message.removeprefix("robot config: "), path=path, value=exc.value) from None


def read_tools(path: str | Path) -> tuple[Tool, ...]:
    """The tools of a tools file (:func:`parse_tools_file`); InputError when it cannot be read."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the tools file: {exc}", path=str(path)) from None
    return parse_tools_file(text, str(path))
