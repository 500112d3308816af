"""shared.mcap_io on real MCAP files written by the recorder's RunWriter: a recording's decoded
messages of one kind."""
import numpy as np

from shared import keys
from shared.mcap_io import RunWriter, read_recording
from shared.messages import Progress, Status

ROBOT = "rl5-1450"


def test_decoded_gives_the_messages_of_one_kind_in_file_order_and_passes_over_bad_ones(tmp_path):
    run = keys.new_run_id()
    done = Status(state="done", run=run, robot=ROBOT, source="plc_gateway")
    executing = Status(state="executing", run=run, robot=ROBOT, source="plc_gateway")
    progress = Progress(index=3, t=0.003, positions=np.zeros(5), tcp=np.zeros(3), run=run, robot=ROBOT,
                        source="plc_gateway")
    w = RunWriter(tmp_path / "a.mcap", robot=ROBOT, run=run)
    records = [("status", executing.to_msgpack()), ("progress", progress.to_msgpack()),
               ("status", b"\xc1 not msgpack"),                      # undecodable: passed over
               ("status", done.to_msgpack())]
    for i, (kind, payload) in enumerate(records):
        w.write_raw(keys.kind_key(ROBOT, run, kind), payload, 1_000_000_000 + i * 1000, "")
    w.write_raw("not/a/deltaplan/key", done.to_msgpack(), 1_000_009_000, "")   # no kind: left out
    w.close("test")
    rec = read_recording(tmp_path / "a.mcap")
    assert list(rec.decoded("status")) == [executing, done]
    assert list(rec.decoded("progress")) == [progress]
    assert list(rec.decoded("trace")) == []
