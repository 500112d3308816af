"""Typed publish / subscribe over Zenoh: keys of messages, congestion control, matching
subscribers, decoding subscribers and the gateway's trace query."""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import zenoh

from shared import keys
from shared.errors import DeltaplanError

if TYPE_CHECKING:  # the message types are imported where they are used: the router needs none
    from shared.envelope import Message

log = logging.getLogger("deltaplan.bus")

def key_of(msg: Message, kind: str | None = None) -> str:
    """The key a message goes to: ``kind`` (default: its type's KIND) under its envelope's
    robot and run."""
    k = kind or msg.KIND
    if not k:
        raise DeltaplanError(f"{msg.SCHEMA} has no default kind: give the key or the kind")
    return keys.kind_key(msg.robot, msg.run or None, k)


def publish(session: zenoh.Session, msg: Message, key: str | None = None, *,
            kind: str | None = None, wait_matched: float = 0.0) -> str:
    """Encode and put ``msg``; the key is ``key``, or derived from ``kind`` / the message type
    (see :func:`key_of`).  With ``wait_matched`` > 0, first wait up to that long for a matching
    subscriber to be known (:func:`put_matched`; for long-lived sessions talking to services
    that may have just restarted).  Returns the key."""
    k = key or key_of(msg, kind)
    if wait_matched > 0:
        put_matched(session, k, msg.to_msgpack(), wait_matched)
    else:
        put_raw(session, k, msg.to_msgpack())
    return k


def congestion_for(key: str) -> zenoh.CongestionControl:
    """BLOCK for everything (a plan or a command must never be dropped because a queue was
    full: Zenoh's default, DROP, loses large messages under load), DROP for live progress
    (``deltaplan/<robot>/progress``: only the latest sample matters).  A replay's progress
    (``deltaplan/<robot>/replay/<replay>/<run>/progress``) is a recording played back, whose every
    message its own file must hold: BLOCK too."""
    parts = key.split("/")
    live = len(parts) == 3 and parts[0] == keys.ROOT and parts[2] == "progress"
    return zenoh.CongestionControl.DROP if live else zenoh.CongestionControl.BLOCK


def put_raw(session: zenoh.Session, key: str, payload: bytes) -> None:
    """``session.put`` with deltaplan's congestion control (:func:`congestion_for`)."""
    session.put(key, payload, congestion_control=congestion_for(key))


def is_matching(pub) -> bool:
    """Whether a publisher's session knows a subscriber matching its key."""
    return _matching(pub)


def _matching(pub) -> bool:
    # (zenoh-python 1.10 returns a MatchingStatus here, not the bool its stub announces)
    status = pub.matching_status
    return bool(getattr(status, "matching", status))


def put_matched(session: zenoh.Session, key: str, payload: bytes, wait: float = 1.0) -> bool:
    """Put ``payload`` on ``key`` once the session knows a matching subscriber, waiting up to
    ``wait`` seconds for one (then putting anyway).  Returns whether one was known.  This closes
    the window in which a long-lived session drops a put meant for a service that has just
    (re)started; see :func:`wait_matching`."""
    pub = session.declare_publisher(key, congestion_control=congestion_for(key))
    try:
        matched = _matching(pub)
        if not matched and wait > 0:
            deadline = time.monotonic() + wait
            while not matched and time.monotonic() < deadline:
                time.sleep(0.005)
                matched = _matching(pub)
        pub.put(payload)
        return matched
    finally:
        pub.undeclare()


def wait_matching(session: zenoh.Session, key: str, timeout: float = 5.0) -> bool:
    """Wait until ``session`` knows of a subscriber matching the concrete ``key``; ``True`` if
    one is known within ``timeout``.

    Zenoh drops a put at its source when the session knows no matching subscriber.  A session
    opened after the subscriber was declared knows it from the start; one that was already open
    learns of it a moment after its declaration.  So before sending a request to a service that
    has just started (seen by its log line or even its liveliness token), wait here.  Subscribers
    of this same session count too."""
    pub = session.declare_publisher(key)
    try:
        deadline = time.monotonic() + timeout
        while not _matching(pub):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True
    finally:
        pub.undeclare()


Handler = Callable[[str, "Message"], Any]
ErrorHandler = Callable[[str, bytes, DeltaplanError], Any]
RawHandler = Callable[[str, bytes, int], Any]


def subscribe_raw(session: zenoh.Session, keyexpr: str, callback: RawHandler):
    """Subscribe to raw payloads: ``callback(key, payload_bytes, receive_time_ns)``.  Runs on
    Zenoh's callback thread: keep it short (queue the work).  Delete samples are skipped.
    Keep the returned subscriber referenced (or it is undeclared)."""
    def on_sample(sample: zenoh.Sample) -> None:
        now = time.time_ns()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            callback(str(sample.key_expr), sample.payload.to_bytes(), now)
        except Exception:  # a callback must never take the session down
            log.exception("subscriber callback for %s failed", keyexpr)
    return session.declare_subscriber(keyexpr, on_sample)


def subscribe(session: zenoh.Session, keyexpr: str, callback: Handler,
              on_error: ErrorHandler | None = None):
    """Subscribe to decoded messages: ``callback(key, message)``; a payload that does not
    decode goes to ``on_error(key, payload, DecodeError)`` (default: one log line)."""
    from shared.codec import DecodeError
    from shared.registry import decode

    def on_raw(key: str, payload: bytes, _now: int) -> None:
        try:
            msg = decode(payload)
        except DecodeError as exc:
            if on_error is not None:
                on_error(key, payload, exc)
            else:
                log.warning("%s: %s", key, exc)
            return
        callback(key, msg)
    return subscribe_raw(session, keyexpr, on_raw)


def ask_trace(session: zenoh.Session, robot: str, run: str, timeout: float = 3.0):
    """The ``(Trace, Deviation)`` of a run from the plc_gateway that holds them (it answers
    ``get .../run/<run>/trace`` from its cache); ``None`` for what no one answered with.
    Both answer on the same key, so the get asks for every reply (no consolidation: with it
    only one of the two would survive)."""
    from shared.codec import DecodeError
    from shared.messages import Deviation, Trace
    from shared.registry import decode
    trace = dev = None
    replies = session.get(keys.run_key(robot, run, "trace"), timeout=timeout,
                          consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            msg = decode(reply.ok.payload.to_bytes())
        except DecodeError:
            continue
        if isinstance(msg, Trace):
            trace = msg
        elif isinstance(msg, Deviation):
            dev = msg
    return trace, dev
