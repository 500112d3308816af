"""The console's view of a streamed run (services.console.run_view, state): the PLC ring's fill of
each Progress as the gauge shows it, its tone, the fill over a recorded run, and the live
progress events carrying it.  Pure logic: no bus, no HTTP."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from shared.messages import Progress, RingFill

from services.console import run_view
from services.console.state import Planned, RunViews

ENV = dict(robot="rl5-1450", run="20261214T012345123Z-stream", source="plc_gateway")


def _progress(index: int, ahead: int | None, capacity: int = 4000, low_water: int = 251,
              cycle: float = 0.001) -> Progress:
    ring = None if ahead is None else RingFill(ahead=ahead, capacity=capacity, low_water=low_water)
    return Progress(index=index, t=index * cycle, positions=np.zeros(5), tcp=np.zeros(3), ring=ring, **ENV)


def test_the_gauge_of_a_ring_in_samples_and_seconds():
    msg = _progress(2044, 3704)
    got = run_view.ring_json(msg.ring, msg.streamed, 0.001, 10303)
    assert got == {"ahead": 3704, "capacity": 4000, "low_water": 251, "streamed": 5749, "samples": 10303,
                   "ahead_s": 3.704, "low_water_s": 0.251, "capacity_s": 4.0, "tone": "ok"}
    # without the plan's cycle: the samples only; a batch run: no gauge
    assert run_view.ring_json(msg.ring, msg.streamed, None, None)["ahead_s"] is None
    assert run_view.ring_json(None, None, 0.001, 10303) is None


@pytest.mark.parametrize("ahead, streamed, tone", [
    (3704, 5749, "ok"),
    (502, 3000, "ok"),          # two low-water marks ahead: not near yet
    (501, 3000, "near"),        # below two marks
    (252, 3000, "near"),
    (251, 3000, "low"),         # at the mark: the PLC holds the feed
    (0, 3000, "low"),
    (0, 10303, "end"),          # all of the program written: the ring drains as planned
    (100, 10303, "end"),
])
def test_the_gauge_warns_near_the_low_water_mark_but_not_while_the_ring_drains_at_the_end(ahead, streamed, tone):
    assert run_view.ring_tone(ahead, 251, streamed, 10303) == tone
    assert run_view.ring_tone(ahead, 251, streamed, None) == (tone if tone != "end" else
                                                              "low" if ahead <= 251 else "near")


def test_the_fill_over_a_recorded_run_is_decimated_keeping_the_least_and_the_last():
    aheads = [753 + (i * 37) % 3000 for i in range(5000)]
    aheads[2345] = 260                                  # the fewest ahead, not on the stride
    msgs = [_progress(i * 2, a) for i, a in enumerate(aheads)] + [_progress(10001, None)]
    points = [p for p in map(run_view.ring_point, msgs) if p is not None]
    assert len(points) == 5000                          # the batch one has none
    got = run_view.ring_history_json(points, max_points=1000)
    assert got is not None and got["count"] == 5000
    assert (got["capacity"], got["low_water"]) == (4000, 251)
    assert got["streamed"] == 9998 + 1 + aheads[-1]
    # every 5th, the least and the last: their times and fills as sent
    want = sorted(set(range(0, 5000, 5)) | {2345, 4999})
    assert got["t"] == [pytest.approx(i * 2 * 0.001) for i in want]
    assert got["ahead"] == [aheads[i] for i in want] and min(got["ahead"]) == 260
    assert run_view.ring_history_json([]) is None
    # the execution of a recording says whether it streamed
    ex = run_view.execution_json([], None, None, rings=points)
    assert ex["streaming"] is True and ex["ring_history"] == run_view.ring_history_json(points)
    assert run_view.execution_json([], None, None)["streaming"] is False


def _planned(run: str, samples: int = 10303, cycle: float = 0.001) -> Planned:
    """A plan as far as on_progress reads it: its samples and its cycle."""
    return Planned(run, SimpleNamespace(samples=samples), None, SimpleNamespace(cycle=cycle), None, None, None, {})


def test_each_progress_event_carries_the_ring_in_seconds_of_the_plan_or_of_the_replayed_run():
    views = RunViews()
    told: list[tuple[str, str, dict | None]] = []
    views.listen(lambda run, kind, fields: told.append((run, kind, fields)))
    views.keep(_planned(ENV["run"], cycle=0.002))
    views.on_progress(_progress(10, 900))
    run, kind, fields = told[-1]
    assert (run, kind) == (ENV["run"], "progress")
    assert fields["ring"] == run_view.ring_json(RingFill(ahead=900, capacity=4000, low_water=251), 911, 0.002, 10303)
    assert fields["ring"]["ahead_s"] == 1.8
    assert views.executions[ENV["run"]].ring == fields["ring"]
    # an Execute forgets the last ring; a batch run's progress has none
    views.command_sent(ENV["run"], "execute")
    assert views.executions[ENV["run"]].ring is None
    views.on_progress(_progress(11, 900))
    views.on_progress(_progress(12, None))
    assert told[-1][2]["ring"] is None and views.executions[ENV["run"]].ring is None
    # a replay's progress: the cycle and samples of the run it replays
    views.replaying("20261214T012345999Z-replay", ENV["run"])
    views.on_progress(_progress(20, 500).with_envelope(run="20261214T012345999Z-replay"))
    assert told[-1][0] == "20261214T012345999Z-replay" and told[-1][2]["ring"]["ahead_s"] == 1.0
    # a run the console has no plan of: the samples alone
    views.on_progress(_progress(5, 700).with_envelope(run="20261214T012345123Z-other"))
    assert told[-1][2]["ring"]["ahead_s"] is None and told[-1][2]["ring"]["samples"] is None
