"""The recorder process degrading loudly on a real router: a full disk (a real tmpfs) is a
named Error on the bus and a health `deltaplan status` prints, recording resumes when space
returns; a flood of run ids leaves a real run recorded whole with the open files bounded; the
queue's bound drops are counted and reported."""
import os
import threading
import time

from shared import bus, keys
from shared.mcap_io import read_recording
from shared.messages import Alive, Error, Status

from tests.conftest import wait_until
from tests.services.recorder.test_process import _closed, _recorder

OWN = "rl5-1450"        # the recorder's own robot (its liveliness token, its health key)


class HealthInbox:
    """Every message on ``deltaplan/*/health/recorder``: ``(key, message)``."""

    def __init__(self, session) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[str, object]] = []
        self.sub = bus.subscribe(session, f"{keys.ROOT}/*/health/recorder", self._on)

    def _on(self, key, msg) -> None:
        with self.lock:
            self.items.append((key, msg))

    def find(self, pred):
        with self.lock:
            return next((m for k, m in self.items if pred(k, m)), None)


def _status_cli(spawn, router):
    p = spawn.python("-m", "deltaplan", "status", "--endpoint", router)
    assert p.wait(30) == 0
    return p.stdout


def _recorder_row(lines, pid):
    rows = [l.split() for l in lines[1:] if len(l.split()) >= 8 and l.split()[3] == str(pid)]
    assert len(rows) == 1, lines
    return rows[0]


def _put_all(session, robot, run, msgs):
    sent = []
    for m in msgs:
        k = bus.key_of(m)
        sent.append((k, m.to_msgpack()))
        bus.put_raw(session, k, sent[-1][1])
    return sent


def _statuses(robot, run, n, done=True):
    out = [Status(state="executing", progress=i / n, robot=robot, run=run, source="probe")
           for i in range(n)]
    return out + ([Status(state="done", robot=robot, run=run, source="probe")] if done else [])


def test_a_full_disk_is_a_named_error_and_a_status_and_recording_resumes(
        spawn, router, session, small_disk, robot):
    inbox = HealthInbox(session)
    rec = _recorder(spawn, router, small_disk.path, "--linger", "0.2", "--retry-max", "1",
                    "--keys", f"deltaplan/{robot}/**", session=session, robot=robot)
    folder = small_disk.path / robot
    r1, r2, r3 = (keys.new_run_id() for _ in range(3))
    sent1 = _put_all(session, robot, r1, _statuses(robot, r1, 3))
    wait_until(lambda: _closed(rec, folder / f"{r1}.mcap"), what="run 1 recorded")
    assert small_disk.fill() > 0

    sent2 = _put_all(session, robot, r2, _statuses(robot, r2, 5, done=False))
    err = wait_until(lambda: inbox.find(lambda k, m: isinstance(m, Error) and m.code == "storage"),
                     timeout=20, what="the recorder's storage Error on the bus")
    assert err.robot == robot and err.stage == "recorder" and err.details["errno"] == "ENOSPC"
    assert str(folder / f"{r2}.mcap") in err.message and "No space left on device" in err.message
    wait_until(lambda: rec.popen.poll() is None and any(
        "recording into" in l and "paused" in l for l in rec.stderr), what="the log line")

    lines = _status_cli(spawn, router)
    row = _recorder_row(lines, rec.pid)
    assert row[1] == "recorder" and row[7] == "degraded", lines
    [note] = [l for l in lines if l.startswith(f"{OWN} recorder: degraded: ")]
    assert f"cannot write {folder}" in note and "(ENOSPC)" in note and "messages lost" in note

    small_disk.free()                                   # space returns: the probe finds it
    back = wait_until(lambda: inbox.find(
        lambda k, m: isinstance(m, Alive) and m.pid == rec.pid and m.health == "ok"
        and "last incident" in m.detail), timeout=20, what="the health back to ok")
    assert back.counters["incidents"] == 1 and back.counters["lost"] >= 5
    sent3 = _put_all(session, robot, r3, _statuses(robot, r3, 4))
    wait_until(lambda: _closed(rec, folder / f"{r3}.mcap"), timeout=20, what="run 3 recorded")
    assert [(m.topic, m.data) for m in read_recording(folder / f"{r3}.mcap").raw()] == sent3
    assert [(m.topic, m.data) for m in read_recording(folder / f"{r1}.mcap").raw()] == sent1

    late = _put_all(session, robot, r2, _statuses(robot, r2, 0))      # run 2 speaks again
    wait_until(lambda: _closed(rec, folder / f"{r2}.mcap"), timeout=20, what="run 2's file")
    r2file = read_recording(folder / f"{r2}.mcap")
    assert [(m.topic, m.data) for m in r2file.raw()] == late
    assert r2file.metadata["deltaplan.gap"]["lost"] == str(len(sent2))   # reported, not silent
    runs = spawn.python("-m", "deltaplan", "runs", str(small_disk.path))
    assert runs.wait(20) == 0
    [r2row] = [l for l in runs.stdout if f" {r2} " in l]
    assert f"({len(sent2)} lost before)" in r2row
    row = _recorder_row(_status_cli(spawn, router), rec.pid)
    assert row[7] == "ok"
    assert rec.stop() == 0 and not any("Traceback" in l for l in rec.stderr)


def _fd_count(pid):
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except FileNotFoundError:
        return 0


def test_a_run_id_flood_leaves_a_real_run_recorded_whole(spawn, router, session, tmp_path,
                                                         robot):
    flood = 20_000
    rec = _recorder(spawn, router, tmp_path, "--linger", "0.2", "--keys",
                    f"deltaplan/{robot}/**", session=session, robot=robot)
    base_fds = _fd_count(rec.pid)
    peak = [base_fds]
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            peak[0] = max(peak[0], _fd_count(rec.pid))
            time.sleep(0.01)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    real = keys.new_run_id()
    sent = []
    for i in range(flood):
        bus.put_raw(session, keys.run_key(robot, keys.new_run_id(), "status"), b"\x01")
        if i % 1000 == 500:
            sent += _put_all(session, robot, real, _statuses(robot, real, 1, done=False))
    sent += _put_all(session, robot, real, _statuses(robot, real, 0))

    def all_written():
        infos = [a for a in bus.query_alive(session, OWN) if a.pid == rec.pid]
        return infos and infos[0].counters["recorded"] >= flood + len(sent) and infos[0]
    info = wait_until(all_written, timeout=240, interval=1.0, what="the flood written")
    wait_until(lambda: any(l.startswith("recorder: closed") and real in l and "status done" in l
                           for l in rec.stderr), timeout=30, what="the real run's last part closed")
    stop.set()
    watcher.join()
    # whole and in order, over its parts: the flood evicted it between its messages
    parts = sorted((tmp_path / robot).glob(f"{real}*.mcap"),
                   key=lambda p: int(p.name.split(".")[1]) if p.name.count(".") == 2 else 1)
    got = [(m.topic, m.data) for p in parts for m in read_recording(p).raw()]
    assert got == sent and len(parts) > 1
    assert all(read_recording(p).complete for p in parts)
    c = info.counters
    assert c["recorded"] == flood + len(sent) and c["lost"] == 0 and c["dropped"] == 0
    assert c["max_open"] == 64 and c["evicted"] >= flood - 64
    assert peak[0] <= base_fds + 64, (peak[0], base_fds)     # the descriptors stay bounded
    assert rec.popen.poll() is None
    assert rec.stop() == 0


def test_the_queue_bound_drops_are_counted_and_reported(spawn, router, session, tmp_path, robot):
    inbox = HealthInbox(session)
    rec = _recorder(spawn, router, tmp_path, "--linger", "0.2", "--max-queue-mb", "0.01",
                    "--keys", f"deltaplan/{robot}/**", session=session, robot=robot)
    run = keys.new_run_id()
    for _ in range(3):                  # larger than the whole queue (10 KiB): never fits
        bus.put_raw(session, keys.run_key(robot, run, "trace"), bytes(20_000))
    sent = _put_all(session, robot, run, _statuses(robot, run, 5))
    path = tmp_path / robot / f"{run}.mcap"
    wait_until(lambda: _closed(rec, path), what="the run's file")
    assert [(m.topic, m.data) for m in read_recording(path).raw()] == sent
    err = wait_until(lambda: inbox.find(lambda k, m: isinstance(m, Error) and m.code == "busy"),
                     timeout=20, what="the busy Error")
    assert err.robot == OWN and err.details["dropped"] == 3
    assert "queue full" in err.message and "3 messages dropped" in err.message
    lines = _status_cli(spawn, router)
    assert _recorder_row(lines, rec.pid)[7] == "degraded"
    [counters] = [l for l in lines if l.startswith(f"{OWN} recorder: recorded=")]
    assert " dropped=3 " in counters and " dropped_bytes=60000" in counters
    assert f" queue_limit_bytes={int(0.01 * 2**20)}" in counters
    assert rec.stop() == 0
