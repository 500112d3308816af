"""Fair planning (issue 11, item 6) through the running stack (`deltaplan up --only segmenter,
timescaler,kinematics` on a free port): a request larger than a run may be is refused with the
limit named, a large one that may be planned does not hold up a small one submitted beside it,
and the small one answers within the client's default timeout in both cases."""
import threading

import pytest

from shared import bus, keys
from shared.config import load_robot
from shared.errors import RunTooLargeError
from shared.limits import PLAN_LIMITS
from shared.messages import Error, decode
from shared.settings import PlanSettings

from bench.load import stack
from deltaplan.client import RemoteError, submit_points
from services.segmenter.points import Point, PointTable, read_points
from services.segmenter.wire import request_message

ROBOT = load_robot()
SMALL = read_points("examples/pick_and_place.csv")
SQUARE = [(0.0, 0.0), (0.03, 0.0), (0.03, 0.03), (0.0, 0.03)]


def laps(n: int) -> PointTable:
    """``n`` points round a 3 cm square at z = -1.4 m, a 5 mm blend at each corner (entered at
    0.45 m/s): a valid path whose every point costs work at every stage."""
    pts = []
    for i in range(n):
        x, y = SQUARE[i % 4]
        end = i in (0, n - 1)
        pts.append(Point(name=f"P{i}", x=x, y=y, z=-1.4, rho=0.0 if end else 0.005,
                         v=None if end else 0.45, q4=-0.8 if end else None,
                         q5=0.0 if end else None))
    return PointTable(tuple(pts))


@pytest.fixture(scope="module")
def endpoint(tmp_path_factory):
    rec = tmp_path_factory.mktemp("fair") / "rec"
    with stack(rec, services=("segmenter", "timescaler", "kinematics"),
               log=rec.parent / "up.log") as (ep, _proc):
        yield ep


def _beside(endpoint, big: PointTable, settings: PlanSettings, after: str):
    """Put the request of ``big`` (on its own session and thread: ``submit_points``, or, for
    more points than a run may have, which the client refuses itself, the bare request as any
    bus client can put it); once its ``after`` message (``request``, ``segments``) is on the
    bus, so that a stage is at work on it, submit the small pick-and-place with the client's
    default stage timeout.  Their outcomes (the large one's: a result, an exception or the
    Error message on the bus), and which run's last message (report or error) reached the bus
    first: ``"small"`` or ``"big"``."""
    outcome, ends = {}, []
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
            bus.publish(s, request_message(big, settings).with_envelope(
                run=run, robot=ROBOT.name, source="test"))
            answer.wait(120)
            sub.undeclare()

    def on_end(key, _payload, _ns):
        ends.append({run: "big", small: "small"}.get(keys.try_parse_key(key).run))

    with bus.open_session(endpoint) as s:
        subs = [bus.subscribe_raw(s, keys.run_key(ROBOT.name, run, after), lambda *_: seen.set())]
        subs += [bus.subscribe_raw(s, keys.run_key(ROBOT.name, r, k), on_end)
                 for r in (run, small) for k in ("report", "error")]
        t = threading.Thread(target=run_big)
        t.start()
        assert seen.wait(60), f"no {after} of the large run"
        outcome["small"] = submit_points(s, SMALL, PlanSettings(), ROBOT.name, run=small)
        t.join(180)
        assert not t.is_alive()
        for sub in subs:
            sub.undeclare()
    return ends[0], outcome


def _planned(result):
    """A whole plan came back (its report may list violations: the robot's own limits)."""
    assert result.report.samples == result.joint.t.shape[0] == result.task.t.shape[0] > 1000


def test_a_65000_point_request_is_refused_with_the_limit_and_a_small_one_answers(endpoint):
    first, outcome = _beside(endpoint, laps(65_000), PlanSettings(v_max=0.75), "request")
    _planned(outcome["small"])
    err = outcome["big"]
    assert isinstance(err, Error), err
    assert (err.stage, err.code) == ("segmenter", "too_large")
    # refused while decoding, before a single point is read (shared.messages.MaxItems)
    assert err.message == (f"decode: points: 65000 points, more than the "
                           f"{PLAN_LIMITS.max_points} a run may have (max_points)")
    assert err.details["limit_name"] == "max_points" and err.details["limit"] == PLAN_LIMITS.max_points
    assert RemoteError(err).exit_code == 2                     # deltaplan submit's exit code
    # the client itself refuses it before sending anything
    with pytest.raises(RunTooLargeError, match=r"^65000 points, more than the 1000 a run may "
                                               r"have \(max_points\)"):
        submit_points(None, laps(65_000), PlanSettings(), ROBOT.name)


def test_a_large_request_does_not_hold_up_a_small_one_beside_it(endpoint):
    """About 2 s of work at the timescaler for the large one (on this machine): the small one,
    submitted once the large one is at the timescaler, ends first (its report is on the bus
    first; with one lane it waits there for the large one and ends after it), and the large one
    is planned too."""
    n = 5 * PLAN_LIMITS.large_points
    first, outcome = _beside(endpoint, laps(n), PlanSettings(v_max=0.75), "segments")
    assert not isinstance(outcome["big"], Exception), outcome["big"]
    _planned(outcome["small"])
    assert len(outcome["big"].report.segments) == 2 * n - 3   # planned (its limits not the point)
    assert first == "small"
