"""Machine-coordinate map and its inverse."""
from __future__ import annotations

import contextlib
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared import machine
from shared.config import MachineAxis, load_robot
from shared.errors import ConfigError
from shared.machine import from_machine, machine_matrix, to_machine

ROBOT = load_robot()
DEG = 180.0 / math.pi
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

CUSTOM = dataclasses.replace(ROBOT, machine=(
    MachineAxis(gear=-55.0, unit="rad", offset=1.5),
    MachineAxis(gear=55.0, unit="deg", offset=-30.0),
    MachineAxis(gear=2.0, unit="deg", offset=0.25, coupling=0.5),   # an odd coupling on a3
    MachineAxis(gear=28.11, unit="rad", offset=-2.0),
    MachineAxis(gear=19.5, unit="deg", offset=90.0, coupling=-1.0),
))

pairs = st.integers(1, 20).flatmap(lambda n: st.tuples(
    *[arrays(np.float64, (n, 5), elements=st.floats(-7.0, 7.0))] * 2))


def test_default_is_motor_side_degrees_with_the_a5_coupling():
    q = np.array([[0.1, -0.2, 0.3, 0.4, 0.5]])
    dq = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    m, dm = to_machine(q, ROBOT, dq)
    np.testing.assert_allclose(m[0, :3], 55.0 * q[0, :3] * DEG)
    np.testing.assert_allclose(m[0, 3], 28.11 * 0.4 * DEG)
    np.testing.assert_allclose(m[0, 4], (0.4 + 19.5 * 0.5) * DEG)
    np.testing.assert_allclose(dm[0, 4], (4.0 + 19.5 * 5.0) * DEG)
    assert to_machine(q, ROBOT)[1] is None


def test_offsets_apply_to_positions_only():
    z = np.zeros((1, 5))
    m, dm = to_machine(z, CUSTOM, z)
    np.testing.assert_allclose(m[0], [1.5, -30.0, 0.25, -2.0, 90.0])
    np.testing.assert_array_equal(dm, 0.0)
    q = np.array([[0.0, 0.0, 0.2, 1.0, 0.1]])
    m, _ = to_machine(q, CUSTOM)
    np.testing.assert_allclose(m[0, 2], DEG * (2.0 * 0.2 + 0.5 * 1.0) + 0.25)
    np.testing.assert_allclose(m[0, 4], DEG * (19.5 * 0.1 - 1.0) + 90.0)


@settings(max_examples=60, deadline=None)
@given(pairs)
def test_from_machine_inverts_to_machine(qdq):
    q, dq = qdq
    for robot in (ROBOT, CUSTOM):
        m, dm = to_machine(q, robot, dq)
        q2, dq2 = from_machine(m, robot, dm)
        np.testing.assert_allclose(q2, q, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dq2, dq, rtol=1e-12, atol=1e-12)
        m3, dm3 = to_machine(q2, robot, dq2)
        np.testing.assert_allclose(m3, m, rtol=1e-12, atol=1e-9)


def test_matrix_form_agrees():
    q = np.random.default_rng(1).normal(size=(8, 5))
    for robot in (ROBOT, CUSTOM):
        A, b = machine_matrix(robot)
        np.testing.assert_allclose(q @ A.T + b, to_machine(q, robot)[0], rtol=1e-13, atol=1e-12)


def test_errors():
    bad = dataclasses.replace(ROBOT, machine=ROBOT.machine[:3] + (
        MachineAxis(gear=2.0, coupling=-2.0), ROBOT.machine[4]))
    with pytest.raises(ConfigError, match="machine.a4"):
        from_machine(np.zeros((1, 5)), bad)
    with pytest.raises(ValueError, match="shape"):
        to_machine(np.zeros((2, 4)), ROBOT)
    with pytest.raises(ValueError, match="shape"):
        to_machine(np.zeros((2, 5)), ROBOT, np.zeros((3, 5)))


# --- the column-by-column, blocked map is bit for bit the broadcast form it replaced -------------

def _ref_to_machine(q, robot, dq=None):
    """The broadcast implementation (before the blocked one), kept as the reference."""
    scale, coupling, offset = _ref_coeffs(robot)
    m = q * scale
    m += q[:, 3:4] * coupling
    m += offset
    dm = None
    if dq is not None:
        dm = dq * scale
        dm += dq[:, 3:4] * coupling
    return m, dm


def _ref_from_machine(m, robot, dm=None):
    scale, coupling, offset = _ref_coeffs(robot)
    s4 = scale[3] + coupling[3]

    def invert(x, off):
        x4 = (x[:, 3] - off[3]) / s4
        out = x - off
        out -= x4[:, None] * coupling
        out /= scale
        out[:, 3] = x4
        return out

    return invert(m, offset), None if dm is None else invert(dm, np.zeros(5))


def _ref_coeffs(robot):
    axes = robot.machine
    f = np.array([a.unit_factor for a in axes])
    return (f * np.array([a.gear for a in axes]), f * np.array([a.coupling for a in axes]),
            np.array([a.offset for a in axes]))


def _same(a, b) -> bool:
    """Equal values, NaN where NaN, and the same sign of every zero (and every other non-NaN)."""
    if a is None or b is None:
        return a is None and b is None
    nan = np.isnan(a)
    return (a.shape == b.shape and b.flags.c_contiguous and np.array_equal(a, b, equal_nan=True)
            and np.array_equal(np.signbit(a[~nan]), np.signbit(b[~nan])))


def _assert_same_as_reference(q, dq, robot):
    m, dm = to_machine(q, robot, dq)
    rm, rdm = _ref_to_machine(q, robot, dq)
    assert _same(rm, m) and _same(rdm, dm)
    assert _same(rm, to_machine(q, robot)[0]) and to_machine(q, robot)[1] is None
    back, dback = from_machine(rm, robot, rdm)
    rback, rdback = _ref_from_machine(rm, robot, rdm)
    assert _same(rback, back) and _same(rdback, dback)
    back, dback = from_machine(q, robot, dq)        # q, dq as machine values: other bits than rm's
    rback, rdback = _ref_from_machine(q, robot, dq)
    assert _same(rback, back) and _same(rdback, dback)


@contextlib.contextmanager
def _blocks(block: int, small: int):
    """The module's block size and small-input cut, set for a while (small blocks: many blocks
    and a ragged last one on a few rows)."""
    saved = machine.BLOCK, machine.SMALL
    machine.BLOCK, machine.SMALL = block, small
    try:
        yield
    finally:
        machine.BLOCK, machine.SMALL = saved


SPECIAL = (0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, 1e308, -1e-310)
coefficient = st.sampled_from((0.0, -0.0, 1.0, -1.0, 0.5, 19.5, 28.11, -55.0, 1e-300, 3.7e5))
axis = st.builds(MachineAxis, gear=coefficient.filter(lambda g: g != 0.0), unit=st.sampled_from(("rad", "deg")),
                 offset=coefficient, coupling=coefficient)
robots = st.lists(axis, min_size=5, max_size=5).map(lambda ax: dataclasses.replace(ROBOT, machine=tuple(ax)))


@settings(max_examples=200, deadline=None)
@given(robot=st.one_of(st.just(ROBOT), st.just(CUSTOM), robots), n=st.integers(1, 60),
       seed=st.integers(0, 2**32 - 1), special=st.floats(0.0, 0.3), block=st.integers(1, 9),
       small=st.sampled_from((0, 5, 2048)))
def test_bit_identical_to_the_broadcast_form(robot, n, seed, special, block, small):
    rng = np.random.default_rng(seed)
    q, dq = (rng.normal(scale=rng.choice([1e-3, 1.0, 1e3]), size=(n, 5)) for _ in range(2))
    for x in (q, dq):                               # signed zeros, inf, NaN, subnormals here and there
        hit = rng.random(x.shape) < special
        x[hit] = rng.choice(SPECIAL, size=int(hit.sum()))
    with _blocks(block, small), np.errstate(all="ignore"):
        scale, coupling, _ = _ref_coeffs(robot)
        if scale[3] + coupling[3] == 0.0:
            with pytest.raises(ConfigError):
                from_machine(q, robot)
            return
        _assert_same_as_reference(q, dq, robot)
        _assert_same_as_reference(np.asfortranarray(q), np.repeat(dq, 2, axis=0)[::2], robot)   # any layout


@settings(max_examples=60, deadline=None)
@given(pairs)
def test_bit_identical_on_hypothesis_arrays(qdq):
    q, dq = qdq
    for robot in (ROBOT, CUSTOM):
        for block, small in ((2048, 2048), (3, 0)):
            with _blocks(block, small):
                _assert_same_as_reference(q, dq, robot)


def test_bit_identical_on_the_shipped_sizes():
    """Past the small-input cut and over several default blocks, ragged last one included."""
    rng = np.random.default_rng(7)
    for n in (machine.SMALL - 1, machine.SMALL, machine.BLOCK, 3 * machine.BLOCK + 17):
        q, dq = rng.normal(size=(n, 5)), rng.normal(size=(n, 5))
        q[::97, 1] = -0.0
        dq[::89] = -0.0
        for robot in (ROBOT, CUSTOM):
            _assert_same_as_reference(q, dq, robot)


@pytest.mark.parametrize("example", sorted(p.stem for p in EXAMPLES.glob("*.csv")))
def test_bit_identical_on_the_examples(example):
    from shared.points import parse_points
    from shared.settings import PlanSettings

    from deltaplan.pipeline import plan_points
    # the adept cycle is planned at the robot's own limits (as in tests/services/timescaler)
    settings = PlanSettings(fastest=True) if example == "adept_cycle" else None
    result = plan_points(parse_points((EXAMPLES / f"{example}.csv").read_text(), f"{example}.csv"), ROBOT, settings)
    j = result.joint
    rm, rdm = _ref_to_machine(j.q, ROBOT, j.dq)
    assert _same(rm, j.m) and _same(rdm, j.dm)
    _assert_same_as_reference(j.q, j.dq, ROBOT)
    _assert_same_as_reference(j.q, j.dq, CUSTOM)
