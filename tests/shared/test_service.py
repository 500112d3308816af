"""shared.service: what a stage tells about its work in its Alive (a real toy stage process on
a real router; bench.submit reads these counters to time each hop inside the stages)."""
from shared import bus, keys
from shared.envelope import Message

from tests.conftest import wait_until
from tests.shared.toy_stage import ToyAnswer, ToyRequest

ROBOT = "rl5-1450"
TOY = "tests/shared/toy_stage.py"


def _ask(session, x: float, delay: float = 0.0) -> Message:
    run = keys.new_run_id()
    got: list[Message] = []
    sub = bus.subscribe(session, keys.run_prefix(ROBOT, run),
                        lambda _k, m: isinstance(m, ToyAnswer) and got.append(m))
    try:
        key = keys.run_key(ROBOT, run, "request")
        assert bus.wait_matching(session, key, timeout=15)
        bus.put_raw(session, key, ToyRequest(x=x, delay=delay, robot=ROBOT, run=run).to_msgpack())
        return wait_until(lambda: got and got[0], timeout=30, what=f"the answer to run {run}")
    finally:
        sub.undeclare()


def _counters(session, handled: int) -> dict[str, int]:
    def probe():
        found = [a for a in bus.query_alive(session, ROBOT, timeout=2.0) if a.service == "toy"]
        return found and found[0].counters.get("handled") == handled and found[0]
    return dict(wait_until(probe, timeout=30, what=f"the toy's Alive with {handled} runs").counters)


def test_a_stage_counts_its_runs_and_the_time_of_each_step_in_its_alive(spawn, router, session):
    p = spawn.python(TOY, "--endpoint", router, name="toy")
    p.wait_line(r"ready: robot rl5-1450, request -> segments", timeout=15)
    first = _counters(session, 0)
    assert first == {"handled": 0, "errors": 0, "refused": 0, "decode_ns": 0, "work_ns": 0,
                     "encode_ns": 0, "publish_ns": 0}
    answer = _ask(session, 1.5)
    assert isinstance(answer, ToyAnswer) and answer.y == 3.0
    one = _counters(session, 1)
    assert all(one[k] > 0 for k in ("decode_ns", "work_ns", "encode_ns", "publish_ns")), one
    # a handler that sleeps 0.3 s: at least that much more work, the other steps unchanged in kind
    assert isinstance(_ask(session, 2.0, delay=0.3), ToyAnswer)
    two = _counters(session, 2)
    assert two["work_ns"] - one["work_ns"] >= 300_000_000
    assert all(two[k] > one[k] for k in ("decode_ns", "encode_ns", "publish_ns"))
    assert two["errors"] == 0 and two["refused"] == 0


def test_serve_until_stopped_says_ready_then_waits_for_the_stop():
    """The serving part of every service's run (shared.service): ready first, then until stop."""
    import threading

    from shared.service import serve_until_stopped

    stop, said = threading.Event(), []
    done = threading.Event()

    def serve() -> None:
        serve_until_stopped(stop, lambda *a: said.append(a), "console ready x")
        done.set()

    threading.Thread(target=serve, daemon=True).start()
    wait_until(lambda: said == [("console ready x",)], timeout=30)
    assert not done.wait(0.6)          # ready, and serving: not returned before the stop
    stop.set()
    assert done.wait(30)
    serve_until_stopped(stop)          # no ready: returns at once once stopped
