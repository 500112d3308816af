"""The stack over mutual TLS with access control: `deltaplan up` on a ``tls/`` endpoint with
the deployment's certificates (each service presents the certificate of its name), the real
gateway and simulated PLC behind it.  The operator plans, uploads and executes; a planning stage
or a guest identity sending the same Upload / Execute commands is dropped by the router: the
gateway never sees them (no status, no motion) and the recorder records nothing of them."""
import asyncio
import io
import time
from collections import Counter

import pytest

from shared import bus, keys
from shared.client import submit_points
from shared.config import load_robot
from shared.errors import TransportError
from shared.mcap_io import read_recording
from shared.messages import Execute
from shared.plc_interface import PlcState
from shared.points import read_points
from shared.settings import PlanSettings

from bench.load import stack
from deltaplan.execution import ExecutionError, execute, upload
from services.plc_gateway.client import ClientConfig, PlcClient
from tests.conftest import REPO, wait_until

ROBOT = load_robot()
NAME = ROBOT.name
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
POINTS = read_points(str(REPO / "examples" / "pick_and_place.csv"))
SERVICES = ("recorder", "segmenter", "timescaler", "kinematics", "plc_sim", "plc_gateway")


@pytest.fixture(scope="module")
def tls_stack(zenoh_certs, tmp_path_factory):
    rec = tmp_path_factory.mktemp("tls-stack") / "rec"
    endpoint = f"tls/127.0.0.1:{bus.free_port()}"
    plc = f"opc.tcp://127.0.0.1:{bus.free_port()}"
    with stack(rec, services=SERVICES, endpoint=endpoint, args=["--plc-endpoint", plc],
               env={"DELTAPLAN_TLS_DIR": str(zenoh_certs), "DELTAPLAN_PLC_TIME_SCALE": "4"},
               log=rec.parent / "up.log") as (ep, _proc):
        yield ep, rec, plc


def test_the_operator_commands_the_plc_and_nobody_else_can(tls_stack, zenoh_certs):
    endpoint, rec, _plc = tls_stack
    with bus.open_session(endpoint, identity="operator", tls_dir=zenoh_certs) as op, \
            bus.open_session(endpoint, identity="kinematics", tls_dir=zenoh_certs) as stage, \
            bus.open_session(endpoint, identity="guest", tls_dir=zenoh_certs) as guest:
        assert {a.service for a in bus.query_alive(op, NAME)} >= {"recorder", "segmenter",
                                                                 "timescaler", "kinematics",
                                                                 "plc_gateway"}
        # a planning request from a non-operator goes nowhere either
        with pytest.raises(TransportError, match="the segmenter did not answer"):
            submit_points(guest, POINTS, THESIS, NAME, stage_timeout=1.5)
        res = submit_points(op, POINTS, THESIS, NAME)
        run, n = res.run, len(res.joint.t)
        statuses: list[str] = []
        sub = bus.subscribe(op, keys.run_key(NAME, run, "status"), lambda k, m: statuses.append(m.state))
        for intruder in (stage, guest):
            with pytest.raises(TransportError, match="plc_gateway did not answer"):
                upload(intruder, NAME, run, stream=io.StringIO(), tty=False, timeout=1.5)
        assert statuses == []
        up = upload(op, NAME, run, stream=io.StringIO(), tty=False, timeout=20)
        assert up.status.state == "uploaded"
        for intruder in (stage, guest):
            bus.publish(intruder, Execute(run=run, robot=NAME, source="intruder"), wait_matched=1.0)
        time.sleep(1.0)
        assert "executing" not in statuses
        done = execute(op, NAME, run, samples=n, stream=io.StringIO(), tty=False, timeout=20)
        assert done.status.state == "done"
        sub.undeclare()
    # the recorder (over TLS too) has the run (its parts: the file closes 2 s after the
    # report, the upload opens a part 2), with the operator's commands only
    wait_until(lambda: "trace" in _kinds(rec, run), 15, what="the recording")
    kinds = _kinds(rec, run)
    assert kinds["upload"] == 1 and kinds["execute"] == 1
    assert {"request", "segments", "task", "joint", "report", "status"} <= set(kinds)


def _kinds(rec, run: str) -> Counter:
    out = Counter()
    for path in (rec / NAME).glob(f"{run}*.mcap"):
        out.update(m.topic.rsplit("/", 1)[-1] for m in read_recording(path).raw())
    return out


def test_a_forged_joint_from_the_operator_is_refused_and_the_plc_stays_idle(tls_stack, zenoh_certs):
    """Over tls/ the operator may not put joint or report at all (the router's policy: only the
    kinematics stage makes them), so the forgery of issue 11 (A1 stepping 2 mrad every 50
    samples, the derivative columns unchanged, m following q) never reaches the gateway: its
    upload is refused as a run with no plan, its execute as not loaded, and the PLC is never
    started.  Over tcp/, where no policy applies, the gate itself refuses the same forgeries
    (tests/services/plc_gateway/test_service.py)."""
    from tests.services.plc_gateway.test_service import _offer, forged_joint
    endpoint, _rec, plc = tls_stack
    with bus.open_session(endpoint, identity="operator", tls_dir=zenoh_certs) as op:
        res = submit_points(op, POINTS, THESIS, NAME)
        idle = _plc_status(plc)
        for lie in ("derivatives", "machine"):
            run = _offer(op, forged_joint(res.joint, lie), res.report)
            with pytest.raises(ExecutionError) as info:
                upload(op, NAME, run, stream=io.StringIO(), tty=False, timeout=20)
            assert info.value.code == "no_plan", str(info.value)
            with pytest.raises(ExecutionError) as info:
                execute(op, NAME, run, samples=len(res.joint.t), stream=io.StringIO(), tty=False, timeout=20)
            assert info.value.code == "not_loaded"
        state, samples, trace = _plc_status(plc)
        assert state in (PlcState.Idle, PlcState.Done) and (samples, trace) == idle[1:], (state, samples, trace)


def _plc_status(url: str):
    """(state, SampleCount, TraceCount) of the stack's simulated PLC, read over OPC UA."""
    async def read():
        async with PlcClient(ClientConfig(endpoint=url)) as plc:
            st = await plc.status()
            return st.state, st.sample_count, st.trace_count
    return asyncio.run(read())
