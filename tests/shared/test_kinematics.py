"""Robot model: home pose, FK/IK round trips, analytic derivatives against finite differences,
unreachable and singular detection."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shared.config import load_robot
from shared.errors import KinematicsError
from shared.kinematics import SINGULAR_TOL, axis_space, forward, inverse, point_e, shaft_v5, wrist_offset

ROBOT = load_robot()
G = ROBOT.geometry
HOME_W = np.array([G.r4, 0.0, -G.h4 - G.r5])          # H - D at q4 = q5 = 0

pose = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-1.5, -1.1),
                 st.floats(-np.pi, np.pi), st.floats(-1.0, 1.0))


def _ik(tcp, q45, **kw):
    return inverse(np.atleast_2d(tcp), np.atleast_2d(q45), ROBOT, **kw)


# --------------------------------------------------------------------------- positions

def test_home_pose():
    fk = forward(np.zeros((1, 5)), ROBOT)
    np.testing.assert_allclose(fk.d[0], [0.0, 0.0, -0.890], atol=1e-3)
    np.testing.assert_allclose(fk.tcp[0], [0.0632, 0.0, -1.157], atol=1e-3)
    np.testing.assert_allclose(fk.e[0], [0.0632, 0.0, fk.d[0, 2]], atol=1e-15)
    np.testing.assert_allclose(fk.tcp[0] - fk.d[0], HOME_W, atol=1e-15)
    ik = _ik(fk.tcp, [0.0, 0.0])
    np.testing.assert_allclose(ik.q, 0.0, atol=1e-12)
    np.testing.assert_allclose(ik.d, fk.d, atol=1e-14)
    assert not ik.unreachable.any() and not ik.singular.any() and ik.ok.all()
    assert ik.dq is None and ik.ddq is None and ik.dddq is None
    assert fk.tcp_vel is None and fk.d_vel is None


def test_home_pose_is_symmetric_and_elbow_out():
    ik = _ik([0.0632, 0.0, -1.2], [0.0, 0.0])
    q = ik.q[0, :3]
    np.testing.assert_allclose(q, q[0], atol=1e-12)
    # elbow out: B_i lies outside the circle of radius r0 (cos theta > 0 here)
    assert np.cos(q[0] - G.q0) > 0.5


def test_tool_length_extends_the_swivel_arm():
    robot = dataclasses.replace(ROBOT, geometry=dataclasses.replace(G, tool_length=0.1))
    fk0 = forward(np.array([[0.0, 0.0, 0.0, 0.3, 0.4]]), ROBOT)
    fk1 = forward(np.array([[0.0, 0.0, 0.0, 0.3, 0.4]]), robot)
    arm = fk1.tcp[0] - fk0.tcp[0]          # 0.1 m along the swivel arm direction
    np.testing.assert_allclose(arm, 0.1 * np.array([np.sin(0.4) * np.cos(0.3),
                                                    np.sin(0.4) * np.sin(0.3), -np.cos(0.4)]),
                               atol=1e-15)
    np.testing.assert_allclose(fk1.d, fk0.d)
    np.testing.assert_allclose(fk1.e, fk0.e)


def test_wrist_offset_and_point_e():
    q45 = np.array([[0.0, 0.0], [np.pi / 2, 0.5], [-2.0, -1.0]])
    w = wrist_offset(q45, ROBOT)
    u = G.r4 + G.r5 * np.sin(q45[:, 1])
    np.testing.assert_allclose(w, np.c_[u * np.cos(q45[:, 0]), u * np.sin(q45[:, 0]),
                                        -G.h4 - G.r5 * np.cos(q45[:, 1])], atol=1e-15)
    d = np.array([[0.1, 0.2, -0.9]] * 3)
    e = point_e(d, q45[:, 0], ROBOT)
    np.testing.assert_allclose(e[:, 2], d[:, 2])
    np.testing.assert_allclose(np.hypot(*(e - d)[:, :2].T), G.r4)


@settings(max_examples=300, deadline=None)
@given(pose)
def test_ik_fk_round_trip(p):
    tcp, q45 = np.array([p[:3]]), np.array([p[3:]])
    ik = inverse(tcp, q45, ROBOT, strict=False)
    assume(ik.ok[0])
    fk = forward(ik.q, ROBOT)
    np.testing.assert_allclose(fk.tcp, tcp, atol=1e-10)
    np.testing.assert_allclose(fk.d, ik.d, atol=1e-10)
    np.testing.assert_allclose(fk.e, ik.e, atol=1e-10)
    # and back: FK -> IK gives the same joints (same branch)
    ik2 = inverse(fk.tcp, q45, ROBOT)
    np.testing.assert_allclose(ik2.q, ik.q, atol=1e-10)


def test_round_trip_batch_over_the_workspace():
    rng = np.random.default_rng(7)
    n = 20_000
    tcp = np.c_[rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-1.5, -1.1, n)]
    q45 = np.c_[rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.0, 1.0, n)]
    ik = inverse(tcp, q45, ROBOT, strict=False)
    assert ik.ok.mean() > 0.99          # the box is (nearly) all reachable
    fk = forward(ik.q[ik.ok], ROBOT)
    assert np.abs(fk.tcp - tcp[ik.ok]).max() < 1e-10
    np.testing.assert_array_equal(ik.q[:, 3:], q45)


# --------------------------------------------------------------------------- derivatives

def _task_path(t, c, amp, freq, phase):
    """Smooth TCP + wrist path X(t) = c + amp sin(freq t + phase), with its derivatives 0..3."""
    ph = freq * t[:, None] + phase
    s, co = np.sin(ph), np.cos(ph)
    return [c + amp * s, amp * freq * co, -amp * freq ** 2 * s, -amp * freq ** 3 * co]


path_params = st.tuples(
    st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-1.4, -1.2),      # centre of H
    st.floats(0.0, 0.15), st.floats(0.0, 0.15), st.floats(0.0, 0.1),        # amplitudes of H
    st.floats(0.0, 2.0), st.floats(0.0, 0.8),                               # amplitudes q4, q5
    st.lists(st.floats(0.2, 3.0), min_size=5, max_size=5),                  # frequencies
    st.lists(st.floats(0.0, 6.3), min_size=5, max_size=5))                  # phases


def _ik_on_path(params, t):
    c = np.array([params[0], params[1], params[2], 0.0, 0.0])
    amp = np.array(params[3:8])
    X = _task_path(t, c, amp, np.array(params[8]), np.array(params[9]))
    return inverse(X[0][:, :3], X[0][:, 3:], ROBOT, vel=X[1][:, :3], dq45=X[1][:, 3:],
                   acc=X[2][:, :3], ddq45=X[2][:, 3:], jerk=X[3][:, :3], dddq45=X[3][:, 3:]), X


def _close(a, b, rel):
    scale = 1.0 + np.abs(b).max()
    assert np.abs(a - b).max() <= rel * scale, (np.abs(a - b).max(), scale)


@settings(max_examples=25, deadline=None)
@given(path_params)
def test_ik_derivatives_against_finite_differences(params):
    t = np.linspace(0.0, 4.0, 41)
    ik, _ = _ik_on_path(params, t)
    h = 1e-5
    ikp, _ = _ik_on_path(params, t + h)
    ikm, _ = _ik_on_path(params, t - h)
    # each analytic derivative against the central difference of the one below
    _close((ikp.q - ikm.q) / (2 * h), ik.dq, 1e-7)
    _close((ikp.dq - ikm.dq) / (2 * h), ik.ddq, 1e-7)
    _close((ikp.ddq - ikm.ddq) / (2 * h), ik.dddq, 1e-7)
    # and against differences of the position map alone
    H = 1e-3
    qs = [_ik_on_path(params, t + k * H)[0].q for k in (-2, -1, 1, 2)]
    _close((qs[2] - ik.q - (ik.q - qs[1])) / H ** 2, ik.ddq, 1e-5)
    _close((qs[3] - 2 * qs[2] + 2 * qs[1] - qs[0]) / (2 * H ** 3), ik.dddq, 1e-4)


def _joint_path(t, centre, amp, freq, phase):
    ph = freq * t[:, None] + phase
    return (centre + amp * np.sin(ph), amp * freq * np.cos(ph), -amp * freq ** 2 * np.sin(ph))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=5, max_size=5),
       st.lists(st.floats(0.0, 0.4), min_size=5, max_size=5),
       st.lists(st.floats(0.2, 3.0), min_size=5, max_size=5))
def test_fk_derivatives_against_finite_differences(centre, amp, freq):
    centre, amp, freq = np.array(centre), np.array(amp), np.array(freq)
    phase = np.arange(5.0)
    t = np.linspace(0.0, 4.0, 41)
    h = 1e-5

    def fk(tt):
        q, dq, ddq = _joint_path(tt, centre, amp, freq, phase)
        return forward(q, ROBOT, dq=dq, ddq=ddq)

    f, fp, fm = fk(t), fk(t + h), fk(t - h)
    _close((fp.tcp - fm.tcp) / (2 * h), f.tcp_vel, 1e-7)
    _close((fp.tcp_vel - fm.tcp_vel) / (2 * h), f.tcp_acc, 1e-7)
    _close((fp.d - fm.d) / (2 * h), f.d_vel, 1e-7)
    _close((fp.d_vel - fm.d_vel) / (2 * h), f.d_acc, 1e-7)
    H = 1e-4
    f2p, f2m = fk(t + H), fk(t - H)
    _close((f2p.tcp - 2 * f.tcp + f2m.tcp) / H ** 2, f.tcp_acc, 1e-5)


@settings(max_examples=25, deadline=None)
@given(path_params)
def test_fk_derivatives_match_ik(params):
    t = np.linspace(0.0, 4.0, 41)
    ik, X = _ik_on_path(params, t)
    fk = forward(ik.q, ROBOT, dq=ik.dq, ddq=ik.ddq)
    _close(fk.tcp, X[0][:, :3], 1e-12)
    _close(fk.tcp_vel, X[1][:, :3], 1e-11)
    _close(fk.tcp_acc, X[2][:, :3], 1e-10)


def test_missing_wrist_derivatives_are_zero():
    t = np.linspace(0.0, 1.0, 5)
    X = _task_path(t, np.array([0.0, 0.0, -1.3, 0.4, 0.2]), np.array([0.1, 0.1, 0.05, 0, 0]),
                   np.ones(5), np.zeros(5))
    a = inverse(X[0][:, :3], X[0][:, 3:], ROBOT, vel=X[1][:, :3], acc=X[2][:, :3])
    b = inverse(X[0][:, :3], X[0][:, 3:], ROBOT, vel=X[1][:, :3], dq45=np.zeros((5, 2)),
                acc=X[2][:, :3], ddq45=np.zeros((5, 2)))
    np.testing.assert_array_equal(a.ddq, b.ddq)
    assert a.dddq is None


# --------------------------------------------------------------------------- bad samples

def _boundary_pose(direction):
    """A TCP pose just inside the reachable workspace along ``direction`` from home: one arm is
    within a few micrometres of full stretch (serial singularity)."""
    base, d = np.array([0.0, 0.0, -0.89]), np.asarray(direction, float)
    lo, hi = 0.0, 3.0
    for _ in range(80):     # bisection, test helper only
        mid = 0.5 * (lo + hi)
        if inverse((base + mid * d + HOME_W)[None], np.zeros((1, 2)), ROBOT,
                   strict=False).unreachable[0]:
            hi = mid
        else:
            lo = mid
    return base + lo * d + HOME_W


def test_ik_unreachable_and_singular_by_index():
    tcp = np.tile([0.05, 0.0, -1.3], (10, 1))
    tcp[3] = [0.0, 0.0, -3.0]          # far below: unreachable
    tcp[7] = [2.0, 0.0, -1.3]          # far out: unreachable
    tcp[5] = _boundary_pose([1.0, 0.0, 0.0])   # singular
    q45 = np.zeros((10, 2))
    vel = np.ones((10, 3))
    res = inverse(tcp, q45, ROBOT, vel=vel, acc=vel, jerk=vel, strict=False)
    np.testing.assert_array_equal(np.flatnonzero(res.unreachable), [3, 7])
    np.testing.assert_array_equal(np.flatnonzero(res.singular), [5])
    np.testing.assert_array_equal(np.flatnonzero(~res.ok), [3, 5, 7])
    for a in (res.q, res.dq, res.ddq, res.dddq, res.d, res.e):
        assert np.isfinite(a).all()
    with pytest.raises(KinematicsError) as info:
        inverse(tcp, q45, ROBOT, vel=vel)
    err = info.value
    assert err.indices == [3, 5, 7] and err.reason == "unreachable"
    assert "sample 3 is unreachable" in str(err) and "3 of 10" in str(err)
    with pytest.raises(KinematicsError) as info:
        inverse(tcp[4:6], q45[4:6], ROBOT)
    assert info.value.indices == [1] and info.value.reason == "singular"
    assert "sample 1 is singular" in str(info.value)


def _assert_reported(res, bad):
    """``bad`` (and nothing else) unreachable and non-finite, every value finite, 0 there."""
    np.testing.assert_array_equal(np.flatnonzero(res.unreachable), bad)
    np.testing.assert_array_equal(np.flatnonzero(res.nonfinite), bad)
    assert not res.singular[bad].any()
    for a in (res.q, res.dq, res.ddq, res.dddq, res.d, res.e):
        if a is not None:
            assert np.isfinite(a).all()
            assert (a[bad] == 0.0).all()


@pytest.mark.filterwarnings("error")     # no RuntimeWarning either: the overflow is reported
@pytest.mark.parametrize("where", ["tcp", "q45", "vel", "dq45", "acc", "ddq45", "jerk", "dddq45"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_ik_non_finite_input_is_unreachable_by_index(where, value):
    n = 6
    args = dict(tcp=np.tile([0.05, 0.0, -1.3], (n, 1)), q45=np.zeros((n, 2)),
                vel=np.full((n, 3), 0.1), dq45=np.full((n, 2), 0.1), acc=np.full((n, 3), 0.1),
                ddq45=np.full((n, 2), 0.1), jerk=np.full((n, 3), 0.1), dddq45=np.full((n, 2), 0.1))
    args[where][[1, 4], -1] = value
    tcp, q45 = args.pop("tcp"), args.pop("q45")
    res = inverse(tcp, q45, ROBOT, strict=False, **args)
    _assert_reported(res, [1, 4])
    ok = inverse(tcp[[0, 2, 3, 5]], q45[[0, 2, 3, 5]], ROBOT, **{k: v[[0, 2, 3, 5]] for k, v in args.items()})
    np.testing.assert_array_equal(res.dddq[[0, 2, 3, 5]], ok.dddq)   # the others are unchanged
    with pytest.raises(KinematicsError, match="sample 1 is unreachable") as info:
        inverse(tcp, q45, ROBOT, **args)
    assert info.value.indices == [1, 4] and info.value.reason == "unreachable"


@pytest.mark.filterwarnings("error")
def test_ik_nan_intermediate_values_are_unreachable():
    """Finite inputs whose squares overflow (R^2 - K^2 = inf - inf = NaN, for which Q2 < 0 is
    False) and derivatives whose joint rates overflow are unreachable, not NaN."""
    tcp = np.tile([0.05, 0.0, -1.3], (5, 1))
    tcp[1] = [1e308, 0.0, -1.3]
    tcp[2] = [1e200, -1e200, 1e200]
    vel = np.full((5, 3), 0.1)
    vel[3] = [1e300, 1e300, 1e300]           # finite, but theta'^2 overflows in theta''
    res = inverse(tcp, np.zeros((5, 2)), ROBOT, vel=vel, acc=vel, jerk=vel, strict=False)
    _assert_reported(res, [1, 2, 3])
    res = inverse(tcp[:3], np.zeros((3, 2)), ROBOT, strict=False)
    _assert_reported(res, [1, 2])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["tcp", "q45", "vel", "acc", "jerk"]), st.integers(0, 7),
                          st.integers(0, 2),
                          st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e200, 1e155])),
                max_size=6))
def test_ik_never_returns_nan(changes):
    """Whatever NaN, infinity or huge value is put where: every returned value is finite, the
    samples given a non-finite value are unreachable, and the untouched samples come out as
    they would alone."""
    n = 8
    args = dict(tcp=np.tile([0.05, 0.0, -1.3], (n, 1)), q45=np.zeros((n, 2)), vel=np.full((n, 3), 0.1),
                acc=np.full((n, 3), 0.1), jerk=np.full((n, 3), 0.1))
    for where, i, col, value in changes:
        args[where][i, min(col, args[where].shape[1] - 1)] = value
    with np.errstate(all="ignore"):
        res = inverse(args["tcp"], args["q45"], ROBOT, vel=args["vel"], acc=args["acc"], jerk=args["jerk"],
                      strict=False)
    for a in (res.q, res.dq, res.ddq, res.dddq, res.d, res.e):
        assert np.isfinite(a).all()
    assert (res.unreachable >= res.nonfinite).all()
    touched = sorted({i for _, i, _, _ in changes})
    given_bad = [i for i in touched if not all(np.isfinite(args[w][i]).all() for w in args)]
    assert res.nonfinite[given_bad].all()
    clean = [i for i in range(n) if i not in touched]
    np.testing.assert_array_equal(np.flatnonzero(~res.ok[clean]), [])
    if clean:
        alone = inverse(args["tcp"][clean], args["q45"][clean], ROBOT, vel=args["vel"][clean],
                        acc=args["acc"][clean], jerk=args["jerk"][clean])
        np.testing.assert_array_equal(res.dddq[clean], alone.dddq)


@pytest.mark.parametrize("direction", [(0, 0, -1), (-1, 0, 0), (0, 1, 0), (0.6, -0.8, 0)])
def test_ik_singular_at_full_stretch(direction):
    p = _boundary_pose(direction)
    res = inverse(p[None], np.zeros((1, 2)), ROBOT, strict=False)
    assert res.singular[0] and not res.unreachable[0]
    # a millimetre inside, it is regular again
    inner = p - 1e-3 * np.asarray(direction, float) / np.linalg.norm(direction)
    assert inverse(inner[None], np.zeros((1, 2)), ROBOT).ok[0]


def test_fk_unreachable_and_parallel_singular_by_index():
    # q1 alone: the spheres stop intersecting between q1 = -2.5 and -3 (forearms coplanar there)
    def unreach(q1):
        return forward(np.array([[q1, 0, 0, 0, 0]]), ROBOT, strict=False).unreachable[0]
    lo, hi = -2.5, -3.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unreach(mid) else (mid, hi)
    q = np.zeros((6, 5))
    q[2, 0] = -3.0
    q[4, 0] = lo + 1e-9
    res = forward(q, ROBOT, dq=np.ones((6, 5)), ddq=np.ones((6, 5)), strict=False)
    np.testing.assert_array_equal(np.flatnonzero(res.unreachable), [2])
    np.testing.assert_array_equal(np.flatnonzero(res.singular), [4])
    for a in (res.d, res.e, res.tcp, res.d_vel, res.d_acc, res.tcp_vel, res.tcp_acc):
        assert np.isfinite(a).all()
    with pytest.raises(KinematicsError, match="sample 2 is unreachable") as info:
        forward(q, ROBOT)
    assert info.value.indices == [2, 4]
    # a little further from the singularity it is regular
    assert forward(np.array([[lo + 1e-2, 0, 0, 0, 0]]), ROBOT).ok[0]


def test_singular_tolerance_is_configurable():
    p = _boundary_pose([0, 0, -1]) + [0, 0, 1e-4]
    assert inverse(p[None], np.zeros((1, 2)), ROBOT).ok[0]
    assert inverse(p[None], np.zeros((1, 2)), ROBOT, strict=False,
                   singular_tol=30 * SINGULAR_TOL).singular[0]


def test_bad_arguments():
    with pytest.raises(ValueError, match="shape"):
        inverse(np.zeros((3, 2)), np.zeros((3, 2)), ROBOT)
    with pytest.raises(ValueError, match="shape"):
        inverse(np.zeros((3, 3)), np.zeros((2, 2)), ROBOT)
    with pytest.raises(ValueError, match="non-finite value at sample 1"):
        forward(np.array([[0, 0, 0, 0, 0], [np.nan, 0, 0, 0, 0]]), ROBOT)
    with pytest.raises(ValueError, match="acc given without vel"):
        inverse(np.zeros((1, 3)), np.zeros((1, 2)), ROBOT, acc=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="dq45 given without vel"):
        inverse(np.zeros((1, 3)), np.zeros((1, 2)), ROBOT, dq45=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="ddq given without dq"):
        forward(np.zeros((1, 5)), ROBOT, ddq=np.zeros((1, 5)))


def test_empty_and_large_batches():
    ik = inverse(np.zeros((0, 3)), np.zeros((0, 2)), ROBOT, vel=np.zeros((0, 3)))
    assert ik.q.shape == (0, 5) and ik.dq.shape == (0, 5)
    fk = forward(np.zeros((0, 5)), ROBOT, dq=np.zeros((0, 5)))
    assert fk.tcp.shape == (0, 3) and fk.tcp_vel.shape == (0, 3)
    # more samples than one internal block: results do not depend on the blocking
    n = 20_000
    rng = np.random.default_rng(3)
    tcp = np.c_[rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-1.4, -1.2, n)]
    q45 = rng.uniform(-1, 1, (n, 2))
    big = inverse(tcp, q45, ROBOT)
    small = inverse(tcp[-7:], q45[-7:], ROBOT)
    np.testing.assert_array_equal(big.q[-7:], small.q)


# --------------------------------------------------------------------------- A5 coupling

def test_shaft_v5_and_axis_space():
    dr = ROBOT.drives
    assert shaft_v5(1.0, 0.0, ROBOT) == dr.coupling_a4
    assert shaft_v5(0.0, 1.0, ROBOT) == dr.gear_a5 == 19.5
    np.testing.assert_allclose(shaft_v5(np.array([0.5, -1.0]), np.array([0.1, 0.2]), ROBOT),
                               [0.5 + 1.95, -1.0 + 3.9])
    x = np.arange(10.0).reshape(2, 5)
    a = axis_space(x, ROBOT)
    np.testing.assert_array_equal(a[:, :4], x[:, :4])
    np.testing.assert_allclose(a[:, 4], x[:, 3] + 19.5 * x[:, 4])
    with pytest.raises(ValueError):
        axis_space(np.zeros((2, 4)), ROBOT)


def test_ik_workspace_is_per_thread_and_keeps_no_state():
    """The IK's scratch arrays are reused from call to call (per thread): results do not depend
    on what ran before, in this thread or concurrently in others."""
    import threading
    rng = np.random.default_rng(11)
    n = 3000
    tcp = np.c_[rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-1.4, -1.2, n)]
    q45 = rng.uniform(-1, 1, (n, 2))
    d = [rng.normal(size=(n, k)) for k in (3, 2, 3, 2, 3, 2)]

    def solve(m):
        return inverse(tcp[:m], q45[:m], ROBOT, vel=d[0][:m], dq45=d[1][:m], acc=d[2][:m], ddq45=d[3][:m],
                       jerk=d[4][:m], dddq45=d[5][:m], strict=False)

    ref = solve(n)
    results = []

    def worker():
        for m in (17, n, 200, n):
            results.append((m, solve(m)))

    threads = [threading.Thread(target=worker) for _ in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(results) == 12
    for m, res in results:
        for a, b in ((res.q, ref.q), (res.dq, ref.dq), (res.ddq, ref.ddq), (res.dddq, ref.dddq), (res.e, ref.e)):
            np.testing.assert_array_equal(a, b[:m])


def test_ik_with_its_second_half_in_the_worker_is_the_ik_of_small_pieces(monkeypatch):
    """From SPLIT samples on, inverse computes the second half in the worker thread: the same
    numbers and masks bit for bit as pieces too small to split (no worker), out-of-reach and
    non-finite samples in both halves included; and called from the worker itself (the bound's
    IK runs there) it computes inline, with the same result."""
    from shared import kinematics as kin
    from shared import worker
    monkeypatch.setattr(worker, "ENABLED", True)          # whatever the machine's load
    rng = np.random.default_rng(5)
    n = 3 * kin.SPLIT + 5
    tcp = np.c_[rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-1.4, -1.2, n)]
    q45 = rng.uniform(-1, 1, (n, 2))
    d = [rng.normal(size=(n, k)) for k in (3, 2, 3, 2, 3, 2)]
    for k in (3, n // 2 - 1, n // 2, n - 2):
        tcp[k] = (3.0, 0.0, -1.3)                          # out of reach, either side of the split
    tcp[n - 9, 2] = np.nan
    d[2][17, 1] = np.inf

    def solve(lo, hi):
        return inverse(tcp[lo:hi], q45[lo:hi], ROBOT, vel=d[0][lo:hi], dq45=d[1][lo:hi], acc=d[2][lo:hi],
                       ddq45=d[3][lo:hi], jerk=d[4][lo:hi], dddq45=d[5][lo:hi], strict=False)

    whole = solve(0, n)
    assert worker._POOL is not None                        # the worker took a half
    step = kin.SPLIT - 1
    pieces = [solve(lo, min(lo + step, n)) for lo in range(0, n, step)]
    nested = worker.beside(solve, 0, n)
    assert nested is not None
    inline = nested.result(timeout=120)
    fields = ("q", "dq", "ddq", "dddq", "d", "e", "unreachable", "singular", "nonfinite")
    for name in fields:
        ref = np.concatenate([getattr(p, name) for p in pieces])
        np.testing.assert_array_equal(getattr(whole, name), ref, err_msg=name)
        np.testing.assert_array_equal(getattr(inline, name), ref, err_msg=name)
    assert whole.unreachable[[3, n // 2 - 1, n // 2, n - 2, n - 9, 17]].all()
    assert whole.nonfinite[[n - 9, 17]].all()


def test_shaft_v5_into_out_even_its_own_input():
    rng = np.random.default_rng(2)
    q4, q5 = rng.normal(size=(2, 50))
    want = shaft_v5(q4, q5, ROBOT)
    out = np.empty(50)
    assert shaft_v5(q4, q5, ROBOT, out=out) is out
    np.testing.assert_array_equal(out, want)
    a, b = q4.copy(), q5.copy()
    np.testing.assert_array_equal(shaft_v5(a, b, ROBOT, out=b), want)      # out is q5
    a, b = q4.copy(), q5.copy()
    np.testing.assert_array_equal(shaft_v5(a, b, ROBOT, out=a), want)      # out is q4
