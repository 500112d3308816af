"""deltaplan.execution's live progress line: a batch run's time, a streamed run's ring too."""
from __future__ import annotations

import io

import numpy as np

from shared.messages import Progress, RingFill

from deltaplan.execution import ProgressBar, progress_note

ENV = dict(robot="rl5-1450", run="20261214T012345123Z-stream", source="plc_gateway")


def _progress(ring: RingFill | None) -> Progress:
    return Progress(index=2044, t=2.044, positions=np.zeros(5), tcp=np.zeros(3), ring=ring, **ENV)


def test_the_progress_line_of_a_batch_run_is_its_time():
    assert progress_note(_progress(None), 10.302, 0.001) == "t =   2.04 of 10.30 s"


def test_the_progress_line_of_a_streamed_run_shows_the_rings_fill():
    ring = RingFill(ahead=3704, capacity=4000, low_water=251)
    note = progress_note(_progress(ring), 10.302, 0.002)
    assert note == "t =   2.04 of 10.30 s; ring 3704 ahead (7.408 s) of 4000, low-water 251"
    out = io.StringIO()
    bar = ProgressBar("execute", out, tty=False, width=10)
    bar.update(0.3, note)
    assert out.getvalue() == ("execute  [###-------]  30.0%  t =   2.04 of 10.30 s; ring 3704 ahead "
                              "(7.408 s) of 4000, low-water 251\n")
