"""shared.replay on real MCAP files (written by the recorder's RunWriter): what a
replay sends and as whom, a replay of a replay, and the re-plan request."""
import numpy as np
import pytest

from shared import keys
from shared.errors import InputError
from shared.mcap_io import RunWriter
from shared.messages import Abort, Execute, Progress, Status, Upload
from shared.plan_messages import PlanRequest
from shared.points import read_points
from shared.registry import decode
from shared.replay import ReplayKindError, check_kinds, replan_request, replay
from shared.settings import PlanSettings

from tests.conftest import REPO

ROBOT = "rl5-1450"


def _recording(path, run, with_request=True):
    w = RunWriter(path, robot=ROBOT, run=run)
    msgs = []
    if with_request:
        req = PlanRequest.of(read_points(str(REPO / "examples" / "pick_and_place.csv")),
                              PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
        msgs.append(("request", req.with_envelope(run=run, robot=ROBOT, source="submit")))
    msgs += [("upload", Upload(run=run, robot=ROBOT)), ("execute", Execute(run=run, robot=ROBOT)),
             ("abort", Abort(run=run, robot=ROBOT)),
             ("status", Status(state="executing", run=run, robot=ROBOT, source="plc_gateway")),
             ("progress", Progress(index=3, t=0.003, positions=np.zeros(5), tcp=np.zeros(3),
                                   run=run, robot=ROBOT, source="plc_gateway")),
             ("progress", Progress(index=4, t=0.004, positions=np.zeros(5), tcp=np.zeros(3),
                                   run="", robot=ROBOT, source="plc_gateway")),   # of no run
             ("status", Status(state="done", run=run, robot=ROBOT, source="plc_gateway"))]
    for i, (kind, msg) in enumerate(msgs):
        w.write_raw(keys.kind_key(ROBOT, run, kind), msg.to_msgpack(), 1_000_000_000 + i * 1000,
                    msg.SCHEMA)
    w.close("test")
    return msgs


def test_a_replay_sends_the_observations_as_itself(tmp_path):
    run = keys.new_run_id()
    msgs = _recording(tmp_path / "a.mcap", run)
    sent = []
    result = replay(tmp_path / "a.mcap", lambda k, p: sent.append((k, p)), speed=0)
    assert result.sent == 3 and result.runs == (run,) and keys.RUN_ID_RE.match(result.replay)
    assert [keys.parse_replay_key(k) for k, _p in sent] == [
        (ROBOT, result.replay, run, kind) for kind in ("status", "progress", "status")]
    originals = [m for k, m in msgs if k in ("status", "progress") and m.run == run]
    for (_k, payload), orig in zip(sent, originals):
        msg = decode(payload)
        assert (msg.run, msg.source) == (result.replay, "replay")
        assert msg == orig.with_envelope(run=result.replay, source="replay", stamp_ns=msg.stamp_ns)

    # a replay of the replay's recording is a replay again, of the same run, never the run
    w = RunWriter(tmp_path / "b.mcap", robot=ROBOT, run=run, extra_metadata={"replay": "x"})
    for i, (k, p) in enumerate(sent):
        w.write_raw(k, p, 1_000 + i, "")
    w.close("test")
    again = []
    r2 = replay(tmp_path / "b.mcap", lambda k, p: again.append(k), speed=0, kinds=["status"])
    assert [keys.parse_replay_key(k) for k in again] == [(ROBOT, r2.replay, run, "status")] * 2


@pytest.mark.parametrize("kind", [*keys.COMMAND_KINDS, *keys.INPUT_KINDS, "deviation", ""])
def test_commands_inputs_and_unknown_kinds_are_refused(kind):
    if not kind:
        assert check_kinds(["", ""]) == keys.OBSERVATION_KINDS
        return
    with pytest.raises(ReplayKindError, match=repr(kind)) as info:
        check_kinds(["status", kind])
    assert info.value.exit_code == 2


def test_replan_request_is_the_recorded_request_under_a_new_run(tmp_path):
    run = keys.new_run_id()
    msgs = _recording(tmp_path / "a.mcap", run)
    req = replan_request(tmp_path / "a.mcap")
    assert isinstance(req, PlanRequest) and req.run != run and keys.RUN_ID_RE.match(req.run)
    assert req.source == "replay" and req.stamp_ns > msgs[0][1].stamp_ns
    assert req == msgs[0][1].with_envelope(run=req.run, source="replay", stamp_ns=req.stamp_ns)
    _recording(tmp_path / "b.mcap", run, with_request=False)
    with pytest.raises(InputError, match="holds no plan request"):
        replan_request(tmp_path / "b.mcap")
