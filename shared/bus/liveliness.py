"""Liveliness of the services: tokens, the Alive queryable, and watching who is alive."""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

import zenoh

from shared import keys
from shared.errors import TransportError

if TYPE_CHECKING:  # the message types are imported where they are used: the router needs none
    from shared.messages import Alive

log = logging.getLogger("deltaplan.bus")

def declare_alive(session: zenoh.Session, robot: str, service: str):
    """The liveliness token ``deltaplan/<robot>/alive/<service>`` (keep it referenced)."""
    return session.liveliness().declare_token(keys.alive_key(robot, service))


def serve_alive(session: zenoh.Session, info: Alive | Callable[[], Alive]):
    """Answer ``get`` on ``deltaplan/<robot>/alive/<service>`` with ``info`` (name, version...),
    or with what ``info()`` returns at each query (a service whose health changes: the
    recorder).  Returns the queryable (keep it referenced)."""
    current = info if callable(info) else None
    first = info() if callable(info) else info
    key = keys.alive_key(first.robot, first.service)
    payload = first.to_msgpack()

    def on_query(query: zenoh.Query) -> None:
        # the query is dropped here, not when Python collects it: the asker's get ends when
        # every queryable's query is gone, and a reference cycle (an exception's traceback
        # caught in ``info()``) kept it open until the next garbage collection (20 s)
        try:
            query.reply(key, payload if current is None else current().to_msgpack())
        except Exception:  # pragma: no cover  # noqa: BLE001 - the asker may be gone
            pass
        finally:
            query.drop()
    return session.declare_queryable(key, on_query)


def alive_services(session: zenoh.Session, robot: str | None = None,
                   timeout: float = 1.0, settle: float = 0.2) -> list[tuple[str, str]]:
    """``(robot, service)`` of every liveliness token alive now.

    Reads the session's one liveliness subscriber (:class:`_AliveHub`), giving a subscriber
    declared just now ``settle`` seconds for the history to arrive, and merges a liveliness
    ``get`` (``timeout`` seconds) for what the history may not have delivered yet."""
    hub = _AliveHub.of(session)
    out = set(alive_tokens(session, robot, timeout))
    left = settle - (time.monotonic() - hub.declared)
    if left > 0:
        time.sleep(left)
    return sorted(out | {(r, s) for r, s in hub.snapshot() if robot is None or r == robot})


def alive_tokens(session: zenoh.Session, robot: str | None = None,
                 timeout: float = 1.0) -> list[tuple[str, str]]:
    """``(robot, service)`` of every liveliness token the router holds, by one liveliness
    ``get``: it returns as soon as the router has answered (``timeout`` bounds a router that
    does not), so a one-shot question (``deltaplan status``) needs no fixed wait.  On a session
    that has just declared its liveliness subscriber (:class:`_AliveHub`) the reply came back
    empty or partial in 2 of 6 trials (zenoh 1.10): such a session asks
    :func:`alive_services`, which merges the subscriber's history after ``settle``."""
    out = set()
    for reply in session.liveliness().get(keys.alive_pattern(robot), timeout=timeout):
        if reply.ok is not None:
            p = keys.try_parse_key(str(reply.ok.key_expr))
            if p is not None and p.kind == "alive" and p.service is not None:
                out.add((p.robot, p.service))
    return sorted(out)


def query_alive(session: zenoh.Session, robot: str | None = None,
                timeout: float = 1.0) -> list[Alive]:
    """The :class:`Alive` info of every service answering on its alive queryable."""
    from shared.codec import DecodeError
    from shared.messages import Alive
    found: dict[tuple[str, str, int], Alive] = {}
    replies = session.get(keys.alive_pattern(robot), timeout=timeout,
                          consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            info = Alive.from_msgpack(reply.ok.payload.to_bytes())
        except DecodeError as exc:
            log.warning("%s: %s", reply.ok.key_expr, exc)
            continue
        found[(info.robot, info.service, info.pid)] = info
    return sorted(found.values(), key=lambda a: (a.robot, a.service, a.pid))


class _AliveHub:
    """The one liveliness subscriber of a session (``deltaplan/*/alive/*``, history included),
    shared by every :class:`AliveWatcher` on it and kept until the session closes.

    Why one: with zenoh 1.10 a session that declares and undeclares several liveliness
    subscribers sometimes loses a remote token's undeclaration for good -- the session goes on
    reporting a dead service as alive while a new session sees it gone (about 4 % of trials of
    tests/shared/test_bus.py::test_liveliness_watch_and_wait), and a liveliness ``get`` on such
    a session may complete with no reply.  A session with a single, never-undeclared
    liveliness subscriber has not shown either (docs/reliability.md)."""

    _hubs: dict[int, _AliveHub] = {}
    _lock = threading.Lock()

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.alive: set[tuple[str, str]] = set()
        self.cond = threading.Condition()
        self._listeners: list[Callable[[str, str, bool], Any]] = []
        self.declared = time.monotonic()
        self._sub = session.liveliness().declare_subscriber(
            keys.alive_pattern(None), self._on_sample, history=True)

    @classmethod
    def of(cls, session: zenoh.Session) -> _AliveHub:
        """The hub of ``session``, declared on first use (hubs of closed sessions dropped)."""
        with cls._lock:
            for key in [k for k, h in cls._hubs.items() if h.session.is_closed()]:
                del cls._hubs[key]
            hub = cls._hubs.get(id(session))
            if hub is None or hub.session is not session:
                hub = cls._hubs[id(session)] = cls(session)
            return hub

    @classmethod
    def forget(cls, session: zenoh.Session) -> None:
        """Drop the hub of a session about to close (the subscriber goes with the session)."""
        with cls._lock:
            hub = cls._hubs.get(id(session))
            if hub is not None and hub.session is session:
                del cls._hubs[id(session)]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        p = keys.try_parse_key(str(sample.key_expr))
        if p is None or p.kind != "alive" or p.service is None:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        with self.cond:
            if up:
                self.alive.add((p.robot, p.service))
            else:
                self.alive.discard((p.robot, p.service))
            listeners = list(self._listeners)
            self.cond.notify_all()
        for listener in listeners:
            listener(p.robot, p.service, up)

    def snapshot(self) -> set[tuple[str, str]]:
        with self.cond:
            return set(self.alive)

    def add_listener(self, listener: Callable[[str, str, bool], Any]) -> None:
        """Register ``listener(robot, service, up)``, first called (here, under the lock, so
        no change can slip in between) for every token alive now."""
        with self.cond:
            for r, s in sorted(self.alive):
                listener(r, s, True)
            self._listeners.append(listener)

    def remove_listener(self, listener: Callable[[str, str, bool], Any]) -> None:
        with self.cond:
            if listener in self._listeners:
                self._listeners.remove(listener)


class AliveWatcher:
    """Tracks liveliness tokens of one robot (or all: ``robot=None``), history included.

    ``alive`` is the set of ``(robot, service)`` alive now; :meth:`wait_for` blocks until
    given services are alive; ``on_change(robot, service, up)`` is called on each change
    (first for every token already alive).  Watchers on one session share its single
    liveliness subscriber (:class:`_AliveHub`); :meth:`close` detaches this one."""

    def __init__(self, session: zenoh.Session, robot: str | None = None,
                 on_change: Callable[[str, str, bool], Any] | None = None) -> None:
        self._robot = robot
        self._on_change = on_change
        self._hub = _AliveHub.of(session)
        self._cond = self._hub.cond
        self._closed = False
        self._hub.add_listener(self._on)

    def _on(self, robot: str, service: str, up: bool) -> None:
        if self._closed or (self._robot is not None and robot != self._robot):
            return
        if self._on_change is not None:
            try:
                self._on_change(robot, service, up)
            except Exception:  # pragma: no cover
                log.exception("liveliness callback failed")

    @property
    def alive(self) -> set[tuple[str, str]]:
        return {(r, s) for r, s in self._hub.snapshot()
                if self._robot is None or r == self._robot}

    def services(self, robot: str | None = None) -> set[str]:
        return {s for r, s in self.alive if robot is None or r == robot}

    def wait_for(self, robot: str, services: Iterable[str], timeout: float,
                 stop: threading.Event | None = None) -> set[str]:
        """Block until every service in ``services`` is alive for ``robot``; return the ones
        still missing when ``timeout`` passed or ``stop`` was set (empty set = all alive)."""
        want = set(services)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                missing = want - {s for r, s in self._hub.alive if r == robot}
                left = deadline - time.monotonic()
                if not missing or left <= 0 or (stop is not None and stop.is_set()):
                    return missing
                self._cond.wait(min(left, 0.2))

    def close(self) -> None:
        self._closed = True
        self._hub.remove_listener(self._on)


def wait_alive(session: zenoh.Session, robot: str, services: Iterable[str],
               timeout: float = 10.0) -> None:
    """Wait until every named service of ``robot`` has its liveliness token; raise
    :class:`TransportError` naming the missing ones after ``timeout`` seconds."""
    watcher = AliveWatcher(session, robot)
    try:
        missing = watcher.wait_for(robot, services, timeout)
    finally:
        watcher.close()
    if missing:
        raise TransportError(f"no liveliness token after {timeout:g} s from: "
                             f"{', '.join(sorted(missing))}")
