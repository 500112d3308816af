"""Kill each service in turn under `deltaplan up` while runs keep coming: the supervisor restarts
it, the run in flight gets a named error (TransportError naming the stage that did not answer),
later runs succeed, nothing is answered twice, and the recordings stay readable.

One stack (`deltaplan up --only recorder,segmenter,timescaler,kinematics` on a free port) for
the module; a background stream submits runs back to back (stage timeout 3 s) the whole time.
A stage is killed with a run provably in its hands: SIGSTOP, submit, wait until the run's input
for that stage is on the bus, SIGKILL."""
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter

import pytest

from shared import bus, keys
from shared.config import load_robot
from shared.mcap_io import find_recordings, read_recording, run_info
from shared.points import read_points
from shared.settings import PlanSettings

from bench.load import RunCounter, _submit, stack
from tests.conftest import REPO, child_env
from tests.faults._support import Comebacks, Stream, alive_pids, children, wait_for

ROBOT = load_robot()
NAME = ROBOT.name
POINTS = read_points(str(REPO / "examples" / "pick_and_place.csv"))
SETTINGS = PlanSettings()
STAGES = ("segmenter", "timescaler", "kinematics")
INPUT = {"segmenter": "request", "timescaler": "segments", "kinematics": "task"}
RESTARTS: dict[str, float] = {}       # what -> seconds from SIGKILL to listening again


@pytest.fixture(scope="module")
def up(tmp_path_factory):
    rec = tmp_path_factory.mktemp("faults") / "rec"
    with stack(rec, log=rec.parent / "up.log") as (endpoint, proc):
        with bus.open_session(endpoint) as session:
            counter = RunCounter()
            sub = bus.subscribe_raw(session, f"deltaplan/{NAME}/run/**", counter.on_raw)
            bus.wait_matching(session, keys.run_key(NAME, keys.new_run_id(), "request"))
            comebacks = Comebacks(session, NAME)
            yield endpoint, proc, rec, session, counter, comebacks
            comebacks.close()
            sub.undeclare()
    if RESTARTS:
        print("\nrestart times (SIGKILL -> liveliness token again): " +
              ", ".join(f"{k} {v:.2f} s" for k, v in RESTARTS.items()))


def _never_twice(counter: RunCounter) -> None:
    with counter.lock:
        twice = {run: dict(c) for run, c in counter.counts.items() if any(v > 1 for v in c.values())}
    assert not twice, f"answered twice: {twice}"


def _named(stream: Stream) -> Counter:
    """Every outcome of the stream is a result or a TransportError naming a stage."""
    got = Counter()
    for r in stream.snapshot():
        o = r.outcome
        assert o.kind in ("ok", "transport"), (o.kind, o.detail)
        if o.kind == "transport":
            assert o.stage in STAGES and f"the {o.stage} did not answer" in o.detail, o.detail
        got[o.kind] += 1
    return got


def test_each_stage_killed_with_a_run_in_its_hands(up):
    endpoint, proc, _rec, session, counter, comebacks = up
    with Stream(endpoint, POINTS, SETTINGS, NAME) as stream:
        wait_for(lambda: stream.ok_since(0) >= 2, 30, "the stream to get going")
        for name in STAGES:
            old = children(proc.pid)[name]
            os.kill(old, signal.SIGSTOP)
            run = keys.new_run_id()
            box: dict = {}
            t = threading.Thread(target=lambda: box.setdefault(  # noqa: B023 - called within this iteration
                "o", _submit(session, POINTS, SETTINGS, NAME, run, 4.0)))  # noqa: B023 - called within this iteration
            t.start()
            wait_for(lambda: counter.of(run).get(INPUT[name]), 10, f"the {INPUT[name]} of {run}")  # noqa: B023 - called within this iteration
            os.kill(old, signal.SIGKILL)
            killed = time.monotonic()
            t.join(20)
            o = box["o"]
            assert o.kind == "transport" and o.stage == name, (o.kind, o.stage, o.detail)
            assert f"the {name} did not answer" in o.detail and run in o.detail
            wait_for(lambda: alive_pids(session, NAME).get(name) not in (None, old), 30,  # noqa: B023 - called within this iteration
                     f"{name} restarted")
            RESTARTS[name] = comebacks.up_after(name, killed) - killed
            # a long-lived session learns of the new subscriber a moment late (docs/deployment.md)
            bus.wait_matching(session, keys.run_key(NAME, keys.new_run_id(), INPUT[name]))
            later = _submit(session, POINTS, SETTINGS, NAME, keys.new_run_id(), 15.0)
            assert later.kind == "ok", later.detail
            assert counter.of(run).get(INPUT[name]) == 1 and "report" not in counter.of(run)
        since = time.monotonic()
        wait_for(lambda: stream.ok_since(since) >= 2, 30, "the stream to succeed again")
    got = _named(stream)
    assert got["ok"] >= 4
    _never_twice(counter)


def test_recorder_killed_mid_stream_the_recordings_stay_readable(up):
    endpoint, proc, rec, session, counter, comebacks = up
    with Stream(endpoint, POINTS, SETTINGS, NAME, pause=0.2) as stream:
        wait_for(lambda: stream.ok_since(0) >= 3, 30, "a few recorded runs")
        old = children(proc.pid)["recorder"]
        os.kill(old, signal.SIGKILL)
        killed = time.monotonic()
        wait_for(lambda: alive_pids(session, NAME).get("recorder") not in (None, old), 30,
                 "recorder restarted")
        back = comebacks.up_after("recorder", killed)
        RESTARTS["recorder"] = back - killed
        wait_for(lambda: stream.ok_since(back + 0.5) >= 3, 30, "runs after the restart")
    assert _named(stream)["transport"] == 0          # the recorder is not on the planning path
    # every run that succeeded well before the kill or after the restart is recorded with its
    # report (the ones around the kill may have lost their last chunk); the restarted recorder
    # may still be writing the last ones (a loaded machine): poll for them, do not race it
    due = {t.outcome.run for t in stream.snapshot() if t.outcome.kind == "ok"
           and (t.end < killed - 1.0 or t.start > back + 0.5)}

    def reported() -> set:
        return {read_recording(f).run for f in find_recordings(rec)
                if any(m.topic.endswith("/report") for m in read_recording(f).raw())}
    wait_for(lambda: due <= reported(), 30, "every run due recorded with its report")
    files = find_recordings(rec)
    infos = {}
    for f in files:                                  # every file reads, cut off or not
        r = read_recording(f)
        infos[f] = (r, run_info(f))
        assert r.messages and r.robot == NAME
    cut = [f for f, (r, _i) in infos.items() if not r.complete]
    assert cut, "the killed recorder left no open file: nothing was in flight"
    for f in cut:                                    # what was flushed before the kill is there
        assert infos[f][0].raw(), f
    by_run: dict[str, set] = {}
    for r, info in infos.values():
        by_run.setdefault(info.run, set()).update(m.topic.rsplit("/", 1)[-1] for m in r.raw())
    # every run that succeeded well before the kill or after the restart is recorded with its
    # report; the ones around the kill may have lost their last chunk
    for t in stream.snapshot():
        if t.outcome.kind == "ok" and (t.end < killed - 1.0 or t.start > back + 0.5):
            assert "report" in by_run.get(t.outcome.run, set()), t.outcome.run
    out = subprocess.run([sys.executable, "-m", "deltaplan", "runs", str(rec)], capture_output=True,
                         text=True, env=child_env(), cwd=str(REPO), timeout=60)
    assert out.returncode == 0, out.stderr
    assert "(truncated)" in out.stdout


def test_router_killed_mid_stream_every_client_reconnects(up):
    endpoint, proc, _rec, session, counter, comebacks = up
    before = alive_pids(session, NAME)
    assert set(STAGES) <= set(before)
    with Stream(endpoint, POINTS, SETTINGS, NAME) as stream:
        wait_for(lambda: stream.ok_since(0) >= 2, 30, "the stream to get going")
        router = children(proc.pid)["router"]
        os.kill(router, signal.SIGKILL)
        killed = time.monotonic()
        wait_for(lambda: children(proc.pid).get("router") not in (None, router), 15,
                 "the router restarted")
        wait_for(lambda: all(comebacks.up_after(n, killed) for n in STAGES + ("recorder",)), 30,
                 "every service reconnected")
        RESTARTS["router (every service reconnected)"] = max(
            comebacks.up_after(n, killed) for n in STAGES + ("recorder",)) - killed
        wait_for(lambda: stream.ok_since(killed) >= 1, 40, "a run through the new router")
        wait_for(lambda: stream.ok_since(killed) >= 3, 30, "more runs")
    _named(stream)
    # the services reconnected (same processes), and so did this long-lived session
    after = alive_pids(session, NAME)
    assert {k: after.get(k) for k in before} == before
    again = _submit(session, POINTS, SETTINGS, NAME, keys.new_run_id(), 15.0)
    assert again.kind == "ok", again.detail
    _never_twice(counter)
