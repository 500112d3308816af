"""services.timescaler.slsqp: the compiled SLSQP step driven by a plain loop gives what
scipy.optimize.minimize gives, bit for bit, on every NLP the planner solves for the examples
(blends with and without joint rows, a fixed and a capped mid speed, an arc's speed spline);
and on a small problem with a known optimum."""
from pathlib import Path

import numpy as np
import pytest

from shared.config import load_robot
from shared.points import parse_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from bench.thesis import blank_speeds
from services.timescaler import fastest, slsqp
from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend"
#: a tight corner with given speeds far above what it can take (the v_blend is a cap to lower)
FAST_CORNER = "\n".join([HEADER, "A,0,0,-1.40,0,0,0,0,,", "B,0.1,0,-1.40,0.02,0,,,1.5,1.2",
                          "C,0.1,0.1,-1.40,0,0,0,0,,"])
ARC = "\n".join([HEADER, "A,0.1,0,-1.40,0,0,0,0,,", "B,0,0.1,-1.40,0,1,,,,", "C,-0.1,0,-1.40,0,0,0,0,,"])


def test_the_step_is_driven_directly_on_this_scipy():
    import scipy
    assert slsqp.direct() == scipy.__version__.startswith("1.17.")


def test_a_small_problem_with_a_known_optimum():
    """min (x - 2)^2 + (y - 1)^2 with x + y <= 2 (ineq), x - y = 0.5 (eq), 0 <= x, y <= 3:
    x = 1.25, y = 0.75 (by hand: on both constraints)."""
    def f(x):
        return float((x[0] - 2) ** 2 + (x[1] - 1) ** 2), np.array([2 * (x[0] - 2), 2 * (x[1] - 1)])

    def ineq(x):
        return np.array([2.0 - x[0] - x[1]]), np.array([[-1.0, -1.0]])

    def eq(x):
        return np.array([x[0] - x[1] - 0.5]), np.array([[1.0, -1.0]])

    for use_step in (True, False):
        r = slsqp.minimize_slsqp(f, np.array([0.0, 0.0]), [(0.0, 3.0), (0.0, 3.0)], ineq, eq,
                                 ftol=1e-12, use_step=use_step)
        assert r.success and r.status == 0
        np.testing.assert_allclose(r.x, [1.25, 0.75], atol=1e-9)


def _plans():
    yield "adept_cycle", build_segments(parse_points(Path(example("adept_cycle.csv")).read_text(), "a.csv"),
                                        PlanSettings(), ROBOT), True
    text = blank_speeds(Path(example("cuboid_small.csv")).read_text())
    yield "cuboid_small", build_segments(parse_points(text, "c.csv"), THESIS, ROBOT), True
    given = build_segments(parse_points(Path(example("pick_and_place.csv")).read_text(), "p.csv"), THESIS, ROBOT)
    yield "pick_and_place given v_blend fixed", given, False
    yield "a fast corner, its given v_blend capped", build_segments(parse_points(FAST_CORNER, "f.csv"),
                                                                   PlanSettings(), ROBOT), True
    yield "arc r 100 mm", build_segments(parse_points(ARC, "arc.csv"), PlanSettings(), ROBOT), True


@pytest.mark.parametrize("case", list(range(5)))
def test_the_direct_loop_equals_minimize_bit_for_bit(case, monkeypatch):
    """Every NLP of the plan solved both ways: the same x (every bit), objective, iterations
    and exit mode; the kinds of problem (joint rows, equality, extra inequality, an arc's
    six fixed coefficients) all occur."""
    if not slsqp.direct():
        pytest.skip("another scipy: the loop is minimize itself")
    name, plan, capped = list(_plans())[case]
    seen = []
    inner = slsqp.minimize_slsqp

    def both(objective, x0, bounds, ineq, eq=None, extra_ineq=None, **kw):
        a = inner(objective, x0, bounds, ineq, eq, extra_ineq, use_step=True, **kw)
        b = inner(objective, x0, bounds, ineq, eq, extra_ineq, use_step=False, **kw)
        assert a.x.tobytes() == b.x.tobytes(), name
        assert (a.fun, a.nit, a.status, a.success) == (b.fun, b.nit, b.status, b.success), name
        seen.append((eq is not None, extra_ineq is not None, ineq(a.x)[0].size))
        return a

    monkeypatch.setattr(fastest, "minimize_slsqp", both)
    monkeypatch.setattr(fastest, "REUSE", False)
    fastest.choose(plan, ROBOT, check, capped=capped)
    assert seen, f"{name}: no NLP solved"
    if "fixed" in name:
        assert any(e for e, _x, _m in seen)
    if "capped" in name:
        assert any(x for _e, x, _m in seen)
