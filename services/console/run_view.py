"""A run's execution as the console shows it: every run state in words and colours (the PLC
panel), the last status, the actual TCP path, the deviation and, of a streamed run, the PLC
ring's fill (the gauge, :func:`ring_json`; over the run, :func:`ring_history_json`)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.messages import Deviation, Progress, RingFill, Status, Trace
from shared.run_state import FAILED_STATES, STARTABLE_STATES, RunState

from services.console.json_body import round_list

#: what the console says of each run state (the PLC panel)
STATE_WORDS: dict[RunState, str] = {
    RunState.IDLE: "Idle",
    RunState.UPLOADING: "Uploading to the PLC…",
    RunState.UPLOADED: "Uploaded. Press Start motion to run it.",
    RunState.EXECUTING: "The robot is moving…",
    RunState.DONE: "Done: the trajectory ran to its end.",
    RunState.ABORTED: "Stopped.",
    RunState.FAILED: "Failed",
    RunState.ERROR: "Error",
}
#: how the progress bar shows a state: the upload's fraction, full, the motion's, a failure
_STATE_BAR = {RunState.UPLOADING: "upload", RunState.UPLOADED: "uploaded", RunState.EXECUTING: "motion",
              RunState.DONE: "motion", RunState.ABORTED: "motion", RunState.FAILED: "failed",
              RunState.ERROR: "failed"}


def run_states_json() -> dict[str, dict[str, Any]]:
    """Every :class:`~shared.run_state.RunState` as the app shows it (``/api/info`` ``states``):
    ``word``, ``terminal``, ``busy`` (Stop is enabled), ``startable`` (Start motion is),
    ``failed``, ``tone`` (``ok``, ``bad`` or ``busy``: the panel's colour) and ``bar``."""
    out: dict[str, dict[str, Any]] = {}
    for s in RunState:
        tone = ("ok" if s in (RunState.DONE, RunState.UPLOADED) else
                "bad" if s in FAILED_STATES or s == RunState.ABORTED else "busy")
        out[s.value] = {"word": STATE_WORDS[s], "terminal": s.terminal, "busy": s.busy,
                        "startable": s in STARTABLE_STATES, "failed": s in FAILED_STATES, "tone": tone,
                        "bar": _STATE_BAR.get(s)}
    return out


#: the gauge warns (tone ``near``) while fewer than this many low-water marks are ahead
NEAR_LOW_WATER = 2


def ring_tone(ahead: int, low_water: int, streamed: int | None, samples: int | None) -> str:
    """How the gauge colours a fill of ``ahead`` samples [samples]: ``end`` once the whole
    program (``samples``) is written (the ring drains as it should), ``low`` at or below the
    low-water mark (the PLC holds the feed there), ``near`` below :data:`NEAR_LOW_WATER` marks,
    else ``ok``."""
    if samples is not None and streamed is not None and streamed >= samples:
        return "end"
    if ahead <= low_water:
        return "low"
    if ahead < NEAR_LOW_WATER * low_water:
        return "near"
    return "ok"


def ring_json(ring: RingFill | None, streamed: int | None, cycle: float | None,
              samples: int | None) -> dict[str, Any] | None:
    """The PLC ring of one Progress as the gauge shows it: ``ahead``, ``capacity``,
    ``low_water``, ``streamed`` [samples] (:class:`~shared.messages.RingFill`,
    ``Progress.streamed``), the same in seconds at the plan's ``cycle`` [s] (``ahead_s``,
    ``low_water_s``, ``capacity_s``; None without a cycle), ``samples`` of the program (None:
    unknown) and the :func:`ring_tone`.  None for a batch run (no ring)."""
    if ring is None:
        return None

    def secs(n: int) -> float | None:
        return round(n * cycle, 6) if cycle else None

    return {"ahead": ring.ahead, "capacity": ring.capacity, "low_water": ring.low_water,
            "streamed": streamed, "samples": samples, "ahead_s": secs(ring.ahead),
            "low_water_s": secs(ring.low_water), "capacity_s": secs(ring.capacity),
            "tone": ring_tone(ring.ahead, ring.low_water, streamed, samples)}


#: one Progress of a streamed run for :func:`ring_history_json`: its trajectory time [s], its
#: ring and ``Progress.streamed``
RingPoint = tuple[float, RingFill, int | None]


def ring_point(msg: Progress) -> RingPoint | None:
    """The ring of ``msg`` for :func:`ring_history_json`; None for a batch run's."""
    return None if msg.ring is None else (msg.t, msg.ring, msg.streamed)


def ring_history_json(rings: list[RingPoint], max_points: int = 1500) -> dict[str, Any] | None:
    """The ring's fill over a streamed run from its Progress messages (a recording's,
    :func:`ring_point` of each): the trajectory time ``t`` [s] and ``ahead`` [samples] of every
    k-th one (k such that ``max_points`` remain, and the fewest-ahead and the last one), the
    last one's ``capacity``, ``low_water`` and ``streamed``, and ``count`` (the Progress
    messages with a ring).  None without any (a batch run)."""
    if not rings:
        return None
    stride = max(1, math.ceil(len(rings) / max_points))
    least = min(range(len(rings)), key=lambda i: rings[i][1].ahead)
    shown = [rings[i] for i in sorted(set(range(0, len(rings), stride)) | {least, len(rings) - 1})]
    _t, ring, streamed = rings[-1]
    return {"t": [round(t, 6) for t, _r, _s in shown], "ahead": [r.ahead for _t, r, _s in shown],
            "capacity": ring.capacity, "low_water": ring.low_water, "streamed": streamed,
            "count": len(rings)}


def execution_json(statuses: list[Status], trace: Trace | None, deviation: Deviation | None,
                   max_points: int = 1500, rings: list[RingPoint] | None = None) -> dict[str, Any]:
    """The execution side of a run: last status, the actual TCP path (decimated) and the
    deviation; given the ``rings`` of its Progress, ``ring_history`` (:func:`ring_history_json`)
    and ``streaming`` (whether a Progress had a ring)."""
    last = statuses[-1] if statuses else None
    out: dict[str, Any] = {"state": last.state if last else None, "detail": last.detail if last else "",
                           "progress": last.progress if last else None,
                           "history": [{"state": s.state, "detail": s.detail, "stamp_ns": s.stamp_ns}
                                       for s in statuses[-50:]]}
    if trace is not None and trace.t.shape[0]:
        stride = max(1, math.ceil(trace.t.shape[0] / max_points))
        tcp = np.asarray(trace.tcp)[::stride]
        out["trace"] = {"t": round_list(np.asarray(trace.t)[::stride], 6),
                        "tcp": [round_list(tcp[:, i], 7) for i in range(3)]}
    else:
        out["trace"] = None
    out["deviation"] = deviation_json(deviation)
    out["ring_history"] = ring_history_json(rings or [], max_points)
    out["streaming"] = out["ring_history"] is not None
    return out


def deviation_json(dev: Deviation | None) -> dict[str, Any] | None:
    if dev is None:
        return None
    return {"max": dev.max, "rms": dev.rms, "axis_max": np.asarray(dev.axis_max).tolist(),
            "axis_rms": np.asarray(dev.axis_rms).tolist()}
