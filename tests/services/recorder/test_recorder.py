"""The recorder's routing, file life cycle, MCAP writing and tolerant reading (no Zenoh)."""
import json
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import keys
from shared.envelope import Message, message
from shared.mcap_io import RunWriter, read_recording, run_info
from shared.messages import Abort, Error, Progress, RingFill, Status, Trace, Upload
from shared.registry import register
from shared.schema import Array

from services.recorder import views
from services.recorder.recorder import Recorder

ROBOT = "rl5-1450"


def _trace(run, n=5):
    return Trace(t=np.arange(n) * 0.001, positions=np.ones((n, 5)), velocities=np.zeros((n, 5)),
                 tcp=np.column_stack([np.linspace(0, 0.1, n), np.zeros(n), np.full(n, -0.9)]),
                 robot=ROBOT, run=run, source="test")


def _put(rec, msg, kind=None, key=None):
    key = key or keys.kind_key(msg.robot, msg.run or None, kind or msg.KIND)
    payload = msg.to_msgpack()
    rec.handle(key, payload, time.time_ns())
    return key, payload


def test_one_file_per_run_raw_bit_exact_and_closed_after_the_report(tmp_path):
    rec = Recorder(tmp_path, linger=0.0, idle=60)
    a, b = keys.new_run_id(), keys.new_run_id()
    sent = [_put(rec, Abort(reason=f"{i}", robot=ROBOT, run=a, source="t")) for i in range(3)]
    sent.append(_put(rec, _trace(a)))
    _put(rec, Abort(robot=ROBOT, run=b, source="t"))
    rec.flush()
    assert set(rec.files) == {(ROBOT, a), (ROBOT, b)}
    sent.append(_put(rec, Error(stage="x", code="c", message="m", robot=ROBOT, run=a)))
    rec.tick()
    assert set(rec.files) == {(ROBOT, b)}                 # a ended with an error
    r = read_recording(tmp_path / ROBOT / f"{a}.mcap")
    assert r.complete and r.problem is None
    assert [(m.topic, m.data) for m in r.raw()] == sent
    assert r.metadata["deltaplan"]["run"] == a and r.metadata["deltaplan.close"]["reason"] == "error"
    assert {m.schema_name for m in r.raw()} == {"deltaplan.Abort/1", "deltaplan.Trace/1",
                                                "deltaplan.Error/1"}
    assert [m.sequence for m in r.raw() if m.topic.endswith("/abort")] == [1, 2, 3]
    json_topics = {m.topic for m in r.messages if m.encoding == "json"}
    assert json_topics == {"/trace/tcp", "/trace/joints", "/trace/joints_sampled"}
    assert {m.topic for m in r.messages if m.encoding == "protobuf"} == {"/trace/path", "/workzone"}
    info = run_info(tmp_path / ROBOT / f"{a}.mcap")
    assert (info.robot, info.run, info.messages, info.outcome, info.complete) == \
        (ROBOT, a, 5, "error", True)
    rec.close_all()
    assert run_info(tmp_path / ROBOT / f"{b}.mcap").close_reason == "shutdown"


def test_linger_upload_continues_and_late_messages_open_a_part(tmp_path):
    rec = Recorder(tmp_path, linger=0.3, idle=60)
    run = keys.new_run_id()
    _put(rec, Abort(robot=ROBOT, run=run), kind="report")   # any payload on the report key
    rec.tick()
    assert (ROBOT, run) in rec.files                          # lingering
    _put(rec, Upload(robot=ROBOT, run=run))                   # execution follows: stays open
    time.sleep(0.35)
    rec.tick()
    assert (ROBOT, run) in rec.files
    _put(rec, Status(state="done", robot=ROBOT, run=run))
    time.sleep(0.35)
    rec.tick()
    assert (ROBOT, run) not in rec.files
    _put(rec, _trace(run))                                    # late: a second part
    rec.close_all()
    assert sorted(p.name for p in (tmp_path / ROBOT).iterdir()) == [f"{run}.2.mcap", f"{run}.mcap"]
    first = run_info(tmp_path / ROBOT / f"{run}.mcap")
    assert first.close_reason == "status done" and first.messages == 3
    assert run_info(tmp_path / ROBOT / f"{run}.2.mcap").part == 2


def test_idle_files_close(tmp_path):
    rec = Recorder(tmp_path, linger=5, idle=0.1)
    _put(rec, Abort(robot=ROBOT, run=keys.new_run_id()))
    time.sleep(0.15)
    rec.tick()
    assert not rec.files and run_info(rec.closed_files[0]).close_reason == "idle"


def test_progress_goes_to_the_file_of_its_run_or_the_session_file(tmp_path):
    rec = Recorder(tmp_path, linger=5, idle=60)
    run = keys.new_run_id()
    p = Progress(index=3, t=0.003, positions=np.zeros(5), tcp=[0.0, 0.1, -0.9], robot=ROBOT,
                 run=run, source="gw")
    _put(rec, p)
    _put(rec, Progress(index=0, t=0.0, positions=np.zeros(5), tcp=np.zeros(3), robot=ROBOT))
    rec.handle("deltaplan/rl5-1450/progress", b"\xc1", time.time_ns())     # undecodable
    rec.handle("elsewhere/x", b"\x01", time.time_ns())                    # not ours: dropped
    rec.close_all()
    run_file = read_recording(tmp_path / ROBOT / f"{run}.mcap")
    assert [m.topic for m in run_file.raw()] == ["deltaplan/rl5-1450/progress"]
    [pj] = [json.loads(m.data) for m in run_file.messages if m.topic == "/progress"]
    assert pj == {"index": 3, "t": 0.003, "x": 0.0, "y": 0.1, "z": -0.9,
                  "q1": 0.0, "q2": 0.0, "q3": 0.0, "q4": 0.0, "q5": 0.0}
    [session_file] = (tmp_path / ROBOT).glob("session-*.mcap")
    assert len(read_recording(session_file).raw()) == 2
    assert rec.recorded == 3


@register
@message("TestBadView", 1, kind="task")
class _BadView(Message):
    x: int


@views.json_view("TestBadView")
def _explode(msg, kind):
    raise RuntimeError("view bug")


def test_json_views_generic_by_field_names_and_failures_do_not_stop_recording(tmp_path):
    msg = _trace(keys.new_run_id(), n=3)
    got = {v.topic: v for v in views.views_of(msg, "trace")}
    assert got["/trace/tcp"].data["x"] == pytest.approx([0, 0.05, 0.1])
    assert got["/trace/joints"].data["q5"] == [1.0, 1.0, 1.0]

    @message("TestTaskLike", 1, kind="task")
    class TaskLike(Message):
        t: "Array('<f8', ('N',))"
        pos: "Array('<f8', ('N', 3))"
        q: "Array('<f8', ('N', 5))"
    tl = TaskLike(t=[0.0, 1.0], pos=np.zeros((2, 3)), q=np.zeros((2, 5)), robot=ROBOT)
    assert {v.topic for v in views.views_of(tl, "task")} == {"/task/tcp", "/task/joints"}
    rec = Recorder(tmp_path, linger=0, idle=60)
    run = keys.new_run_id()
    _put(rec, _BadView(x=1, robot=ROBOT, run=run))
    _put(rec, _BadView(x=2, robot=ROBOT, run=run))
    rec.close_all()
    assert len(read_recording(tmp_path / ROBOT / f"{run}.mcap").raw()) == 2


def test_the_progress_view_of_a_streamed_run_has_the_rings_fill_and_a_batch_runs_not():
    env = dict(run=keys.new_run_id(), robot="rl5-1450", source="plc_gateway")
    q, tcp = np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([0.0, 0.1, -0.9])
    batch = Progress(index=7, t=0.007, positions=q, tcp=tcp, **env)
    streamed = Progress(index=7, t=0.007, positions=q, tcp=tcp,
                        ring=RingFill(ahead=300, capacity=4000, low_water=251), **env)
    [b] = views.views_of(batch, "progress")
    [s] = views.views_of(streamed, "progress")
    assert b.topic == s.topic == "/progress"
    assert b.data == {"index": 7, "t": 0.007, "x": 0.0, "y": 0.1, "z": -0.9, "q1": 0.1, "q2": 0.2, "q3": 0.3,
                      "q4": 0.4, "q5": 0.5}
    assert s.data == {**b.data, "ahead": 300, "capacity": 4000, "low_water": 251, "streamed": 308}
    assert set(s.data) <= set(s.schema["properties"])


def test_json_views_decimate_long_series():
    n = views.MAX_POINTS * 3 + 7
    msg = Trace(t=np.arange(n, dtype=float), positions=np.zeros((n, 5)),
                velocities=np.zeros((n, 5)), tcp=np.zeros((n, 3)), robot=ROBOT)
    for v in views.views_of(msg, "trace"):
        if v.topic == "/trace/tcp":
            assert len(v.data["t"]) <= views.MAX_POINTS and v.data["t"][1] == 4.0


# ------------------------------------------------------------------ crash safety of the files

def _write_chunks(path: Path, n_messages: int, flush_every: int):
    w = RunWriter(path, robot=ROBOT, run="r1")
    payloads = []
    for i in range(n_messages):
        data = bytes([i % 256]) * (50 + i)
        w.write_raw(f"deltaplan/{ROBOT}/run/r1/trace", data, 1_000 + i)
        payloads.append(data)
        if (i + 1) % flush_every == 0:
            w.flush()
    return w, payloads


def test_truncated_file_gives_back_every_flushed_chunk(tmp_path):
    path = tmp_path / "r1.mcap"
    w, payloads = _write_chunks(path, 40, flush_every=4)
    w.close()
    full = path.read_bytes()
    assert [m.data for m in read_recording(path).raw()] == payloads
    seen_counts = set()
    for cut in range(0, len(full), 97):
        cut_path = tmp_path / f"cut{cut}.mcap"
        cut_path.write_bytes(full[:cut])
        r = read_recording(cut_path)             # never raises
        got = [m.data for m in r.raw()]
        assert got == payloads[:len(got)]        # a prefix, in order, bit-exact
        assert len(got) % 4 == 0                 # whole chunks only
        assert not r.complete and r.problem
        seen_counts.add(len(got))
    assert len(seen_counts) > 5


def test_unclosed_file_is_readable_up_to_the_last_flush(tmp_path):
    path = tmp_path / "r1.mcap"
    w, payloads = _write_chunks(path, 10, flush_every=3)   # 9 flushed, 1 still in memory
    r = read_recording(path)
    assert [m.data for m in r.raw()] == payloads[:9] and not r.complete
    info = run_info(path)
    assert info.messages == 9 and not info.complete and info.run == "r1"


@settings(max_examples=30, deadline=None)
@given(st.binary(min_size=0, max_size=200), st.integers(min_value=0))
def test_corrupted_file_never_raises(tmp_path_factory, noise, pos):
    path = tmp_path_factory.mktemp("c") / "r.mcap"
    w, payloads = _write_chunks(path, 12, flush_every=2)
    w.close()
    data = bytearray(path.read_bytes())
    pos = pos % len(data)
    data[pos:pos + len(noise)] = noise
    path.write_bytes(bytes(data))
    r = read_recording(path)
    for m in r.raw():
        assert isinstance(m.data, bytes)
