"""shared.limits: the duration bound never refuses a plannable run, and is exact where one limit
alone shapes the motion; the limits are checked before the work."""
import math
from dataclasses import replace

import numpy as np
import pytest

from shared.config import load_robot
from shared.errors import RunTooLargeError, SegmentError
from shared.limits import PLAN_LIMITS, PlanLimits, check_duration, min_time
from shared.points import read_points
from shared.segmenting import check_limits
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from services.timescaler import core as timescaler
from services.timescaler.scurve import plan_scurve
from tests.conftest import EXAMPLES

ROBOT = load_robot()
EXAMPLE_FILES = sorted(EXAMPLES.glob("*.csv"))


def test_min_time_is_a_lower_bound_of_the_s_curve_and_exact_for_jerk_or_speed_alone():
    rng = np.random.default_rng(11)
    L = 10 ** rng.uniform(-5, 1, 400)
    v, a, j = 10 ** rng.uniform(-2, 1, 400), 10 ** rng.uniform(-1, 2, 400), 10 ** rng.uniform(0, 3, 400)
    bound = min_time(L, v, a, j, np.ones(400, bool))
    exact = np.array([plan_scurve(*args, 0.0, 0.0, *lim).duration
                      for *args, lim in zip(L, zip(v, a, j))])
    assert np.all(bound <= exact * (1 + 1e-9))
    # a short move at high v and a: jerk alone bounds it, T = cbrt(32 L / j)
    short = plan_scurve(1e-4, 0.0, 0.0, 10.0, 1e3, 200.0).duration
    assert short == pytest.approx(math.cbrt(32 * 1e-4 / 200.0), rel=1e-9)
    assert min_time(np.array([1e-4]), 10.0, 1e3, 200.0, np.array([True]))[0] == pytest.approx(short)
    # cruising, not stopping: length over speed
    assert min_time(np.array([2.0]), 0.5, 1.0, 1.0, np.array([False]))[0] == 4.0


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.name)
def test_the_bound_never_refuses_a_run_that_fits(path):
    """Every example at the thesis limits and at the robot's: with max_samples set to the
    samples the run really has, neither the segmenter's nor the timescaler's bound refuses it
    (settings an example cannot be planned with are skipped, one at least is planned)."""
    planned = 0
    for settings in (PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4), PlanSettings(),
                     PlanSettings(fastest=True)):
        points = read_points(path)
        try:
            res = plan_points(points, ROBOT, settings)
        except SegmentError:
            continue
        planned += 1
        fits = replace(PLAN_LIMITS, max_samples=res.task.t.shape[0] - 1)
        check_limits(points, settings.resolve(ROBOT), fits)
        timescaler.check_limits(res.plan, fits)
    assert planned


def test_check_duration_names_the_piece_that_passes_the_limit():
    limits = PlanLimits(max_samples=1000)
    check_duration(np.array([0.4, 0.6]), ["A", "B"], 0.001, "point", limits)      # 1000: at it
    with pytest.raises(RunTooLargeError, match=r"^point B: the path up to here takes at least 1\.1 s, "
                                         r"more than the 1000 samples of 0\.001 s \(1 s\)") as e:
        check_duration(np.array([0.4, 0.7, np.inf]), ["A", "B", "C"], 0.001, "point", limits,
                       first_index=1)
    assert e.value.context["point"] == "B" and e.value.context["index"] == 2
    assert e.value.limit_name == "max_samples" and e.value.limit == 1000
    assert e.value.exit_code == 2 and e.value.code == "too_large"
