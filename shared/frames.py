"""Work-object frames: points taught relative to a fixture, a pallet or a conveyor.

A :class:`Frame` is a rigid transform of the robot's base frame: the frame's origin ``x, y, z``
[m] in base coordinates and its orientation as roll-pitch-yaw angles ``rx, ry, rz`` [rad]
(extrinsic rotations about the base's x, then y, then z axis: ``R = Rz(rz) Ry(ry) Rx(rx)``, the
columns of ``R`` the frame's axes in base coordinates).  A point given in frame F at ``p_F`` is
at ``p_base = origin + R p_F``.  Only positions move with a frame: q4 / q5 stay the wrist's own
axis angles (docs/planning.md, "Work-object frames").

Frames are defined in a points file's ``# frame:`` comment lines (:func:`frame_line`), in a
frames file (TOML, :func:`read_frames`, ``--frames FILE``), or measured:
:func:`calibrate` builds one from three points touched with the TCP (the origin, a point on the
frame's +x axis, a point in its xy plane with y > 0), as ``deltaplan frame calibrate`` does.
"""
from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from shared.errors import InputError, PointError, shorten
from shared.schema import Payload, payload

#: a frame's name: a letter, then letters, digits, ``_`` or ``-`` (at most 64)
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")
#: the name of the robot's own base frame: a point with this frame (or none) is in base coordinates
BASE = "base"
#: the most frames one request may define (a frames file and the points file's lines together)
MAX_FRAMES = 64
#: the least distance [m] between calibration points, and the least sine of the angle between
#: the x direction and the xy-plane point: below either the frame is not determined
MIN_SPAN = 1e-3
MIN_SINE = 1e-2


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """``Rz(rz) Ry(ry) Rx(rx)`` (3, 3) for roll-pitch-yaw angles [rad]."""
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    return np.array([[cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
                     [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
                     [-sy, cy * sx, cy * cx]])


def rpy(r: np.ndarray) -> tuple[float, float, float]:
    """The roll-pitch-yaw angles ``(rx, ry, rz)`` [rad] of a rotation matrix (3, 3), the inverse of
    :func:`rotation` (ry in [-pi/2, pi/2]; at ry = +-pi/2 the roll is taken as 0)."""
    sy = -float(r[2, 0])
    ry = math.asin(max(-1.0, min(1.0, sy)))
    if abs(sy) < 1.0 - 1e-12:
        return math.atan2(float(r[2, 1]), float(r[2, 2])), ry, math.atan2(float(r[1, 0]), float(r[0, 0]))
    return 0.0, ry, math.atan2(-float(r[0, 1]), float(r[1, 1]))


@payload
class Frame(Payload):
    """A named work-object frame: origin ``x, y, z`` [m] in the base frame, orientation
    ``rx, ry, rz`` [rad] (roll-pitch-yaw, see the module); every number finite.  One
    declaration: the frames of a points table and of a ``PlanRequest`` (docs/messages.md)."""

    name: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not NAME.fullmatch(self.name):
            raise TypeError(f"Frame.name: {shorten(self.name)!r} is not a frame name (a letter, then letters, "
                            "digits, _ or -, at most 64)")
        if self.name == BASE:
            raise TypeError(f"Frame.name: {BASE!r} is the robot's base frame and cannot be redefined")

    @property
    def origin(self) -> np.ndarray:
        """(3,) [m] in base coordinates"""
        return np.array([self.x, self.y, self.z])

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3): the frame's axes (columns) in base coordinates"""
        return rotation(self.rx, self.ry, self.rz)

    def to_base(self, p: np.ndarray) -> np.ndarray:
        """Positions in this frame (..., 3) [m] -> base coordinates (..., 3) [m]."""
        return np.asarray(p, dtype=float) @ self.matrix.T + self.origin

    def from_base(self, p: np.ndarray) -> np.ndarray:
        """Base coordinates (..., 3) [m] -> positions in this frame (..., 3) [m]."""
        return (np.asarray(p, dtype=float) - self.origin) @ self.matrix

    def line(self) -> str:
        """The frame as a points file's comment line (``frame_line`` reads it back; lengths in m
        to 0.1 um, angles in degrees to 1e-6 deg)."""
        o = ",".join(f"{v:.7g}" for v in (self.x, self.y, self.z))
        a = ",".join(f"{math.degrees(v):.9g}" for v in (self.rx, self.ry, self.rz))
        return f"# frame: {self.name} origin={o} rpy={a}"

    def toml(self) -> str:
        """The frame as a table of a frames file (:func:`read_frames` reads it back exactly: every
        number with repr precision)."""
        o = ", ".join(repr(v) for v in (self.x, self.y, self.z))
        a = ", ".join(repr(math.degrees(v)) for v in (self.rx, self.ry, self.rz))
        return f"[frame.{self.name}]\norigin = [{o}]   # m, in the base frame\nrpy = [{a}]   # deg\n"


def calibrate(name: str, origin: Sequence[float], x_point: Sequence[float], xy_point: Sequence[float]) -> Frame:
    """The frame of three measured points [m, base coordinates]: ``origin``, a point on the
    frame's +x axis, a point in its xy plane on the +y side.  x = (x_point - origin) normalised,
    z = x cross (xy_point - origin) normalised, y = z cross x (so the frame is right-handed and
    orthonormal whatever the noise of the points).  InputError naming the point when the points
    are too close (< MIN_SPAN) or nearly in a line (sine < MIN_SINE)."""
    o, px, pxy = (np.asarray(p, dtype=float).reshape(3) for p in (origin, x_point, xy_point))
    for label, p in (("origin", o), ("x point", px), ("xy point", pxy)):
        if not np.isfinite(p).all():
            raise InputError(f"frame {name}: the {label} {p.tolist()} is not three finite numbers")
    dx, dxy = px - o, pxy - o
    for label, d in (("x point", dx), ("xy point", dxy)):
        if float(np.linalg.norm(d)) < MIN_SPAN:
            raise InputError(f"frame {name}: the {label} is {float(np.linalg.norm(d)) * 1e3:.3g} mm from the origin "
                             f"(at least {MIN_SPAN * 1e3:g} mm)")
    ex = dx / np.linalg.norm(dx)
    n = np.cross(ex, dxy)
    sine = float(np.linalg.norm(n)) / float(np.linalg.norm(dxy))
    if sine < MIN_SINE:
        raise InputError(f"frame {name}: the xy point lies on the x axis (sine {sine:.2g} < {MIN_SINE:g}): "
                         "take it well to the side of the x axis")
    ez = n / np.linalg.norm(n)
    ey = np.cross(ez, ex)
    rx, ry, rz = (a + 0.0 for a in rpy(np.column_stack([ex, ey, ez])))     # no -0.0
    return Frame(name=name, x=float(o[0]), y=float(o[1]), z=float(o[2]), rx=rx, ry=ry, rz=rz)


LINE = re.compile(r"#\s*frame\s*:(.*)$", re.IGNORECASE)


def _triple(text: str, what: str, path: str, row: int) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise InputError(f"frame line: {what}={text!r} is not three numbers", path=path, row=row) from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise InputError(f"frame line: {what}={text!r} is not three finite numbers", path=path, row=row)
    return values[0], values[1], values[2]


def frame_line(text: str, *, path: str = "", row: int = 0) -> Frame | None:
    """The frame of a points file's comment line ``# frame: NAME origin=X,Y,Z rpy=RX,RY,RZ``
    (origin in m, angles in degrees; ``rpy`` may be left out: no rotation).  None when the line
    is not a frame line; InputError naming the row for a bad one."""
    m = LINE.match(text)
    if m is None:
        return None
    words = m.group(1).split()
    if not words:
        raise InputError("frame line: no frame (write e.g. '# frame: fixture origin=0.1,0,-0.9 rpy=0,0,30')",
                         path=path, row=row)
    name, values = words[0], {}
    for item in words[1:]:
        key, sep, raw = item.partition("=")
        if key not in ("origin", "rpy") or not sep:
            raise InputError(f"frame line: {shorten(item)!r} is not origin=X,Y,Z or rpy=RX,RY,RZ", path=path, row=row)
        if key in values:
            raise InputError(f"frame line: {key} given twice", path=path, row=row)
        values[key] = _triple(raw, key, path, row)
    if "origin" not in values:
        raise InputError(f"frame line: frame {shorten(name)!r} has no origin=X,Y,Z", path=path, row=row)
    x, y, z = values["origin"]
    rx, ry, rz = (math.radians(a) for a in values.get("rpy", (0.0, 0.0, 0.0)))
    try:
        return Frame(name=name, x=x, y=y, z=z, rx=rx, ry=ry, rz=rz)
    except TypeError as exc:
        raise InputError(f"frame line: {str(exc).removeprefix('Frame.name: ')}", path=path, row=row) from None


def kind_tables(text: str, path: str, kind: str) -> object:
    """The ``[KIND.NAME]`` tables of a TOML file that holds only those (a frames file, a tools
    file): the value under ``kind`` ({} when absent; its type is the caller's to check).
    InputError naming the file for text that is not TOML or for another top-level table."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not TOML: {exc}", path=path) from None
    unknown = [k for k in data if k != kind]
    if unknown:
        raise InputError(f"unknown table {shorten(unknown[0])!r} (a {kind}s file has [{kind}.NAME] tables)",
                         path=path)
    return data.get(kind, {})


def parse_frames(text: str, path: str = "<frames>") -> tuple[Frame, ...]:
    """The frames of a frames file's text: TOML with a table ``[frame.NAME]`` per frame holding
    ``origin = [x, y, z]`` [m] and optionally ``rpy = [rx, ry, rz]`` [deg].  InputError naming
    the file and the dotted field for anything else."""
    tables = kind_tables(text, path, "frame")
    if not isinstance(tables, dict):
        raise InputError("frame: expected [frame.NAME] tables", path=path)
    out = []
    for name, body in tables.items():
        field = f"frame.{shorten(name)}"
        if not isinstance(body, dict):
            raise InputError(f"{field}: expected a table with origin and rpy", path=path)
        extra = [k for k in body if k not in ("origin", "rpy")]
        if extra:
            raise InputError(f"{field}.{shorten(extra[0])}: unknown key (origin, rpy)", path=path)
        vec = {}
        for key in ("origin", "rpy"):
            raw = body.get(key, [0.0, 0.0, 0.0] if key == "rpy" else None)
            if raw is None:
                raise InputError(f"{field}.origin: missing (origin = [x, y, z] in m)", path=path)
            ok = isinstance(raw, list) and len(raw) == 3 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in raw)
            if not ok:
                raise InputError(f"{field}.{key}: expected three finite numbers, got {shorten(repr(raw))}", path=path)
            vec[key] = [float(v) for v in raw]
        try:
            out.append(Frame(name=name, x=vec["origin"][0], y=vec["origin"][1], z=vec["origin"][2],
                             rx=math.radians(vec["rpy"][0]), ry=math.radians(vec["rpy"][1]),
                             rz=math.radians(vec["rpy"][2])))
        except TypeError as exc:
            raise InputError(f"{field}: {str(exc).removeprefix('Frame.name: ')}", path=path) from None
    return tuple(out)


def read_frames(path: str | Path) -> tuple[Frame, ...]:
    """The frames of a frames file (:func:`parse_frames`); InputError when it cannot be read."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the frames file: {exc}", path=str(path)) from None
    return parse_frames(text, str(path))


def merge(*groups: Iterable[Frame]) -> tuple[Frame, ...]:
    """The frames of several sources, in order; a name defined twice is an InputError (a frames
    file and a points file may not both define one frame); more than MAX_FRAMES too."""
    out: dict[str, Frame] = {}
    for group in groups:
        for f in group:
            if f.name in out:
                raise InputError(f"frame {f.name!r} is defined twice")
            out[f.name] = f
    if len(out) > MAX_FRAMES:
        raise InputError(f"{len(out)} frames defined, at most {MAX_FRAMES}")
    return tuple(out.values())


def resolve(names: Sequence[str | None], positions: np.ndarray, frames: Sequence[Frame],
            points: Sequence[str]) -> np.ndarray:
    """Positions (N, 3) [m], each in the frame its ``names`` entry names (None or ``base``: the
    base frame), in base coordinates (N, 3).  PointError naming the point, field ``frame``, for a
    frame that is not defined."""
    by_name = {f.name: f for f in frames}
    out = np.array(positions, dtype=float, copy=True)
    for i, name in enumerate(names):
        if name is None or name == BASE:
            continue
        frame = by_name.get(name)
        if frame is None:
            known = ", ".join(sorted(by_name)) or "none"
            raise PointError(points[i], f"unknown frame {shorten(name)!r} (defined: {known}; the base frame is "
                             f"{BASE!r} or a blank cell)", field="frame", value=name, index=i)
        out[i] = frame.to_base(out[i])
    return out
