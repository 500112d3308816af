"""Tests of the quintic blend law (services/timescaler/quintic.py), thesis eqs. 3.23-3.33."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.errors import SegmentError

from services.timescaler.quintic import QuinticLaw, plan_quintic, plan_quintic_duration


def test_pick_and_place_blend_hand_checked():
    # L = 0.07 m, v0 = 0.05 m/s, v_mid = 0.03 m/s.
    # (3.31): T = 15 * 0.07 / (7 * 0.05 + 8 * 0.03) = 1.05 / 0.59 = 1.7796610 s.
    # D = L - v0 T = 0.07 - 0.0889831 = -0.0189831 m.
    # (3.27): a3 = 10 D / T^3 = -0.0336786, a4 = -15 D / T^4 = 0.0283863, a5 = 6 D / T^5 = -0.0063801.
    # Peak |a| at the jerk roots tau = (3 -+ sqrt 3)/6: (16 sqrt3 / 9) * 0.02 / T = 0.0346044 m/s^2.
    # Peak |jerk| at the ends: 60 |D| / T^3 = 0.2020717 m/s^3.
    q = plan_quintic(0.07, 0.05, 0.03)
    T = 1.05 / 0.59
    assert q.duration == pytest.approx(T, rel=1e-15)
    assert q.duration == pytest.approx(1.7796610169, rel=1e-10)
    a0, a1, a2, a3, a4, a5 = q.coefficients
    assert (a0, a1, a2) == (0.0, 0.05, 0.0)
    assert a3 == pytest.approx(-0.033678609221, rel=1e-9)
    assert a4 == pytest.approx(0.028386256344, rel=1e-9)
    assert a5 == pytest.approx(-0.0063801490449, rel=1e-9)
    assert q.peak_acceleration == pytest.approx(16 * math.sqrt(3) / 9 * 0.02 / T, rel=1e-12)
    assert q.peak_acceleration == pytest.approx(0.0346043590, rel=1e-9)
    assert q.peak_jerk == pytest.approx(0.2020716553, rel=1e-9)
    assert q.min_speed == pytest.approx(0.03, rel=1e-13) and q.max_speed == pytest.approx(0.05, rel=1e-13)
    s, v, a, jk = q.evaluate(np.array([0.0, T / 2, q.duration]))
    assert s[0] == 0.0 and s[2] == 0.07 and v[0] == 0.05 and v[2] == 0.05
    assert a[0] == 0.0 and a[2] == 0.0
    assert v[1] == pytest.approx(0.03, rel=1e-13) and s[1] == pytest.approx(0.035, rel=1e-13)


def test_coefficients_satisfy_the_polynomial_form():
    q = plan_quintic(0.07, 0.05, 0.03)
    t = np.linspace(0, q.duration, 101)
    poly = np.polynomial.Polynomial(q.coefficients)
    s, v, a, jk = q.evaluate(t)
    np.testing.assert_allclose(s, poly(t), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v, poly.deriv(1)(t), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a, poly.deriv(2)(t), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(jk, poly.deriv(3)(t), rtol=1e-10, atol=1e-14)


def test_thesis_relative_slowdown_eq_3_33():
    # p = (v0 - v_M)/v0 = 0.4 with v0 = 0.05: T = 15 L / (15 v0 - 8 p v0)
    L, v0, p = 0.07, 0.05, 0.4
    q = plan_quintic(L, v0, v0 * (1 - p))
    assert q.duration == pytest.approx(15 * L / (15 * v0 - 8 * p * v0), rel=1e-14)


def test_constant_speed_when_v_mid_equals_v0():
    q = plan_quintic(0.1, 0.05, 0.05)
    assert q.duration == pytest.approx(2.0, rel=1e-15)
    t = np.linspace(0, 2, 11)
    s, v, a, jk = q.evaluate(t)
    np.testing.assert_allclose(s, 0.05 * t, rtol=1e-14, atol=1e-17)
    assert np.allclose(v, 0.05, rtol=1e-14) and np.allclose(a, 0, atol=1e-15)
    assert q.peak_acceleration == pytest.approx(0, abs=1e-15)
    assert q.peak_jerk == pytest.approx(0, abs=1e-15)


def test_from_rest_and_to_a_stop():
    q = plan_quintic(0.05, 0.0, 0.04)       # starts and ends at rest
    assert q.duration == pytest.approx(15 * 0.05 / 0.32)
    assert q.min_speed == 0.0 and q.max_speed == pytest.approx(0.04)
    q = plan_quintic(0.05, 0.04, 0.0)       # stops momentarily in the middle
    assert q.min_speed == pytest.approx(0.0, abs=1e-15)


def test_evaluate_clips_and_keeps_shape():
    q = plan_quintic(0.07, 0.05, 0.03)
    s, v, a, _ = q.evaluate(np.array([-1.0, q.duration + 1.0]))
    assert list(s) == [0.0, 0.07] and list(v) == [0.05, 0.05] and list(a) == [0.0, 0.0]
    assert q.evaluate(0.5)[0].shape == ()


def test_plan_quintic_duration_matches_plan_quintic():
    q = plan_quintic(0.07, 0.05, 0.03)
    r = plan_quintic_duration(0.07, 0.05, q.duration)
    assert r.duration == q.duration
    assert r.v_mid == pytest.approx(0.03, rel=1e-14)
    np.testing.assert_allclose(r.coefficients, q.coefficients, rtol=1e-14)
    # the longest admissible duration stops at half time
    t_max = 15 * 0.07 / (7 * 0.05)
    z = plan_quintic_duration(0.07, 0.05, t_max)
    assert z.v_mid == pytest.approx(0.0, abs=1e-15) and z.min_speed >= -1e-15
    # from rest any duration is fine
    assert plan_quintic_duration(0.07, 0.0, 100.0).v_mid == pytest.approx(15 * 0.07 / 800)


def test_dict_round_trip_is_exact():
    q = plan_quintic(0.07, 0.05, 0.03)
    d = q.to_dict()
    assert QuinticLaw.from_dict(d) == q
    assert all(type(c) is float for c in d["coefficients"])
    with pytest.raises(ValueError, match="missing"):
        QuinticLaw.from_dict({k: v for k, v in d.items() if k != "v_mid"})
    with pytest.raises(ValueError, match="unknown"):
        QuinticLaw.from_dict({**d, "x": 1})
    with pytest.raises(ValueError, match="6 coefficients"):
        QuinticLaw.from_dict({**d, "coefficients": [0.0] * 5})


@pytest.mark.parametrize("args, text", [
    ((0.0, 0.05, 0.03), "length"),
    ((-0.1, 0.05, 0.03), "length"),
    ((0.07, -0.05, 0.03), "v0"),
    ((0.07, 0.05, -0.03), "v_mid"),
    ((0.07, 0.0, 0.0), "forever"),
    ((float("nan"), 0.05, 0.03), "length"),
    ((0.07, float("nan"), 0.03), "v0"),
    ((0.07, 0.05, float("inf")), "v_mid"),
    ((0.07, None, 0.03), "v0"),
])
def test_plan_quintic_errors(args, text):
    with pytest.raises(SegmentError) as info:
        plan_quintic(*args, name="B2")
    assert info.value.segment == "B2" and text in str(info.value)


def test_plan_quintic_duration_errors():
    t_max = 15 * 0.07 / (7 * 0.05)
    with pytest.raises(SegmentError) as info:
        plan_quintic_duration(0.07, 0.05, t_max * 1.01, name="B4")
    err = info.value
    assert err.segment == "B4" and "negative" in str(err)
    assert err.value == t_max * 1.01 and err.limit == pytest.approx(t_max)
    for bad in ((0.07, 0.05, 0.0), (0.07, 0.05, -1.0), (0.07, 0.05, float("nan")),
                (0.0, 0.05, 1.0), (0.07, -0.01, 1.0)):
        with pytest.raises(SegmentError, match="segment B4"):
            plan_quintic_duration(*bad, name="B4")


# ---------------------------------------------------------------- properties
laws = st.tuples(
    st.floats(1e-4, 2.0),                                   # length
    st.one_of(st.just(0.0), st.floats(1e-3, 3.0)),          # v0
    st.one_of(st.just(0.0), st.floats(1e-3, 3.0)),          # v_mid
).filter(lambda c: c[1] + c[2] > 0)


@given(laws)
@settings(max_examples=200, deadline=None)
def test_boundary_conditions_and_peaks(case):
    L, v0, vm = case
    q = plan_quintic(L, v0, vm)
    T = q.duration
    assert pytest.approx(15 * L / (7 * v0 + 8 * vm), rel=1e-15) == T
    s, v, a, jk = q.evaluate(np.array([0.0, T / 2, T]))
    assert s[0] == 0.0 and s[2] == L and v[0] == v0 and v[2] == v0 and a[0] == 0 and a[2] == 0
    assert v[1] == pytest.approx(vm, rel=1e-12, abs=1e-14 * max(v0, vm))
    assert s[1] == pytest.approx(L / 2, rel=1e-12)        # the law is symmetric about T/2
    # peaks: analytic against dense sampling, and the closed forms
    t = np.linspace(0.0, T, 20001)
    s, v, a, jk = q.evaluate(t)
    scale_a = abs(vm - v0) / T
    # rounding floor: D = L - v0 T carries ~1e-16 L of rounding, giving ~1e-13 v / T in a
    tiny_v = 1e-12 * max(v0, vm)
    tiny_a, tiny_j = tiny_v / T, tiny_v / T**2
    assert q.peak_acceleration >= np.abs(a).max() - tiny_a
    assert q.peak_acceleration == pytest.approx(np.abs(a).max(), rel=1e-6, abs=tiny_a)
    assert q.peak_acceleration == pytest.approx(16 * math.sqrt(3) / 9 * scale_a, rel=1e-9, abs=tiny_a)
    assert q.peak_jerk == pytest.approx(np.abs(jk).max(), rel=1e-9, abs=tiny_j)
    assert q.peak_jerk == pytest.approx(60 * abs(L - v0 * T) / T**3, rel=1e-9, abs=tiny_j)
    assert q.min_speed == pytest.approx(min(v0, vm), rel=1e-12, abs=tiny_v)
    assert q.max_speed == pytest.approx(max(v0, vm), rel=1e-12, abs=tiny_v)
    # speed between v0 and v_mid, never negative; s monotonic within [0, L]
    assert np.all(v >= min(v0, vm) - 1e-12 * max(v0, vm)) and np.all(v <= max(v0, vm) * (1 + 1e-12))
    assert np.all(np.diff(s) >= 0) and s.min() >= 0 and s.max() <= L
    # derivatives consistent: trapezoid integral of v is s
    dt = t[1] - t[0]
    s_int = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    assert np.max(np.abs(s_int - s)) <= q.peak_jerk * dt**2 * T / 6 + 1e-10 * L


@given(laws, st.floats(0.05, 1.0))
@settings(max_examples=100, deadline=None)
def test_duration_form_round_trips(case, frac):
    L, v0, vm = case
    T = plan_quintic(L, v0, vm).duration
    r = plan_quintic_duration(L, v0, T)
    assert r.v_mid == pytest.approx(vm, rel=1e-12, abs=1e-14 * max(v0, vm))
    # any T up to the bound gives a law whose speed stays >= 0
    if v0 > 0:
        t_max = 15 * L / (7 * v0)
        law = plan_quintic_duration(L, v0, t_max * frac)
        assert law.min_speed >= -1e-12 * v0
        _, v, _, _ = law.evaluate(np.array([law.duration / 2]))
        assert v[0] == pytest.approx(law.v_mid, rel=1e-10, abs=1e-13 * v0)
