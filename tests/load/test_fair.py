"""Fair planning (issue 11, item 6) through the running stack (`deltaplan up --only segmenter,
timescaler,kinematics` on a free port): a request larger than a run may be is refused with the
limit named, a large one that may be planned does not hold up a small one submitted beside it,
and the small one answers within the client's default timeout in both cases.  The harness
(``laps``, ``beside``) is bench/fair.py's."""
import pytest

from shared.client import RemoteError, submit_points
from shared.codec import DEFAULT_LIMITS
from shared.errors import RunTooLargeError
from shared.limits import PLAN_LIMITS
from shared.messages import Error
from shared.points import Point
from shared.settings import PlanSettings

from bench.fair import ROBOT, beside, laps
from bench.load import stack


@pytest.fixture(scope="module")
def endpoint(tmp_path_factory):
    rec = tmp_path_factory.mktemp("fair") / "rec"
    with stack(rec, services=("segmenter", "timescaler", "kinematics"),
               log=rec.parent / "up.log") as (ep, _proc):
        yield ep


def _planned(result):
    """A whole plan came back (its report may list violations: the robot's own limits)."""
    assert result.report.samples == result.joint.t.shape[0] == result.task.t.shape[0] > 1000


@pytest.mark.parametrize("n", [20_000, 65_000])
def test_a_huge_point_request_is_refused_at_decode_and_a_small_one_answers(endpoint, n):
    """The attack of issue 11 (65,000 points on the bus beside the pick-and-place) and a smaller
    one: each refused while decoding, before a single point is read: 20,000 points by
    max_points (shared.schema.MaxItems, code too_large); 65,000 by the decoder's budget of
    arrays, maps and elements first (20 fields a point: shared.codec.Limits.max_items)."""
    first, outcome, _ = beside(endpoint, laps(n), PlanSettings(v_max=0.75), "request")
    _planned(outcome["small"])
    err = outcome["big"]
    assert isinstance(err, Error), err
    if n * (1 + len(Point._specs)) <= DEFAULT_LIMITS.max_items:     # a map costs 1 + its keys
        assert (err.stage, err.code) == ("segmenter", "too_large")
        assert err.message == (f"decode: points: {n} points, more than the "
                               f"{PLAN_LIMITS.max_points} a run may have (max_points)")
        assert err.details["limit_name"] == "max_points" and err.details["limit"] == PLAN_LIMITS.max_points
    else:
        assert (err.stage, err.code) == ("segmenter", "decode")
        assert err.message == f"decode: more than {DEFAULT_LIMITS.max_items} arrays, maps and their elements"
    assert RemoteError(err).exit_code == 2                     # deltaplan submit's exit code
    # the client itself refuses it before sending anything
    with pytest.raises(RunTooLargeError, match=rf"^{n} points, more than the 1000 a run may "
                                               r"have \(max_points\)"):
        submit_points(None, laps(n), PlanSettings(), ROBOT.name)


def test_a_large_request_does_not_hold_up_a_small_one_beside_it(endpoint):
    """About 2 s of work at the timescaler for the large one (on this machine): the small one,
    submitted once the large one is at the timescaler, ends first (its report is on the bus
    first; with one lane it waits there for the large one and ends after it), and the large one
    is planned too."""
    n = 5 * PLAN_LIMITS.large_points
    first, outcome, _ = beside(endpoint, laps(n), PlanSettings(v_max=0.75), "segments")
    assert not isinstance(outcome["big"], Exception), outcome["big"]
    _planned(outcome["small"])
    assert len(outcome["big"].report.segments) == 2 * n - 3   # planned (its limits not the point)
    assert first == "small"
