"""The recorder as a process on a real router: files per run, `deltaplan runs`, bit-exact
replay recorded by a second recorder, and a SIGKILLed recorder's file still readable."""
import signal
import time

import numpy as np

from shared import bus, keys
from shared.messages import Abort, Error, Progress, Status, Trace, Upload

from services.recorder.mcap_io import read_recording, run_info
from tests.conftest import wait_until


def _recorder(spawn, router, folder, *extra, session=None, robot=None):
    p = spawn.python("-m", "services.recorder", "--recordings", str(folder), "--endpoint", router,
                     *extra, name="recorder")
    p.wait_line(r"recorder: ready", timeout=15)
    if session is not None:
        # An open session learns of the recorder's subscriber a moment after it logs "ready".
        assert bus.wait_matching(session, keys.progress_key(robot))
    return p


def _trace(robot, run, n=50):
    return Trace(t=np.arange(n) * 1e-3, positions=np.random.default_rng(1).normal(size=(n, 5)),
                 velocities=np.zeros((n, 5)), tcp=np.zeros((n, 3)), robot=robot, run=run,
                 source="probe")


def _closed(proc, path):
    return any(l.startswith("recorder: closed") and str(path) in l for l in proc.stderr)


def test_recorder_process_one_file_per_run_and_runs_listing(spawn, router, session, tmp_path,
                                                            robot):
    rec = _recorder(spawn, router, tmp_path, "--linger", "0.2", session=session, robot=robot)
    a, b = keys.new_run_id(), keys.new_run_id()
    bus.publish(session, Abort(robot=robot, run=a, source="probe"), kind="request")
    bus.publish(session, _trace(robot, a))
    bus.publish(session, Progress(index=1, t=0.001, positions=np.zeros(5), tcp=np.zeros(3),
                                  robot=robot, run=a, source="gw"))
    bus.publish(session, Abort(robot=robot, run=a, source="probe"), kind="report")
    bus.publish(session, Error(stage="segmenter", code="point", message="m", robot=robot, run=b))
    fa, fb = tmp_path / robot / f"{a}.mcap", tmp_path / robot / f"{b}.mcap"
    wait_until(lambda: _closed(rec, fa) and _closed(rec, fb), what="both files closed")
    ra = read_recording(fa)
    assert ra.complete and [m.topic.rsplit("/", 1)[1] for m in ra.raw()] == \
        ["request", "trace", "progress", "report"]
    assert {"/trace/tcp", "/trace/path", "/progress"} <= {m.topic for m in ra.messages}

    runs = spawn.python("-m", "deltaplan", "runs", str(tmp_path))
    assert runs.wait(20) == 0
    header, *rows = runs.stdout
    assert header.split()[:4] == ["ROBOT", "RUN", "START", "(UTC)"]
    by_run = {r.split()[1]: r.split() for r in rows}
    assert by_run[a][0] == robot and by_run[a][4] == "4" and by_run[a][6] == "report"
    assert by_run[b][4] == "1" and by_run[b][6] == "error" and by_run[b][-1] == str(fb)
    assert rows[0].split()[1] == a          # sorted by start time
    assert rec.stop() == 0


def test_replay_is_bit_exact_and_keeps_the_timing(spawn, router, session, tmp_path, robot):
    first, second = tmp_path / "first", tmp_path / "second"
    rec1 = _recorder(spawn, router, first, "--linger", "0.2", session=session, robot=robot)
    run = keys.new_run_id()
    sent = []
    for i, msg in enumerate([Abort(reason="go", robot=robot, run=run),
                             Upload(robot=robot, run=run), _trace(robot, run),
                             Status(state="executing", progress=0.5, robot=robot, run=run),
                             Status(state="done", robot=robot, run=run)]):
        k = bus.key_of(msg, "request" if i == 0 else None)
        payload = msg.to_msgpack()
        session.put(k, payload)
        sent.append((k, payload))
        time.sleep(0.15)
    original = first / robot / f"{run}.mcap"
    wait_until(lambda: _closed(rec1, original), what="first recording closed")
    rec1.stop()
    r1 = read_recording(original)
    assert [(m.topic, m.data) for m in r1.raw()] == sent

    rec2 = _recorder(spawn, router, second, "--linger", "0.2")
    bus.wait_alive(session, "rl5-1450", ["recorder"], timeout=5)
    rp = spawn.python("-m", "deltaplan", "replay", str(original), "--endpoint", router)
    assert rp.wait(30) == 0 and rp.stderr[-1] == f"replayed 5 messages from {original}"
    copy = second / robot / f"{run}.mcap"
    wait_until(lambda: _closed(rec2, copy), what="replay recorded")
    r2 = read_recording(copy)
    assert [(m.topic, m.data) for m in r2.raw()] == sent            # bit-exact, same order
    gaps1 = np.diff([m.log_time for m in r1.raw()]) / 1e9
    gaps2 = np.diff([m.log_time for m in r2.raw()]) / 1e9
    assert np.all(np.abs(gaps2 - gaps1) < 0.08), (gaps1, gaps2)    # original relative timing
    rec2.stop()


def test_sigkilled_recorder_leaves_a_readable_file(spawn, router, session, tmp_path, robot):
    rec = _recorder(spawn, router, tmp_path, session=session, robot=robot)
    run = keys.new_run_id()
    sent = []
    for i in range(20):
        msg = Status(state="executing", progress=i / 20, robot=robot, run=run, source="gw")
        sent.append(msg.to_msgpack())
        session.put(keys.run_key(robot, run, "status"), sent[-1])
        time.sleep(0.01)
    path = tmp_path / robot / f"{run}.mcap"
    wait_until(lambda: path.exists() and len(read_recording(path).raw()) == 20, timeout=10,
               what="20 messages flushed")
    rec.popen.send_signal(signal.SIGKILL)
    rec.wait(10)
    r = read_recording(path)
    assert [m.data for m in r.raw()] == sent and not r.complete
    info = run_info(path)
    assert info.messages == 20 and not info.complete
    runs = spawn.python("-m", "deltaplan", "runs", str(tmp_path))
    assert runs.wait(20) == 0 and runs.stdout[1].split()[-3:] == ["-", "(truncated)", str(path)]


def test_sigterm_closes_open_files_with_a_summary(spawn, router, session, tmp_path, robot):
    rec = _recorder(spawn, router, tmp_path, session=session, robot=robot)
    run = keys.new_run_id()
    bus.publish(session, Upload(robot=robot, run=run))
    path = tmp_path / robot / f"{run}.mcap"
    wait_until(lambda: path.exists() and read_recording(path).raw(), what="recorded")
    assert rec.stop(signal.SIGTERM) == 0
    info = run_info(path)
    assert info.complete and info.close_reason == "shutdown" and info.messages == 1
    assert not any("Traceback" in l for l in rec.stderr)
