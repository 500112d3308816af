"""The console showing a streamed run, in a real browser (headless Debian chromium driven by
playwright) against the real stack with the gateway in ``--stream`` mode and the simulated PLC at
4x time scale (the pick-and-place's 10303 samples through the PLC's ring of 4000): the ring's
gauge appears, moves and shows what each Progress said; the run view says it streamed and how
many samples; the recording of the run shows the fill over time, and its replay drives the gauge
again.  Screenshots under test-artifacts/console/."""
from __future__ import annotations

import io
import threading
import time

import pytest

from shared import bus, keys
from shared.client import submit_points
from shared.mcap_io import read_recording
from shared.messages import Progress
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.commands.trace import recording_files
from deltaplan.execution import execute, upload
from services.console import run_view
from tests.services.console.conftest import ARTIFACTS, EXAMPLE, console_page, missing_module, running_stack, shot
from tests.services.console.test_browser import plan_and_wait, set_limits, trace_of

NAME = "rl5-1450"


@pytest.fixture(scope="module")
def stream_stack(tmp_path_factory):
    missing = missing_module("services.plc_sim", "services.plc_gateway")
    if missing:
        pytest.skip(f"{missing} does not exist (python -m {missing}): no PLC side to stream to")
    with running_stack(tmp_path_factory, ("--stream",)) as s:
        yield s


@pytest.fixture
def stream_page(browser_context, stream_stack):
    with console_page(browser_context, stream_stack) as pg:
        yield pg


class Progresses:
    """Every Progress on the bus of the robot while it lives (the gateway's, as the console gets
    them)."""

    def __init__(self, session) -> None:
        self.lock = threading.Lock()
        self.got: list[Progress] = []
        self.sub = bus.subscribe(session, keys.progress_key(NAME), self._on)

    def _on(self, _key: str, msg) -> None:
        if isinstance(msg, Progress):
            with self.lock:
                self.got.append(msg)

    def of(self, run: str) -> list[Progress]:
        with self.lock:
            return [p for p in self.got if p.run == run]


def _gauge_text(ring: dict, cycle: float) -> str:
    """The gauge's words as the page must write them for ``ring`` (independent of app.js)."""
    return (f"{ring['ahead']} samples ({ring['ahead'] * cycle:.3f} s) ahead of {ring['capacity']}; "
            f"low-water mark {ring['low_water']} ({ring['low_water'] * cycle:.3f} s)")


def card_shot(page, name: str) -> None:
    """A screenshot of the run's card alone (test-artifacts/console/<name>.png): cheaper than
    the whole page with its 3D view, so it can be taken while the robot moves."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.locator(".card", has=page.locator("#ring")).screenshot(path=str(ARTIFACTS / f"{name}.png"))


def _wait_done(page) -> dict:
    page.wait_for_function("(() => { const e = window.deltaplanConsole.exec.last;"
                           " if (e && (e.state === 'failed' || e.state === 'error')) return true;"
                           " return e && e.state === 'done' && e.deviation; })()", timeout=60_000)
    ex = page.evaluate("window.deltaplanConsole.exec.last")
    assert ex["state"] == "done", ex["detail"]
    return ex


def test_the_ring_gauge_of_a_streamed_run_follows_its_progress(stream_page, stream_stack):
    page = stream_page
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    n, cycle = plan["samples"], plan["cycle"]
    page.click("#tab-trajectory")
    page.wait_for_function("!document.getElementById('upload-btn').disabled")
    assert page.is_hidden("#ring")                           # nothing streams yet
    with bus.open_session(stream_stack.endpoint) as session:
        seen = Progresses(session)
        page.click("#upload-btn")
        page.wait_for_function("window.deltaplanConsole.exec.last"
                               " && window.deltaplanConsole.exec.last.state === 'uploaded'", timeout=30_000)
        assert "staged for streaming" in page.inner_text("#plc-status")
        page.click("#execute-btn")
        page.wait_for_selector("#ring-gauge:not(.hidden)", timeout=30_000)
        page.wait_for_function("window.deltaplanConsole.exec.gaugeDrawn.length >= 3")
        card_shot(page, "stream-gauge")                         # mid-run: the gauge and its fill
        ex = _wait_done(page)
        page.wait_for_function("window.deltaplanConsole.exec.progressEvents"
                               " === window.deltaplanConsole.exec.last.progress_count", timeout=10_000)
        deadline = time.monotonic() + 5
        while len(seen.of(plan["run"])) < ex["progress_count"] and time.monotonic() < deadline:
            time.sleep(0.05)
        sent = seen.of(plan["run"])
    rings = {(p.index, p.ring.ahead, p.ring.capacity, p.ring.low_water) for p in sent if p.ring is not None}
    assert sent and len(rings) == len({p.index for p in sent}), "every Progress of the run has a ring"
    drawn = page.evaluate("window.deltaplanConsole.exec.gaugeDrawn")
    # the gauge moved: many fills drawn, each one a Progress's ring, its width its fraction of the
    # ring and its words the samples and seconds ahead
    aheads = {d["ahead"] for d in drawn}
    print(f"\nthe gauge took {len(aheads)} fills from {len(sent)} Progress messages "
          f"({min(aheads)}..{max(aheads)} samples ahead of {drawn[0]['capacity']})")
    assert len(aheads) >= 5, drawn[:5]
    assert {(d["index"], d["ahead"]) for d in drawn} == {(p.index, p.ring.ahead) for p in sent}, \
        "the gauge showed every Progress's ring"
    for d in drawn:
        assert (d["index"], d["ahead"], d["capacity"], d["low_water"]) in rings, d
        assert float(d["width"].rstrip("%")) == pytest.approx(100 * d["ahead"] / d["capacity"], abs=1e-9)
        assert d["text"] == _gauge_text(d, cycle)
        assert d["tone"] == run_view.ring_tone(d["ahead"], d["low_water"], None, None) or d["tone"] == "end"
    last = sent[-1]
    assert last.streamed == n and last.ring is not None
    low = float(page.eval_on_selector("#ring-low", "e => parseFloat(e.style.left)"))
    assert low == pytest.approx(100 * last.ring.low_water / last.ring.capacity, abs=1e-9)
    # at the end: the whole program streamed, the gauge empty (draining is no warning) and the
    # fill over the run plotted from the progress events received
    assert page.inner_text("#ring-streamed") == f"{n} of {n} samples streamed into the PLC's ring"
    assert page.get_attribute("#ring-gauge", "data-ahead") == "0"
    assert page.get_attribute("#ring-gauge", "data-tone") == "end"
    assert "streamed" in page.inner_text("#plc-status")
    page.wait_for_function("document.getElementById('ring-plot').data"
                           " && document.getElementById('ring-plot').data[0].x.length > 0")
    plotted = trace_of(page, "ring-plot", "Samples ahead")
    events = page.evaluate("window.deltaplanConsole.exec.ringSeries.ahead.length")
    assert len(plotted["y"]) == events == ex["progress_count"]
    assert plotted["y"] == [p.ring.ahead for p in sent]     # in order, one point a Progress
    shot(page, "stream-done")


@pytest.fixture(scope="module")
def streamed_run(stream_stack):
    """A streamed run of the pick-and-place made through the bus (as `deltaplan submit --upload
    --execute` makes one), recorded: (plan result, its recorded Progress in file order)."""
    with bus.open_session(stream_stack.endpoint) as session:
        res = submit_points(session, read_points(str(EXAMPLE)), PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4),
                            NAME)
        n = len(res.joint.t)
        upload(session, NAME, res.run, stream=io.StringIO(), tty=False)
        execute(session, NAME, res.run, samples=n, stream=io.StringIO(), tty=False)
    # the recording (the run's part files: the recorder starts a part after a pause of the run)
    deadline = time.monotonic() + 15
    while True:
        parts = [read_recording(f) for f in recording_files(stream_stack.recordings, res.run)]
        recorded = [p for rec in parts for p in rec.decoded("progress") if isinstance(p, Progress)]
        if recorded and all(rec.complete for rec in parts):
            return res, recorded
        assert time.monotonic() < deadline, "the run's recording with its progress was not closed"
        time.sleep(0.2)


def test_a_recorded_streamed_run_shows_its_fill_and_its_replay_drives_the_gauge(stream_page, streamed_run):
    page = stream_page
    res, recorded = streamed_run
    run, n, cycle = res.run, len(res.joint.t), res.report.cycle
    assert all(p.ring is not None for p in recorded) and recorded[-1].streamed == n
    page.click("#tab-runs")
    row = f"#runs-body tr[data-run='{run}']"
    page.click("#runs-refresh")
    page.wait_for_selector(row)
    page.click(f"{row} button:text-is('Open')")
    page.wait_for_selector("#page-trajectory:not(.hidden)")
    page.wait_for_function("document.getElementById('ring-plot').data"
                           " && document.getElementById('ring-plot').data[0].x.length > 0")
    history = page.evaluate("window.deltaplanConsole.exec.last.ring_history")
    assert history["count"] == len(recorded) <= 1500        # not decimated: every recorded one
    plotted = trace_of(page, "ring-plot", "Samples ahead")
    assert plotted["y"] == [p.ring.ahead for p in recorded]
    assert plotted["x"] == [pytest.approx(p.t, abs=1e-6) for p in recorded]
    low = trace_of(page, "ring-plot", "Low-water mark")
    assert low["y"] == [recorded[-1].ring.low_water] * 2
    assert page.is_hidden("#ring-gauge")                     # no live ring: the plot only
    assert page.inner_text("#ring-streamed") == f"{n} of {n} samples streamed into the PLC's ring"
    shot(page, "stream-recorded")
    # its replay: the recorded progress on the bus again, the gauge drawn from it (the seconds
    # of the recorded run's cycle)
    page.click("#tab-runs")
    with page.expect_response(lambda r: r.url.endswith("/replay")) as answer:
        page.click(f"{row} button:text-is('Replay')")
    replay = answer.value.json()["replay"]
    page.wait_for_function("(r) => window.deltaplanConsole.exec.run === r", arg=replay)
    page.wait_for_function("window.deltaplanConsole.exec.gaugeDrawn"
                           " && window.deltaplanConsole.exec.gaugeDrawn.length >= 5", timeout=30_000)
    drawn = page.evaluate("window.deltaplanConsole.exec.gaugeDrawn")
    rings = {(p.index, p.ring.ahead, p.ring.capacity, p.ring.low_water) for p in recorded}
    assert all((d["index"], d["ahead"], d["capacity"], d["low_water"]) in rings for d in drawn), drawn[:3]
    assert all(d["text"] == _gauge_text(d, cycle) for d in drawn)
    card_shot(page, "stream-replay")


def test_the_gauge_turns_amber_near_the_low_water_mark_and_red_at_it(stream_page, stream_stack):
    """The gauge's colour is run_view's tone of each Progress: published here by the test, one
    at a time, for the uploaded (staged, not started) run (a real stream at 4x never comes near
    the mark: the feeder keeps the ring full)."""
    import numpy as np

    from shared.messages import RingFill
    page = stream_page
    page.click("#load-example")
    set_limits(page)
    plan = plan_and_wait(page, ok=True)
    n = plan["samples"]
    page.click("#tab-trajectory")
    page.wait_for_function("!document.getElementById('upload-btn').disabled")
    page.click("#upload-btn")
    page.wait_for_function("window.deltaplanConsole.exec.last"
                           " && window.deltaplanConsole.exec.last.state === 'uploaded'", timeout=30_000)
    colours = {"ok": "rgb(26, 127, 55)", "near": "rgb(212, 167, 44)", "low": "rgb(198, 40, 40)",
               "end": "rgb(140, 149, 159)"}
    # (index, ahead, tone): 2 x 251 = 502 ahead is still ok, 501 near, 251 low; the last sample
    # written (index + 1 + ahead = n) ends the warnings
    cases = [(1000, 3000, "ok"), (2000, 502, "ok"), (3000, 501, "near"), (4000, 251, "low"), (4100, 0, "low"),
             (n - 101, 100, "end")]
    with bus.open_session(stream_stack.endpoint) as session:
        for index, ahead, tone in cases:
            msg = Progress(index=index, t=index * plan["cycle"], positions=np.zeros(5), tcp=np.zeros(3),
                           ring=RingFill(ahead=ahead, capacity=4000, low_water=251)).with_envelope(
                run=plan["run"], robot=NAME, source="test")
            bus.publish(session, msg, keys.progress_key(NAME), wait_matched=2.0)
            page.wait_for_function("(a) => document.getElementById('ring-gauge').dataset.ahead === String(a)",
                                   arg=ahead)
            assert page.get_attribute("#ring-gauge", "data-tone") == tone, (index, ahead)
            fill = page.eval_on_selector("#ring-fill", "e => getComputedStyle(e).backgroundColor")
            assert fill == colours[tone], (index, ahead, fill)
            if ahead == 251:
                card_shot(page, "stream-gauge-low")
    assert page.inner_text("#ring-streamed") == f"{n} of {n} samples streamed into the PLC's ring"
