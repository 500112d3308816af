"""Forged key levels at a stage: a real stage process (the toy stage of shared.service) on a
real router ignores a request whose run level is not a valid name (no answer, no error on a
key built from it) and goes on answering good runs."""
import threading
import time

from shared import bus, keys

from tests.shared.test_bus import ROBOT, Client, _toy
from tests.shared.toy_stage import ToyRequest


def test_a_stage_ignores_requests_on_forged_run_levels(spawn, router, session):
    stage = _toy(spawn, router)
    client = Client(session).ready()
    seen, lock = [], threading.Lock()

    def note(sample):
        with lock:
            seen.append(str(sample.key_expr))
    sub = session.declare_subscriber(f"deltaplan/{ROBOT}/**", note)
    forged = ["..", "．．", "a.b", "ｒ"]
    good_payload = ToyRequest(x=1.0, robot=ROBOT, run="r1", source="forger").to_msgpack()
    sent = []
    for level in forged:
        try:
            bus.put_raw(session, f"deltaplan/{ROBOT}/run/{level}/request", good_payload)
            sent.append(level)
        except Exception:  # noqa: BLE001 - Zenoh refusing the key itself is fine too
            pass
    assert sent
    run = client.ask(x=2.0)               # after the forged ones, on the same session
    [answer] = client.wait(run)
    assert answer.y == 4.0
    deadline = time.monotonic() + 10          # the observer's subscriber gets the answer on its own
    while True:
        with lock:
            answered = [k for k in seen if not k.endswith("/request")]
        if answered or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    time.sleep(0.2)                           # and nothing else arrives after it
    with lock:
        answered = [k for k in seen if not k.endswith("/request")]
    assert answered == [keys.run_key(ROBOT, run, "segments")], answered
    assert sum("ignored: not a run key" in l for l in stage.stderr) == len(sent), stage.stderr
    sub.undeclare()
    client.close()
