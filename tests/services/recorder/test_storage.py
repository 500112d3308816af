"""The recorder degrading loudly, in process on real files (no Zenoh): a full disk (a real
tmpfs filled up) and a read-only one, the bound on open files, the bounded queue."""
import json
import os
import subprocess
import threading
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from shared import keys
from shared.envelope import Message, message
from shared.mcap_io import read_recording, run_info
from shared.messages import Status, Trace
from shared.registry import register

from services.recorder import views
from services.recorder.intake import Intake
from services.recorder.recorder import Recorder
from tests.conftest import wait_until

ROBOT = "rl5-1450"


def _put(rec, msg, kind=None):
    key = keys.kind_key(msg.robot, msg.run or None, kind or msg.KIND)
    payload = msg.to_msgpack()
    rec.handle(key, payload, time.time_ns())
    return key, payload


def _status(run, i):
    return Status(state="executing", progress=i / 100, robot=ROBOT, run=run, source="test")


def _big(run, n=1500):
    """A Trace of more than one chunk (64 KiB): writing it writes a chunk at once."""
    rng = np.random.default_rng(n)
    return Trace(t=np.arange(n) * 1e-3, positions=rng.normal(size=(n, 5)),
                 velocities=rng.normal(size=(n, 5)), tcp=rng.normal(size=(n, 3)),
                 robot=ROBOT, run=run, source="test")


def _raw(path):
    return [(m.topic, m.data) for m in read_recording(path).raw()]


def _wait_probe(rec):
    for o in list(rec.outages.values()):
        time.sleep(max(0.0, o.probe_at - time.monotonic()) + 0.01)
    rec.tick()


def test_a_full_disk_cuts_the_file_back_counts_the_loss_and_resumes(small_disk):
    rec = Recorder(small_disk.path / "rec", linger=0, idle=60, robot=ROBOT, retry=(0.05, 0.2))
    a, b, c = (keys.new_run_id() for _ in range(3))
    fa = small_disk.path / "rec" / ROBOT / f"{a}.mcap"
    sent = {a: [_put(rec, _status(a, i)) for i in range(5)], b: [], c: []}
    rec.flush()
    assert _raw(fa) == sent[a]
    assert small_disk.fill() > 0

    sent[a] += [_put(rec, _big(a)) for _ in range(3)]       # the first one's chunk: ENOSPC
    sent[b] += [_put(rec, _status(b, i)) for i in range(2)]  # the folder is out: counted
    [err] = rec.take_events()
    assert (err.stage, err.code, err.robot) == ("recorder", "storage", ROBOT)
    assert err.details["errno"] == "ENOSPC" and err.details["path"] == str(fa)
    assert "No space left on device" in err.message and str(fa) in err.message
    h = rec.health()
    assert h.state == "degraded" and "ENOSPC" in h.detail and "5 messages lost" in h.detail
    assert rec.lost == 5 and h.counters["lost"] == 5 and h.counters["storage_errors"] == 1
    assert not rec.files                                      # cut off and closed
    cut = read_recording(fa)                                  # a clean prefix: no torn record
    assert [(m.topic, m.data) for m in cut.raw()] == sent[a][:5]
    assert not cut.complete and cut.problem == "EndOfFile"      # (a torn record: "error: ...")

    _wait_probe(rec)                                          # still full: back-off doubles
    assert ROBOT in rec.outages and rec.outages[ROBOT].backoff == pytest.approx(0.1)
    assert rec.take_events() == []                            # one Error per outage
    small_disk.free()
    _wait_probe(rec)
    h = rec.health()
    assert h.state == "ok" and not rec.outages
    assert "5 messages of 2 runs lost" in h.detail and h.counters["incidents"] == 1

    sent[a].append(_put(rec, _status(a, 9)))                  # a goes on in its next part
    sent[b].append(_put(rec, _status(b, 9)))
    sent[c] += [_put(rec, _status(c, i)) for i in range(4)]   # a new run: recorded whole
    rec.close_all()
    folder = small_disk.path / "rec" / ROBOT
    a2, b1, c1 = folder / f"{a}.2.mcap", folder / f"{b}.mcap", folder / f"{c}.mcap"
    gap_a, gap_b = (read_recording(p).metadata["deltaplan.gap"] for p in (a2, b1))
    assert (gap_a["lost"], gap_a["previous"]) == ("3", fa.name) and "ENOSPC" in gap_a["error"]
    assert (gap_b["lost"], gap_b["previous"]) == ("2", "")
    assert int(gap_a["from_ns"]) < int(gap_a["to_ns"])
    assert (run_info(a2).lost, run_info(b1).lost, run_info(c1).lost) == (3, 2, 0)
    assert _raw(a2) == sent[a][-1:] and _raw(b1) == sent[b][-1:] and _raw(c1) == sent[c]
    assert all(read_recording(p).complete for p in (a2, b1, c1))
    # every message sent is either in a file or counted as lost
    on_disk = sum(len(read_recording(p).raw()) for p in folder.glob("*.mcap"))
    assert on_disk + rec.lost == sum(map(len, sent.values()))


def test_a_read_only_disk_is_an_error_and_recording_resumes_when_writable(small_disk):
    rec = Recorder(small_disk.path, linger=0, idle=60, robot=ROBOT, retry=(0.05, 0.1))
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk.path)], check=True)
    try:
        run = keys.new_run_id()
        _put(rec, _status(run, 0))
        [err] = rec.take_events()
        assert err.code == "storage" and err.details["errno"] == "EROFS"
        assert rec.health().state == "degraded" and rec.lost == 1
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(small_disk.path)], check=True)
    _wait_probe(rec)
    assert rec.health().state == "ok"
    sent = [_put(rec, _status(run, i)) for i in range(3)]
    rec.close_all()
    path = small_disk.path / ROBOT / f"{run}.mcap"
    assert _raw(path) == sent and read_recording(path).metadata["deltaplan.gap"]["lost"] == "1"


def _fds():
    return len(os.listdir("/proc/self/fd"))


def test_open_files_are_bounded_and_an_evicted_run_goes_on_in_its_next_part(tmp_path):
    rec = Recorder(tmp_path, linger=60, idle=60, max_open=3)
    runs = [keys.new_run_id() for _ in range(10)]
    sent = {r: [] for r in runs}
    fds0, most = _fds(), 0
    for i in range(3):
        for r in runs:
            sent[r].append(_put(rec, _status(r, i)))
            assert len(rec.files) <= 3
            most = max(most, _fds() - fds0)
    assert most <= 3 and rec.evicted == 27
    rec.close_all()
    assert _fds() == fds0
    for r in runs:
        parts = [tmp_path / ROBOT / (f"{r}.mcap" if p == 1 else f"{r}.{p}.mcap") for p in (1, 2, 3)]
        got = []
        for p in parts:               # each part a whole MCAP file: the mcap library's own
            with open(p, "rb") as f:  # indexed reader (summary, chunk indexes) reads it
                reader = make_reader(f)
                got += [(ch.topic, bytes(m.data)) for _s, ch, m in reader.iter_messages()]
        assert got == sent[r]
        last = "shutdown" if r in runs[-3:] else "evicted"      # the 3 still open at the end
        assert [read_recording(p).metadata["deltaplan.close"]["reason"] for p in parts] == \
            ["evicted", "evicted", last]


def test_the_queue_is_bounded_by_messages_and_bytes_and_its_drops_are_reported(tmp_path):
    q = Intake(max_messages=3, max_bytes=100)
    assert all(q.put("k", b"x" * 10, 0) for _ in range(3))
    assert not q.put("k", b"x", 0)                             # 4th message
    q.get(0.1)
    assert not q.put("k", b"x" * 90, 0)                        # 20 + 90 bytes > 100
    assert q.put("k", b"x" * 80, 0)
    assert q.counters() | {} == {"queued": 3, "queued_bytes": 100, "queue_peak": 3,
                                 "queue_limit": 3, "queue_limit_bytes": 100, "dropped": 2,
                                 "dropped_bytes": 91}

    rec = Recorder(tmp_path, robot=ROBOT, max_queue=2, max_queue_bytes=1 << 20)
    run = keys.new_run_id()
    payloads = [_status(run, i).to_msgpack() for i in range(5)]
    accepted = [rec.enqueue(keys.run_key(ROBOT, run, "status"), p, time.time_ns())
                for p in payloads]
    assert accepted == [True, True, False, False, False]
    rec.tick()
    [err] = rec.take_events()
    assert err.code == "busy" and err.details["dropped"] == 3 and err.robot == ROBOT
    assert "queue full (2 messages" in err.message and "3 messages dropped" in err.message
    h = rec.health()
    assert h.state == "degraded" and "queue full" in h.detail and h.counters["dropped"] == 3
    assert not rec.enqueue(keys.run_key(ROBOT, run, "status"), payloads[0], time.time_ns())
    rec.tick()
    assert rec.take_events() == []                  # at most one report every 5 s
    assert rec.health().counters["dropped"] == 4


@register
@message("TestSlowView", 1, kind="task")
class _SlowView(Message):
    x: int


_RELEASE = threading.Event()


@views.json_view("TestSlowView")
def _block(msg, kind):
    _RELEASE.wait(30)              # a write that does not return, like one to a hung disk
    return []


def test_a_stuck_writer_shows_in_the_health_and_the_queue_bound_holds(tmp_path):
    rec = Recorder(tmp_path, robot=ROBOT, max_queue=10, stalled_after=0.3)
    stop = threading.Event()
    writer = threading.Thread(target=rec.serve, args=(stop,))
    writer.start()
    try:
        run = keys.new_run_id()
        key = keys.run_key(ROBOT, run, "task")
        rec.enqueue(key, _SlowView(x=0, robot=ROBOT, run=run).to_msgpack(), time.time_ns())
        time.sleep(0.2)
        assert sum(rec.enqueue(key, _SlowView(x=i, robot=ROBOT, run=run).to_msgpack(),
                               time.time_ns()) for i in range(20)) == 10
        h = wait_until(lambda: (lambda h: h.state == "degraded" and "has not finished" in h.detail
                                and h)(rec.health()), what="the stall in the health")
        assert "10 messages waiting" in h.detail and h.counters["dropped"] == 10
    finally:
        _RELEASE.set()
        stop.set()
        writer.join(30)
    assert not writer.is_alive() and rec.health().counters["recorded"] == 11


def test_a_full_disk_under_a_flood_of_robot_names_costs_a_bounded_number_of_errors(small_disk):
    rec = Recorder(small_disk.path, linger=0, idle=60, robot=ROBOT, retry=(0.05, 0.1))
    small_disk.fill()
    names = [f"r{i}" for i in range(200)]
    for name in names:
        rec.handle(keys.run_key(name, keys.new_run_id(), "status"), b"\x01", time.time_ns())
    errors = rec.take_events()
    assert len(errors) == 16 and all(e.code == "storage" for e in errors)
    h = rec.health()
    assert h.state == "degraded" and "(and 199 more folders)" in h.detail and rec.lost == 200
    small_disk.free()
    _wait_probe(rec)
    assert rec.health().state == "ok" and not rec.outages


def test_a_writer_behind_skips_the_json_views_keeps_every_raw_payload_and_catches_up(tmp_path):
    # a backlog of big traces (each about 150 KB, with views): beyond views_backlog bytes
    # waiting, a message goes in raw only; as the queue drains below the bound, views again
    rec = Recorder(tmp_path, linger=0, idle=60, robot=ROBOT, views_backlog=400_000)
    run = keys.new_run_id()
    key = keys.run_key(ROBOT, run, "trace")
    payloads = [_big(run, n=1500 + i).to_msgpack() for i in range(8)]
    size = len(payloads[0])
    assert all(rec.enqueue(key, p, time.time_ns()) for p in payloads)
    while (item := rec.queue.get(0.1)) is not None:
        rec.handle(*item)
    rec.close_all()
    # waiting after each get: 7, 6, ... 0 payloads; views skipped while more than 400 kB wait
    behind = sum(1 for k in range(7, -1, -1) if k * size > 400_000)
    assert 0 < behind < 8
    assert rec.views_skipped == behind and rec.health().counters["views_skipped"] == behind
    recording = read_recording(tmp_path / ROBOT / f"{run}.mcap")
    assert [m.data for m in recording.raw()] == payloads            # every payload, bit exact
    joints = [m for m in recording.messages if m.topic == "/trace/joints"]
    assert len(joints) == 8 - behind                                # the views of the rest
    assert len(json.loads(joints[-1].data)["t"]) == 1507             # the last one's, in full
