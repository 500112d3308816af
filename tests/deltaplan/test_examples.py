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

ROBOT = load_robot()
EXAMPLES = sorted((REPO / "examples").glob("*.csv"))
#: relative slack of a difference over its limit, and the rounding of third differences [SI]
TOL = 1e-3
NEEDS_DEFAULT_SEMANTICS = {
    # blank speeds mean the robot's v_max today: too fast for 5 mm lines (exit 2)
    "adept_cycle": "needs issue 17 item 1 (default semantics)",
    # the arc's normal acceleration and jerk are only checked, not planned, today (exit 3)
    "arc_and_wrist": "needs issue 17 item 1 (default semantics)",
}


def _cases() -> list:
    out = []
    for path in EXAMPLES:
        reason = NEEDS_DEFAULT_SEMANTICS.get(path.stem)
        marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
        out.append(pytest.param(path, id=path.stem, marks=marks))
    return out


def _window_limit(limit: np.ndarray, n: int) -> np.ndarray:
    """(N - n,) the largest of the per-sample limits over each window of n + 1 samples."""
    out = limit[: limit.shape[0] - n].copy()
    for k in range(1, n + 1):
        np.maximum(out, limit[k: limit.shape[0] - n + k], out=out)
    return out


def _over(diff: np.ndarray, limit: np.ndarray, noise: float) -> float:
    """The largest |diff| / (limit (1 + TOL) + noise); above 1 is a broken limit."""
    return float(np.max(np.abs(diff) / (limit * (1 + TOL) + noise))) if diff.size else 0.0


def finite_difference_excess(out: Path) -> dict[str, float]:
    """For a plan's folder: each limit's largest finite difference over the limit (with TOL);
    above 1 is a broken limit."""
    report = json.loads((out / "report.json").read_text())
    traj = read_table(out / "trajectory.csv")
    t = traj.floats("t")
    h = float(np.median(np.diff(t)))
    assert np.allclose(np.diff(t), h, rtol=0, atol=1e-9)
    seg = traj.floats("segment").astype(int)
    p = np.column_stack([traj.floats(c) for c in "xyz"])
    q = np.column_stack([traj.floats(f"q{i}") for i in range(1, 6)])
    # the axes' derivatives are of a1..a4 and the A5 input shaft v5 = coupling * q4 + gear * q5
    d = ROBOT.drives
    axes = np.column_stack([q[:, :4], d.coupling_a4 * q[:, 3] + d.gear_a5 * q[:, 4]])
    # the TCP limits of each sample's segment, as the report gives them (the file's limits line)
    seg_lim = {k: np.array([s[k] for s in report["segments"]])[seg] for k in ("v_max", "a_max", "j_max")}
    joint_lim = (ROBOT.velocity_max, ROBOT.acceleration_max, ROBOT.jerk_max)
    worst = {}
    for n, key in ((1, "v_max"), (2, "a_max"), (3, "j_max")):
        dp = np.diff(p, n=n, axis=0) / h ** n
        da = np.diff(axes, n=n, axis=0) / h ** n
        noise = 8 * np.finfo(float).eps * 2 / h ** n       # rounding of the n-th difference of O(1) values
        worst[f"tcp {key}"] = _over(np.sqrt((dp ** 2).sum(axis=1)), _window_limit(seg_lim[key], n), noise)
        for i in range(5):
            worst[f"A{i + 1} {key[0]}"] = _over(da[:, i], np.full(da.shape[0], joint_lim[n - 1][i]), noise * 20)
    worst["position"] = float(max(np.max((ROBOT.position_min - q) / 1e-9), np.max((q - ROBOT.position_max) / 1e-9), 0.0))
    return worst


@pytest.mark.parametrize("path", _cases())
def test_every_example_plans_with_no_flags_and_keeps_every_limit(path, tmp_path):
    assert main(["plan", str(path), "-o", str(tmp_path)]) == 0
    worst = finite_difference_excess(tmp_path)
    assert max(worst.values()) <= 1.0, {k: round(v, 4) for k, v in worst.items() if v > 1.0}
    report = json.loads((tmp_path / "report.json").read_text())
    # the check is not vacuous: the TCP runs at its speed limit somewhere, the jerk near its limit
    assert worst["tcp v_max"] > 0.95 and worst["tcp j_max"] > 0.5
    assert report["ok"] is True and (tmp_path / "machine.csv").stat().st_size > 0


def test_the_finite_difference_check_sees_a_broken_limit(tmp_path):
    """The check can fail: the pick-and-place at the robot's own limits breaks joint limits
    (A1 acceleration and jerk, the planner's report says so) and so must the differences."""
    assert main(["plan", str(REPO / "examples" / "pick_and_place.csv"), "-o", str(tmp_path), "--v-max", "1.5",
                 "--a-max", "10", "--j-max", "200"]) == 3
    report = json.loads((tmp_path / "report.json").read_text())
    worst = finite_difference_excess(tmp_path)
    said = {f"A{v['axis'][1]} {v['check'][6]}" for v in report["violations"] if v["check"].startswith("joint_")}
    seen = {k for k, v in worst.items() if v > 1.0}
    assert said and said == seen, (said, {k: round(v, 4) for k, v in worst.items()})


def test_the_examples_carry_a_limits_line():
    from services.segmenter.points import read_points
    for path in EXAMPLES:
        lim = read_points(path).limits
        assert lim is not None and None not in (lim.v_max, lim.a_max, lim.j_max), path.name
