"""Path primitives parametrised by arc length: :class:`Line`, :class:`Arc`, :class:`PHBlend`,
:class:`G2Blend`.

Common interface (what the timescaler uses), for a primitive ``p``:

``p.length``                    float, m
``p.evaluate(s)``               s: array of arc lengths (any shape, flattened to N; clipped to
                                [0, length]) -> ``(pos, d1, d2, d3)``, each an (N, 3) array: the
                                position and its first three derivatives with respect to ARC
                                LENGTH (d1 the unit tangent, d2 the curvature vector, d3).
                                With a motion law s(t): vel = d1 sdot, acc = d2 sdot^2 + d1 sddot,
                                jerk = d3 sdot^3 + 3 d2 sdot sddot + d1 sdddot.
``p.start``, ``p.end``          (3,) arrays (read-only)
``p.start_tangent()``, ``p.end_tangent()``   (3,) unit tangents
``p.curvature(s)``              (N,) curvature |d2|
``p.max_curvature``             float, 1/m
``p.to_dict()`` / ``cls.from_dict(d)``  plain floats and lists; the round trip is bit-exact
                                (the fields are stored as given and every derived quantity is
                                recomputed by the same deterministic code).  ``to_dict`` carries
                                a ``"type"`` key ("line", "arc", "ph_blend", "g2_blend"); ``from_dict``
                                accepts the dict with or without it.

All arrays are float64; all evaluation is vectorised (no per-sample Python loops).  Units: SI.
Errors: a primitive that cannot be built raises :class:`shared.errors.GeometryError`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from shared.bezier import QuinticBezier
from shared.errors import GeometryError
from shared.ph import CHUNK, PHQuinticBlend

__all__ = ["PathPrimitive", "Line", "Arc", "PHBlend", "G2Blend", "primitive_from_dict", "cross3",
           "POINT_TOL", "COLLINEAR_TOL", "STRAIGHT_TOL", "REVERSAL_TOL", "UNIT_TOL"]

POINT_TOL = 1e-12       # m (scaled by max(1, |coordinates|)): two points closer are the same point
COLLINEAR_TOL = 1e-9    # three points with |(E-D) x (F-D)| <= this * (longest side)^2 are collinear
STRAIGHT_TOL = 1e-9     # rad: a corner turning less than this is straight through (no blend)
REVERSAL_TOL = 1e-9     # rad: a corner turning more than pi minus this is a full reversal
UNIT_TOL = 1e-12        # | |n| - 1 | allowed for a stored unit vector


# --------------------------------------------------------------------------- helpers
def _vec3(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise GeometryError(f"{name} must be a 3-vector of numbers, got {value!r}", value=value) from None
    if arr.shape != (3,):
        raise GeometryError(f"{name} must be a 3-vector, got shape {arr.shape}", value=value)
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name} must be finite, got {arr.tolist()}", value=arr.tolist())
    arr.flags.writeable = False
    return arr


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (3,) -> (3,): the same floating-point operations as
    ``np.cross`` (a1 b2 - a2 b1, ...), without its general-shape overhead (~20 us a call)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _float(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise GeometryError(f"{name} must be a number, got {value!r}", value=value) from None
    if not math.isfinite(out):
        raise GeometryError(f"{name} must be finite, got {out!r}", value=out)
    return out


def _unit(value: np.ndarray, name: str) -> np.ndarray:
    norm = float(np.linalg.norm(value))
    if not norm > 0:
        raise GeometryError(f"{name} is a zero vector", value=value.tolist())
    out = value / norm
    out.flags.writeable = False
    return out


def _check_unit(value: np.ndarray, name: str) -> None:
    if abs(float(np.linalg.norm(value)) - 1.0) > UNIT_TOL:
        raise GeometryError(f"{name} must be a unit vector, |{name}| = {float(np.linalg.norm(value))!r}",
                            value=value.tolist())


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


def _same_point_tol(*points: np.ndarray) -> float:
    scale = max(1.0, max(float(np.max(np.abs(p))) for p in points))
    return POINT_TOL * scale


class PathPrimitive:
    """Base of the path primitives: the shared interface, equality by value, dict helpers."""

    TYPE: ClassVar[str] = ""
    _FIELDS: ClassVar[tuple[str, ...]] = ()

    length: float

    # subclasses implement evaluate, curvature, max_curvature, start/end, tangents
    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def motion(self, s: Any, sd: np.ndarray, sdd: np.ndarray, sddd: np.ndarray,
               out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration and jerk (each (N, 3) [m, m/s, m/s^2, m/s^3]) of a
        motion along the primitive with arc length ``s`` (N,) [m] and its time derivatives
        ``sd, sdd, sddd`` (N,): the chain rule vel = d1 sd, acc = d2 sd^2 + d1 sdd,
        jerk = d3 sd^3 + 3 d2 sd sdd + d1 sddd on :meth:`evaluate`.  ``out``: four (N, 3)
        arrays to write into (returned), e.g. slices of the whole trajectory's arrays."""
        p, d1, d2, d3 = self.evaluate(s)
        sd_, sdd_, sddd_ = sd[:, None], sdd[:, None], sddd[:, None]
        res = (p, d1 * sd_, d2 * sd_ ** 2 + d1 * sdd_, d3 * sd_ ** 3 + 3.0 * d2 * sd_ * sdd_ + d1 * sddd_)
        if out is None:
            return res
        for o, r in zip(out, res):
            o[...] = r
        return out

    def _s(self, s: Any) -> np.ndarray:
        arr = np.asarray(s, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{type(self).__name__}.evaluate: arc lengths must be finite")
        return np.clip(arr, 0.0, self.length)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE}
        for name in self._FIELDS:
            value = getattr(self, name)
            out[name] = [float(x) for x in value] if isinstance(value, np.ndarray) else float(value)
        return out

    @classmethod
    def _fields_from_dict(cls, d: Any) -> dict[str, Any]:
        if not isinstance(d, dict):
            raise GeometryError(f"{cls.__name__}.from_dict needs a dict, got {type(d).__name__}")
        kind = d.get("type", cls.TYPE)
        if kind != cls.TYPE:
            raise GeometryError(f"{cls.__name__}.from_dict: type {kind!r} is not {cls.TYPE!r}", value=kind)
        missing = [k for k in cls._FIELDS if k not in d]
        extra = sorted(set(d) - set(cls._FIELDS) - {"type"})
        if missing or extra:
            raise GeometryError(f"{cls.__name__}.from_dict: missing fields {missing}, unknown fields {extra}")
        return {k: d[k] for k in cls._FIELDS}

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(self.to_dict()))


# --------------------------------------------------------------------------- line
@dataclass(frozen=True, eq=False)
class Line(PathPrimitive):
    """Straight segment from ``start`` to ``end`` (thesis 3.1-3.3).

    X(s) = (1 - s/L) start + (s/L) end, so X(0) and X(L) are exactly the end points.
    """

    start: np.ndarray
    end: np.ndarray
    length: float = field(init=False, repr=False)
    direction: np.ndarray = field(init=False, repr=False)

    TYPE: ClassVar[str] = "line"
    _FIELDS: ClassVar[tuple[str, ...]] = ("start", "end")

    def __post_init__(self) -> None:
        start = _vec3(self.start, "line start")
        end = _vec3(self.end, "line end")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        delta = end - start
        length = float(np.linalg.norm(delta))
        if not math.isfinite(length):  # finite end points 1e308 apart: the length overflows
            raise GeometryError(f"line from {start.tolist()} to {end.tolist()} is too long: its length "
                                "overflows", value=end.tolist())
        if length <= _same_point_tol(start, end):
            raise GeometryError(f"line has zero length: start == end == {start.tolist()}",
                                value=start.tolist())
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "direction", _readonly(delta / length))

    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t = self._s(s) / self.length
        n = t.shape[0]
        pos = np.empty((n, 3))
        self._position(t, pos)
        d1 = np.broadcast_to(self.direction, (n, 3)).copy()
        zero = np.zeros((n, 3))
        return pos, d1, zero, zero.copy()

    def _position(self, t: np.ndarray, out: np.ndarray) -> None:
        """(1 - t) start + t end into out (N, 3), t = s / length (N,): column by column (an
        (N, 1) x (3,) broadcast runs an inner loop of 3 and is 3x slower; the same numbers)."""
        omt = 1.0 - t
        for k in range(3):
            col = out[:, k]
            np.multiply(omt, self.start[k], out=col)
            col += t * self.end[k]

    def motion(self, s: Any, sd: np.ndarray, sdd: np.ndarray, sddd: np.ndarray,
               out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`PathPrimitive.motion` of a line: d2 = d3 = 0, so vel, acc and jerk are the
        direction times sd, sdd, sddd (the same numbers as the general chain rule, up to the
        sign of a zero), without the products with zeros."""
        t = self._s(s) / self.length
        n = t.shape[0]
        if out is None:
            out = tuple(np.empty((n, 3)) for _ in range(4))  # type: ignore[assignment]
        pos, vel, acc, jerk = out  # type: ignore[misc]
        self._position(t, pos)
        for k in range(3):                            # column by column, as _position
            d = float(self.direction[k])
            np.multiply(sd, d, out=vel[:, k])
            np.multiply(sdd, d, out=acc[:, k])
            np.multiply(sddd, d, out=jerk[:, k])
        return out  # type: ignore[return-value]

    def start_tangent(self) -> np.ndarray:
        return self.direction

    def end_tangent(self) -> np.ndarray:
        return self.direction

    def curvature(self, s: Any) -> np.ndarray:
        return np.zeros(self._s(s).shape[0])

    @property
    def max_curvature(self) -> float:
        return 0.0

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Line:
        f = cls._fields_from_dict(d)
        return cls(f["start"], f["end"])


# --------------------------------------------------------------------------- arc
@dataclass(frozen=True, eq=False)
class Arc(PathPrimitive):
    """Circular arc X(s) = center + radius (cos(s/r) u + sin(s/r) v), s in [0, radius * sweep].

    ``u``: unit vector from the centre to the start, ``v``: unit tangent at the start (u . v = 0),
    ``sweep``: swept angle in (0, 2 pi] (rad).  Build it from three points with :meth:`through`.
    """

    center: np.ndarray
    radius: float
    u: np.ndarray
    v: np.ndarray
    sweep: float
    length: float = field(init=False, repr=False)

    TYPE: ClassVar[str] = "arc"
    _FIELDS: ClassVar[tuple[str, ...]] = ("center", "radius", "u", "v", "sweep")

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3(self.center, "arc center"))
        object.__setattr__(self, "u", _vec3(self.u, "arc u"))
        object.__setattr__(self, "v", _vec3(self.v, "arc v"))
        radius = _float(self.radius, "arc radius")
        sweep = _float(self.sweep, "arc sweep")
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "sweep", sweep)
        if not radius > 0:
            raise GeometryError(f"arc radius must be positive, got {radius!r}", value=radius)
        if not 0 < sweep <= 2 * math.pi:
            raise GeometryError(f"arc sweep must be in (0, 2 pi], got {sweep!r}", value=sweep)
        _check_unit(self.u, "arc u")
        _check_unit(self.v, "arc v")
        if abs(float(self.u @ self.v)) > UNIT_TOL:
            raise GeometryError("arc u and v must be orthogonal", value=float(self.u @ self.v))
        object.__setattr__(self, "length", radius * sweep)

    @classmethod
    def through(cls, p_start: Any, p_via: Any, p_end: Any) -> Arc:
        """The arc from ``p_start`` through ``p_via`` to ``p_end`` (thesis 3.1.2, corrected).

        If ``p_start == p_end`` it is the full circle with diameter start-via (thesis 3.15-3.16):
        centre the midpoint, the circle's plane chosen so that the tangent at the start is
        horizontal, i.e. the normal w is the unit vector perpendicular to the diameter with the
        largest z component (the circle runs counter-clockwise seen from above, about w); for a
        vertical diameter (where the thesis' formula gives w = 0) the start tangent is +y.
        Raises GeometryError for start == via, via == end, or three collinear distinct points.
        """
        d = _vec3(p_start, "arc start")
        e = _vec3(p_via, "arc via point")
        f = _vec3(p_end, "arc end")
        tol = _same_point_tol(d, e, f)
        de = float(np.linalg.norm(e - d))
        ef = float(np.linalg.norm(f - e))
        df = float(np.linalg.norm(f - d))
        if de <= tol:
            raise GeometryError(f"arc start and via point coincide at {d.tolist()}", value=d.tolist())
        if ef <= tol:
            raise GeometryError(f"arc via point and end coincide at {e.tolist()}", value=e.tolist())
        if df <= tol:
            center = 0.5 * (d + e)
            radius = 0.5 * de
            a = (d - e) / de                      # unit, centre -> start
            # w = unit(z - a_z a) = (-a_z a_x, -a_z a_y, r_h^2) / r_h with r_h = hypot(a_x, a_y)
            # (thesis 3.16 up to scale, without its 1/a_z), and b = w x a = (-a_y, a_x, 0) / r_h:
            # horizontal, computed without cancellation for any a that is not exactly vertical
            r_h = math.hypot(float(a[0]), float(a[1]))
            if r_h > 0.0:
                b = np.array([-a[1] / r_h, a[0] / r_h, 0.0])
            else:                                 # vertical diameter: every b is horizontal
                b = np.array([0.0, 1.0, 0.0])
            return cls(center, radius, a, b, 2 * math.pi)
        a_vec = e - d
        b_vec = f - d
        cross = cross3(a_vec, b_vec)
        longest = max(de, ef, df)
        if float(np.linalg.norm(cross)) <= COLLINEAR_TOL * longest * longest:
            raise GeometryError(f"arc points are collinear, no circle through them: {d.tolist()}, "
                                f"{e.tolist()}, {f.tolist()}", value=[d.tolist(), e.tolist(), f.tolist()])
        n = cross / np.linalg.norm(cross)         # D -> E -> F runs counter-clockwise about n
        ux = a_vec / de
        vy = cross3(n, ux)
        ex = de
        fy = float(b_vec @ vy)                    # > 0
        h = float(b_vec @ (f - e)) / (2.0 * fy)   # = ((fx - ex/2)^2 + fy^2 - (ex/2)^2) / (2 fy)
        center = d + (0.5 * ex) * ux + h * vy
        radius = math.hypot(0.5 * ex, h)
        u = (d - center) / radius
        u = u / np.linalg.norm(u)
        v = cross3(n, u)
        v = v - (v @ u) * u
        v = v / np.linalg.norm(v)
        rf = f - center
        theta_e = math.atan2(float((e - center) @ v), float((e - center) @ u)) % (2 * math.pi)
        theta_f = math.atan2(float(rf @ v), float(rf @ u)) % (2 * math.pi)
        if theta_f <= theta_e:   # only by rounding when the end is a hair before the start
            theta_f = 2 * math.pi
        return cls(center, radius, u, v, theta_f)

    def part(self, s0: float, s1: float) -> Arc:
        """The same circle from arc length ``s0`` to ``s1`` (0 <= s0 < s1 <= length) [m]: the
        arc cut by the blends at its ends.  GeometryError for an empty or reversed range."""
        if not 0.0 <= s0 < s1 <= self.length * (1 + 1e-15):
            raise GeometryError(f"arc part [{s0:.6g}, {s1:.6g}] m is not within the arc's length "
                                f"{self.length:.6g} m", value=s1)
        theta = s0 / self.radius
        c, sn = math.cos(theta), math.sin(theta)
        u = c * self.u + sn * self.v
        v = c * self.v - sn * self.u
        u = u / np.linalg.norm(u)
        v = v - (v @ u) * u
        v = v / np.linalg.norm(v)
        return Arc(self.center, self.radius, u, v, min((s1 - s0) / self.radius, 2 * math.pi))

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the arc's plane; the arc runs counter-clockwise about it."""
        return _readonly(cross3(self.u, self.v))

    @property
    def start(self) -> np.ndarray:
        return _readonly(self.center + self.radius * self.u)

    @property
    def end(self) -> np.ndarray:
        return _readonly(self.evaluate(np.array([self.length]))[0][0])

    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        theta = self._s(s) / self.radius
        c = np.cos(theta)
        sn = np.sin(theta)
        n = theta.shape[0]
        pos, tangent, d2, d3 = (np.empty((n, 3)) for _ in range(4))
        k = 1.0 / self.radius
        for j in range(3):                                # column by column (no inner loop of 3)
            radial = c * self.u[j] + sn * self.v[j]       # unit, centre -> point
            tangent[:, j] = c * self.v[j] - sn * self.u[j]
            pos[:, j] = self.center[j] + self.radius * radial
            d2[:, j] = -k * radial
            d3[:, j] = -(k * k) * tangent[:, j]
        return pos, tangent, d2, d3

    def start_tangent(self) -> np.ndarray:
        return self.v

    def end_tangent(self) -> np.ndarray:
        return _readonly(self.evaluate(np.array([self.length]))[1][0])

    def curvature(self, s: Any) -> np.ndarray:
        return np.full(self._s(s).shape[0], 1.0 / self.radius)

    @property
    def max_curvature(self) -> float:
        return 1.0 / self.radius

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Arc:
        f = cls._fields_from_dict(d)
        return cls(f["center"], f["radius"], f["u"], f["v"], f["sweep"])


# --------------------------------------------------------------------------- PH blend
@dataclass(frozen=True, eq=False)
class PHBlend(PathPrimitive):
    """PH quintic corner blend (thesis 3.3, corrected; docs/ph-blend.md).

    Starts at ``corner - rho n_in`` tangent to ``n_in``, ends at ``corner + rho n_out`` tangent to
    ``n_out``, zero curvature at both ends, curvature symmetric about the middle (maximum
    there), inside the triangle (start, corner, end), in the plane of n_in and n_out.
    ``n_in`` / ``n_out``: unit directions of travel on the arriving / leaving line.  Build it
    with :meth:`at_corner` (which normalises the directions); the fields are stored as given.

    Frame: the planar curve (first line along +y, turning toward +x) is placed by the proper
    rotation R = [e_x, n_in, e_x x n_in] (det +1), with e_x the unit component of n_out
    orthogonal to n_in, so the blend turns toward the leaving line.
    """

    corner: np.ndarray
    n_in: np.ndarray
    n_out: np.ndarray
    rho: float
    length: float = field(init=False, repr=False)
    turn_angle: float = field(init=False, repr=False)
    curve: PHQuinticBlend = field(init=False, repr=False)
    rotation: np.ndarray = field(init=False, repr=False)

    TYPE: ClassVar[str] = "ph_blend"
    _FIELDS: ClassVar[tuple[str, ...]] = ("corner", "n_in", "n_out", "rho")

    def __post_init__(self) -> None:
        corner = _vec3(self.corner, "blend corner")
        n_in = _vec3(self.n_in, "blend n_in")
        n_out = _vec3(self.n_out, "blend n_out")
        rho = _float(self.rho, "blend rho")
        object.__setattr__(self, "corner", corner)
        object.__setattr__(self, "n_in", n_in)
        object.__setattr__(self, "n_out", n_out)
        object.__setattr__(self, "rho", rho)
        if not rho > 0:
            raise GeometryError(f"blend radius rho must be positive, got {rho!r}", value=rho)
        _check_unit(n_in, "n_in")
        _check_unit(n_out, "n_out")
        # half turning angle without cancellation: cos h = |n_in + n_out|/2, sin h = |n_out - n_in|/2
        ch = 0.5 * float(np.linalg.norm(n_in + n_out))
        sh = 0.5 * float(np.linalg.norm(n_out - n_in))
        r = math.hypot(ch, sh)
        ch, sh = ch / r, sh / r
        turn = 2.0 * math.atan2(sh, ch)
        if turn < STRAIGHT_TOL:
            raise GeometryError(f"collinear corner (straight through, turning angle {turn:.3g} rad): no "
                                f"blend is needed; plan a straight segment of length 2 rho = {2 * rho:g} m",
                                value=turn)
        if turn > math.pi - REVERSAL_TOL:
            raise GeometryError(f"full reversal at the corner (turning angle pi - {math.pi - turn:.3g} rad): "
                                f"a blend cannot turn back on itself", value=turn)
        # e_x: unit component of n_out orthogonal to n_in, from the small difference vector
        ref = n_out - n_in if float(n_in @ n_out) >= 0.0 else n_out + n_in
        w = ref - float(ref @ n_in) * n_in
        w = w - float(w @ n_in) * n_in
        ex = w / np.linalg.norm(w)
        ez = cross3(ex, n_in)
        ez = ez / np.linalg.norm(ez)
        rotation = np.column_stack([ex, n_in, ez])
        curve = PHQuinticBlend.for_corner(rho, ch, sh)
        object.__setattr__(self, "turn_angle", turn)
        object.__setattr__(self, "curve", curve)
        object.__setattr__(self, "rotation", _readonly(rotation))
        object.__setattr__(self, "_plane", _readonly(np.ascontiguousarray(rotation[:, :2].T)))  # (2, 3)
        object.__setattr__(self, "length", curve.length)
        object.__setattr__(self, "_start", _readonly(corner - rho * n_in))
        object.__setattr__(self, "_end", _readonly(corner + rho * n_out))

    @classmethod
    def at_corner(cls, corner: Any, n_in: Any, n_out: Any, rho: float) -> PHBlend:
        """The blend of the corner where the path arrives along ``n_in`` and leaves along ``n_out``
        (any non-zero vectors; they are normalised) at distance ``rho`` from the corner.

        Raises GeometryError for rho <= 0, a zero direction, a straight-through corner (turning
        angle < STRAIGHT_TOL: the caller plans a straight piece of length 2 rho) or a full
        reversal (turning angle > pi - REVERSAL_TOL)."""
        a = _unit(_vec3(n_in, "blend n_in"), "blend n_in")
        b = _unit(_vec3(n_out, "blend n_out"), "blend n_out")
        return cls(corner, a, b, rho)

    # ----------------------------------------------------------------- interface
    @property
    def start(self) -> np.ndarray:
        """corner - rho n_in (exactly; evaluate(0) gives the same point)."""
        return self._start  # type: ignore[attr-defined]

    @property
    def end(self) -> np.ndarray:
        """corner + rho n_out (evaluate(length) agrees to rounding, ~1e-16 relative)."""
        return self._end  # type: ignore[attr-defined]

    def start_tangent(self) -> np.ndarray:
        return self.n_in

    def end_tangent(self) -> np.ndarray:
        return self.n_out

    @property
    def control_points(self) -> np.ndarray:
        """Bezier control points P0..P5 in space, (6, 3)."""
        return _readonly(self._start + self.curve.control_points @ self._plane)  # type: ignore[attr-defined]

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the blend plane, e_x x n_in (the third column of the rotation)."""
        return self.rotation[:, 2]

    def gamma(self, s: Any) -> np.ndarray:
        """Curve parameter gamma in [0, 1] at arc length s (safeguarded Newton, see shared.ph)."""
        return self.curve.gamma(self._s(s))

    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Planar curve (shared.ph) placed in space: X = start + x e_x + y n_in, likewise the
        derivatives.  Computed in blocks of ph.CHUNK samples so that the temporaries stay in
        cache; every element depends only on its own s (bit-for-bit, whatever the batch)."""
        s = self._s(s)
        n = s.shape[0]
        ex, ey = self._plane  # type: ignore[attr-defined]
        start = self._start  # type: ignore[attr-defined]
        out = tuple(np.empty((n, 3)) for _ in range(4))
        for i0 in range(0, n, CHUNK):
            block = slice(i0, i0 + CHUNK)
            for j, (o, (x, y)) in enumerate(zip(out, self.curve.evaluate_components(s[block]))):
                # x e_x + y e_y (+ start), column by column: the numbers of the outer products
                # x (N,) x e_x (3,), without their slow inner loop of 3
                for k in range(3):
                    col = o[block, k]
                    np.multiply(x, ex[k], out=col)
                    col += y * ey[k]
                    if j == 0:
                        col += start[k]
        return out  # type: ignore[return-value]

    def motion(self, s: Any, sd: np.ndarray, sdd: np.ndarray, sddd: np.ndarray,
               out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`PathPrimitive.motion` of the blend: the planar derivatives placed in space and
        the chain rule applied column by column, straight into ``out`` (the same numbers as
        :meth:`evaluate` followed by the general chain rule, without the (N, 3) temporaries)."""
        s = self._s(s)
        n = s.shape[0]
        if out is None:
            out = tuple(np.empty((n, 3)) for _ in range(4))  # type: ignore[assignment]
        pos, vel, acc, jerk = out  # type: ignore[misc]
        ex, ey = self._plane  # type: ignore[attr-defined]
        start = self._start  # type: ignore[attr-defined]
        for i0 in range(0, n, CHUNK):
            b = slice(i0, i0 + CHUNK)
            (px, py), (x1, y1), (x2, y2), (x3, y3) = self.curve.evaluate_components(s[b])
            v1, v2, v3 = sd[b], sdd[b], sddd[b]
            v1_2, v1_3 = v1 ** 2, v1 ** 3
            for k in range(3):
                col = pos[b, k]
                np.multiply(px, ex[k], out=col)
                col += py * ey[k]
                col += start[k]
                d1 = x1 * ex[k]
                d1 += y1 * ey[k]
                d2 = x2 * ex[k]
                d2 += y2 * ey[k]
                d3 = x3 * ex[k]
                d3 += y3 * ey[k]
                np.multiply(d1, v1, out=vel[b, k])                   # vel = d1 sd
                col = acc[b, k]                                      # acc = d2 sd^2 + d1 sdd
                np.multiply(d2, v1_2, out=col)
                col += d1 * v2
                col = jerk[b, k]                                     # jerk = d3 sd^3 + 3 d2 sd sdd + d1 sddd
                np.multiply(d3, v1_3, out=col)
                d2 *= 3.0
                d2 *= v1
                d2 *= v2
                col += d2
                d1 *= v3
                col += d1
        return out  # type: ignore[return-value]

    def curvature(self, s: Any) -> np.ndarray:
        return self.curve.curvature_at(self.gamma(s))

    @property
    def max_curvature(self) -> float:
        return self.curve.max_curvature

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PHBlend:
        f = cls._fields_from_dict(d)
        return cls(f["corner"], f["n_in"], f["n_out"], f["rho"])


# --------------------------------------------------------------------------- G2 blend
#: the speed factors lambda (|r'| at the ends over the chord) the G2 blend chooses among
G2_FACTORS = tuple(0.5 + 0.05 * k for k in range(21))
#: samples of the checks of a G2 blend candidate (within rho of the corner, regular)
G2_SAMPLES = 401


@dataclass(frozen=True, eq=False)
class G2Blend(PathPrimitive):
    """Quintic Bezier corner blend where a line meets an arc or two arcs meet (docs/ph-blend.md,
    "G2 blend"): G2 at both ends, i.e. position, unit tangent and curvature VECTOR of the piece
    it leaves and of the piece it joins.  ``p0..p5``: the control points (3,) [m], stored as
    given; build it with :meth:`joining`.  Arc length by quadrature (shared.bezier)."""

    p0: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    p3: np.ndarray
    p4: np.ndarray
    p5: np.ndarray
    length: float = field(init=False, repr=False)
    curve: QuinticBezier = field(init=False, repr=False)

    TYPE: ClassVar[str] = "g2_blend"
    _FIELDS: ClassVar[tuple[str, ...]] = ("p0", "p1", "p2", "p3", "p4", "p5")

    def __post_init__(self) -> None:
        for name in self._FIELDS:
            object.__setattr__(self, name, _vec3(getattr(self, name), f"blend {name}"))
        cp = np.array([getattr(self, n) for n in self._FIELDS])
        if float(np.linalg.norm(cp[1] - cp[0])) <= 0.0 or float(np.linalg.norm(cp[5] - cp[4])) <= 0.0:
            raise GeometryError("G2 blend: a zero tangent at an end (p1 = p0 or p5 = p4)", value=cp.tolist())
        curve = QuinticBezier(cp)
        sig = curve.sigma(np.linspace(0.0, 1.0, G2_SAMPLES))
        if not (np.all(np.isfinite(sig)) and float(sig.min()) > 1e-9 * float(sig.max())):
            raise GeometryError("G2 blend: the curve is not regular (its parametric speed vanishes)",
                                value=float(sig.min()))
        object.__setattr__(self, "curve", curve)
        object.__setattr__(self, "length", curve.length)
        object.__setattr__(self, "_kmax", float(curve.curvature_grid().max()))

    @staticmethod
    def control_points(p_a: np.ndarray, t_a: np.ndarray, k_a: np.ndarray, p_b: np.ndarray, t_b: np.ndarray,
                       k_b: np.ndarray, speed: float) -> np.ndarray:
        """(6, 3) control points of the quintic with r(0) = p_a, r'(0) = speed t_a,
        r''(0) = speed^2 k_a, r(1) = p_b, r'(1) = speed t_b, r''(1) = speed^2 k_b (t unit
        tangents, k curvature vectors, k . t = 0): then the curvature vector at each end is k."""
        b1 = p_a + (speed / 5.0) * t_a
        b2 = 2.0 * b1 - p_a + (speed * speed / 20.0) * k_a
        b4 = p_b - (speed / 5.0) * t_b
        b3 = 2.0 * b4 - p_b + (speed * speed / 20.0) * k_b
        return np.array([p_a, b1, b2, b3, b4, p_b])

    @classmethod
    def joining(cls, arriving: Line | Arc, leaving: Line | Arc, corner: Any, rho: float) -> G2Blend:
        """The blend from the end of ``arriving`` to the start of ``leaving`` (the two pieces
        already cut at distance ``rho`` [m] along each from ``corner``, the point where the
        uncut pieces meet): G2 at both ends; of the end speeds G2_FACTORS x chord, the one with
        the least maximum curvature among those whose curve stays within rho of the corner
        (so within rho of the path).  GeometryError for a full reversal or when no candidate
        stays within rho."""
        c = _vec3(corner, "blend corner")
        p_a = np.array(arriving.end, dtype=np.float64)
        p_b = np.array(leaving.start, dtype=np.float64)
        _, d1a, d2a, _ = arriving.evaluate(np.array([arriving.length]))
        _, d1b, d2b, _ = leaving.evaluate(np.array([0.0]))
        t_a, k_a, t_b, k_b = d1a[0], d2a[0], d1b[0], d2b[0]
        turn = math.atan2(float(np.linalg.norm(cross3(t_a, t_b))), float(t_a @ t_b))
        if turn > math.pi - REVERSAL_TOL:
            raise GeometryError(f"full reversal at the corner (turning angle pi - {math.pi - turn:.3g} rad): "
                                "a blend cannot turn back on itself", value=turn)
        chord = float(np.linalg.norm(p_b - p_a))
        if not chord > 0.0:
            raise GeometryError("the blend's ends coincide: the blend radius is too small", value=chord)
        best: tuple[float, np.ndarray] | None = None
        u = np.linspace(0.0, 1.0, G2_SAMPLES)
        for lam in G2_FACTORS:
            cp = cls.control_points(p_a, t_a, k_a, p_b, t_b, k_b, lam * chord)
            curve = QuinticBezier(cp)
            pos, r1, _, _ = curve.derivatives(u)
            sig = np.linalg.norm(r1, axis=1)
            if not float(sig.min()) > 1e-9 * float(sig.max()):
                continue
            if float(np.max(np.linalg.norm(pos - c, axis=1))) > rho * (1.0 + 1e-9):
                continue
            kmax = float(curve.curvature_grid().max())
            if best is None or kmax < best[0]:
                best = (kmax, cp)
        if best is None:
            raise GeometryError(f"no G2 blend within rho = {rho:g} m of the corner here: make rho smaller",
                                value=rho)
        return cls(*best[1])

    @property
    def start(self) -> np.ndarray:
        return self.p0

    @property
    def end(self) -> np.ndarray:
        return self.p5

    def start_tangent(self) -> np.ndarray:
        return _unit(self.p1 - self.p0, "blend start tangent")

    def end_tangent(self) -> np.ndarray:
        return _unit(self.p5 - self.p4, "blend end tangent")

    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.curve.evaluate(self._s(s))

    def curvature(self, s: Any) -> np.ndarray:
        d2 = self.evaluate(s)[2]
        return np.sqrt(np.einsum("ij,ij->i", d2, d2))

    @property
    def max_curvature(self) -> float:
        """Largest curvature on a grid of G2_SAMPLES parameters, 1/m."""
        return self._kmax  # type: ignore[attr-defined]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> G2Blend:
        f = cls._fields_from_dict(d)
        return cls(*(f[n] for n in cls._FIELDS))


_TYPES: dict[str, type[PathPrimitive]] = {"line": Line, "arc": Arc, "ph_blend": PHBlend, "g2_blend": G2Blend}


def primitive_from_dict(d: dict[str, Any]) -> PathPrimitive:
    """Rebuild any primitive from its ``to_dict`` form (dispatch on ``"type"``)."""
    if not isinstance(d, dict) or d.get("type") not in _TYPES:
        kind = d.get("type") if isinstance(d, dict) else None
        raise GeometryError(f"unknown path primitive type {kind!r}", value=kind)
    return _TYPES[d["type"]].from_dict(d)  # type: ignore[attr-defined]
