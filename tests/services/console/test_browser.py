"""The console in a real browser (headless Debian chromium driven by playwright) against the real
stack: enter points, plan, see the path and the plots, a violation marked where it happens, a
validation error at its row, upload and execution on the simulated PLC, and the recorded runs.
Each test keeps a screenshot under test-artifacts/console/."""
from __future__ import annotations

import csv
import math
import time

import numpy as np
import pytest

from tests.services.console.conftest import EXAMPLE, LIMITS, shot

PLAN_TIMEOUT = 30_000


def example_points() -> list[dict[str, str]]:
    lines = [ln for ln in EXAMPLE.read_text().splitlines() if ln and not ln.startswith("#")]
    return list(csv.DictReader(lines))


def type_points(page, points) -> None:
    """Type the points into the table as an operator would: + Add point, then each cell."""
    for i, p in enumerate(points):
        page.click("#add-point")
        for col in ("name", "x", "y", "z", "rho", "q4", "q5", "v", "v_blend"):
            page.fill(f'input[aria-label="{col} at row {i + 1}"]', p[col])


def set_limits(page, limits=LIMITS) -> None:
    page.click("#tab-segments")
    for k, v in limits.items():
        page.fill(f"#set-{k}", v)


def plan_and_wait(page, ok: bool | None = None) -> dict:
    before = page.evaluate("window.deltaplanConsole.plan && window.deltaplanConsole.plan.run")
    page.click("#plan-btn")
    page.wait_for_function("(b) => { const S = window.deltaplanConsole; return !S.planning && "
                           "((S.plan && S.plan.run !== b) || S.error); }", arg=before, timeout=PLAN_TIMEOUT)
    plan = page.evaluate("window.deltaplanConsole.plan")
    if ok is not None:
        assert plan is not None, page.evaluate("window.deltaplanConsole.error")
        assert plan["ok"] is ok
    return plan


def trace_of(page, div: str, name: str) -> dict:
    return page.evaluate("([d, n]) => { const t = document.getElementById(d).data.find(t => t.name === n);"
                         " return t ? {x: Array.from(t.x), y: Array.from(t.y),"
                         " z: t.z ? Array.from(t.z) : null} : null; }",
                         [div, name])


def test_typed_points_plan_into_a_path_and_a_speed_profile(page, stack):
    type_points(page, example_points())
    assert page.locator("#points-body tr[data-row]").count() == 4
    page.wait_for_function("document.getElementById('preview3d').data && "
                           "document.getElementById('preview3d').data"
                           ".some(t => t.name === 'Points' && t.x.length === 4)")
    shot(page, "points")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    assert abs(plan["duration"] - 10.3014) < 1e-3
    names = page.locator("#segments-body tr[data-seg] .segname").all_inner_texts()
    assert names == ["Line A-B", "Blend at B", "Line B-C", "Blend at C", "Line C-D"]
    assert page.locator("#segments-body tr.err").count() == 0
    speed = trace_of(page, "speed-plot", "TCP speed")
    assert len(speed["y"]) > 1000 and max(speed["y"]) == pytest.approx(0.05)
    shapes = page.evaluate("document.getElementById('speed-plot').layout.shapes.length")
    assert shapes == 4  # the boundaries between the five segments
    assert "every limit is kept" in page.inner_text("#plan-status")
    shot(page, "segments")
    page.click("#tab-trajectory")
    path = trace_of(page, "path3d", "Path")
    assert len(path["x"]) == len(plan["series"]["t"]) and path["z"][0] == pytest.approx(-1.46)
    assert "Every limit is kept" in page.inner_text("#violations")
    for label in ("Axes", "Acceleration"):
        page.click(f"#page-trajectory .toggle button:text-is('{label}')")
    assert trace_of(page, "motion-plot", "A1") is not None
    page.click("#page-trajectory .toggle button:text-is('TCP')")
    page.click("#page-trajectory .toggle button:text-is('Velocity')")
    assert trace_of(page, "motion-plot", "speed |v|") is not None
    shot(page, "trajectory")
    href = page.get_attribute("#dl-report", "href")
    assert href.endswith(f"/api/plan/{plan['run']}/files/report.json")
    with page.expect_download() as dl:
        page.click("#dl-trajectory")
    assert dl.value.suggested_filename == f"{plan['run']}-trajectory.csv"
    page.click("#tab-points")
    planned = trace_of(page, "preview3d", "Planned path")
    wrist = trace_of(page, "preview3d", "Tool axis (q4, q5)")
    assert planned and len(planned["x"]) > 100
    assert wrist["z"][0] == pytest.approx(-1.46) and wrist["z"][1] == pytest.approx(-1.49)  # q5 = 0: straight down


def test_a_broken_limit_is_marked_in_the_segment_table_on_the_path_and_on_the_plots(page, stack):
    page.set_input_files("#import-file", str(EXAMPLE))
    page.wait_for_selector("#points-body tr[data-row='3']")
    assert "Imported 4 points" in page.inner_text("#import-msg")
    set_limits(page)
    plan_and_wait(page, ok=True)
    page.fill('input[aria-label="j_max of Blend at C"]', "0.01")
    assert "press Plan trajectory again" in page.inner_text("#plan-status")
    # without Strict the planner lowers the speeds at C and says so on the Trajectory page
    lowered = plan_and_wait(page, ok=True)
    assert {a["segment"] for a in lowered["adjustments"]} == {"Line B-C", "Blend at C"}
    page.click("#tab-trajectory")
    assert page.inner_text("#adjustments li >> nth=0").startswith("Lowered: ")
    page.click("#tab-segments")
    page.click("#set-strict + .slider")             # keep the given speeds: the limit breaks
    assert page.is_checked("#set-strict")
    plan = plan_and_wait(page, ok=False)
    bad = page.locator("#segments-body tr.err")
    assert sorted(bad.nth(i).get_attribute("data-seg") for i in range(bad.count())) == ["2", "3"]
    message = page.inner_text("#segments-body tr[data-seg-error='3']")
    assert "TCP jerk" in message and "over the limit 0.01" in message and "raise j_max" in message
    v = next(v for v in plan["violations"] if v["check"] == "tcp_jerk")
    page.click("#tab-trajectory")
    assert page.inner_text("#adjustments li >> nth=0").startswith("Would lower (Strict): ")
    marks = trace_of(page, "path3d", "Limit broken")
    assert [v["pos"][0], v["pos"][1], v["pos"][2]] in [pytest.approx(list(p))
                                                       for p in zip(marks["x"], marks["y"], marks["z"])]
    shapes = page.evaluate("document.getElementById('motion-plot').layout.shapes")
    assert any(s["line"]["color"] == "#c62828" and s["x0"] == pytest.approx(v["t"]) for s in shapes)
    assert page.locator("#violations-table tbody tr").count() == len(plan["violations"]) == 3
    assert page.locator("#upload-btn").is_disabled()
    shot(page, "violation")
    page.click("#violations-table tr[data-seg='3'] button >> nth=0")
    assert page.is_visible("#page-segments")
    assert page.locator("#segments-body tr.flash").get_attribute("data-seg") == "3"


def test_a_blank_speed_shows_the_speed_the_planner_chose(page, stack):
    page.set_input_files("#import-file", str(EXAMPLE))
    page.wait_for_selector("#points-body tr[data-row='3']")
    set_limits(page)
    plan_and_wait(page, ok=True)
    assert page.locator("#segments-body .used-speed").count() == 0   # every speed is given
    page.fill('input[aria-label="blend speed of Blend at B"]', "")   # leave it to the planner
    plan = plan_and_wait(page, ok=True)
    chosen = next(s for s in plan["segments"] if s["name"] == "Blend at B")["v_used"]["mid"]
    note = page.inner_text("#segments-body tr[data-seg='1'] .used-speed")
    assert note.startswith("planned at ") and note.endswith(" m/s")
    assert float(note.split()[2]) == pytest.approx(chosen, rel=1e-3)
    assert page.locator("#segments-body .used-speed").count() == 1    # the given ones stay
    # the thesis's meaning of the limits: a switch, said on the Trajectory page
    page.click("#set-path_limits + .slider")
    assert page.is_checked("#set-path_limits")
    plan = plan_and_wait(page, ok=True)
    assert plan["limits"] == "path" and plan["settings"]["path_limits"] is True


def test_a_validation_error_is_shown_at_the_offending_row(page, stack):
    page.click("#load-example")
    page.fill('input[aria-label="rho at row 1"]', "0.02")
    set_limits(page)
    page.click("#tab-points")
    plan_and_wait(page)
    row = page.locator("#points-body tr[data-row='0']")
    assert "err" in row.get_attribute("class")
    assert "bad" in page.get_attribute('input[aria-label="rho at row 1"]', "class")
    msg = page.inner_text("#points-body tr[data-error-row='0']")
    assert "Point A" in msg and "Blend radius" in msg and "no blend at the first point" in msg
    assert page.locator("#points-body tr.err").count() == 1
    shot(page, "points-error")
    page.fill('input[aria-label="x at row 2"]', "0,0408")  # a decimal comma is fine
    page.fill('input[aria-label="rho at row 1"]', "0")
    plan_and_wait(page, ok=True)
    assert page.locator("#points-body tr.err").count() == 0


def test_upload_and_execute_on_the_simulated_plc(page, stack_with_plc):
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    page.click("#tab-trajectory")
    page.wait_for_function("!document.getElementById('upload-btn').disabled")
    page.click("#upload-btn")
    page.wait_for_function("window.deltaplanConsole.exec.last"
                           " && window.deltaplanConsole.exec.last.state === 'uploaded'",
                           timeout=30_000)
    assert "Uploaded" in page.inner_text("#plc-status")
    page.click("#execute-btn")
    seen = set()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        ex = page.evaluate("window.deltaplanConsole.exec.last")
        if ex and ex.get("tcp"):
            seen.add(tuple(round(x, 4) for x in ex["tcp"]))
        if ex and ex["state"] == "done" and ex.get("deviation"):
            break
        if ex and ex["state"] in ("failed", "error"):
            pytest.fail(f"execution failed: {ex['detail']}")
        page.wait_for_timeout(100)
    else:
        pytest.fail(f"no done within 60 s: {page.evaluate('window.deltaplanConsole.exec.last')}")
    assert len(seen) >= 5, "the robot's TCP should move along the path in the 3D view"
    fraction = float(page.get_attribute("#plc-bar", "data-fraction"))
    assert fraction == pytest.approx(1.0, abs=1e-3)
    assert "Done" in page.inner_text("#plc-status")
    robot = trace_of(page, "path3d", "Robot TCP")
    assert robot["x"] and robot["z"][0] == pytest.approx(-1.46, abs=1e-3)  # at D, the end of the path
    # the robot drawn at the last actual joints: its flange at D too
    page.wait_for_function("(() => { const e = window.deltaplanConsole.exec;"
                           " return e.poseDrawn && String(e.poseDrawn.q) === String(e.last.positions); })()")
    assert robot_bottom(page) == pytest.approx((-0.15, 0.15, -1.46), abs=1e-3)
    dev = page.inner_text("#deviation")
    assert "largest TCP deviation" in dev and "mm" in dev
    page.wait_for_function("(() => { const t = document.getElementById('path3d').data"
                           ".find(t => t.name === 'Actual (trace)');"
                           " return t && t.x.length > 10; })()")
    shot(page, "execution")
    assert plan["run"] == page.evaluate("window.deltaplanConsole.exec.run")


def test_the_progress_bar_moves_with_progress_pushed_not_polled(page, stack_with_plc):
    """The page receives every Progress the console got (one event each, on the stream it opened
    at the upload) and asks nothing about the execution meanwhile; the bar moves forward only.
    The bar's positions are recorded as the page draws them (a MutationObserver), the events'
    arrival in the page: neither is sampled."""
    asked = []
    page.on("request", lambda r: asked.append(r.url) if "/execution" in r.url else None)
    page.click("#load-example")
    set_limits(page)
    plan_and_wait(page, ok=True)
    page.click("#tab-trajectory")
    page.wait_for_function("!document.getElementById('upload-btn').disabled")
    page.click("#upload-btn")
    page.wait_for_function("window.deltaplanConsole.exec.last"
                           " && window.deltaplanConsole.exec.last.state === 'uploaded'", timeout=30_000)
    page.evaluate("""() => {
        const w = window.watched = {fractions: [], times: []}, exec = window.deltaplanConsole.exec;
        const bar = document.getElementById('plc-bar');
        new MutationObserver(() => {
          if (exec.last && exec.last.state === 'executing') w.fractions.push(Number(bar.dataset.fraction));
        }).observe(bar, {attributes: true, attributeFilter: ['data-fraction']});
        exec.source.addEventListener('progress', () => w.times.push(performance.now()));
      }""")
    page.click("#execute-btn")
    page.wait_for_function("window.deltaplanConsole.exec.last.state === 'done'"
                           " && window.deltaplanConsole.exec.last.deviation", timeout=60_000)
    # every Progress the console received (its count in the execution view) reached the page
    page.wait_for_function("window.deltaplanConsole.exec.progressEvents"
                           " === window.deltaplanConsole.exec.last.progress_count", timeout=10_000)
    events = page.evaluate("window.deltaplanConsole.exec.progressEvents")
    fractions, times = page.evaluate("[window.watched.fractions, window.watched.times]")
    moving = sorted(set(fractions))
    rate = (len(times) - 1) / (times[-1] - times[0]) * 1000
    print(f"\nthe bar took {len(moving)} positions while executing; {events} progress events pushed, "
          f"received at {rate:.0f} Hz")
    assert events >= 20 and len(times) == events
    assert len(moving) >= 5 and 0 < moving[-1] <= 1, moving
    assert fractions == sorted(fractions), "the bar never goes back"
    assert asked == [], f"the page asked for the execution: {asked[:3]}"
    assert float(page.get_attribute("#plc-bar", "data-fraction")) == pytest.approx(1.0, abs=1e-3)
    shot(page, "progress-pushed")


def test_recorded_runs_open_with_their_plots(page, stack):
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    # per segment v_max, a_max, j_max; the speeds v of B, C, D... and v_blend, p of the two blends
    assert page.locator("#segments-body input[data-limit]").count() == 5 * 3 + 4 + 2
    # reordering the points moves the points the segments arrive at: no editing until planned again
    page.click("#tab-points")
    page.click('button[aria-label="move row 2 down"]')
    assert page.input_value('input[aria-label="name at row 2"]') == "C"
    page.click("#tab-segments")
    assert page.is_visible("#segments-reshaped")
    assert page.locator("#segments-body input[data-limit]").count() == 0
    page.click("#tab-runs")
    row = f"#runs-body tr[data-run='{plan['run']}']"
    deadline = time.monotonic() + 15
    while page.locator(row).count() == 0:
        assert time.monotonic() < deadline, "the run was not recorded"
        page.wait_for_timeout(300)
        page.click("#runs-refresh")
    shot(page, "runs")
    page.click(f"{row} button:text-is('Open')")
    page.wait_for_selector("#page-trajectory:not(.hidden)")
    assert plan["run"] in page.inner_text("#recorded-note")
    path = trace_of(page, "path3d", "Path")
    assert len(path["x"]) == len(plan["series"]["t"])
    assert "Recorded run" in page.inner_text("#plan-status")
    shot(page, "run-opened")


def test_load_example_brings_its_limits_line_and_plans_with_no_limits_typed(page, stack):
    """"Load example" fills the limit fields from the example's limits line (issue 17 item 6):
    the pick-and-place plans the thesis's 10.301 s without a limit typed; another example can be
    picked from the list; an infeasible plan offers no machine.csv."""
    page.wait_for_function("document.querySelectorAll('#example-name option').length >= 5")
    page.click("#load-example")
    page.wait_for_function("window.deltaplanConsole.points.length === 4")
    assert [page.input_value(f"#set-{k}") for k in LIMITS] == list(LIMITS.values())
    plan = plan_and_wait(page, ok=True)
    assert plan["duration"] == pytest.approx(10.3014, abs=5e-4)
    page.on("dialog", lambda d: d.accept())           # "Replace the points ...?"
    page.select_option("#example-name", "cuboid_small")
    page.click("#load-example")
    page.wait_for_function("window.deltaplanConsole.points.length === 9")
    assert page.input_value("#set-j_max") == "0.4"
    page.fill('input[aria-label="z at row 4"]', "-0.70")  # D out of reach
    plan = plan_and_wait(page, ok=False)
    assert plan["violations"][0]["check"] == "reach" and plan["hint"].startswith("Move point D: its z is ")
    page.click("#tab-trajectory")
    assert "Move point D" in page.inner_text("#root-hint")
    assert page.get_attribute("#dl-machine", "href") is None and page.get_attribute("#dl-report", "href")


def test_an_example_in_a_work_object_frame_plans_and_a_wrong_frame_names_its_row(page, stack):
    """The fixture example brings its frame into the frames field and its points' frame cells;
    it plans; a point naming a frame that is not defined is shown at its row."""
    page.wait_for_function("document.querySelectorAll('#example-name option').length >= 5")
    page.select_option("#example-name", "fixture_frame")
    page.click("#load-example")
    page.wait_for_function("window.deltaplanConsole.points.length === 6")
    assert page.input_value("#set-frames") == "fixture origin=0.05,-0.02,-1.4 rpy=2,0,30"
    assert page.input_value('input[aria-label="frame at row 2"]') == "fixture"
    plan = plan_and_wait(page, ok=True)
    assert plan["frames"] == "fixture origin=0.05,-0.02,-1.4 rpy=2,0,30"
    # the 3D preview puts each typed point where the planner has it, in the base frame
    page.click("#tab-points")
    pts = trace_of(page, "preview3d", "Points")
    base = [p["pos"] for p in plan["points"]]
    assert pts is not None and len(pts["x"]) == len(base) == 6
    for i, (x, y, z) in enumerate(base):
        assert (pts["x"][i], pts["y"][i], pts["z"][i]) == pytest.approx((x, y, z), abs=1e-9)
    assert base[1][2] == pytest.approx(-1.4 - 0.005 * math.cos(math.radians(2)), abs=1e-9)
    shot(page, "fixture-frame")
    page.fill("#set-frames", "plate origin=0.05,-0.02,-1.4 rpy=2,0,30")
    page.click("#tab-points")
    plan_and_wait(page)
    msg = page.inner_text("#points-body tr[data-error-row='1']")
    assert "Point B" in msg and "unknown frame 'fixture'" in msg, msg


def test_the_move_column_edits_the_ptp_transfers_of_an_example(page, stack):
    """The pick-and-place with ptp transfers loads with its joint moves in the Move column (a
    drop-down of the server's words); planned, its segments are joint moves; a transfer set
    back to blank (lin) plans as a line."""
    page.wait_for_function("document.querySelectorAll('#example-name option').length >= 5")
    page.on("dialog", lambda d: d.accept())           # "Replace the points ...?"
    page.select_option("#example-name", "pick_and_place_ptp")
    page.click("#load-example")
    page.wait_for_function("window.deltaplanConsole.points.length === 7")
    move = page.locator('select[aria-label="move at row 3"]')
    assert move.input_value() == "ptp"
    assert move.locator("option").all_inner_texts() == ["", "lin", "circ", "ptp"]
    plan = plan_and_wait(page, ok=True)
    kinds = page.evaluate("window.deltaplanConsole.plan.segments.map(s => s.kind)")
    assert kinds == ["line", "ptp", "line", "line", "ptp", "line"], plan.get("segments")
    move.select_option("")
    plan_and_wait(page, ok=True)
    kinds = page.evaluate("window.deltaplanConsole.plan.segments.map(s => s.kind)")
    assert kinds == ["line", "line", "line", "line", "ptp", "line"]


def test_the_points_table_is_built_from_the_servers_columns(page, stack):
    """The console has no column list of its own: /api/info ``columns`` (shared.points) builds
    the table's header and cells, with the points file's units."""
    from shared.points import COLUMNS, columns
    page.wait_for_function("window.deltaplanConsole.info && window.deltaplanConsole.info.columns")
    assert page.evaluate("window.deltaplanConsole.info.columns") == columns()
    cells = [c["name"] for c in columns() if not c["limit"]]
    # the thesis's table, its relative slow-down p, the work-object frame, the move column and the
    # tool axis
    assert cells == ["name", "x", "y", "z", "rho", "arc", "q4", "q5", "v", "v_blend", "p", "frame", "move",
                     "axis_x", "axis_y", "axis_z"]
    assert [c for c in COLUMNS if c not in cells] == ["v_max", "a_max", "j_max"]
    heads = [h.strip() for h in page.locator("#points-head th").all_inner_texts()]
    assert heads == ["#", "Name", "x [m]", "y [m]", "z [m]", "Blend radius [m]", "Arc", "q4 [deg]",
                     "q5 [deg]", "Speed v [m/s]", "Blend speed [m/s]", "Slow-down p", "Frame", "Move",
                     "Tool axis x", "Tool axis y", "Tool axis z", "Order / delete"]
    page.click("#add-point")
    row = page.locator('#points-body tr[data-row="0"] [data-col]')
    row.first.wait_for()
    assert row.evaluate_all("els => els.map(e => e.dataset.col)") == cells
    assert page.evaluate("Object.keys(window.deltaplanConsole.points[0]).sort()") == sorted(COLUMNS)


def robot_bottom(page, div: str = "path3d") -> tuple[float, float, float]:
    """The centre of the drawn robot's lowest vertices: with the tool axis straight down (q5 = 0)
    the bottom cap of the swivel arm, whose centre is the flange, the TCP (no tool length)."""
    r = trace_of(page, div, "Robot")
    zmin = min(r["z"])
    low = [k for k, z in enumerate(r["z"]) if abs(z - zmin) < 1e-6]
    return (sum(r["x"][k] for k in low) / len(low), sum(r["y"][k] for k in low) / len(low), zmin)


def test_the_3d_view_draws_the_robot_and_its_work_zone_to_scale_and_the_axis_limits(page, stack):
    """Issue 14 part 3: the robot (GET /api/robot's mesh at the plan's link poses), the work zone
    and the path, axes to scale; the slider puts the robot at a planned time; the axis plots
    show each axis's limits."""
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    page.click("#tab-trajectory")
    page.wait_for_function("document.getElementById('path3d').data"
                           ".some(t => t.name === 'Robot' && t.x.length > 0)")
    layout = page.evaluate("document.getElementById('path3d').layout.scene.aspectmode")
    assert layout == "data"
    _st, model = stack.get_json("/api/robot")
    names = page.evaluate("document.getElementById('path3d').data.map(t => t.name)")
    assert {"Path", "Actual (trace)", "Robot", "Work zone (point E)", "Blocked"} <= set(names)
    assert len(trace_of(page, "path3d", "Robot")["x"]) == len(model["mesh"]["vertices"])
    zone = trace_of(page, "path3d", "Work zone (point E)")
    sphere = model["workzone"]["sphere"]
    assert max(zone["z"]) == pytest.approx(sphere["center"][2] + sphere["radius"], abs=1e-6)
    assert min(zone["z"]) == pytest.approx(sphere["center"][2] - sphere["radius"], abs=1e-6)
    assert len(trace_of(page, "path3d", "Blocked")["x"]) == 8 * len(model["workzone"]["blocked"]) > 0
    first, last = plan["points"][0]["pos"], plan["points"][-1]["pos"]
    assert robot_bottom(page) == pytest.approx(tuple(first), abs=1e-5)       # at A, the start
    shot(page, "robot-start")
    page.eval_on_selector("#robot-scrub", "e => { e.value = e.max; e.dispatchEvent(new Event('input')); }")
    assert robot_bottom(page) == pytest.approx(tuple(last), abs=1e-5)        # at D, the end
    assert page.inner_text("#robot-scrub-text") == f"planned, t = {plan['duration']:.2f} s"
    shot(page, "robot-end")
    for label in ("Axes", "Position"):
        page.click(f"#page-trajectory .toggle button:text-is('{label}')")
    peak = max(abs(v) for col in plan["series"]["q"] for v in col)
    shown = page.evaluate("Object.fromEntries(document.getElementById('motion-plot').data"
                          ".map(t => [t.name, t.visible === undefined ? true : t.visible]))")
    for i, lim in enumerate(plan["axis_limits"]):
        line = trace_of(page, "motion-plot", f"A{i + 1} limits")
        lo, hi = lim["position"]
        assert line["y"] == [pytest.approx(lo), pytest.approx(lo), None, pytest.approx(hi), pytest.approx(hi)]
        # a limit far beyond the curves starts hidden (its legend entry shows it)
        assert shown[f"A{i + 1} limits"] == (True if max(-lo, hi) <= 4 * peak else "legendonly")
    assert plan["axis_limits"][0]["position"][0] == pytest.approx(-math.degrees(1.0))
    assert shown["A1 limits"] is True and shown["A4 limits"] == "legendonly"     # +-57..69 deg; +-360 deg
    shot(page, "axis-limits")
    page.click("#page-trajectory .toggle button:text-is('Velocity')")
    shaft = trace_of(page, "motion-plot", "A5 shaft limits")
    assert shaft["y"][0] == pytest.approx(-math.degrees(78.0)) and shaft["y"][3] == pytest.approx(math.degrees(78.0))


def test_the_robot_in_the_3d_view_follows_the_live_joints_of_the_progress(page, stack):
    """The robot is drawn at the actual joints of each Progress of the run watched (their link
    poses from POST /api/robot/poses, drawn with the next live update or soon after): the
    flange drawn is FK's TCP of those joints. The Progress
    is published by the test, one at a time (a robot's 100 a second would be drawn as often as
    the WebGL redraw allows, which headless chromium makes slow: a count would be a timing)."""
    import numpy as np

    from shared import bus, keys
    from shared.config import load_robot
    from shared.kinematics import forward
    from shared.messages import Progress
    robot = load_robot(None)
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    page.click("#tab-trajectory")
    page.wait_for_function("document.getElementById('path3d').data.some(t => t.name === 'Robot' && t.x.length)")
    page.click("#upload-btn")                     # the app watches the run's events from here on
    page.wait_for_function("window.deltaplanConsole.exec.source && window.deltaplanConsole.exec.last")
    joints = np.array([[-0.3, -0.5, -0.1, 1.0, 0.0], [0.1, -0.4, -0.7, -2.0, 0.0]])   # q5 = 0: tool axis down
    tcp = forward(joints, robot).tcp
    with bus.open_session(stack.endpoint) as session:
        for k, (q, p) in enumerate(zip(joints, tcp)):
            msg = Progress(index=k, t=0.5 * k, positions=q, tcp=p).with_envelope(
                run=plan["run"], robot=robot.name, source="test")
            bus.publish(session, msg, keys.progress_key(robot.name), wait_matched=2.0)
            page.wait_for_function("(q) => { const p = window.deltaplanConsole.exec.poseDrawn;"
                                   " return p && p.q.every((x, i) => Math.abs(x - q[i]) < 1e-12); }",
                                   arg=q.tolist())
            assert robot_bottom(page) == pytest.approx(tuple(p), abs=1e-5)
            assert page.inner_text("#robot-scrub-text") == f"live, t = {0.5 * k:.2f} s"
    shot(page, "robot-live")
    # the slider goes back to the plan; the next Progress takes the robot again
    page.eval_on_selector("#robot-scrub", "e => { e.value = e.max; e.dispatchEvent(new Event('input')); }")
    assert robot_bottom(page) == pytest.approx(tuple(plan["points"][-1]["pos"]), abs=1e-5)


def test_the_robot_in_the_3d_view_follows_a_replay_of_a_recorded_run(page, stack):
    """The Replay button of a recorded run opens its plan and watches the replay under its own
    id: each Progress in the replay key space (``deltaplan/<robot>/replay/<replay>/<run>/progress``,
    what a replay publishes, envelope run = the replay's id) reaches the page over the replay's
    event stream and moves the robot drawn, its flange at FK's TCP of the joints; the recorded
    run's own execution view never gets it. The run replayed is a planned one (its replay sends
    its report and joints); the Progress is published by the test, one at a time, as in the live
    test above (no timing)."""
    import numpy as np

    from shared import bus, keys
    from shared.config import load_robot
    from shared.kinematics import forward
    from shared.messages import Progress
    robot = load_robot(None)
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    page.click("#tab-runs")
    row = f"#runs-body tr[data-run='{plan['run']}']"
    deadline = time.monotonic() + 15
    while page.locator(row).count() == 0:
        assert time.monotonic() < deadline, "the run was not recorded"
        page.wait_for_timeout(300)
        page.click("#runs-refresh")
    with page.expect_response(lambda r: r.url.endswith("/replay")) as answer:
        page.click(f"{row} button:text-is('Replay')")
    replay = answer.value.json()["replay"]
    assert replay != plan["run"]
    page.wait_for_function("(r) => { const e = window.deltaplanConsole.exec;"
                           " return e.run === r && e.watched === r && e.source && e.last; }", arg=replay)
    page.wait_for_selector("#page-trajectory:not(.hidden)")
    page.wait_for_function("document.getElementById('path3d').data.some(t => t.name === 'Robot' && t.x.length)")
    joints = np.array([[0.2, -0.6, -0.3, 0.5, 0.0], [-0.4, -0.2, -0.5, -1.0, 0.0]])   # q5 = 0: tool axis down
    tcp = forward(joints, robot).tcp
    key = keys.replay_key(robot.name, replay, plan["run"], "progress")
    with bus.open_session(stack.endpoint) as session:
        for k, (q, p) in enumerate(zip(joints, tcp)):
            msg = Progress(index=k, t=0.25 * k, positions=q, tcp=p).with_envelope(
                run=replay, robot=robot.name, source="replay")
            bus.publish(session, msg, key, wait_matched=2.0)
            page.wait_for_function("(q) => { const p = window.deltaplanConsole.exec.poseDrawn;"
                                   " return p && p.q.every((x, i) => Math.abs(x - q[i]) < 1e-12); }",
                                   arg=q.tolist())
            assert robot_bottom(page) == pytest.approx(tuple(p), abs=1e-5)
            assert page.inner_text("#robot-scrub-text") == f"live, t = {0.25 * k:.2f} s"
    shot(page, "robot-replay")
    assert page.evaluate("window.deltaplanConsole.exec.last.progress_count") == len(joints)
    _st, own = stack.get_json(f"/api/plan/{plan['run']}/execution")
    assert own["progress_count"] == 0 and own["tcp"] is None, "a replay is never shown as the run"


def test_a_session_edits_the_axis_limits_and_a_blends_relative_slow_down(page, stack):
    """Issue 16 item 5: the axis limits of the session (blank = the robot's, shown in grey) reach
    the planner and the plan keeps them; one above the robot's is refused at its cell; the blend
    at B slowed down by p = 0.4 passes its middle at 0.6 of its entry speed."""
    page.set_input_files("#import-file", str(EXAMPLE))
    page.wait_for_selector("#points-body tr[data-row='3']")
    page.fill('input[aria-label="v_blend at row 2"]', "")
    page.fill('input[aria-label="p at row 2"]', "0.4")
    set_limits(page, {"v_max": "0.5", "a_max": "2", "j_max": "20"})
    assert page.get_attribute("#set-axis_v_max-0", "placeholder") == "robot: 3"
    assert page.get_attribute("#set-axis_j_max-4", "placeholder") == "robot: 9750"
    for i in range(3):
        page.fill(f"#set-axis_v_max-{i}", "0.4")
    plan = plan_and_wait(page, ok=True)
    assert plan["settings"]["axis_v_max"] == [0.4, 0.4, 0.4, None, None]
    assert plan["axis_limits"][0]["velocity"] == pytest.approx(math.degrees(0.4))
    blend = next(s for s in plan["segments"] if s["name"] == "Blend at B")["v_used"]
    assert blend["mid"] == pytest.approx(0.6 * blend["start"], rel=1e-9)
    # the Segments page edits the same p, beside the blend speed
    assert page.input_value('input[aria-label="slow-down p of Blend at B"]') == "0.4"
    assert page.input_value('input[aria-label="blend speed of Blend at B"]') == ""
    page.fill("#set-axis_v_max-1", "9")                  # above the robot's 3 rad/s
    plan_and_wait(page)
    assert "bad" in page.get_attribute("#set-axis_v_max-1", "class")
    assert "bad" not in (page.get_attribute("#set-axis_v_max-0", "class") or "")
    assert "above the robot's limit 3 rad/s" in page.inner_text("#axis-limits-err")
    shot(page, "axis-limits-refused")
    page.fill("#set-axis_v_max-1", "")
    plan_and_wait(page, ok=True)
    assert page.inner_text("#axis-limits-err") == ""


def test_the_points_preview_draws_the_robot_and_its_work_zone_to_scale(page, stack):
    """Issue 14, the Points page: its preview draws the same robot and work zone as the
    trajectory's 3D view (GET /api/robot's mesh and zone, axes to scale), at rest (every axis at
    0) before a plan and at the plan's start once there is one."""
    from shared.config import load_robot
    from shared.kinematics import forward
    page.wait_for_function("document.getElementById('preview3d').data && document.getElementById('preview3d')"
                           ".data.some(t => t.name === 'Robot' && t.x.length > 0)")
    _st, model = stack.get_json("/api/robot")
    assert page.evaluate("document.getElementById('preview3d').layout.scene.aspectmode") == "data"
    names = page.evaluate("document.getElementById('preview3d').data.map(t => t.name)")
    assert {"Points", "Robot", "Work zone (point E)", "Blocked"} <= set(names)
    assert len(trace_of(page, "preview3d", "Robot")["x"]) == len(model["mesh"]["vertices"])
    zone = trace_of(page, "preview3d", "Work zone (point E)")
    sphere = model["workzone"]["sphere"]
    assert max(zone["z"]) == pytest.approx(sphere["center"][2] + sphere["radius"], abs=1e-6)
    assert min(zone["z"]) == pytest.approx(sphere["center"][2] - sphere["radius"], abs=1e-6)
    assert len(trace_of(page, "preview3d", "Blocked")["x"]) == 8 * len(model["workzone"]["blocked"]) > 0
    # at rest: the flange where forward kinematics puts it with every axis at 0
    rest = forward(np.zeros((1, 5)), load_robot(None)).tcp[0]
    assert model["rest"]["q"] == [0.0] * 5
    assert robot_bottom(page, "preview3d") == pytest.approx(tuple(rest), abs=1e-5)
    shot(page, "points-robot-rest")
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    page.click("#tab-points")
    page.wait_for_function("(a) => { const r = document.getElementById('preview3d').data.find(t => t.name === 'Robot');"
                           " return r && Math.abs(Math.min(...r.z) - a) < 1e-6; }", arg=plan["points"][0]["pos"][2])
    assert robot_bottom(page, "preview3d") == pytest.approx(tuple(plan["points"][0]["pos"]), abs=1e-5)
    shot(page, "points-robot-plan")
