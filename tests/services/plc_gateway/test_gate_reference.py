"""The fast gate against the gate as it was (tests/services/plc_gateway/gate_reference.py, a
frozen copy): the same verdict on every trajectory, good or forged, to the bit: the same first
refusal (code, check, axis, samples, value, limit, line) or both none, and the screen alone
passes exactly what the reference passes (so it is neither looser nor stricter).

Trajectories: sums of sines with exact derivatives (tests/services/plc_gateway/test_gate.py),
the planner's thesis plan, each forged in every way the gate knows (a stepped q, lying v, a, j
columns, lying m and dm, on every axis, A5 and its coupled machine axis included, values set to
a threshold exactly and one ulp above it), at lengths around the screen's block boundaries
(the block shrunk to a few samples, so that stencils straddle them)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import worker
from shared.machine import to_machine
from shared.points import parse_points
from shared.settings import PlanSettings

from bench.plan import THESIS, pick_and_place_text
from deltaplan.pipeline import plan_points
from services.plc_gateway import gate
from tests.services.plc_gateway import gate_reference
from tests.services.plc_gateway.test_gate import DT, ROBOT, sines, stepped

FIELDS = ("code", "check", "axis", "first", "last", "value", "limit", "unit")


def verdict(err):
    return None if err is None else tuple(getattr(err, f) for f in FIELDS) + (str(err),)


def assert_same(joint, block=None, monkeypatch=None, robot=ROBOT):
    """trajectory_problem (fresh and reused scratch) == the reference, and the screen alone
    passes exactly when the reference finds nothing."""
    if block is not None:
        monkeypatch.setattr(gate, "BLOCK", block)
    want = verdict(gate_reference.trajectory_problem(joint, robot, DT))
    n = len(joint.t)
    work = gate.GateScratch(n + 7)
    for w in (None, work, work):
        got = verdict(gate.trajectory_problem(joint, robot, DT, w))
        assert got == want, (got, want)
    if n >= 4:
        assert gate._screen(joint, robot, DT, gate.GateScratch(n)) is (want is None), want
    return want


def _base(n: int, fill: float = 0.9):
    return sines(n, np.array([0.3, 0.2, 0.25, 0.6, 1.5]), np.array([2.0, 3.1, 1.7, 4.0, 6.0]),
                 np.array([0.1, 0.7, 1.3, 2.1, 0.4]), fill=fill)


def _forgeries(joint):
    """(label, trajectory): every way of lying the gate checks, on every axis."""
    n = len(joint.t)
    out = [("honest", joint)]
    for j in range(5):
        for s in sorted({1, 2, 3, n // 2, n - 3, n - 2, n - 1}):
            if 0 < s < n:
                for size in (0.3, 0.6, 1.5, 40.0):
                    out.append((f"step a{j + 1} @{s} x{size}",
                                stepped(joint, s, j, size * ROBOT.acceleration_max[j] * DT ** 2)))
        k = n // 3
        for column, delta in (("dq", 1e-4), ("dq", 1e-5), ("ddq", 0.3), ("ddq", 0.1),
                              ("dddq", 2.0 * ROBOT.jerk_max[j])):
            x = getattr(joint, column).copy()
            x[k, j] += delta
            forged = replace(joint, **{column: x})
            if column == "dq":
                forged = replace(forged, dm=to_machine(joint.q, ROBOT, x)[1])
            out.append((f"{column} a{j + 1} +{delta:g}", forged))
        for column, delta in (("m", 0.5), ("m", 1e-7), ("dm", 1e-3), ("dm", 3e-6)):
            x = getattr(joint, column).copy()
            x[k:, j] += delta
            out.append((f"{column} a{j + 1} +{delta}", replace(joint, **{column: x})))
        q = joint.q.copy()
        q[k, j] = ROBOT.position_max[j] + 1e-3
        out.append((f"box a{j + 1}", replace(joint, q=q, m=to_machine(q, ROBOT)[0])))
    return out


@pytest.mark.parametrize("n, block", [(4, None), (5, 2), (9, 3), (23, 4), (64, 5), (300, 7), (300, 297),
                                      (301, 297), (302, 297), (303, 297), (304, 297), (2000, None)])
def test_the_fast_gate_gives_the_reference_verdict_on_every_forgery(n, block, monkeypatch):
    joint = _base(n)
    seen = set()
    for _label, forged in _forgeries(joint):
        v = assert_same(forged, block, monkeypatch)
        seen.add(None if v is None else v[1])
    assert None in seen and len(seen) >= 4, seen          # the set holds passes and refusals


def test_short_trajectories_are_the_reference_itself():
    for n in (1, 2, 3):
        joint = _base(n)
        assert_same(joint)
        m = joint.m.copy()
        m[-1, 4] += 1.0
        assert assert_same(replace(joint, m=m)) is not None


@pytest.mark.parametrize("column, word", [("dq", "velocity"), ("ddq", "acceleration"), ("dddq", "jerk")])
def test_a_stated_value_at_its_threshold_passes_and_one_ulp_above_fails_alike(column, word, monkeypatch):
    """The screen's thresholds are the reference's to the bit: a stated value set to its
    threshold exactly passes both, the next double above fails both, on a1..a4 and straddling a
    block boundary."""
    joint = _base(40, fill=0.2)
    lim = getattr(ROBOT, {"dq": "velocity_max", "ddq": "acceleration_max", "dddq": "jerk_max"}[column])
    thr = lim * (1.0 + gate.GATE_TOL) + gate.ABS_TOL
    for j in range(4):
        for k, sign in ((0, 1.0), (21, -1.0), (39, 1.0)):
            x = getattr(joint, column).copy()
            x[k, j] = sign * thr[j]
            for value, fails in ((sign * thr[j], False), (sign * np.nextafter(thr[j], np.inf), True)):
                x[k, j] = value
                forged = replace(joint, **{column: x})
                if column == "dq":
                    forged = replace(forged, dm=to_machine(joint.q, ROBOT, x)[1])
                v = assert_same(forged, 20, monkeypatch)
                if column == "dddq" or not fails:
                    assert (v is not None and v[1] == f"stated_{word}") is fails, v


def test_the_box_edge_is_the_reference_edge():
    joint = _base(50, fill=0.2)
    lo_t, hi_t = gate.joint_position_thresholds(ROBOT)
    for j in range(5):
        for edge, beyond in ((hi_t[j], np.nextafter(hi_t[j], np.inf)), (lo_t[j], np.nextafter(lo_t[j], -np.inf))):
            for value in (edge, beyond):                 # axis j held at the value throughout
                q, cols = joint.q.copy(), {c: getattr(joint, c).copy() for c in ("dq", "ddq", "dddq")}
                q[:, j] = value
                for x in cols.values():
                    x[:, j] = 0.0
                m, dm = to_machine(q, ROBOT, cols["dq"])
                v = assert_same(replace(joint, q=q, m=m, dm=dm, **cols))
                assert (v is not None and v[1] == "position") is bool(value == beyond)


@pytest.fixture(scope="module")
def planned():
    res = plan_points(parse_points(pick_and_place_text()), ROBOT, PlanSettings(**THESIS))   # bench.gate's
    assert res.report.ok
    return res.joint


def test_a_real_plan_and_its_forgeries_get_the_reference_verdicts(planned, monkeypatch):
    assert assert_same(planned) is None
    assert assert_same(planned, 1000, monkeypatch) is None
    n = len(planned.t)
    q = planned.q.copy()
    q[:, 0] += 2e-3 * (np.arange(n) // 50)                # the attack of issue 11
    assert assert_same(replace(planned, q=q, m=to_machine(q, ROBOT)[0]))[1] == "derived_acceleration"
    for s in (4095, 4096, 4097, 4098, 4099, n - 2):
        for j in (0, 4):
            assert assert_same(stepped(planned, s, j, 3 * ROBOT.acceleration_max[j] * DT ** 2)) is not None
    m = planned.m.copy()
    m[5000:, 4] += 1e-6                                   # the coupled machine axis, a micro lie
    assert_same(replace(planned, m=m))


@settings(max_examples=40, deadline=None)
@given(st.integers(4, 400), st.integers(2, 64), st.integers(0, 4), st.floats(0.0, 1.0), st.floats(0.05, 5.0),
       st.sampled_from(["q", "dq", "ddq", "dddq", "m", "dm"]), st.floats(0.1, 1.0))
def test_any_forgery_gets_the_reference_verdict(n, block, j, where, size, column, fill):
    joint = _base(n, fill)
    k = int(where * (n - 1))
    if column == "q":
        forged = stepped(joint, max(k, 1), j, size * ROBOT.acceleration_max[j] * DT ** 2)
    else:
        x = getattr(joint, column).copy()
        scale = {"dq": ROBOT.velocity_max, "ddq": ROBOT.acceleration_max, "dddq": ROBOT.jerk_max,
                 "m": np.full(5, 1e-6), "dm": np.full(5, 1e-6)}[column]
        x[k, j] += size * scale[j] * (1e-3 if column in ("dq", "ddq") else 1.0)
        forged = replace(joint, **{column: x})
    with pytest.MonkeyPatch.context() as mp:
        assert_same(forged, block, mp)


@pytest.mark.parametrize("factor", [0.3, 0.6])
def test_the_machine_step_gets_the_reference_verdict_where_it_binds(factor, monkeypatch):
    """With the robot's own limits the machine step (check 6) is implied by the derived velocity
    (the machine map is proportional to the axis space); with the PLC's machine velocity limits
    scaled down it binds, and the screen still agrees with the reference."""
    real = gate.machine_limits

    def tighter(robot):
        lim = real(robot)
        return replace(lim, velocity_max=tuple(factor * np.asarray(lim.velocity_max)))

    monkeypatch.setattr(gate, "machine_limits", tighter)
    monkeypatch.setattr(gate_reference, "machine_limits", tighter)
    monkeypatch.setattr(gate, "_LAST", None)              # the thresholds follow the limits
    seen = set()
    for n, block in ((40, 9), (700, 64)):
        for _label, forged in _forgeries(_base(n, fill=0.7))[::3]:
            v = assert_same(forged, block, monkeypatch)
            seen.add(None if v is None else v[1])
    assert "machine_step" in seen, seen


def test_machine_offsets_and_other_couplings_get_the_reference_verdicts(monkeypatch):
    """A robot whose machine map has offsets and a q4 term on A1 and A3 as well (the screen's
    other branches): the honest trajectory and its forgeries, alike."""
    machine = list(ROBOT.machine)
    machine[0] = replace(machine[0], offset=12.5, coupling=0.25)
    machine[2] = replace(machine[2], offset=-7.0, coupling=-0.5)
    machine[4] = replace(machine[4], offset=3.0)
    robot = replace(ROBOT, machine=tuple(machine))
    joint = _base(300)
    m, dm = to_machine(joint.q, robot, joint.dq)
    joint = replace(joint, m=m, dm=dm)
    seen = set()
    for label, forged in _forgeries(joint):
        if label.startswith(("step", "box")):
            forged = replace(forged, m=to_machine(forged.q, robot, forged.dq)[0])
        if label.startswith("dq"):
            forged = replace(forged, dm=to_machine(forged.q, robot, forged.dq)[1])
        v = assert_same(forged, 37, monkeypatch, robot)
        seen.add(None if v is None else v[1])
    assert None in seen and "machine_position" in seen and "machine_velocity" in seen, seen


@pytest.mark.parametrize("n, block", [(8, 2), (9, 2), (23, 4), (64, 5), (300, 7), (301, 100), (2000, None)])
def test_the_screen_with_its_second_half_in_the_worker_gives_the_reference_verdict(n, block, monkeypatch):
    """From gate.SPLIT samples on, the screen's second half runs in the worker thread in a
    scratch of its own (lowered here so that short trajectories split, around block boundaries):
    every forgery, in either half or across the middle, gets the reference verdict."""
    monkeypatch.setattr(gate, "SPLIT", 4)
    monkeypatch.setattr(worker, "ENABLED", True)          # whatever the machine's load
    joint = _base(n)
    seen = set()
    for _label, forged in _forgeries(joint):
        v = assert_same(forged, block, monkeypatch)
        seen.add(None if v is None else v[1])
    assert None in seen and len(seen) >= 4, seen


def test_a_real_plan_split_in_the_worker_gets_the_reference_verdicts(planned, monkeypatch):
    monkeypatch.setattr(gate, "SPLIT", 4096)
    monkeypatch.setattr(worker, "ENABLED", True)
    n = len(planned.t)
    assert assert_same(planned) is None
    for s in (3, 4095, n // 2 - 1, n // 2, n // 2 + 3, n - 2):
        for j in (0, 3, 4):
            assert assert_same(stepped(planned, s, j, 3 * ROBOT.acceleration_max[j] * DT ** 2)) is not None
    m = planned.m.copy()
    m[n - 5:, 4] += 1e-6                                  # a micro lie at the very end, in the worker's half
    assert_same(replace(planned, m=m))
