"""The recorder as a process on a real router: files per run, `deltaplan runs`, a replay (only
observations, its own keys and identity) recorded into its own file, and a SIGKILLed
recorder's file still readable."""
import re
import signal
import time

import numpy as np

from shared import bus, keys
from shared.mcap_io import read_recording, run_info
from shared.messages import Abort, Error, Progress, Status, Trace, Upload
from shared.registry import decode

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
    # OUTCOME: a's report, no Status (never uploaded): planned; b's Error: refused (its code)
    assert by_run[a][0] == robot and by_run[a][4] == "4" and by_run[a][6] == "planned"
    assert by_run[b][4] == "1" and by_run[b][6:8] == ["refused", "(point)"] and by_run[b][-1] == str(fb)
    assert rows[0].split()[1] == a          # sorted by start time
    assert rec.stop() == 0


def test_replay_sends_only_observations_as_itself_into_its_own_file(spawn, router, session,
                                                                   tmp_path, robot):
    rec = _recorder(spawn, router, tmp_path, "--linger", "0.2", session=session, robot=robot)
    run = keys.new_run_id()
    sent = []
    for i, msg in enumerate([Abort(reason="go", robot=robot, run=run),
                             Upload(robot=robot, run=run), _trace(robot, run),
                             Status(state="executing", progress=0.5, robot=robot, run=run),
                             Status(state="done", robot=robot, run=run)]):
        k = bus.key_of(msg, "request" if i == 0 else None)
        payload = msg.to_msgpack()
        session.put(k, payload)
        sent.append((k, msg))
        time.sleep(0.15)
    original = tmp_path / robot / f"{run}.mcap"
    wait_until(lambda: _closed(rec, original), what="the recording closed")
    before = original.read_bytes()
    r1 = read_recording(original)

    echo = spawn.python("-m", "deltaplan", "echo", f"deltaplan/{robot}/replay/**", "--endpoint",
                        router, "--count", "3", "--timeout", "30")    # a user watching it
    echo.wait_line("listening on", timeout=15)
    rp = spawn.python("-m", "deltaplan", "replay", str(original), "--endpoint", router)
    assert rp.wait(30) == 0
    assert echo.wait(30) == 0 and len(echo.stdout) == 3
    assert all(l.startswith(f"deltaplan/{robot}/replay/") and "source=replay" in l
               for l in echo.stdout), echo.stdout
    m = re.fullmatch(rf"replay (\S+): replayed 3 messages of run {run} from {original}",
                     rp.stderr[-1])
    assert m, rp.stderr
    replay_id = m.group(1)
    own = tmp_path / robot / f"{run}.replay-{replay_id}.mcap"
    wait_until(lambda: _closed(rec, own), what="the replay recorded in its own file")
    assert original.read_bytes() == before                          # the run's file untouched
    assert sorted(p.name for p in (tmp_path / robot).iterdir()) == sorted([original.name, own.name])
    r2 = read_recording(own)
    assert r2.metadata["deltaplan"]["run"] == run and r2.metadata["deltaplan"]["replay"] == replay_id
    assert {"/trace/tcp", "/trace/path"} <= {m.topic for m in r2.messages}   # Foxglove's views
    # the observations only (no request, no upload), each under the replay's key and identity
    want = [(k, msg) for k, msg in sent if k.rsplit("/", 1)[1] in ("trace", "status")]
    got = r2.raw()
    assert [m.topic for m in got] == [keys.replay_key(robot, replay_id, run, k.rsplit("/", 1)[1])
                                      for k, _ in want]
    for m, (_k, orig) in zip(got, want):
        msg = decode(m.data)
        assert (msg.run, msg.source, msg.robot) == (replay_id, "replay", robot)
        assert msg.stamp_ns > orig.stamp_ns                     # stamped when replayed
        assert msg == orig.with_envelope(run=replay_id, source="replay", stamp_ns=msg.stamp_ns)
    gaps1 = np.diff([m.log_time for m in r1.raw()][2:]) / 1e9
    gaps2 = np.diff([m.log_time for m in got]) / 1e9
    assert np.all(np.abs(gaps2 - gaps1) < 0.08), (gaps1, gaps2)    # original relative timing

    runs = spawn.python("-m", "deltaplan", "runs", str(tmp_path))
    assert runs.wait(20) == 0
    rows = {r.split()[-1]: r for r in runs.stdout[1:]}
    # ... OUTCOME DEVIATION FILE: a replay's outcome is "replay", the run's never is
    assert f"(replay {replay_id})" in rows[str(own)] and rows[str(own)].split()[-3] == "replay"
    assert "(replay" not in rows[str(original)] and rows[str(original)].split()[-3] != "replay"
    assert rec.stop() == 0


def test_replay_refuses_commands_and_inputs_by_name(spawn, router, tmp_path, robot):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"")
    for kind, what in (("upload", "is a command"), ("execute", "is a command"),
                       ("abort", "is a command"), ("request", "is the input of a stage"),
                       ("task", "is the input of a stage"), ("bogus", "unknown kind")):
        p = spawn.python("-m", "deltaplan", "replay", str(path), "--kinds", f"status,{kind}",
                         "--endpoint", router)
        assert p.wait(20) == 2, p.stderr
        assert len(p.stderr) == 1 and what in p.stderr[0] and repr(kind) in p.stderr[0], p.stderr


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
    assert runs.wait(20) == 0 and runs.stdout[1].split()[-4:] == ["executing", "(truncated)", "-", str(path)]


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
