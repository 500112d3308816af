"""JSON views of deltaplan messages, written beside the raw payloads for Foxglove (the
Foxglove-native channels -- transforms, poses, scenes -- are :mod:`services.recorder.foxglove`).

A view function turns one decoded message into zero or more :class:`View` s (topic, schema name,
JSON schema, data).  Register one per message type::

    from services.recorder.views import json_view, tcp_series, joint_series

    @json_view("Task")                       # the message TYPE (schema "deltaplan.Task/<major>")
    def _task(msg, kind):
        return [tcp_series(f"/{kind}/tcp", msg.t, msg.position)]

Types without a registered view get the generic one: a message with a 1-D ``t`` and an ``(N, 3)``
``tcp`` / ``pos`` / ``position`` array gets ``/<kind>/tcp``; with ``t`` and
an ``(N, 5)`` ``positions`` / ``q`` array, ``/<kind>/joints``.  So Task (``pos``) and Joint
(``q``) are shown without a view of their own.

In Foxglove: the series topics hold whole arrays (``{"t": [...], "x": [...], ...}``); plot them in
a Plot panel with the X axis "path (current)" = ``/task/tcp.t[:]`` and Y ``/task/tcp.x[:]``.
``/progress`` (one message per Progress, at its receive time) plots against the timeline.
Long series are decimated to at most :data:`MAX_POINTS` points;
the raw msgpack channel keeps every sample.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.envelope import Message
from shared.messages import Progress, Trace

MAX_POINTS = 2_000


@dataclass(frozen=True)
class View:
    """One JSON message: topic, schema name and JSON schema, the data; ``log_ns`` its log time
    [ns since epoch] (``None``: the receive time of the message it comes from)."""

    topic: str
    schema_name: str
    schema: dict
    data: Any
    log_ns: int | None = None


#: ``fn(message, kind)``; the message is of the type name the function is registered for
ViewFn = Callable[[Any, str], list[View]]
_VIEWS: dict[str, ViewFn] = {}


def json_view(type_name: str) -> Callable[[ViewFn], ViewFn]:
    """Register ``fn(message, kind) -> list[View]`` for a message type name (e.g. ``"Task"``)."""
    def wrap(fn: ViewFn) -> ViewFn:
        _VIEWS[type_name] = fn
        return fn
    return wrap


def views_of(msg: Message, kind: str) -> list[View]:
    """The JSON views of one message (registered, else generic)."""
    fn = _VIEWS.get(msg.TYPE, generic_views)
    return fn(msg, kind)


# --------------------------------------------------------------------------- builders

def _num_array_schema(title: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "description": title}


def _decimate(n: int) -> slice:
    step = max(1, -(-n // MAX_POINTS))
    return slice(None, None, step)


def _floats(a: np.ndarray) -> list:
    a = np.asarray(a, dtype=float)
    return np.where(np.isfinite(a), a, 0.0).tolist()


SERIES_TCP_SCHEMA: dict[str, Any] = {
    "title": "deltaplan.json.TcpSeries", "type": "object",
    "description": "TCP position samples: time [s], x, y, z [m]",
    "properties": {k: _num_array_schema(u) for k, u in
                   (("t", "s"), ("x", "m"), ("y", "m"), ("z", "m"))},
    "required": ["t", "x", "y", "z"],
}

SERIES_JOINT_SCHEMA: dict[str, Any] = {
    "title": "deltaplan.json.JointSeries", "type": "object",
    "description": "Axis position samples: time [s], q1..q5 [rad]",
    "properties": {k: _num_array_schema(u) for k, u in
                   (("t", "s"), ("q1", "rad"), ("q2", "rad"), ("q3", "rad"), ("q4", "rad"),
                    ("q5", "rad"))},
    "required": ["t", "q1", "q2", "q3", "q4", "q5"],
}

PROGRESS_SCHEMA: dict[str, Any] = {
    "title": "deltaplan.json.Progress", "type": "object",
    "description": "Live progress: sample index, time [s], TCP x, y, z [m], q1..q5 [rad]; of a "
                   "streamed run the PLC ring's fill [samples]: ahead, capacity, low_water, "
                   "streamed",
    "properties": {**{k: {"type": "integer"} for k in ("index", "ahead", "capacity", "low_water",
                                                        "streamed")},
                   **{k: {"type": "number"} for k in ("t", "x", "y", "z", "q1", "q2", "q3",
                                                       "q4", "q5")}},
}


def tcp_series(topic: str, t: np.ndarray, xyz: np.ndarray) -> View:
    s = _decimate(len(t))
    xyz = np.asarray(xyz)[s]
    return View(topic, SERIES_TCP_SCHEMA["title"], SERIES_TCP_SCHEMA,
                {"t": _floats(np.asarray(t)[s]), "x": _floats(xyz[:, 0]),
                 "y": _floats(xyz[:, 1]), "z": _floats(xyz[:, 2])})


def joint_series(topic: str, t: np.ndarray, q: np.ndarray) -> View:
    s = _decimate(len(t))
    q = np.asarray(q)[s]
    data: dict[str, Any] = {"t": _floats(np.asarray(t)[s])}
    for i in range(q.shape[1]):
        data[f"q{i + 1}"] = _floats(q[:, i])
    return View(topic, SERIES_JOINT_SCHEMA["title"], SERIES_JOINT_SCHEMA, data)


# --------------------------------------------------------------------------- views

def _arr(msg: Message, name: str, ndim: int, cols: int | None = None) -> np.ndarray | None:
    a = getattr(msg, name, None)
    if not isinstance(a, np.ndarray) or a.ndim != ndim or a.dtype.kind not in "fi":
        return None
    if cols is not None and a.shape[1] != cols:
        return None
    return a


def generic_views(msg: Message, kind: str) -> list[View]:
    """Views by field names: ``t`` + ``tcp`` / ``pos`` (N, 3) -> tcp series; ``t`` +
    ``positions`` / ``q`` (N, 5) -> joint series."""
    out: list[View] = []
    t = _arr(msg, "t", 1)
    if t is None or len(t) == 0:
        return out
    for name in ("tcp", "pos", "position"):
        tcp = _arr(msg, name, 2, 3)
        if tcp is not None and len(tcp) == len(t):
            out.append(tcp_series(f"/{kind}/tcp", t, tcp))
            break
    for name in ("positions", "q"):
        q = _arr(msg, name, 2, 5)
        if q is not None and len(q) == len(t):
            out.append(joint_series(f"/{kind}/joints", t, q))
            break
    return out


@json_view("Progress")
def _progress(msg: Progress, kind: str) -> list[View]:
    data: dict[str, Any] = {"index": int(msg.index), "t": float(msg.t)}
    data.update(zip("xyz", _floats(msg.tcp)))
    data.update((f"q{i + 1}", v) for i, v in enumerate(_floats(msg.positions)))
    if msg.ring is not None:          # a streamed run: the ring's fill plots against the timeline
        data.update(ahead=msg.ring.ahead, capacity=msg.ring.capacity, low_water=msg.ring.low_water,
                    streamed=msg.streamed)
    return [View("/progress", PROGRESS_SCHEMA["title"], PROGRESS_SCHEMA, data)]


@json_view("Trace")
def _trace(msg: Trace, kind: str) -> list[View]:
    if len(msg.t) == 0:
        return []
    return [tcp_series("/trace/tcp", msg.t, msg.tcp),
            joint_series("/trace/joints", msg.t, msg.positions)]
