"""Tests of the 7-phase jerk-limited S-curve (services/timescaler/scurve.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import ruckig
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from shared.errors import SegmentError

from services.timescaler.scurve import SCurve, plan_scurve


# ---------------------------------------------------------------- independent reference formulas
def part_time(dv: float, a: float, j: float) -> float:
    """Duration of a time-optimal speed change |dv| with zero end accelerations."""
    dv = abs(dv)
    return 2.0 * math.sqrt(dv / j) if dv * j < a * a else a / j + dv / a


def part_dist(vs: float, ve: float, a: float, j: float) -> float:
    return 0.5 * (vs + ve) * part_time(ve - vs, a, j)


RUCKIG_RETRIES = [0]


def ruckig_solve(h, v0, v1, vm, a, j) -> tuple[float, float]:
    """ruckig's time-optimal duration for the same target (default min_velocity = -v_max), and
    the distance by which ruckig's own trajectory misses the target position at its end.

    ruckig 0.19 raises "error in step 1" exactly at some boundaries between its profile types:
    v0 or v1 exactly max_velocity with a very short cruise (h within ~1e-4 of the minimum), and
    h exactly the distance that just reaches v_max.  Then the velocity limit is widened by 1e-8
    relative, which moves the optimum by at most that much (counted in RUCKIG_RETRIES).
    A pure cruise (v0 == v1 == v_max) is not passed to ruckig at all: it raises there and for
    some values crashes the process (segmentation fault); its optimum is h / v_max."""
    if v0 == v1 == vm:
        return h / vm, 0.0

    def solve(v_lim: float) -> tuple[float, float]:
        # fresh objects each time: reusing them after a RuckigError can crash ruckig
        otg, inp, tr = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [h], [v1], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v_lim], [a], [j]
        assert otg.calculate(inp, tr) == ruckig.Result.Working
        return tr.duration, abs(tr.at_time(tr.duration)[0][0] - h)

    try:
        return solve(vm)
    except ruckig.RuckigError:
        RUCKIG_RETRIES[0] += 1
        return solve(vm * (1.0 + 1e-8))


def assert_matches_ruckig(case, rel: float = 1e-6) -> float:
    """Our duration equals ruckig's to ``rel``; returns the relative difference.

    Exception, found on ~1 in 50 000 random cases: when h exceeds the minimum displacement by a
    few 1e-6 relative and the jerk is large, the optimum has a tiny triangular part (~1e-7 s)
    that ruckig drops; its trajectory then ends short of the target by exactly the distance of
    that part (~1e-10 m, ruckig's position tolerance).  There we require ours to be longer by
    no more than the time to cover ruckig's position miss at the boundary speed."""
    h, v0, v1, vm, a, j = case
    ours = plan_scurve(*case).duration
    theirs, miss = ruckig_solve(*case)
    diff = (ours - theirs) / theirs
    if abs(diff) > rel and miss > 1e-12 * h and max(v0, v1) > 0:
        assert 0 < ours - theirs <= 1.01 * miss / min(v for v in (v0, v1, vm) if v > 0), case
    else:
        assert abs(diff) <= rel, (case, ours, theirs, miss)
    return diff


def boundaries(p: SCurve) -> list[float]:
    t4 = p.t_a + p.t_v
    return [p.t_j1, p.t_a - p.t_j1, p.t_a, t4, t4 + p.t_j2, t4 + p.t_d - p.t_j2]


def check_profile(p: SCurve, n: int = 4001) -> None:
    """Every property a valid profile must have."""
    h, T = p.length, p.duration
    tol_v, tol_a, tol_j = 1e-9 * p.v_max, 1e-9 * p.a_max, 1e-9 * p.j_max
    # exact ends
    s, v, a, jk = p.evaluate(np.array([0.0, T]))
    assert s[0] == 0.0 and v[0] == p.v0 and s[1] == h and v[1] == p.v1
    assert abs(a[0]) <= tol_a and abs(a[1]) <= tol_a
    # phase times are consistent
    assert p.t_a >= 0 and p.t_v >= 0 and p.t_d >= 0
    assert 0 <= 2 * p.t_j1 <= p.t_a * (1 + 1e-12) and 0 <= 2 * p.t_j2 <= p.t_d * (1 + 1e-12)
    # limits, positivity, monotonicity on a dense grid plus the phase boundaries
    t = np.sort(np.concatenate([np.linspace(0.0, T, n), np.clip(boundaries(p), 0, T)]))
    s, v, a, jk = p.evaluate(t)
    assert np.all(v <= p.v_max + tol_v) and np.all(v >= -tol_v)
    assert np.all(np.abs(a) <= p.a_max + tol_a)
    assert np.all(np.abs(jk) <= p.j_max + tol_j)
    assert np.all(np.diff(s) >= -1e-12 * max(h, 1e-300))
    assert np.all((s >= 0) & (s <= h))
    # continuity of s, v, a at every phase boundary: one-sided values at tb -/+ eps
    eps = 1e-9 * T
    for tb in boundaries(p):
        if not 0.0 < tb < T:
            continue
        (sl, sr), (vl, vr), (al, ar), _ = p.evaluate(np.array([tb - eps, tb + eps]))
        assert abs(sr - sl) <= 2 * eps * p.v_max * 1.01 + 1e-12 * h
        assert abs(vr - vl) <= 2 * eps * p.a_max * 1.01 + 1e-12 * p.v_max
        assert abs(ar - al) <= 2 * eps * p.j_max * 1.01 + 1e-12 * p.a_max
    # the derivatives are consistent: s is the integral of v, v the integral of a (trapezoid
    # rule errors: |s''' | = |jerk| <= j gives <= j dt^2 T / 12; a is piecewise linear with at
    # most 8 kinks where the jerk jumps by <= 2j, each costing <= 2j dt^2 / 4)
    if T > 0:
        t = np.linspace(0.0, T, n)
        s, v, a, _ = p.evaluate(t)
        dt = t[1] - t[0]
        s_int = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
        v_int = p.v0 + np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
        assert np.max(np.abs(s_int - s)) <= p.j_max * dt * dt * T / 6 + 1e-9 * (h + p.v_max * T)
        assert np.max(np.abs(v_int - v)) <= 8 * p.j_max * dt * dt + 1e-9 * p.v_max


# ---------------------------------------------------------------- hand-checked numbers
def test_rest_to_rest_thesis_limits():
    # h = 0.11, v_max = 0.05, a_max = 0.2, j_max = 0.4, v0 = v1 = 0.
    # a_max^2 / j_max = 0.1 > v_max = 0.05: a_max is not reached; the part 0 -> 0.05 is
    # triangular: t_j = sqrt(0.05 / 0.4) = sqrt(0.125) = 0.3535534, t_a = 0.7071068,
    # peak acceleration j t_j = 0.1414214; it covers 0.025 * 0.7071068 = 0.0176777 m.
    # Both parts cover 0.0353553 m < 0.11 m: cruise at v_max for
    # t_v = (0.11 - 0.0353553) / 0.05 = 1.4928932 s; duration = 1.4142136 + 1.4928932 = 2.9071068.
    p = plan_scurve(0.11, 0.0, 0.0, 0.05, 0.2, 0.4)
    assert p.t_j1 == pytest.approx(math.sqrt(0.125), rel=1e-14)
    assert p.t_a == pytest.approx(2 * math.sqrt(0.125), rel=1e-14)
    assert p.t_j2 == p.t_j1 and p.t_d == p.t_a
    assert p.t_v == pytest.approx((0.11 - 0.05 * math.sqrt(0.5)) / 0.05, rel=1e-14)
    assert p.t_v == pytest.approx(1.4928932188, rel=1e-10)
    assert p.duration == pytest.approx(2.9071067812, rel=1e-10)
    assert p.v_lim == 0.05
    assert p.a_lim_a == pytest.approx(0.14142135624, rel=1e-10)
    assert p.a_lim_d == p.a_lim_a
    s, v, a, _ = p.evaluate(np.array([p.duration / 2]))
    assert s[0] == pytest.approx(0.055, rel=1e-14) and v[0] == 0.05 and a[0] == 0.0
    check_profile(p)


def test_rest_to_rest_no_cruise_a_max_reached():
    # h = 1, v_max = 1, a_max = 1, j_max = 2: a^2/j = 0.5.  Cruising at 1 needs
    # 2 * 0.5 * (0.5 + 1) = 1.5 m > 1 m, so no cruise.  At vp = 0.5 both parts are triangles
    # covering 2 * 0.25 * 1 = 0.5 m < 1 m, so both reach a_max: D = vp^2/a + vp a/j = 1,
    # vp^2 + 0.5 vp - 1 = 0, vp = (-0.5 + sqrt(4.25)) / 2 = 0.7807764;
    # t_j = a/j = 0.5, t_a = 0.5 + vp / a = 1.2807764, duration = 2.5615528.
    p = plan_scurve(1.0, 0.0, 0.0, 1.0, 1.0, 2.0)
    vp = (-0.5 + math.sqrt(4.25)) / 2
    assert p.v_lim == pytest.approx(vp, rel=1e-14)
    assert p.t_v == 0.0 and p.t_j1 == 0.5 and p.a_lim_a == 1.0 == p.a_lim_d
    assert p.t_a == pytest.approx(0.5 + vp, rel=1e-14)
    assert p.duration == pytest.approx(2.5615528128, rel=1e-10)
    check_profile(p)


def test_rest_to_rest_no_cruise_a_max_not_reached():
    # h = 0.01, v_max = 0.05, a_max = 0.2, j_max = 0.4 (a^2/j = 0.1): triangles both ways,
    # D = 2 vp sqrt(vp / j) = 0.01 -> vp^3 = (0.005)^2 * 0.4 = 1e-5, vp = 0.0215443;
    # t_j = sqrt(vp / j) = 0.2320794, duration = 4 t_j = 0.9283178.
    p = plan_scurve(0.01, 0.0, 0.0, 0.05, 0.2, 0.4)
    vp = 1e-5 ** (1 / 3)
    assert p.v_lim == pytest.approx(vp, rel=1e-13)
    assert p.t_j1 == pytest.approx(math.sqrt(vp / 0.4), rel=1e-13)
    assert p.duration == pytest.approx(0.9283177667, rel=1e-9)
    assert p.t_v == 0.0
    check_profile(p)


def test_mixed_v0_above_v1():
    # v0 = 0.8 -> v1 = 0, v_max = 1, a = 1, j = 2 (a^2/j = 0.5), h = 2.
    # Accel 0.8 -> 1: dv = 0.2 < 0.5, triangle, t_j1 = sqrt(0.1) = 0.3162278, t_a = 0.6324555,
    # covers 0.9 * 0.6324555 = 0.5692100 m.  Decel 1 -> 0: dv = 1 >= 0.5, trapezoid,
    # t_j2 = 0.5, t_d = 1.5, covers 0.75 m.  t_v = (2 - 1.3192100) / 1 = 0.6807900;
    # duration = 0.6324555 + 0.6807900 + 1.5 = 2.8132456.
    p = plan_scurve(2.0, 0.8, 0.0, 1.0, 1.0, 2.0)
    assert p.t_j1 == pytest.approx(math.sqrt(0.1), rel=1e-14)
    assert p.t_a == pytest.approx(2 * math.sqrt(0.1), rel=1e-14)
    assert p.a_lim_a == pytest.approx(2 * math.sqrt(0.1), rel=1e-14)
    assert (p.t_j2, p.t_d, p.a_lim_d, p.v_lim) == (0.5, 1.5, 1.0, 1.0)
    assert p.t_v == pytest.approx(2 - 0.9 * 2 * math.sqrt(0.1) - 0.75, rel=1e-14)
    assert p.duration == pytest.approx(2.8132455532, rel=1e-10)
    check_profile(p)


def test_exactly_the_minimum_displacement_is_one_part():
    # 0.05 -> 0 within a = 0.2, j = 0.4: triangle, t = 2 sqrt(0.125) = 0.7071068 s,
    # distance 0.025 * 0.7071068 = 0.0176777 m.
    h = 0.025 * 2 * math.sqrt(0.125)
    p = plan_scurve(h, 0.05, 0.0, 0.05, 0.2, 0.4)
    assert p.t_a == 0.0 and p.t_v == 0.0
    assert p.duration == pytest.approx(2 * math.sqrt(0.125), rel=1e-14)
    check_profile(p)
    # and up: 0 -> 0.05 over the same distance
    p = plan_scurve(h, 0.0, 0.05, 0.05, 0.2, 0.4)
    assert p.t_d == 0.0 and p.t_v == 0.0
    check_profile(p)


def test_pure_cruise():
    p = plan_scurve(0.3, 0.05, 0.05, 0.05, 0.2, 0.4)
    assert (p.t_a, p.t_d, p.t_j1, p.t_j2) == (0.0, 0.0, 0.0, 0.0)
    assert p.t_v == pytest.approx(6.0, rel=1e-15)
    t = np.linspace(0, p.duration, 7)
    s, v, a, jk = p.evaluate(t)
    np.testing.assert_allclose(s, 0.05 * t, rtol=1e-14)
    assert np.all(v == 0.05) and np.all(a == 0.0) and np.all(jk == 0.0)
    assert s[-1] == 0.3


def test_equal_nonzero_speeds_below_v_max():
    p = plan_scurve(0.5, 0.02, 0.02, 0.05, 0.2, 0.4)
    assert p.t_j1 == p.t_j2 and p.t_a == p.t_d and p.v_lim == 0.05
    check_profile(p)


def test_zero_length_rest():
    p = plan_scurve(0.0, 0.0, 0.0, 0.05, 0.2, 0.4)
    assert p.duration == 0.0
    s, v, a, jk = p.evaluate(np.array([0.0, 1.0]))
    assert np.all(s == 0) and np.all(v == 0) and np.all(a == 0) and np.all(jk == 0)


def test_evaluate_clips_and_keeps_shape():
    p = plan_scurve(0.11, 0.0, 0.0, 0.05, 0.2, 0.4)
    s, v, a, jk = p.evaluate(np.array([-1.0, 0.0, p.duration, p.duration + 5.0]))
    assert list(s) == [0.0, 0.0, 0.11, 0.11] and list(v) == [0.0, 0.0, 0.0, 0.0]
    out = p.evaluate(np.zeros((0,)))
    assert all(x.shape == (0,) for x in out)
    assert p.evaluate(1.0)[0].shape == ()


# ---------------------------------------------------------------- errors
def test_too_short_message_and_fields():
    with pytest.raises(SegmentError) as info:
        plan_scurve(0.012, 0.05, 0.0, 0.05, 0.2, 0.4, name="L3")
    err = info.value
    d_min = 0.025 * 2 * math.sqrt(0.125)
    assert err.segment == "L3" and err.value == 0.012
    assert err.limit == pytest.approx(d_min, rel=1e-14)
    assert str(err) == ("segment L3: too short (0.012 m) to change speed from 0.05 to 0 m/s "
                        "within a=0.2 m/s^2, j=0.4 m/s^3: needs 0.0176777 m")


def test_zero_length_with_a_speed_change_is_too_short():
    with pytest.raises(SegmentError, match="too short"):
        plan_scurve(0.0, 0.0, 0.01, 0.05, 0.2, 0.4, name="L1")


def test_rounding_below_the_minimum_is_accepted():
    d_min = 0.025 * 2 * math.sqrt(0.125)
    p = plan_scurve(d_min * (1 - 1e-13), 0.05, 0.0, 0.05, 0.2, 0.4)
    s, v, _, _ = p.evaluate(np.array([0.0, p.duration]))
    assert s[-1] == p.length and v[-1] == 0.0 and s[0] == 0.0


@pytest.mark.parametrize("args, field", [
    ((0.1, 0.06, 0.0, 0.05, 0.2, 0.4), "v0"),
    ((0.1, 0.0, 0.051, 0.05, 0.2, 0.4), "v1"),
    ((0.1, -0.01, 0.0, 0.05, 0.2, 0.4), "v0"),
    ((0.1, 0.0, -1e-9, 0.05, 0.2, 0.4), "v1"),
    ((-0.1, 0.0, 0.0, 0.05, 0.2, 0.4), "length"),
    ((0.1, 0.0, 0.0, 0.0, 0.2, 0.4), "v_max"),
    ((0.1, 0.0, 0.0, 0.05, -0.2, 0.4), "a_max"),
    ((0.1, 0.0, 0.0, 0.05, 0.2, 0.0), "j_max"),
    ((float("nan"), 0.0, 0.0, 0.05, 0.2, 0.4), "length"),
    ((0.1, float("nan"), 0.0, 0.05, 0.2, 0.4), "v0"),
    ((0.1, 0.0, 0.0, float("inf"), 0.2, 0.4), "v_max"),
    ((0.1, 0.0, 0.0, 0.05, float("nan"), 0.4), "a_max"),
    ((0.1, 0.0, 0.0, 0.05, 0.2, "x"), "j_max"),
])
def test_bad_inputs(args, field):
    with pytest.raises(SegmentError) as info:
        plan_scurve(*args, name="P7")
    assert info.value.segment == "P7"
    assert str(info.value).startswith("segment P7: ") and field in str(info.value)


# ---------------------------------------------------------------- scaling, serialisation
def test_scaled_is_the_optimum_for_scaled_limits():
    p = plan_scurve(0.11, 0.0, 0.0, 0.05, 0.2, 0.4)
    k = 1.7
    q = p.scaled(p.duration * k)
    assert q.duration == p.duration * k
    r = plan_scurve(0.11, 0.0, 0.0, 0.05 / k, 0.2 / k**2, 0.4 / k**3)
    for name in ("t_j1", "t_a", "t_v", "t_j2", "t_d", "v_lim", "a_lim_a", "a_lim_d"):
        assert getattr(q, name) == pytest.approx(getattr(r, name), rel=1e-12, abs=1e-15)
    t = np.linspace(0, p.duration, 1001)
    s, v, a, jk = p.evaluate(t)
    s2, v2, a2, jk2 = q.evaluate(t * k)
    np.testing.assert_allclose(s2, s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v2, v / k, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a2, a / k**2, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(jk2, jk / k**3, rtol=1e-12, atol=1e-14)
    check_profile(q)


@given(st.floats(1.0, 50.0), st.sampled_from([(1.0, 1.0, 2.0), (0.05, 0.2, 0.4), (2.0, 5.0, 20.0)]),
       st.floats(1e-4, 3.0))
@settings(max_examples=60, deadline=None)
def test_scaled_duration_is_exact(k, limits, h):
    p = plan_scurve(h, 0.0, 0.0, *limits)
    target = p.duration * k
    q = p.scaled(target)
    assert q.duration == target
    s, v, _, _ = q.evaluate(np.array([0.0, target]))
    assert s[-1] == h and v[-1] == 0.0 and s[0] == 0.0


def test_scaled_errors_and_standstill():
    p = plan_scurve(0.11, 0.0, 0.0, 0.05, 0.2, 0.4)
    assert p.scaled(p.duration) == p
    with pytest.raises(ValueError):
        p.scaled(p.duration * 0.99)
    with pytest.raises(ValueError):
        p.scaled(float("nan"))
    with pytest.raises(ValueError):
        plan_scurve(0.3, 0.02, 0.0, 0.05, 0.2, 0.4).scaled(100.0)
    z = plan_scurve(0.0, 0.0, 0.0, 0.05, 0.2, 0.4).scaled(2.0)
    assert z.duration == 2.0
    s, v, a, jk = z.evaluate(np.linspace(0, 2, 5))
    assert np.all(s == 0) and np.all(v == 0) and np.all(a == 0) and np.all(jk == 0)


def test_dict_round_trip_is_exact():
    for p in (plan_scurve(0.11, 0.0, 0.0, 0.05, 0.2, 0.4), plan_scurve(1.0, 0.3, 0.1, 1.0, 1.0, 2.0)):
        d = p.to_dict()
        assert all(type(x) is float for x in d.values())
        assert SCurve.from_dict(d) == p
        assert SCurve.from_dict(d).to_dict() == d
    with pytest.raises(ValueError, match="missing"):
        SCurve.from_dict({k: v for k, v in d.items() if k != "t_v"})
    with pytest.raises(ValueError, match="unknown"):
        SCurve.from_dict({**d, "extra": 1.0})


def test_frozen():
    p = plan_scurve(0.11, 0.0, 0.0, 0.05, 0.2, 0.4)
    with pytest.raises(AttributeError):
        p.t_v = 0.0  # type: ignore[misc]


# ---------------------------------------------------------------- properties
speed_fraction = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0))


@st.composite
def feasible(draw, exact_min=True):
    vm = 10 ** draw(st.floats(-2.0, 1.0))
    a = 10 ** draw(st.floats(-2.0, 2.0))
    j = 10 ** draw(st.floats(-1.0, 3.0))
    v0 = vm * draw(speed_fraction)
    v1 = vm * draw(speed_fraction)
    d_min = part_dist(v0, v1, a, j)
    d_full = part_dist(v0, vm, a, j) + part_dist(vm, v1, a, j)
    r = 10 ** draw(st.floats(-9.0 if exact_min else -6.0, 1.0))
    kind = draw(st.sampled_from(["between", "above_min"] + ["exact_min"] * exact_min))
    if kind == "exact_min" and d_min > 0:
        h = d_min
    elif kind == "between" and d_full > d_min:
        h = d_min + (d_full - d_min) * min(r, 1.0)
    else:
        h = (max(d_min, d_full * 1e-3) or vm) * (1.0 + r)
    return h, v0, v1, vm, a, j


@given(feasible())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_profile_properties(case):
    p = plan_scurve(*case)
    check_profile(p, n=1001)


@given(feasible(exact_min=False))
@settings(max_examples=300, deadline=None)
def test_duration_equals_ruckig(case):
    # h exactly at the minimum is left out: rounding can make it infinitesimally too short for
    # ruckig, which then overshoots and comes back (seconds longer); plan_scurve accepts a
    # displacement up to 1e-12 relative below the minimum.  Displacements within 100x ruckig's
    # position tolerance (~1e-10 m) are left out too: there ruckig may pick a profile seconds
    # long (found: h = 4.2e-15 m between v0 = v1 = 0.9999999999999999 v_max, ruckig 4.02 s where
    # cruising takes 4.2e-15 s); sub-10 nm moves are checked by test_profile_properties.
    assume(case[0] >= 1e-8)
    assert_matches_ruckig(case)


def random_case(rng: np.random.Generator) -> tuple[float, ...]:
    """A random feasible case: all speed classes (0, v_max, v0 == v1, any), round and random
    limits, h just above the minimum, in between, exactly reaching v_max, or with a cruise."""
    vm, a, j = 10 ** rng.uniform(-2, 1), 10 ** rng.uniform(-2, 2), 10 ** rng.uniform(-1, 3)
    if rng.uniform() < 0.2:
        a, j = 10.0 ** int(rng.integers(-1, 2)), 10.0 ** int(rng.integers(-1, 3))
    v0 = vm * rng.choice([0.0, 1.0, rng.uniform(), rng.uniform()])
    v1 = vm * rng.choice([0.0, 1.0, rng.uniform(), rng.uniform(), v0 / vm])
    d_min = part_dist(v0, v1, a, j)
    d_full = part_dist(v0, vm, a, j) + part_dist(vm, v1, a, j)
    kind = rng.integers(0, 3)
    if d_full > d_min and kind < 2:
        h = d_min + (d_full - d_min) * (10 ** rng.uniform(-6, 0.5) if kind == 0 else 1.0)
    else:
        h = (max(d_min, d_full * 1e-3) or vm) * (1 + 10 ** rng.uniform(-6, 1))
    return h, v0, v1, vm, a, j


def test_duration_equals_ruckig_many_random_cases():
    """A fixed sample over all the cases; also checks that ruckig (which may use negative
    velocity and overshoot the target) never finds a faster profile."""
    rng = np.random.default_rng(20240601)
    diffs = np.array([assert_matches_ruckig(random_case(rng)) for _ in range(4000)])
    assert len(diffs) == 4000 and np.all(diffs >= -1e-6)


@given(feasible(), st.floats(0.0, 0.999))
@settings(max_examples=100, deadline=None)
def test_shorter_than_minimum_raises(case, frac):
    h, v0, v1, vm, a, j = case
    d_min = part_dist(v0, v1, a, j)
    if d_min * frac >= d_min * (1 - 1e-9):
        return
    with pytest.raises(SegmentError) as info:
        plan_scurve(d_min * frac, v0, v1, vm, a, j, name="S9")
    assert info.value.segment == "S9" and "too short" in str(info.value)
    assert info.value.limit == pytest.approx(d_min, rel=1e-12)


@given(feasible(), st.floats(1.0001, 3.0))
@settings(max_examples=100, deadline=None)
def test_duration_increases_with_length(case, factor):
    h, v0, v1, vm, a, j = case
    if h == 0:
        return
    assert plan_scurve(h * factor, v0, v1, vm, a, j).duration > plan_scurve(*case).duration


@given(feasible(), st.floats(1.0, 3.0), st.integers(0, 2 ** 32 - 1))
@settings(max_examples=300, deadline=None)
def test_sorted_evaluation_is_bit_identical(case, stretch, seed):
    """evaluate() on sorted times (the timescaler's t = k * cycle) slices the phases instead of
    selecting among every formula; it gives the same numbers bit for bit, also at the phase
    boundaries and beyond both ends."""
    from services.timescaler import scurve
    p = plan_scurve(*case)
    if p.v0 == p.v1 == 0.0:
        p = p.scaled(p.duration * stretch)
    T = p.duration
    rng = np.random.default_rng(seed)
    edges = [0.0, T, p.t_j1, p.t_a - p.t_j1, p.t_a, p.t_a + p.t_v, T - p.t_d + p.t_j2, T - p.t_j2]
    t = np.sort(np.concatenate([rng.uniform(-0.1 * T, 1.1 * T, 100), edges,
                                np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf)]))
    fast = p.evaluate(t)
    old, scurve._SORTED_MIN = scurve._SORTED_MIN, 10 ** 9     # the general (np.select) path
    try:
        slow = p.evaluate(t)
    finally:
        scurve._SORTED_MIN = old
    for x, y in zip(fast, slow):
        np.testing.assert_array_equal(x, y)
