"""A run's execution as the console shows it: every run state in words and colours (the PLC
panel), the last status, the actual TCP path and the deviation."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.messages import Deviation, Status, Trace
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


def execution_json(statuses: list[Status], trace: Trace | None, deviation: Deviation | None,
                   max_points: int = 1500) -> dict[str, Any]:
    """The execution side of a run: last status, the actual TCP path (decimated) and the deviation."""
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
    return out


def deviation_json(dev: Deviation | None) -> dict[str, Any] | None:
    if dev is None:
        return None
    return {"max": dev.max, "rms": dev.rms, "axis_max": np.asarray(dev.axis_max).tolist(),
            "axis_rms": np.asarray(dev.axis_rms).tolist()}
