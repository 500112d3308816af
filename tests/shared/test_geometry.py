"""Path primitives (shared.geometry): Line, Arc, PHBlend, G2Blend."""
from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from shared.errors import GeometryError
from shared.geometry import Arc, G2Blend, Line, PHBlend, primitive_from_dict

EPS = np.finfo(float).eps
EDGE = 1e-6  # rad: closest tested approach to straight-through / full reversal


# ------------------------------------------------------------------ helpers
def fd1(f, s: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central first difference of f (array-valued) at s."""
    return (-f(s + 2 * h) + 8 * f(s + h) - 8 * f(s - h) + f(s - 2 * h)) / (12 * h)


def fd2(f, s: np.ndarray, h: float) -> np.ndarray:
    return (-f(s + 2 * h) + 16 * f(s + h) - 30 * f(s) + 16 * f(s - h) - f(s - 2 * h)) / (12 * h * h)


def check_derivatives(prim, k_scale: float, rtol: float = 1e-6) -> None:
    """d1, d2, d3 against finite differences of pos (and of d1, d2), away from the clipped ends.

    ``k_scale`` is the natural size of d2 (1/m); d3 is compared in units of k_scale^2.  The
    rounding of pos (relative to the coordinates' size) is added to the tolerance."""
    L = prim.length
    h = 3e-4 * L
    s = np.linspace(3 * h, L - 3 * h, 97)
    pos, d1, d2, d3 = prim.evaluate(s)
    size = float(np.max(np.abs(pos))) + L
    pos_f = lambda x: prim.evaluate(x)[0]  # noqa: E731
    d1_f = lambda x: prim.evaluate(x)[1]  # noqa: E731
    d2_f = lambda x: prim.evaluate(x)[2]  # noqa: E731
    assert np.allclose(fd1(pos_f, s, h), d1, rtol=0, atol=rtol + 20 * EPS * size / h)
    assert np.allclose(fd1(d1_f, s, h), d2, rtol=0, atol=rtol * k_scale + 20 * EPS / h)
    assert np.allclose(fd1(d2_f, s, h), d3, rtol=0, atol=rtol * k_scale ** 2 + 20 * EPS * k_scale / h)
    h2 = 3e-3 * L
    s2 = np.linspace(3 * h2, L - 3 * h2, 31)
    assert np.allclose(fd2(pos_f, s2, h2), prim.evaluate(s2)[2], rtol=0,
                       atol=1e-4 * k_scale + 100 * EPS * size / h2 ** 2)


def check_arc_length_parametrised(prim) -> None:
    """|d pos / ds| = 1 numerically, and scipy's integral of it over [0, L] is L.

    The finite-difference speed carries the rounding of pos (~eps |pos| / h); the quadrature
    tolerance is set to that noise level."""
    L = prim.length
    h = 1e-4 * L
    size = float(np.max(np.abs(prim.evaluate(np.array([0.0, L]))[0]))) + L
    noise = 20 * EPS * size / h
    speed = lambda x: float(np.linalg.norm(fd1(lambda y: prim.evaluate(y)[0], np.array([x]), h)[0]))  # noqa: E731
    total, _ = quad(speed, 2 * h, L - 2 * h, epsabs=0, epsrel=max(1e-12, noise), limit=200)
    assert math.isclose(total + 4 * h, L, rel_tol=1e-8 + noise)
    _, d1, _, _ = prim.evaluate(np.linspace(0, L, 101))
    assert np.allclose(np.linalg.norm(d1, axis=1), 1.0, rtol=0, atol=1e-14)


def round_trip(prim) -> None:
    d = prim.to_dict()
    for value in d.values():
        assert isinstance(value, (str, float)) or (isinstance(value, list) and all(type(x) is float for x in value))
    wire = msgpack.unpackb(msgpack.packb(d), raw=False)
    back = type(prim).from_dict(wire)
    assert back == prim and back.to_dict() == d
    no_type = {k: v for k, v in wire.items() if k != "type"}      # how shared.segments calls it
    assert type(prim).from_dict(no_type) == prim
    assert primitive_from_dict(wire) == prim
    s = np.linspace(-0.1, prim.length * 1.1, 301)
    for a, b in zip(prim.evaluate(s), back.evaluate(s)):
        assert np.array_equal(a, b)
    assert np.array_equal(prim.curvature(s), back.curvature(s))
    assert prim.max_curvature == back.max_curvature and prim.length == back.length


def unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


coord = st.floats(-2.0, 2.0)
points = st.tuples(coord, coord, coord).map(np.array)
directions = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: np.linalg.norm(v) > 0.1).map(unit)
turns = st.one_of(st.floats(EDGE, math.pi - EDGE),
                  st.sampled_from([EDGE, 1e-4, math.pi / 2, math.pi - 1e-4, math.pi - EDGE]))


def corner_directions(n_in: np.ndarray, other: np.ndarray, alpha: float) -> np.ndarray:
    """n_out at turning angle alpha from n_in, toward the direction ``other``."""
    p = other - (other @ n_in) * n_in
    if np.linalg.norm(p) < 1e-3:
        p = np.cross(n_in, [1.0, 0.0, 0.0]) if abs(n_in[0]) < 0.9 else np.cross(n_in, [0.0, 1.0, 0.0])
    p = unit(p)
    return unit(math.cos(alpha) * n_in + math.sin(alpha) * p)


# ------------------------------------------------------------------ Line
def test_line_basics():
    a, b = np.array([0.1, -0.2, 0.3]), np.array([0.4, 0.2, -0.9])
    line = Line(a, b)
    L = float(np.linalg.norm(b - a))
    assert line.length == L
    pos, d1, d2, d3 = line.evaluate(np.array([0.0, L / 2, L]))
    assert np.array_equal(pos[0], a) and np.array_equal(pos[2], b)
    assert np.allclose(pos[1], (a + b) / 2, atol=1e-16)
    assert np.allclose(d1, (b - a) / L, atol=1e-16) and not d2.any() and not d3.any()
    assert np.array_equal(line.start_tangent(), line.end_tangent())
    assert np.array_equal(line.start, a) and np.array_equal(line.end, b)
    assert line.max_curvature == 0.0 and not line.curvature(np.linspace(0, L, 5)).any()
    # clipping and shapes
    pos, *_ = line.evaluate([-1.0, 10.0])
    assert np.array_equal(pos, [a, b])
    assert line.evaluate(0.25)[0].shape == (1, 3)
    with pytest.raises(ValueError):
        line.evaluate([np.nan])
    with pytest.raises((ValueError, AttributeError, TypeError)):
        line.start[0] = 5.0                                     # read-only
    check_derivatives(line, 1.0)
    check_arc_length_parametrised(line)
    round_trip(line)


def test_line_zero_length_is_an_error():
    with pytest.raises(GeometryError, match="zero length"):
        Line([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(GeometryError):
        Line([0, 0, 0], [0, 0, np.inf])
    with pytest.raises(GeometryError):
        Line([0, 0], [0, 1])


@given(a=points, b=points)
@settings(max_examples=50, deadline=None)
def test_line_property(a, b):
    assume(np.linalg.norm(b - a) > 1e-3)
    line = Line(a, b)
    pos, d1, d2, d3 = line.evaluate(np.linspace(0, line.length, 11))
    assert np.array_equal(pos[0], a) and np.array_equal(pos[-1], b)
    assert np.allclose(np.linalg.norm(d1, axis=1), 1.0, atol=1e-15)
    assert np.allclose(np.diff(np.linalg.norm(pos - a, axis=1)), line.length / 10, atol=1e-14)
    round_trip(line)


# ------------------------------------------------------------------ Arc
def inscribed_sweep(d, e, f) -> float:
    """Swept angle of the arc D -> E -> F from the inscribed angle theorem: 2 pi - 2 angle(DEF)."""
    a, b = d - e, f - e
    angle = math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))
    return 2 * math.pi - 2 * angle


def check_arc_through(arc: Arc, d, e, f) -> None:
    scale = max(1.0, float(np.max(np.abs([d, e, f]))))
    tol = 1e-12 * scale * max(1.0, arc.radius)
    for p in (d, e, f):
        assert math.isclose(float(np.linalg.norm(p - arc.center)), arc.radius, rel_tol=1e-12, abs_tol=tol)
    assert np.allclose(arc.start, d, atol=tol, rtol=0)
    assert np.allclose(arc.end, f, atol=tol, rtol=0)
    # the via point lies on the arc strictly between the ends
    rel = e - arc.center
    theta = math.atan2(float(rel @ arc.v), float(rel @ arc.u)) % (2 * math.pi)
    assert 0.0 < theta < arc.sweep
    assert np.allclose(arc.evaluate(np.array([arc.radius * theta]))[0][0], e, atol=tol, rtol=0)
    # the arc and the triangle normal: D -> E -> F runs counter-clockwise about the arc's normal
    assert float(arc.normal @ np.cross(e - d, f - d)) > 0
    assert math.isclose(arc.sweep, inscribed_sweep(d, e, f), rel_tol=1e-9)
    assert math.isclose(arc.length, arc.radius * arc.sweep, rel_tol=1e-15)


@given(d=points, e=points, f=points)
@settings(max_examples=150, deadline=None)
def test_arc_through_three_points(d, e, f):
    sides = [np.linalg.norm(e - d), np.linalg.norm(f - e), np.linalg.norm(f - d)]
    assume(min(sides) > 1e-2)
    assume(np.linalg.norm(np.cross(e - d, f - d)) > 1e-2 * max(sides) ** 2)
    arc = Arc.through(d, e, f)
    check_arc_through(arc, d, e, f)
    _, d1, d2, d3 = arc.evaluate(np.linspace(0, arc.length, 33))
    assert np.allclose(np.linalg.norm(d2, axis=1), 1 / arc.radius, rtol=1e-13)
    assert np.allclose(np.sum(d1 * d2, axis=1), 0, atol=1e-13 / arc.radius)
    assert np.allclose(np.cross(d1, d2) @ arc.normal, 1 / arc.radius, rtol=1e-12)
    round_trip(arc)


@pytest.mark.parametrize("pts", [
    ([0, 0, 0], [1, 1, 0], [2, 0, 0]),          # half circle
    ([1, 0, 0], [0, 1, 0], [0, -1, 0]),         # three quarters
    ([1, 0, 0], [0, 1, 0], [0.999, -0.0447, 0]),  # almost the full circle
    ([1, 0, 0], [0.9995, 0.0316, 0], [0, 1, 0]),  # via close to the start
    ([0.3, 0.2, 0.5], [0.1, -0.4, 0.7], [-0.2, 0.1, 0.2]),
])
def test_arc_cases(pts):
    d, e, f = (np.array(p, float) for p in pts)
    arc = Arc.through(d, e, f)
    check_arc_through(arc, d, e, f)
    check_derivatives(arc, 1 / arc.radius)
    check_arc_length_parametrised(arc)
    assert arc.max_curvature == 1 / arc.radius
    assert np.all(arc.curvature(np.linspace(0, arc.length, 7)) == 1 / arc.radius)
    assert np.allclose(arc.start_tangent(), arc.evaluate(np.array([0.0]))[1][0], atol=0)
    assert np.allclose(arc.end_tangent(), arc.evaluate(np.array([arc.length]))[1][0], atol=0)
    round_trip(arc)


def test_arc_quarter_circle_numbers():
    arc = Arc.through([1, 0, 0], [math.sqrt(0.5), math.sqrt(0.5), 0], [0, 1, 0])
    assert np.allclose(arc.center, 0, atol=1e-15) and math.isclose(arc.radius, 1.0, rel_tol=1e-15)
    assert math.isclose(arc.sweep, math.pi / 2, rel_tol=1e-14)
    assert np.allclose(arc.normal, [0, 0, 1], atol=1e-15)
    assert np.allclose(arc.evaluate(np.array([math.pi / 4]))[0][0], [math.sqrt(0.5), math.sqrt(0.5), 0])


def thesis_w1(a: np.ndarray) -> np.ndarray:
    """Thesis (3.16) as printed."""
    ax, ay, az = a
    if az < 0:
        return np.array([ax, ay, (-ax * ax - ay * ay) / az])
    if az == 0:
        return np.array([0.0, 0.0, 1.0])
    return np.array([-ax, -ay, (ax * ax + ay * ay) / az])


@given(d=points, e=points)
@settings(max_examples=60, deadline=None)
def test_full_circle(d, e):
    assume(np.linalg.norm(e - d) > 1e-2)
    arc = Arc.through(d, e, d)
    L = arc.length
    assert arc.sweep == 2 * math.pi
    assert np.allclose(arc.center, (d + e) / 2, atol=1e-15) and math.isclose(arc.radius, np.linalg.norm(e - d) / 2)
    assert abs(arc.v[2]) < 1e-15                            # b horizontal
    w = arc.normal
    assert w[2] >= -1e-15                                 # normal upward (horizontal for a vertical diameter)
    a = d - arc.center
    if np.hypot(a[0], a[1]) > 1e-6 * np.linalg.norm(a) and abs(a[2]) > 1e-6 * np.linalg.norm(a):
        assert np.allclose(w, unit(thesis_w1(a)), atol=1e-12)  # same plane as the thesis' w1
    pos = arc.evaluate(np.array([0.0, L / 2, L]))[0]
    assert np.allclose(pos, [d, e, d], atol=1e-14)
    round_trip(arc)


def test_full_circle_nearly_horizontal_diameter():
    # the thesis' w1 divides by a_z: it overflows for a tiny a_z; ours is the limit [0, 0, 1]
    a = np.array([0.0, -0.5, -1e-300])
    with np.errstate(over="ignore", invalid="ignore"):
        assert not math.isclose(float(np.linalg.norm(unit(thesis_w1(a)))), 1.0)   # |w1| overflows
    arc = Arc.through([0, 0, 0], [0, 1, 2e-300], [0, 0, 0])
    assert np.allclose(arc.normal, [0, 0, 1], atol=1e-15) and abs(arc.v[2]) < 1e-15


def test_full_circle_vertical_diameter():
    # the thesis' w1 is the zero vector here: a = [0, 0, a_z]
    assert not thesis_w1(np.array([0.0, 0.0, -0.5])).any()
    arc = Arc.through([0, 0, 0], [0, 0, 1], [0, 0, 0])
    assert arc.sweep == 2 * math.pi and abs(arc.v[2]) < 1e-15
    assert np.allclose(arc.evaluate(np.array([arc.length / 2]))[0][0], [0, 0, 1], atol=1e-15)
    check_derivatives(arc, 1 / arc.radius)


@pytest.mark.parametrize("pts,match", [
    (([0, 0, 0], [0, 0, 0], [1, 0, 0]), "start and via"),
    (([0, 0, 0], [1, 0, 0], [1, 0, 0]), "via point and end"),
    (([0, 0, 0], [1, 1, 1], [2, 2, 2]), "collinear"),
    (([0, 0, 0], [3, 0, 0], [1, 0, 0]), "collinear"),        # via beyond the end
    (([0, 0, 0], [1, 1e-11, 0], [2, 0, 0]), "collinear"),    # flat to 1e-11
    (([0, 0, 0], [1, np.nan, 0], [2, 0, 0]), "finite"),
])
def test_arc_errors(pts, match):
    with pytest.raises(GeometryError, match=match):
        Arc.through(*pts)


def test_arc_constructor_validates():
    with pytest.raises(GeometryError):
        Arc([0, 0, 0], 1.0, [1, 0, 0], [0.5, 0.5, 0], 1.0)     # not orthonormal
    with pytest.raises(GeometryError):
        Arc([0, 0, 0], -1.0, [1, 0, 0], [0, 1, 0], 1.0)
    with pytest.raises(GeometryError):
        Arc([0, 0, 0], 1.0, [1, 0, 0], [0, 1, 0], 7.0)
    with pytest.raises(GeometryError, match="unknown fields"):
        Arc.from_dict({**Arc.through([1, 0, 0], [0, 1, 0], [-1, 0, 0]).to_dict(), "extra": 1.0})
    with pytest.raises(GeometryError):
        Arc.from_dict(Line([0, 0, 0], [1, 0, 0]).to_dict())


def test_thesis_arc_orientation_as_printed_misses_the_end():
    """(3.8)-(3.14) literally: w1 = (F - D) x u, b = w x a, theta_max by the sign of p . w.

    With the printed b = w x a (and a made unit: (3.12a) lacks the 1/r that (3.6) needs) the
    parametrisation runs the other way round and X(theta_max) is not F; with b = a x w it is."""
    d, e, f = np.array([0.0, 0, 0]), np.array([1.0, 1, 0]), np.array([2.0, 0.3, 0])
    u = unit(e - d)
    w = unit(np.cross(f - d, u))
    v = np.cross(w, u)
    ex, fx, fy = np.linalg.norm(e - d), (f - d) @ u, (f - d) @ v
    h = ((fx - ex / 2) ** 2 + fy ** 2 - (ex / 2) ** 2) / (2 * fy)
    c = d + ex / 2 * u + h * v
    r = np.linalg.norm(c - d)
    a = (d - c) / r
    p = np.cross(d - c, f - c)
    cosang = (d - c) @ (f - c) / (np.linalg.norm(d - c) * np.linalg.norm(f - c))
    theta_max = math.acos(cosang) if p @ w < 0 else 2 * math.pi - math.acos(cosang)
    printed = c + r * math.cos(theta_max) * a + r * math.sin(theta_max) * np.cross(w, a)
    fixed = c + r * math.cos(theta_max) * a + r * math.sin(theta_max) * np.cross(a, w)
    assert np.linalg.norm(printed - f) > 0.1
    assert np.allclose(fixed, f, atol=1e-14)
    arc = Arc.through(d, e, f)
    assert math.isclose(arc.sweep, theta_max, rel_tol=1e-13)


# ------------------------------------------------------------------ PH blend
def plane_normal(n_in: np.ndarray, n_out: np.ndarray) -> np.ndarray:
    """Accurate unit normal of span(n_in, n_out): cross with the small difference vector."""
    ref = n_out - n_in if n_in @ n_out >= 0 else n_out + n_in
    return unit(np.cross(n_in, ref))


def check_blend(b: PHBlend, corner, n_in, n_out, rho) -> None:
    corner = np.asarray(corner, float)
    L = b.length
    scale = float(np.max(np.abs(corner))) + rho
    tol = 1e-12 * max(1.0, scale)
    s = np.linspace(0, L, 401)
    pos, d1, d2, d3 = b.evaluate(s)
    kmax = b.max_curvature
    k_scale = kmax + 1 / L
    # ends: position, tangent, zero curvature
    assert np.allclose(pos[0], corner - rho * n_in, atol=tol, rtol=0)
    assert np.allclose(pos[-1], corner + rho * n_out, atol=tol, rtol=0)
    assert np.allclose(b.start, corner - rho * n_in, atol=tol, rtol=0)
    assert np.allclose(b.end, corner + rho * n_out, atol=tol, rtol=0)
    assert np.allclose(d1[0], n_in, atol=1e-12, rtol=0) and np.allclose(d1[-1], n_out, atol=1e-12, rtol=0)
    assert np.allclose(b.start_tangent(), n_in, atol=1e-15) and np.allclose(b.end_tangent(), n_out, atol=1e-15)
    kappa = b.curvature(s)
    assert kappa[0] == 0.0 and kappa[-1] == 0.0
    assert np.linalg.norm(d2[0]) <= 1e-13 * k_scale and np.linalg.norm(d2[-1]) <= 1e-13 * k_scale
    # unit tangent, |d2| = curvature, symmetric profile, maximum in the middle
    assert np.allclose(np.linalg.norm(d1, axis=1), 1.0, atol=1e-14, rtol=0)
    assert np.allclose(np.linalg.norm(d2, axis=1), kappa, atol=1e-13 * k_scale, rtol=0)
    assert np.allclose(kappa, b.curvature(L - s), atol=1e-10 * kmax, rtol=0)
    assert math.isclose(kappa[200], kmax, rel_tol=1e-12) and kappa.max() <= kmax * (1 + 1e-12)
    assert np.all(np.diff(kappa[:201]) >= -1e-12 * kmax)
    # d2 orthogonal to d1, pointing inward: toward the turn and toward the chord
    assert np.all(np.abs(np.sum(d1 * d2, axis=1)) <= 1e-13 * k_scale)
    assert np.all(d2 @ (n_out - n_in) >= -1e-13 * k_scale * np.linalg.norm(n_out - n_in))
    mid = 0.5 * (b.start + b.end)
    assert np.all(np.sum(d2 * (mid - pos), axis=1) >= -1e-13 * k_scale * scale)
    # planar: in the plane through the corner spanned by n_in and n_out
    m = plane_normal(n_in, n_out)
    assert np.all(np.abs((pos - corner) @ m) <= tol)
    assert np.all(np.abs(d1 @ m) <= 1e-13) and np.all(np.abs(d2 @ m) <= 1e-13 * k_scale)
    assert np.all(np.abs(d3 @ m) <= 1e-11 * k_scale ** 2)
    # inside the triangle (start, corner, end): no loop, no bulge
    tri = (b.start, corner, b.end)
    for i in range(3):
        p, q, o = tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]
        side = np.cross(q - p, pos - p) @ m
        sign = np.sign(np.cross(q - p, o - p) @ m)
        assert np.all(side * sign >= -tol * np.linalg.norm(q - p))
    # tangent turns monotonically, by the turning angle in total
    step = np.arctan2(np.cross(d1[:-1], d1[1:]) @ m, np.sum(d1[:-1] * d1[1:], axis=1))
    assert np.all(step >= -1e-13)
    alpha = math.atan2(float(np.linalg.norm(np.cross(n_in, n_out))), float(n_in @ n_out))
    assert math.isclose(float(step.sum()), alpha, rel_tol=1e-9, abs_tol=1e-12)
    # proper rotation, built toward the second line
    R = b.rotation
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-15) and math.isclose(np.linalg.det(R), 1.0, rel_tol=1e-14)
    assert np.allclose(R[:, 1], n_in, atol=0) and float(R[:, 0] @ n_out) >= 0
    # gamma round trip
    g = b.gamma(s)
    assert np.max(np.abs(b.curve.arc_length(g) - s)) <= 1e-14 * L
    assert np.max(np.abs(b.gamma(b.curve.arc_length(g)) - g)) <= 1e-14
    # control points (world) reproduce the curve
    cp = b.control_points
    assert np.allclose(cp[0], b.start, atol=0) and np.allclose(cp[5], b.end, atol=tol)


@given(corner=points, n_in=directions, other=directions, alpha=turns, rho=st.floats(1e-3, 2.0))
@settings(max_examples=150, deadline=None)
def test_blend_property(corner, n_in, other, alpha, rho):
    n_out = corner_directions(n_in, other, alpha)
    b = PHBlend.at_corner(corner, n_in, n_out, rho)
    check_blend(b, corner, b.n_in, b.n_out, rho)
    round_trip(b)


@given(corner=points, n_in=directions, other=directions, alpha=turns, rho=st.floats(1e-3, 2.0))
@settings(max_examples=40, deadline=None)
def test_blend_derivatives_match_finite_differences(corner, n_in, other, alpha, rho):
    n_out = corner_directions(n_in, other, alpha)
    b = PHBlend.at_corner(corner, n_in, n_out, rho)
    check_derivatives(b, b.max_curvature + 1 / b.length)


@pytest.mark.parametrize("alpha", [EDGE, math.pi - EDGE])
@pytest.mark.parametrize("seed", range(4))
def test_blend_at_the_edges_of_the_range(alpha, seed):
    rng = np.random.default_rng(seed)
    n_in = unit(rng.normal(size=3))
    n_out = corner_directions(n_in, rng.normal(size=3), alpha)
    corner = rng.uniform(-1, 1, size=3)
    rho = float(rng.uniform(0.01, 1.0))
    b = PHBlend.at_corner(corner, n_in, n_out, rho)
    assert math.isclose(b.turn_angle, alpha, rel_tol=1e-9)
    for arr in b.evaluate(np.linspace(0, b.length, 1001)):
        assert np.all(np.isfinite(arr))
    check_blend(b, corner, b.n_in, b.n_out, rho)
    check_derivatives(b, b.max_curvature + 1 / b.length)
    check_arc_length_parametrised(b)
    if alpha < 1:
        assert math.isclose(b.length, 2 * rho, rel_tol=1e-12)     # ~ a straight piece of 2 rho
    else:
        assert b.length < 1e-5 * rho                               # the blend shrinks to the corner


def test_thesis_example_rho1_phi10():
    """Thesis frame: first line along +y into the corner (0, rho), second line at phi to +x."""
    rho, phi = 1.0, math.radians(10.0)
    corner = np.array([0.0, rho, 0.0])
    n_in, n_out = np.array([0.0, 1.0, 0.0]), np.array([math.cos(phi), math.sin(phi), 0.0])
    b = PHBlend.at_corner(corner, n_in, n_out, rho)
    assert np.allclose(b.rotation, np.eye(3), atol=1e-16)
    # u0, u2, v2 of the printed (3.50) at this angle
    sp, cp = math.sin(phi), math.cos(phi)
    k = -6 - 6 * sp + math.sqrt(2) * math.sqrt(1 + sp)
    u0 = math.sqrt(15 * (1 + sp) * (rho * (-1 + sp) * k / (17 + 18 * sp))) / cp
    q = 15 * rho * cp ** 2 * k / (cp ** 2 - 35 * (1 + sp) ** 2)
    u2, v2 = (1 + sp) * math.sqrt(q) / cp, math.sqrt(q)
    assert np.allclose([b.curve.u0, b.curve.u2, b.curve.v2], [u0, u2, v2], rtol=1e-14)
    # control points (3.41)
    expected = np.array([[0, 0], [0, u0 ** 2 / 5], [0, u0 ** 2 / 5],
                         [u0 * v2 / 15, u0 ** 2 / 5 + u0 * u2 / 15], [u0 * v2 / 15, u0 ** 2 / 5 + u0 * u2 / 15],
                         [u0 * v2 / 15 + 2 * u2 * v2 / 5, u0 ** 2 / 5 + u0 * u2 / 15 + u2 ** 2 / 5 - v2 ** 2 / 5]])
    assert np.allclose(b.control_points[:, :2], expected, atol=1e-15) and not b.control_points[:, 2].any()
    assert np.allclose(b.end, [rho * cp, rho * (1 + sp), 0.0], atol=1e-16)
    assert math.isclose(b.turn_angle, math.radians(80.0), rel_tol=1e-14)


def test_right_angle_blend_numbers():
    b = PHBlend.at_corner([0, 0, 0], [1, 0, 0], [0, 1, 0], 1.0)
    # u0^2 = 15 sqrt2 / (1 + 3 sqrt2): length = u0^2 (6 + cos 45) / 15, kmax = u0 v2 / sigma(1/2)^2
    u0sq = 15 * math.sqrt(2) / (1 + 3 * math.sqrt(2))
    assert math.isclose(b.length, u0sq * (6 + math.sqrt(0.5)) / 15, rel_tol=1e-15)
    sig_mid = u0sq * (1 + math.sqrt(0.5)) / 8
    assert math.isclose(b.max_curvature, u0sq * math.sqrt(0.5) / sig_mid ** 2, rel_tol=1e-14)
    mid = b.evaluate(np.array([b.length / 2]))
    assert math.isclose(-mid[0][0][0], mid[0][0][1], rel_tol=1e-14)       # on the symmetry axis y = -x
    assert np.allclose(mid[1][0], unit([1, 1, 0]), atol=1e-14)            # tangent at 45 deg
    assert np.allclose(unit(mid[2][0]), unit([-1, 1, 0]), atol=1e-13)     # toward the inside: n_out - n_in
    check_blend(b, [0, 0, 0], np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 1.0)


def test_thesis_rotation_as_printed_mirrors_the_blend():
    """(3.63): c = (-n1) x n2 / |.|, d = n1 x c with n2 = (B - C)/|B - C| = -n_out (3.59)."""
    corner = np.array([0.2, -0.1, 0.4])
    n_in = unit([1.0, 0.2, -0.3])
    n_out = corner_directions(n_in, np.array([0.0, 0.0, 1.0]), 1.2)
    b = PHBlend.at_corner(corner, n_in, n_out, 0.3)
    n2 = -n_out
    c = unit(np.cross(-n_in, n2))
    d = unit(np.cross(n_in, c))
    r_thesis = np.column_stack([d, n_in, c])
    assert math.isclose(np.linalg.det(r_thesis), 1.0, rel_tol=1e-12)          # proper ...
    p5 = np.array([*b.curve.control_points[5], 0.0])
    thesis_end = b.start + r_thesis @ p5
    assert np.linalg.norm(thesis_end - b.end) > 0.1                           # ... but mirrored
    assert np.allclose(d, -b.rotation[:, 0], atol=1e-15)                      # x axis the wrong way
    assert np.allclose(b.start + b.rotation @ p5, b.end, atol=1e-15)


@pytest.mark.parametrize("n_out,match", [
    ([1.0, 0.0, 0.0], "straight"),
    ([1.0, 1e-10, 0.0], "straight"),
    ([-1.0, 0.0, 0.0], "reversal"),
    ([-1.0, 1e-10, 0.0], "reversal"),
    ([0.0, 0.0, 0.0], "zero"),
    ([np.nan, 1.0, 0.0], "finite"),
])
def test_blend_errors(n_out, match):
    with pytest.raises(GeometryError, match=match):
        PHBlend.at_corner([0, 0, 0], [1.0, 0, 0], n_out, 0.1)


def test_blend_argument_errors():
    with pytest.raises(GeometryError, match="positive"):
        PHBlend.at_corner([0, 0, 0], [1, 0, 0], [0, 1, 0], 0.0)
    with pytest.raises(GeometryError, match="positive"):
        PHBlend.at_corner([0, 0, 0], [1, 0, 0], [0, 1, 0], -1.0)
    with pytest.raises(GeometryError, match="unit"):
        PHBlend([0, 0, 0], [2.0, 0, 0], [0, 1.0, 0], 0.1)               # constructor stores as given
    b = PHBlend.at_corner([0, 0, 0], [3.0, 0, 0], [0, 0.5, 0], 0.1)      # at_corner normalises
    assert np.array_equal(b.n_in, [1, 0, 0]) and np.array_equal(b.n_out, [0, 1, 0])
    with pytest.raises(GeometryError, match="unknown path primitive"):
        primitive_from_dict({"type": "spline"})
    with pytest.raises(GeometryError, match="missing"):
        PHBlend.from_dict({"corner": [0.0, 0.0, 0.0], "n_in": [1.0, 0.0, 0.0], "rho": 0.1})


def test_segments_interface_shapes():
    """Every primitive returns (N, 3) arrays for any N and handles N = 0."""
    prims = [Line([0, 0, 0], [1, 0, 0]), Arc.through([1, 0, 0], [0, 1, 0], [-1, 0, 0]),
             PHBlend.at_corner([0, 0, 0], [1, 0, 0], [0, 0, 1], 0.1)]
    for p in prims:
        for n in (0, 1, 7):
            out = p.evaluate(np.linspace(0, p.length, n))
            assert len(out) == 4 and all(a.shape == (n, 3) for a in out)
            assert p.curvature(np.linspace(0, p.length, n)).shape == (n,)
        assert p.start.shape == (3,) and p.end.shape == (3,)
        assert isinstance(p.length, float) and isinstance(p.max_curvature, float)


def test_evaluation_does_not_depend_on_the_batch():
    """Sample i of evaluate(s) is bit-for-bit the same whatever else is in s (blocks, slices)."""
    prims = [Line([0, 0, 0], [1, 0.5, 0]), Arc.through([1, 0, 0], [0, 1, 0.2], [-1, 0, 0]),
             PHBlend.at_corner([0.1, 0, 0.3], [1, 0, 0], [0, 0.6, 0.8], 0.1)]
    for p in prims:
        s = np.random.default_rng(5).uniform(0, p.length, 20011)
        whole = p.evaluate(s)
        pieces = [p.evaluate(s[i:i + 777]) for i in range(0, s.size, 777)]
        for k in range(4):
            assert np.array_equal(whole[k], np.concatenate([q[k] for q in pieces]))
        assert np.array_equal(p.curvature(s)[100:200], p.curvature(s[100:200]))


@pytest.mark.parametrize("prim", [
    Line([0.1, -0.2, -1.3], [-0.3, 0.25, -1.1]),
    Arc.through([0.1, 0.0, -1.3], [0.0, 0.1, -1.25], [-0.1, 0.0, -1.3]),
    PHBlend.at_corner([0.0, 0.0, -1.3], [1.0, 0.0, 0.2], [0.3, 1.0, -0.1], 0.05),
], ids=["line", "arc", "blend"])
def test_motion_is_the_chain_rule(prim):
    """Line.motion (which skips the products with d2 = d3 = 0) and PHBlend.motion (which places
    and differentiates column by column) give the numbers of the general chain rule
    PathPrimitive.motion on evaluate() (a zero may differ in sign only), across CHUNK blocks."""
    from shared.geometry import PathPrimitive
    from shared.ph import CHUNK
    rng = np.random.default_rng(5)
    n = CHUNK + 300
    s = np.sort(rng.uniform(-0.1 * prim.length, 1.1 * prim.length, n))
    sd, sdd, sddd = rng.normal(size=(3, n))
    sdd[:20] = 0.0
    fast = prim.motion(s, sd, sdd, sddd)
    general = PathPrimitive.motion(prim, s, sd, sdd, sddd)
    for x, y in zip(fast, general):
        np.testing.assert_array_equal(x, y)
    out = tuple(np.full((n, 3), np.nan) for _ in range(4))
    assert prim.motion(s, sd, sdd, sddd, out=out) is out
    for x, y in zip(out, general):
        np.testing.assert_array_equal(x, y)


def test_evaluate_column_by_column_is_the_outer_form():
    """The column-by-column evaluation gives the numbers of the (N, 1) x (3,) broadcasts it
    replaced."""
    rng = np.random.default_rng(9)
    line = Line([0.1, -0.2, -1.3], [-0.3, 0.25, -1.1])
    s = rng.uniform(0, line.length, 500)
    t = (s / line.length)[:, None]
    np.testing.assert_array_equal(line.evaluate(s)[0], (1.0 - t) * line.start + t * line.end)
    arc = Arc.through([0.1, 0.0, -1.3], [0.0, 0.1, -1.25], [-0.1, 0.0, -1.3])
    s = rng.uniform(0, arc.length, 500)
    th = (s / arc.radius)[:, None]
    radial = np.cos(th) * arc.u + np.sin(th) * arc.v
    tangent = np.cos(th) * arc.v - np.sin(th) * arc.u
    k = 1.0 / arc.radius
    for got, want in zip(arc.evaluate(s), (arc.center + arc.radius * radial, tangent, -k * radial,
                                           -(k * k) * tangent)):
        np.testing.assert_array_equal(got, want)
    blend = PHBlend.at_corner([0.0, 0.0, -1.3], [1.0, 0.0, 0.2], [0.3, 1.0, -0.1], 0.05)
    s = rng.uniform(0, blend.length, 500)
    ex, ey = blend.rotation[:, 0], blend.rotation[:, 1]
    for j, (got, (x, y)) in enumerate(zip(blend.evaluate(s), blend.curve.evaluate_components(s))):
        want = np.multiply.outer(x, ex) + np.multiply.outer(y, ey)
        np.testing.assert_array_equal(got, want + blend.start if j == 0 else want)


# ------------------------------------------------------------------ G2 blend (line-arc, arc-arc)
def _dist_to_line(q: np.ndarray, line: Line) -> np.ndarray:
    """Distance (N,) of points q (N, 3) to the segment, from its end points (independent of Line)."""
    a, b = np.asarray(line.start), np.asarray(line.end)
    t = np.clip((q - a) @ (b - a) / float((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(q - (a + t[:, None] * (b - a)), axis=1)


def _dist_to_arc(q: np.ndarray, arc: Arc) -> np.ndarray:
    """Distance (N,) of points q (N, 3) to the arc: the circle's nearest point if its angle is in
    the sweep, else the nearer end point (the arc is the set {c + r (cos t u + sin t v)})."""
    c, u, v = np.asarray(arc.center), np.asarray(arc.u), np.asarray(arc.v)
    w = np.cross(u, v)
    rel = q - c
    x, y, z = rel @ u, rel @ v, rel @ w
    theta = np.arctan2(y, x) % (2 * math.pi)
    inside = np.hypot(np.hypot(x, y) - arc.radius, z)
    ends = np.minimum(np.linalg.norm(q - c - arc.radius * u, axis=1),
                      np.linalg.norm(q - c - arc.radius * (math.cos(arc.sweep) * u + math.sin(arc.sweep) * v), axis=1))
    return np.where(theta <= arc.sweep, np.minimum(inside, ends), ends)


def _distance(q: np.ndarray, piece) -> np.ndarray:
    return _dist_to_line(q, piece) if isinstance(piece, Line) else _dist_to_arc(q, piece)


def _cut(piece, s0: float, s1: float):
    if isinstance(piece, Line):
        d = (np.asarray(piece.end) - np.asarray(piece.start)) / piece.length
        return Line(np.asarray(piece.start) + s0 * d, np.asarray(piece.start) + s1 * d)
    return piece.part(s0, s1)


unit3 = st.tuples(*[st.floats(-1, 1)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.2).map(
    lambda v: v / np.linalg.norm(v))


@st.composite
def corners(draw, kinds: tuple[str, str]):
    """Two uncut pieces meeting at the corner (0.1, -0.2, -1.3): a line or an arc each (any plane,
    radius 5 mm .. 0.5 m, sweep up to 2 pi), and a blend radius within both."""
    corner = np.array([0.1, -0.2, -1.3])
    pieces = []
    for side, kind in enumerate(kinds):
        d = draw(unit3)
        if kind == "line":
            length = draw(st.floats(0.02, 0.5))
            a, b = (corner - length * d, corner) if side == 0 else (corner, corner + length * d)
            pieces.append(Line(a, b))
        else:
            radius = draw(st.floats(0.005, 0.5))
            sweep = draw(st.floats(0.3, 2 * math.pi - 0.05))
            nrm = draw(unit3)
            assume(np.linalg.norm(np.cross(d, nrm)) > 0.2)
            u = np.cross(nrm, d)
            u /= np.linalg.norm(u)                        # centre -> corner, tangent d at the corner
            v = np.cross(np.cross(u, d), u)
            v /= np.linalg.norm(v)
            arc = Arc(corner - radius * u, radius, u, v, sweep)
            if side == 0:                                 # the arriving arc ends at the corner
                back = Arc(arc.center, radius, *_rotated(u, v, -sweep), sweep)
                pieces.append(back)
            else:
                pieces.append(arc)
    turn = math.acos(float(np.clip(pieces[0].end_tangent() @ pieces[1].start_tangent(), -1, 1)))
    assume(turn < math.pi - 0.1)
    rho = draw(st.floats(0.05, 0.8)) * min(p.length for p in pieces)
    return corner, pieces[0], pieces[1], rho


def _rotated(u: np.ndarray, v: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(theta), math.sin(theta)
    uu = c * u + s * v
    vv = c * v - s * u
    uu /= np.linalg.norm(uu)
    vv = vv - (vv @ uu) * uu
    return uu, vv / np.linalg.norm(vv)


def _check_g2(corner, arriving, leaving, rho) -> G2Blend:
    cut_in = _cut(arriving, 0.0, arriving.length - rho)
    cut_out = _cut(leaving, rho, leaving.length)
    blend = G2Blend.joining(cut_in, cut_out, corner, rho)
    p, d1, d2, _ = blend.evaluate(np.array([0.0, blend.length]))
    # on the path, rho along each piece from the corner (the uncut pieces evaluated there)
    pa, ta, ka, _ = arriving.evaluate(np.array([arriving.length - rho]))
    pb, tb, kb, _ = leaving.evaluate(np.array([rho]))
    assert np.linalg.norm(p[0] - pa[0]) < 1e-9 and np.linalg.norm(p[1] - pb[0]) < 1e-9
    np.testing.assert_allclose(d1, np.vstack([ta, tb]), atol=1e-9)                # G1
    kscale = max(1.0, float(np.linalg.norm(ka)), float(np.linalg.norm(kb)))
    np.testing.assert_allclose(d2, np.vstack([ka, kb]), atol=1e-7 * kscale)      # G2: the curvature vector
    # within rho of the path: every sample's distance to the union of the uncut pieces
    q = blend.evaluate(np.linspace(0.0, blend.length, 2001))[0]
    dist = np.minimum(_distance(q, arriving), _distance(q, leaving))
    assert float(dist.max()) <= rho * (1 + 1e-9)
    return blend


@pytest.mark.parametrize("kinds", [("line", "arc"), ("arc", "line"), ("arc", "arc")])
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_g2_blend_is_on_the_path_g2_and_within_rho(kinds, data):
    corner, arriving, leaving, rho = data.draw(corners(kinds))
    try:
        blend = _check_g2(corner, arriving, leaving, rho)
    except GeometryError as exc:                 # refused, then with the one-line reason
        assert "within rho" in str(exc) and "\n" not in str(exc)
        return
    # arc length: the quadrature table against scipy's adaptive integral of |r'(u)|
    total, _ = quad(lambda u: float(blend.curve.sigma(np.array([u]))[0]), 0.0, 1.0, epsabs=0, epsrel=1e-13,
                    limit=200)
    assert math.isclose(blend.length, total, rel_tol=1e-11)
    s = np.linspace(0.0, blend.length, 37)
    np.testing.assert_allclose(blend.curve.arc_length(blend.curve.parameter(s)), s, rtol=0,
                               atol=1e-14 * blend.length + 1e-18)


def test_g2_blend_derivatives_round_trip_and_curvature():
    arc = Arc.through([0.1, 0, -1.4], [0.15, 0.05, -1.4], [0.1, 0.1, -1.4])
    corner = np.array([0.1, 0.0, -1.4])
    blend = _check_g2(corner, Line([0, 0, -1.4], corner), arc, 0.02)
    check_derivatives(blend, 20.0, rtol=1e-5)
    check_arc_length_parametrised(blend)
    round_trip(blend)
    assert primitive_from_dict(blend.to_dict()) == blend
    # the line is straight (0), the arc 1 / 0.05: the least peak the blend can have is 20 1/m
    assert blend.max_curvature == pytest.approx(20.0, rel=1e-6)
    np.testing.assert_allclose(blend.curvature(np.array([0.0, blend.length])), [0.0, 20.0], atol=1e-9)


def test_g2_blend_batch_independent():
    arc = Arc.through([0.1, 0, -1.4], [0.15, 0.05, -1.4], [0.1, 0.1, -1.4])
    blend = G2Blend.joining(Line([0, 0, -1.4], [0.08, 0, -1.4]), arc.part(0.02, arc.length), [0.1, 0, -1.4], 0.02)
    s = np.linspace(0.0, blend.length, 50)
    whole = blend.evaluate(s)
    for i in (0, 17, 49):
        one = blend.evaluate(s[i:i + 1])
        for a, b in zip(whole, one):
            assert np.array_equal(a[i], b[0])


def test_g2_blend_refuses_a_reversal_and_a_corner_farther_than_rho():
    arc = Arc.through([0.1, 0, -1.4], [0.15, 0.05, -1.4], [0.1, 0.1, -1.4])
    line = Line([0, 0, -1.4], [0.08, 0, -1.4])
    with pytest.raises(GeometryError, match="within rho"):      # ends 2 cm from a corner rho = 1 cm away
        G2Blend.joining(line, arc.part(0.02, arc.length), [0.1, 0, -1.4], 0.01)
    back = Line([0.2, 0, -1.4], [0.1, 0, -1.4])
    with pytest.raises(GeometryError, match="reversal"):
        G2Blend.joining(Line([0, 0, -1.4], [0.1, 0, -1.4]), back, [0.1, 0, -1.4], 0.01)


def test_arc_part_is_the_same_circle():
    arc = Arc.through([0.1, 0, -1.4], [0.15, 0.05, -1.4], [0.1, 0.1, -1.4])
    part = arc.part(0.01, arc.length - 0.03)
    assert part.length == pytest.approx(arc.length - 0.04, abs=1e-15)
    s = np.linspace(0.0, part.length, 11)
    np.testing.assert_allclose(part.evaluate(s)[0], arc.evaluate(s + 0.01)[0], atol=1e-15)
    with pytest.raises(GeometryError):
        arc.part(0.1, 0.05)


def test_a_tiny_g2_blend_far_from_the_origin_keeps_its_end_curvatures():
    """A 0.19 mm blend from a 5 mm circle onto a line at z = -1.3 m (a case hypothesis found):
    held in the power basis of its absolute control points the line end's curvature came out
    2.6e-5 1/m instead of 0 (alternating sums of 1.3 m cancelling to a curve 0.4 mm wide); of
    the points relative to b_0, below 1e-9 1/m, and the arc end's 200 1/m to 1e-9 relative."""
    corner = np.array([0.1, -0.2, -1.3])
    r, rho = 0.005, 0.0001904296875
    centre = corner - np.array([r, 0.0, 0.0])
    arc = Arc.through(*[centre + r * np.array([math.cos(t), math.sin(t), 0.0]) for t in (-0.3, -0.15, 0.0)])
    d = np.array([math.cos(2.0), math.sin(2.0), 0.0])
    blend = G2Blend.joining(arc.part(0.0, arc.length - rho), Line(corner + rho * d, corner + 0.3 * d), corner, rho)
    _, _, d2, _ = blend.evaluate(np.array([0.0, blend.length]))
    k_arc = arc.evaluate(np.array([arc.length - rho]))[2][0]
    assert float(np.linalg.norm(d2[1])) < 1e-9
    assert float(np.linalg.norm(d2[0] - k_arc)) < 1e-9 * float(np.linalg.norm(k_arc))
