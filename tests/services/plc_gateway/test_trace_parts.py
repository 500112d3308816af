"""A streamed run's trace in parts (services/plc_gateway/deviation.py::TraceParts) and their
join (deltaplan/commands/trace.py::join_parts): the parts of any split, joined, are the whole
trace of the same records (actual_motion of all of them), bit for bit."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.machine import to_machine

from deltaplan.commands.trace import join_parts
from services.plc_gateway.deviation import TraceParts, actual_motion
from tests.services.plc_gateway.helpers import ROBOT

CYCLE = 0.001


def _records(n: int) -> tuple[np.ndarray, np.ndarray]:
    """n trace records (machine units) of a smooth joint motion inside the workspace."""
    t = np.arange(n)[:, None] * CYCLE
    q = np.array([0.3, 0.3, 0.3, 0.2, 0.1]) + 0.05 * np.sin(t * np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    dq = 0.05 * np.array([1.0, 2.0, 3.0, 4.0, 5.0]) * np.cos(t * np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    return to_machine(q, ROBOT, dq)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 60), min_size=1, max_size=6))
def test_the_parts_of_a_trace_joined_are_the_whole_trace(sizes):
    pm, vm = _records(sum(sizes))
    parts, tracing, at = [], TraceParts("r", CYCLE), 0
    for m in sizes:
        parts.append(tracing.part(pm[at:at + m], vm[at:at + m], ROBOT))
        at += m
    assert [p.offset for p in parts] == list(np.cumsum([0, *sizes[:-1]]))
    assert (tracing.records, tracing.parts) == (sum(sizes), len(sizes))
    whole = actual_motion(pm, vm, ROBOT, CYCLE)
    joined = join_parts(parts) if len(parts) > 1 else parts[0]
    assert joined.offset == 0
    np.testing.assert_array_equal(joined.t, whole.t)
    np.testing.assert_array_equal(joined.positions, whole.q)
    np.testing.assert_array_equal(joined.velocities, whole.dq)
    np.testing.assert_array_equal(joined.tcp, whole.tcp)
