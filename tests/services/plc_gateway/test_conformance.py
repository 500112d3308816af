"""The conformance suite (services/plc_gateway/conformance.py) in process against the real
simulated PLC over OPC UA: the clauses that do not move pass and move nothing; a simulator broken
on purpose (``PlcParams.breaks``) fails the clause that checks that rule, and only that one, and
is left Idle.  (The motion clauses and the command: tests/deltaplan/test_plc_check.py.)"""
from __future__ import annotations

import pytest

from shared.plc_interface import STREAM_METHODS, STREAM_VARIABLES, NodeMap, PlcState

from services.plc_gateway.client import ClientConfig, ClientSecurity, PlcClient
from services.plc_gateway.conformance import CLAUSES, MOTION_CLAUSES, Verdict, run_suite
from services.plc_sim.model import BREAKS
from tests.services.plc_gateway.helpers import PASSWORD, fresh


async def _suite(sim, security=None, node_map=None, **kw):
    cfg = ClientConfig(sim.endpoint, security=security)
    if node_map is not None:
        cfg = ClientConfig(sim.endpoint, security=security, node_map=node_map)
    async with PlcClient(cfg) as plc:
        results = await run_suite(plc, cycle=0.001, **kw)
        return results, await plc.state()


def _verdicts(results):
    return {r.clause: r.verdict for r in results}


def test_the_suite_passes_without_motion_and_never_starts_a_motion(ua, sim):
    seen = len(sim.state_log)                # the session's simulator: earlier tests ran on it
    results, state = ua.run(_suite(sim))
    verdicts = _verdicts(results)
    assert [r.clause for r in results] == [c.name for c in CLAUSES]
    assert {c for c, v in verdicts.items() if v != Verdict.PASS} == set(MOTION_CLAUSES), results
    assert all(r.detail == "needs --allow-motion" for r in results if r.clause in MOTION_CLAUSES)
    # nothing moved: the simulator never was Running and recorded no trace
    assert PlcState.Running not in {s for _, s in sim.state_log[seen:]}
    assert sim.model.trace_count == 0
    assert state == PlcState.Idle


def test_the_suite_passes_over_the_secure_link(ua, secure_sim, certs):
    sec = ClientSecurity.from_dir(certs, password=PASSWORD)
    results, _ = ua.run(_suite(secure_sim, sec, only=["address-space", "upload-chunks-crc"]))
    assert [(r.clause, r.verdict) for r in results] == [("address-space", Verdict.PASS),
                                                        ("upload-chunks-crc", Verdict.PASS)]


@pytest.mark.parametrize("broken", [b for b in BREAKS if b not in MOTION_CLAUSES])
def test_a_broken_simulator_fails_the_clause_of_its_rule(ua, sim, broken):
    ua.run(fresh(sim, breaks=frozenset({broken})))
    results, state = ua.run(_suite(sim))
    failed = [r for r in results if r.verdict == Verdict.FAIL]
    assert [r.clause for r in failed] == [broken]
    method = "StreamWrite" if broken.startswith("stream") else "Commit"
    assert failed[0].expected.startswith(f"{method} refused with"), failed[0]
    assert failed[0].actual, failed[0]
    assert state == PlcState.Idle            # aborted after the failure


def test_a_motion_the_gate_refuses_is_never_uploaded(ua, sim):
    """The motion clauses pass their trajectory through the gateway's gate first: one whose
    first sample is 5 units away from the robot (A2) fails the clause and never reaches the PLC."""
    from dataclasses import replace

    import numpy as np

    from shared.config import load_robot

    from deltaplan.commands.plc_check import plan_motion

    robot = load_robot(None)
    real = plan_motion(robot)

    def off_by_5(actual):
        joint = real(actual)
        return replace(joint, m=joint.m + np.array([0.0, 5.0, 0.0, 0.0, 0.0]))

    seen = len(sim.state_log)
    results, state = ua.run(_suite(sim, allow_motion=True, plan_motion=off_by_5, robot=robot,
                                   only=["execute-abort"]))
    (r,) = results
    assert r.verdict == Verdict.FAIL and r.expected == "a motion the gateway's gate passes", r
    assert r.actual.startswith("not uploaded: "), r
    assert not {PlcState.Receiving, PlcState.Running} & {s for _, s in sim.state_log[seen:]}
    assert state == PlcState.Idle


def test_a_plc_without_streaming_passes_with_the_stream_clauses_skipped(ua, sim):
    nodes = {**NodeMap().nodes, **dict.fromkeys((*STREAM_METHODS, *STREAM_VARIABLES), "")}
    results, state = ua.run(_suite(sim, node_map=NodeMap(nodes=nodes),
                                   only=["address-space", "stream-ring"]))
    (space, ring) = results
    assert space.verdict == Verdict.PASS and "optional absent: " in space.detail
    assert "BeginStream" in space.detail and "StreamWriteIndex" in space.detail
    assert ring.verdict == Verdict.SKIP and ring.detail == "no streaming mode: its nodes are not mapped"
    assert state == PlcState.Idle
