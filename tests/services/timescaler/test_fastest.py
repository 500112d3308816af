"""--fastest: the chosen speeds keep every limit, are never slower than the user's feasible
speeds, keep the given speeds exactly, and come within 6 % of the time-optimal bound on the
thesis trajectories; the blend speed law itself."""
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from shared.config import load_robot
from shared.errors import DeltaplanError
from shared.points import parse_points, read_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from bench.thesis import blank_speeds
from deltaplan.pipeline import plan_points
from services.timescaler import core as ts
from services.timescaler.fastest import (
    SpeedSplineLaw,
    _BlendProblem,
    _law_ratio,
    _limits,
    _segment_path,
    choose,
)
from tests.conftest import EXAMPLES, example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
THESIS_FAST = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, fastest=True)
HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend"


@pytest.mark.parametrize("name", ["pick_and_place.csv", "cuboid_small.csv", "cuboid_large.csv"])
def test_thesis_trajectories_within_six_percent_of_the_bound(name):
    path = example(name)
    r = plan_points(parse_points(blank_speeds(Path(path).read_text()), path), ROBOT, THESIS_FAST)
    assert r.report.ok, [v.message for v in r.report.violations]
    assert r.report.bound_ratio <= 1.06
    user = plan_points(read_points(path), ROBOT, THESIS)
    assert r.report.duration < user.report.duration


def test_adept_cycle_with_the_robot_limits_is_feasible():
    r = plan_points(read_points(example("adept_cycle.csv")), ROBOT, PlanSettings(fastest=True))
    assert r.report.ok, [v.message for v in r.report.violations]
    assert r.report.duration < 2.0


def test_arc_reorientation_and_moving_wrist_are_feasible():
    r = plan_points(read_points(example("arc_and_wrist.csv")), ROBOT, PlanSettings(fastest=True))
    assert r.report.ok, [v.message for v in r.report.violations]
    assert r.report.duration >= r.task.time_optimal_bound


# --------------------------------------------------------------------------- random paths
@st.composite
def paths(draw, speeds: float | None = None):
    """3-5 points with x, y in [-0.15, 0.15], z in [-1.45, -1.3], blend radii that fit, q4 = q5
    = 0 at the ends; with ``speeds`` the blends get user speeds in (0.05, 0.5) * speeds."""
    n = draw(st.integers(3, 5))
    xyz = [(draw(st.floats(-0.15, 0.15)), draw(st.floats(-0.15, 0.15)), draw(st.floats(-1.45, -1.3)))
           for _ in range(n)]
    p = np.array(xyz)
    rho = [0.0] * n
    rows_user, rows_blank = [HEADER], [HEADER]
    for i in range(1, n - 1):
        la, lb = float(np.linalg.norm(p[i] - p[i - 1])), float(np.linalg.norm(p[i + 1] - p[i]))
        room = min(la - rho[i - 1], lb) * 0.45
        if room > 0.002 and draw(st.booleans() | st.just(True)):
            rho[i] = draw(st.floats(0.002, max(room, 0.002)))
    for i in range(n):
        q = "0,0" if i in (0, n - 1) else ","
        v = vb = ""
        if speeds and rho[i] > 0:
            v = f"{draw(st.floats(0.05, 0.5)) * speeds:.6f}"
            vb = f"{draw(st.floats(0.05, 0.5)) * speeds:.6f}"
        base = f"P{i},{p[i, 0]:.6f},{p[i, 1]:.6f},{p[i, 2]:.6f},{rho[i]:.6f},0,{q}"
        rows_user.append(f"{base},{v},{vb}")
        rows_blank.append(f"{base},,")
    return "\n".join(rows_user), "\n".join(rows_blank)


def plan_or_skip(text: str, settings: PlanSettings):
    try:
        return plan_points(parse_points(text, "random.csv"), ROBOT, settings)
    except DeltaplanError:
        assume(False)           # a path the segmenter rejects (e.g. three collinear points reversing)


SLOW = settings(max_examples=8, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@SLOW
@given(paths(), st.sampled_from(["thesis", "robot"]))
def test_fastest_never_breaks_a_limit_on_random_paths(texts, which):
    _, blank = texts
    s = THESIS_FAST if which == "thesis" else PlanSettings(fastest=True)
    r = plan_or_skip(blank, s)
    assert r.report.ok, [v.message for v in r.report.violations]
    assert r.report.duration >= r.task.time_optimal_bound * (1 - 1e-9)


@SLOW
@given(st.data(), st.sampled_from([(THESIS, 0.05), (PlanSettings(), 0.3)]))
def test_fastest_is_never_slower_than_feasible_user_speeds(data, case):
    base, scale = case
    user_text, blank = data.draw(paths(speeds=scale))
    user = plan_or_skip(user_text, base)
    assume(user.report.ok)
    fast = plan_or_skip(blank, PlanSettings(v_max=base.v_max, a_max=base.a_max, j_max=base.j_max, fastest=True))
    assert fast.report.ok
    assert fast.report.duration <= user.report.duration * (1 + 1e-9)


def test_given_speeds_stay_exactly_as_given():
    text = "\n".join([HEADER, "A,0.05,-0.05,-1.45,0,0,0,0,,", "B,0.05,-0.05,-1.35,0.03,0,,,0.04,",
                      "C,-0.1,0.1,-1.35,0.04,0,,,,0.025", "D,-0.12,0.12,-1.45,0,0,0,0,,"])
    plan = build_segments(parse_points(text, "t.csv"), THESIS_FAST, ROBOT)
    chosen = choose(plan, ROBOT, check)
    by_name = {s.name: s for s in chosen.plan.segments}
    assert by_name["Line A-B"].v_end == 0.04 and by_name["Blend at B"].v_start == 0.04
    assert by_name["Blend at B"].v_end == 0.04 and by_name["Line B-C"].v_start == 0.04
    assert by_name["Blend at C"].v_mid == 0.025
    law = chosen.laws[by_name["Blend at C"].index]
    assert law.v_mid == pytest.approx(0.025, rel=1e-9)       # the law passes the middle at it
    # the free ones were chosen: B's mid speed and C's entry speed
    assert by_name["Blend at C"].v_start != by_name["Blend at C"].v_mid
    task = ts.time_scale(chosen.plan, ROBOT, laws=chosen.laws)
    assert check(task, ROBOT)[1].ok


def test_a_given_v_blend_is_a_slow_down_under_fastest():
    """The thesis pick-and-place with its own speeds (v 0.05, v_blend 0.03) at the RL5's limits:
    the blends stay between v_blend and the entry speed instead of rushing up and down
    around the fixed middle (0.05 -> 0.32 -> 0.03 m/s before the cap)."""
    r = plan_points(read_points(example("pick_and_place.csv")), ROBOT, PlanSettings(fastest=True))
    assert r.report.ok, [v.message for v in r.report.violations]
    speed = np.linalg.norm(r.task.vel, axis=1)
    blends = [k for k, seg in enumerate(r.task.segments) if seg.name.startswith("Blend")]
    assert len(blends) == 2
    for k in blends:                      # entry 0.05 m/s (v at B and C), middle 0.03 m/s
        inside = speed[r.task.segment == k]
        assert inside.max() <= 0.05 * (1 + 1e-9) and inside.min() >= 0.03 * (1 - 1e-3)


def test_without_fastest_nothing_changes():
    plan = build_segments(read_points(example("pick_and_place.csv")), THESIS, ROBOT)
    timed = ts.time_segments(plan, ROBOT)
    blend = timed[1]
    assert blend.duration == pytest.approx(15 * blend.segment.length / (7 * 0.05 + 8 * 0.03))


def test_fastest_trajectory_is_c2_at_every_junction():
    text = blank_speeds((EXAMPLES / "cuboid_small.csv").read_text())
    plan = build_segments(parse_points(text, "c.csv"), THESIS_FAST, ROBOT)
    chosen = choose(plan, ROBOT, check)
    timed = ts.time_segments(chosen.plan, ROBOT, chosen.laws)
    for a, b in zip(timed, timed[1:]):
        if a.law is None or b.law is None:
            continue
        sa, va, aa, _ = a.law.evaluate(np.array([a.duration]))
        sb, vb, ab, _ = b.law.evaluate(np.array([0.0]))
        pa, d1a, d2a, _ = a.segment.geometry.evaluate(sa)
        pb, d1b, d2b, _ = b.segment.geometry.evaluate(sb)
        np.testing.assert_allclose(pa, pb, atol=1e-12)
        np.testing.assert_allclose(d1a * va[:, None], d1b * vb[:, None], atol=1e-12)
        np.testing.assert_allclose(d2a * va[:, None] ** 2 + d1a * aa[:, None],
                                   d2b * vb[:, None] ** 2 + d1b * ab[:, None], atol=1e-9)


# --------------------------------------------------------------------------- the blend law
@pytest.fixture(scope="module")
def spline():
    c = np.array([0.05, 0.05, 0.049, 0.045, 0.035, 0.03, 0.035, 0.045, 0.049, 0.05, 0.05])
    return SpeedSplineLaw(0.07, c)


def test_spline_law_ends_and_derivatives(spline):
    T = spline.duration
    s, v, a, j = spline.evaluate(np.array([0.0, T]))
    assert s[0] == 0.0 and s[1] == 0.07
    assert v == pytest.approx([0.05, 0.05]) and a == pytest.approx([0.0, 0.0], abs=1e-15)
    t = np.linspace(0.0, T, 20001)
    s, v, a, j = spline.evaluate(t)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(s, dt)[5:-5], v[5:-5], rtol=1e-6)
    np.testing.assert_allclose(np.gradient(v, dt)[5:-5], a[5:-5], atol=1e-6)
    np.testing.assert_allclose(np.gradient(a, dt)[5:-5], j[5:-5], atol=2e-4)
    assert np.all(np.diff(s) > 0)
    assert v.min() >= 0.03 - 1e-12 and v.max() <= 0.05 + 1e-15       # convex hull of the coefficients
    assert pytest.approx(np.trapezoid(1.0 / spline.spline(np.linspace(0, 0.07, 200001)),
                                           np.linspace(0, 0.07, 200001)), rel=1e-8) == T


def test_spline_law_round_trip_and_validation(spline):
    back = SpeedSplineLaw.from_dict(spline.to_dict())
    assert back.duration == spline.duration and back.v_mid == spline.v_mid
    with pytest.raises(ValueError):
        SpeedSplineLaw(0.07, [0.05, 0.04, 0.03, 0.05])        # slope at the start not zero
    with pytest.raises(ValueError):
        SpeedSplineLaw(0.07, [0.05, 0.05, -0.01, 0.05, 0.05])


def test_a_given_stop_at_a_blend_is_kept():
    text = "\n".join([HEADER, "A,0.04,-0.05,-1.46,0,0,0,0,,", "B,0.04,-0.05,-1.35,0.04,0,,,0,0.02",
                      "C,-0.1,0.1,-1.35,0.05,0,,,,", "D,-0.15,0.15,-1.46,0,0,0,0,,"])
    plan = build_segments(parse_points(text, "t.csv"), THESIS_FAST, ROBOT)
    chosen = choose(plan, ROBOT, check)
    by_name = {s.name: s for s in chosen.plan.segments}
    assert by_name["Line A-B"].v_end == 0.0 and by_name["Blend at B"].v_start == 0.0
    assert by_name["Blend at B"].v_mid == 0.02
    r = plan_points(parse_points(text, "t.csv"), ROBOT, THESIS_FAST)
    assert r.report.ok and r.report.duration >= r.task.time_optimal_bound


# --------------------------------------------------------------------------- the blend NLP's rows
@pytest.mark.parametrize("path, settings", [("examples/adept_cycle.csv", PlanSettings()),
                                            ("examples/cuboid_small.csv", THESIS)])
def test_blend_rows_asked_for_equal_the_full_rows_bit_for_bit(path, settings):
    """The NLP evaluates only its active rows (fastest._BlendProblem.constraints with a mask):
    values and Jacobian equal the full evaluation's rows, bit for bit, for random masks and
    iterates, joint rows included (the Adept blends bind at the arms)."""
    plan = build_segments(parse_points(blank_speeds(Path(path).read_text()), path), settings, ROBOT)
    rng = np.random.default_rng(7)
    blends = [s for s in plan.segments if s.kind == "blend"][:2]
    assert blends
    joint_rows = 0
    for seg in blends:
        lim = _limits(seg, ROBOT)
        prob = _BlendProblem(_segment_path(plan, ROBOT, seg.index), lim, seg.length, seg.v_start, None,
                             knots=16, u_free=True)
        joint_rows += sum(int(r.sum()) for r in (prob.rows1, prob.rows2, prob.rows3))
        for _ in range(5):
            w = rng.uniform(0.05, 1.0, prob.size)
            g, jac = prob.constraints(w)
            assert jac is not None and jac.shape == (g.size, prob.size)
            g_only, none = prob.constraints(w, jacobian=False)
            assert none is None and np.array_equal(g_only, g)
            for share in (0.0, 0.1, 0.5, 1.0):
                mask = rng.random(g.size) < share
                gm, jm = prob.constraints(w, mask)
                assert jm is not None
                assert np.array_equal(gm, g[mask]) and np.array_equal(jm, jac[mask])
    assert path != "examples/adept_cycle.csv" or joint_rows > 0



def test_the_local_check_with_a_stop_decides_as_the_full_check():
    """fastest._ratio with ``stop`` returns early once a ratio is above it (the TCP's, then the
    joints' order by order): the full ratio where it is at most ``stop``, else a value above
    ``stop``, for laws below, at and above the limits on a line and a blend (joint rows)."""
    from services.timescaler.scurve import plan_scurve
    plan = build_segments(parse_points(Path("examples/adept_cycle.csv").read_text(), "a.csv"),
                          PlanSettings(), ROBOT)
    cycle = plan.settings.resolved("cycle")
    checked = above = 0
    for seg in plan.segments:
        if seg.kind not in ("line", "blend"):
            continue
        path, lim = _segment_path(plan, ROBOT, seg.index), _limits(seg, ROBOT)
        for scale in (0.2, 0.5, 0.8, 1.0, 1.5, 3.0):
            law = plan_scurve(seg.length, 0.0, 0.0, seg.v_max * min(scale, 1.0), seg.a_max * scale ** 2,
                              seg.j_max * scale ** 3)
            for tcp in (True, False):
                full = _law_ratio(path, lim, law, cycle, tcp)
                for stop in (0.5 * full, 0.999 * full, full, 1.001 * full, 2.0 * full):
                    got = _law_ratio(path, lim, law, cycle, tcp, stop=stop)
                    if full <= stop:
                        assert got == full
                    else:
                        assert got > stop
                        above += 1
                    checked += 1
    assert checked > 0 and above > 0


# --------------------------------------------------------------------------- the plan's NLP memo
def _chosen(text: str, settings: PlanSettings, reuse: bool, monkeypatch) -> tuple[dict, int]:
    """The chosen laws' samples of a plan with fastest.REUSE on or off, and how many NLP solves
    ran SLSQP."""
    from services.timescaler import fastest
    runs = []
    inner = fastest._BlendProblem._solve

    def counted(self, *a):
        runs.append(1)
        return inner(self, *a)

    monkeypatch.setattr(fastest, "REUSE", reuse)
    monkeypatch.setattr(fastest._BlendProblem, "_solve", counted)
    plan = build_segments(parse_points(text, "memo.csv"), settings, ROBOT)
    choice = choose(plan, ROBOT, check, capped=True)
    out = {k: np.vstack(law.evaluate(np.linspace(0.0, law.duration, 777))) for k, law in choice.laws.items()}
    out["t"] = np.array([choice.task.t[-1]])
    out["v"] = np.array([s.v_start for s in choice.plan.segments] + [s.v_mid or 0.0 for s in choice.plan.segments])
    return out, len(runs)


@pytest.mark.parametrize("name, settings", [("cuboid_small.csv", THESIS), ("cuboid_large.csv", THESIS),
                                            ("adept_cycle.csv", PlanSettings())])
def test_the_nlp_memo_gives_the_plan_without_it_bit_for_bit(name, settings, monkeypatch):
    """fastest.REUSE: a solve (or a speed spline) whose inputs are equal bit for bit to one made
    before in the plan is not made again; every law, speed and the duration equal those of the
    plan with every blend solved on its own, bit for bit.  The seven congruent blends of a cuboid
    at the thesis limits (joint rows that cannot bind) are one solve each time they are asked."""
    text = blank_speeds(Path(example(name)).read_text())
    ref, ref_runs = _chosen(text, settings, False, monkeypatch)
    got, runs = _chosen(text, settings, True, monkeypatch)
    assert ref.keys() == got.keys()
    for k in ref:
        assert np.array_equal(ref[k], got[k]), k
    if name.startswith("cuboid"):
        assert runs * 7 == ref_runs        # seven blends, one set of solves
    else:
        assert runs == ref_runs            # the Adept blends differ at the arms: nothing shared


#: durations [s] of main at bdf6412 (before the memo and the direct SLSQP loop), every speed
#: blank: the plan-time work changed no result, so these are kept to the last bit
REFERENCE_DURATIONS = {
    "pick_and_place thesis": 9.465489538013063,
    "cuboid_small thesis": 21.563129975639587,
    "adept_cycle robot": 1.617368649160186,
    "line_arc_blends robot": 3.1044238385727,
    "half arc r 100 mm robot": 0.5030043578167129,
    "10 points round a 3 cm square robot": 1.591437231992329,
}


def _reference_case(name: str) -> tuple[str, PlanSettings]:
    from bench.fastest import square
    what, limits = name.rsplit(" ", 1)
    settings = THESIS if limits == "thesis" else PlanSettings()
    if what.startswith("half arc"):
        return "\n".join([HEADER, "A,0.1,0,-1.40,0,0,0,0,,", "B,0,0.1,-1.40,0,1,,,,",
                          "C,-0.1,0,-1.40,0,0,0,0,,"]), settings
    if what.startswith("10 points"):
        return square(10), settings
    return blank_speeds(Path(example(f"{what}.csv")).read_text()), settings


@pytest.mark.parametrize("name", sorted(REFERENCE_DURATIONS))
def test_the_durations_are_those_before_the_plan_time_work_bit_for_bit(name):
    """The thesis paths, the Adept cycle, an arc (its speed spline's NLP), the example with
    lines, arcs and blends and the 3 cm square, speeds blank: the durations equal main's at
    bdf6412 exactly (tolerance 0: the memo and the SLSQP loop change no bit)."""
    text, settings = _reference_case(name)
    r = plan_points(parse_points(text, "ref.csv"), ROBOT, settings)
    assert r.report.ok
    assert r.report.duration == REFERENCE_DURATIONS[name]


@settings(max_examples=6, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(paths(), st.sampled_from(["thesis", "robot"]))
def test_random_corners_plan_the_same_with_and_without_the_memo(texts, which):
    """Random corner paths (hypothesis), speeds blank: the plan with fastest.REUSE (a plan's
    equal NLPs solved once) has the duration and the speeds of the plan with every blend solved
    on its own, bit for bit (tolerance 0)."""
    from services.timescaler import fastest
    _, blank = texts
    s = THESIS if which == "thesis" else PlanSettings()
    got = plan_or_skip(blank, s)
    fastest.REUSE = False
    try:
        ref = plan_or_skip(blank, s)
    finally:
        fastest.REUSE = True
    assert got.report.duration == ref.report.duration
    assert [(x.v_start, x.v_end, x.v_mid) for x in got.plan.segments] == \
        [(x.v_start, x.v_end, x.v_mid) for x in ref.plan.segments]
