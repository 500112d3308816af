"""Fair planning through the running stack: how long a small run takes beside a large one.

``python -m bench.fair`` starts ``deltaplan up --only segmenter,timescaler,kinematics`` on a free
loopback port and measures, from the bus (a monitor's receive times), the pick-and-place's
latency from its request to its report: alone; submitted while a 500-point request is at the
timescaler (the large run's own lane: docs/reliability.md, Fair planning); and beside a
65 000-point request put on the bus, with the time until the segmenter refused that one.
tests/load/test_fair.py asserts the same with this harness (``laps``, ``beside``).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

from shared import bus, keys
from shared.client import submit_points
from shared.config import load_robot
from shared.limits import PLAN_LIMITS
from shared.plan_messages import PlanRequest
from shared.points import Point, PointTable, read_points
from shared.registry import decode
from shared.settings import PlanSettings

from bench.load import stack

ROBOT = load_robot()
SMALL = read_points(Path(__file__).resolve().parent.parent / "examples" / "pick_and_place.csv")
SQUARE = [(0.0, 0.0), (0.03, 0.0), (0.03, 0.03), (0.0, 0.03)]


def laps(n: int) -> PointTable:
    """``n`` points round a 3 cm square at z = -1.4 m, a 5 mm blend at each corner (entered and
    passed at 0.45 m/s, given: no speed is left blank, so the planner does not choose them with
    its optimiser, which PLAN_LIMITS.max_fastest_points bounds): a valid path whose every point
    costs work at every stage."""
    pts = []
    for i in range(n):
        x, y = SQUARE[i % 4]
        end = i in (0, n - 1)
        pts.append(Point(name=f"P{i}", x=x, y=y, z=-1.4, rho=0.0 if end else 0.005,
                         v=None if end else 0.45, v_blend=None if end else 0.45,
                         q4=-0.8 if end else None,
                         q5=0.0 if end else None))
    return PointTable(tuple(pts))


def beside(endpoint: str, big: PointTable, settings: PlanSettings, after: str,
           small_points: PointTable | None = None) -> tuple[str, dict, dict]:
    """Put the request of ``big`` (on its own session and thread: ``submit_points``, or, for
    more points than a run may have, which the client refuses itself, the bare request as any
    bus client can put it); once its ``after`` message (``request``, ``segments``) is on the
    bus, so that a stage is at work on it, submit the small pick-and-place with the client's
    default stage timeout.  Their outcomes (the large one's: a result, an exception or the
    Error message on the bus), which run's last message (report or error) reached the bus first
    (``"small"`` or ``"big"``), and when [s, monotonic] each run's request and last message
    passed (``times[("small", "request")]``...)."""
    outcome, ends, times = {}, [], {}
    run, small = keys.new_run_id(), keys.new_run_id()
    seen = threading.Event()

    def run_big():
        with bus.open_session(endpoint) as s:
            if len(big) <= PLAN_LIMITS.max_points:
                try:
                    outcome["big"] = submit_points(s, big, settings, ROBOT.name, run=run,
                                                   stage_timeout=120.0)
                except Exception as exc:  # noqa: BLE001 - checked below
                    outcome["big"] = exc
                return
            answer = threading.Event()

            def on_error(_key, payload, _ns):
                outcome.setdefault("big", decode(payload))
                answer.set()
            sub = bus.subscribe_raw(s, keys.run_key(ROBOT.name, run, "error"), on_error)
            bus.wait_matching(s, keys.run_key(ROBOT.name, run, "request"), 10.0)
            bus.publish(s, PlanRequest.of(big, settings).with_envelope(
                run=run, robot=ROBOT.name, source="test"))
            answer.wait(120)
            sub.undeclare()

    def on_end(key, _payload, _ns):
        parsed = keys.try_parse_key(key)
        who = {run: "big", small: "small"}.get(parsed.run)
        times[(who, parsed.kind)] = time.monotonic()
        if parsed.kind != "request":
            ends.append(who)

    with bus.open_session(endpoint) as s:
        subs = [bus.subscribe_raw(s, keys.run_key(ROBOT.name, run, after), lambda *_: seen.set())]
        subs += [bus.subscribe_raw(s, keys.run_key(ROBOT.name, r, k), on_end)
                 for r in (run, small) for k in ("request", "report", "error")]
        t = threading.Thread(target=run_big)
        t.start()
        assert seen.wait(60), f"no {after} of the large run"
        outcome["small"] = submit_points(s, small_points or SMALL, PlanSettings(), ROBOT.name,
                                         run=small)
        t.join(180)
        assert not t.is_alive()
        for sub in subs:
            sub.undeclare()
    return ends[0], outcome, times


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.fair", description=__doc__.split("\n")[0])
    p.add_argument("--large", type=int, default=5 * PLAN_LIMITS.large_points,
                   help="points of the large request that is planned (default %(default)s)")
    args = p.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp, \
            stack(Path(tmp) / "rec", services=("segmenter", "timescaler", "kinematics")) as (ep, _):
        with bus.open_session(ep) as s:
            submit_points(s, SMALL, PlanSettings(), ROBOT.name)            # warm up
            alone = submit_points(s, SMALL, PlanSettings(), ROBOT.name).latency
        print(f"pick-and-place alone: {1000 * alone:.0f} ms (client, request to report)")
        for n, after in ((args.large, "segments"), (65_000, "request")):
            first, outcome, t = beside(ep, laps(n), PlanSettings(v_max=0.75), after)
            small = t[("small", "report")] - t[("small", "request")]
            end = "report" if ("big", "report") in t else "error"
            big = t[("big", end)] - t[("big", "request")]
            print(f"beside {n} points (submitted once it had its {after}): pick-and-place "
                  f"{1000 * small:.0f} ms; the large one's {end} {big:.2f} s after its "
                  f"request; first to end: {first}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
