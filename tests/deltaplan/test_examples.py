"""Every shipped example plans with no flags (its limits come from its own limits line) and its
samples keep every limit, by an independent check: finite differences of the written
trajectory.csv, not the planner's analytic derivatives.

The n-th difference of samples h apart, divided by h^n, is an average of the n-th derivative
over the n intervals it spans (a B-spline weighted mean, for a C2 path with a bounded third
derivative), so its magnitude, the vector's norm for the TCP, is at most the largest magnitude
of the derivative there: a trajectory within its limits has every difference within them too,
up to rounding and what the sampled check cannot see between two samples (TOL)."""
import json
from pathlib import Path

import numpy as np
import pytest

from shared.config import load_robot
from shared.csvio import read_table

from deltaplan.cli import main
from tests.conftest import REPO
from tests.limits_check import excess

ROBOT = load_robot()
EXAMPLES = sorted((REPO / "examples").glob("*.csv"))
#: relative slack of a difference over its limit, and the rounding of third differences [SI]
TOL = 1e-3
#: examples that could not plan cleanly before issue 17 item 1 (now none: blank speeds are as fast
#: as allowed and the arcs' normal parts are planned)
NEEDS_DEFAULT_SEMANTICS: dict[str, str] = {}


def _cases() -> list:
    out = []
    for path in EXAMPLES:
        reason = NEEDS_DEFAULT_SEMANTICS.get(path.stem)
        marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
        out.append(pytest.param(path, id=path.stem, marks=marks))
    return out


def finite_difference_excess(out: Path) -> dict[str, float]:
    """For a plan's folder: each limit's largest finite difference of the written trajectory.csv
    over the limit (with TOL; ``tests.limits_check.excess``); above 1 is a broken limit."""
    report = json.loads((out / "report.json").read_text())
    traj = read_table(out / "trajectory.csv")
    t = traj.floats("t")
    h = float(np.median(np.diff(t)))
    assert np.allclose(np.diff(t), h, rtol=0, atol=1e-9)
    seg = traj.floats("segment").astype(int)
    p = np.column_stack([traj.floats(c) for c in "xyz"])
    q = np.column_stack([traj.floats(f"q{i}") for i in range(1, 6)])
    # the TCP limits of each sample's segment, as the report gives them (the file's limits line)
    seg_lim = {k: np.array([s[k] for s in report["segments"]])[seg] for k in ("v_max", "a_max", "j_max")}
    return excess(t, p, q, ROBOT, **seg_lim, tol=TOL)


@pytest.mark.parametrize("path", _cases())
def test_every_example_plans_with_no_flags_and_keeps_every_limit(path, tmp_path):
    assert main(["plan", str(path), "-o", str(tmp_path)]) == 0
    worst = finite_difference_excess(tmp_path)
    assert max(worst.values()) <= 1.0, {k: round(v, 4) for k, v in worst.items() if v > 1.0}
    report = json.loads((tmp_path / "report.json").read_text())
    # the check is not vacuous: some limit is nearly reached (the TCP speed on the thesis paths;
    # the TCP jerk on the Adept cycle, where the joints keep the speed below the TCP's limit),
    # and the jerk is near its limit
    assert max(v for k, v in worst.items() if k != "position") > 0.95 and worst["tcp j_max"] > 0.5
    assert report["ok"] is True and (tmp_path / "machine.csv").stat().st_size > 0


def test_the_finite_difference_check_sees_a_broken_limit(tmp_path):
    """The check can fail: the pick-and-place at the robot's own limits with --strict (the given
    speeds and limits kept, not lowered) breaks joint limits (A1 acceleration and jerk, the
    planner's report says so) and so must the differences."""
    assert main(["plan", str(REPO / "examples" / "pick_and_place.csv"), "-o", str(tmp_path), "--v-max", "1.5",
                 "--a-max", "10", "--j-max", "200", "--strict"]) == 3
    report = json.loads((tmp_path / "report.json").read_text())
    worst = finite_difference_excess(tmp_path)
    said = {f"A{v['axis'][1]} {v['check'][6]}" for v in report["violations"] if v["check"].startswith("joint_")}
    seen = {k for k, v in worst.items() if v > 1.0}
    assert said and said == seen, (said, {k: round(v, 4) for k, v in worst.items()})


def test_the_examples_carry_a_limits_line():
    from shared.points import read_points
    for path in EXAMPLES:
        lim = read_points(path).limits
        assert lim is not None and None not in (lim.v_max, lim.a_max, lim.j_max), path.name
