"""A run's execution pushed to the browser as server-sent events (``GET /api/plan/<run>/events``),
fed by the bus: every Progress the console receives is one ``progress`` event, the moment it
arrives; anything else of the run (a Status, the Trace, the Deviation, a command sent) is an
``execution`` event with the whole view (:meth:`Console.execution
<services.console.console.Console.execution>`, as ``GET /api/plan/<run>/execution`` answers),
at most every :data:`MIN_FULL_S`, and looked at every :data:`TICK_S` (so "no answer from the
gateway" shows, and a late trace is asked for; sent when it differs from the last one sent).
No polling: the page opens one stream per run it watches.

An open stream costs the console a connection and a listener, never a thread: at most
:data:`MAX_STREAMS_PER_SESSION` are open of one session and :data:`MAX_STREAMS` in all
(:class:`Streams`); one more is refused with 429 before it starts.

Events (``event:`` name, ``data:`` one JSON object)::

    execution   the execution view (state, detail, progress, index, t, tcp, trace, deviation, ...)
    progress    {index, t, tcp [m], positions [rad], progress_count}: one Progress message
    end         {reason}: the session ended (log in again) or the console is stopping; the
                stream closes
"""
from __future__ import annotations

import asyncio
import collections
import contextlib
import threading
from collections.abc import AsyncIterator, Callable
from typing import TYPE_CHECKING, Any

from starlette.concurrency import run_in_threadpool
from starlette.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from services.console import json_body

if TYPE_CHECKING:
    from services.console.console import Console

#: seconds between two execution events at most (a tick: the session is checked again too)
TICK_S = 1.0
#: seconds between two execution events at least (a burst of Status messages is one event)
MIN_FULL_S = 0.1
#: progress events kept for a browser that reads slower than they come (the oldest go first)
MAX_QUEUED = 1000
#: event streams open at once of one session (a browser's tabs; HTTP/1.1 browsers open at
#: most 6 connections to a host) and of all clients together
MAX_STREAMS_PER_SESSION = 4
MAX_STREAMS = 32


class Streams:
    """The event streams a console has open, by session: :meth:`open` counts one in, or
    refuses it (429) when its session has ``per_session`` open or all have ``total``;
    :meth:`stop` ends them all (the server is stopping)."""

    def __init__(self, per_session: int = MAX_STREAMS_PER_SESSION, total: int = MAX_STREAMS) -> None:
        self.per_session, self.total = per_session, total
        self.lock = threading.Lock()
        self.count: collections.Counter[str | None] = collections.Counter()
        self.feeds: set[Feed] = set()
        self.stopping = False

    def open(self, session: str | None) -> Callable[[], None]:
        """Count a stream of ``session`` (None: the open console, bound by the total only) in;
        the function returned counts it out (once, however often it is called)."""
        with self.lock:
            if self.stopping or sum(self.count.values()) >= self.total:
                raise json_body.ApiError(429, f"the console has {self.total} event streams open already: "
                                              "try again when one has closed", kind="busy", retry_after=5)
            if session is not None and self.count[session] >= self.per_session:
                raise json_body.ApiError(429, f"this session has {self.per_session} event streams open already: "
                                              "close a tab of the console", kind="busy", retry_after=5)
            self.count[session] += 1
        done = threading.Event()

        def close() -> None:
            with self.lock:
                if not done.is_set():
                    done.set()
                    self.count[session] -= 1
                    if self.count[session] <= 0:
                        del self.count[session]
        return close

    def stop(self) -> None:
        """End every stream (each says so: an ``end`` event) and open no more (any thread)."""
        with self.lock:
            self.stopping = True
            feeds = list(self.feeds)
        for feed in feeds:
            feed.poke()

    def __len__(self) -> int:
        with self.lock:
            return sum(self.count.values())


def sse(event: str, data: Any) -> bytes:
    """One server-sent event: its name and its data as one line of compact JSON."""
    return b"event: " + event.encode() + b"\ndata: " + json_body.dumps(data) + b"\n\n"


class Feed:
    """What the bus tells of run ``run``, handed from the bus's threads to one stream's event
    loop: the progress fields in order (at most MAX_QUEUED), and whether anything else changed."""

    def __init__(self, loop: asyncio.AbstractEventLoop, run: str) -> None:
        self.loop, self.run = loop, run
        self.progress: collections.deque[dict[str, Any]] = collections.deque(maxlen=MAX_QUEUED)
        self.changed = False
        self.wake = asyncio.Event()

    def __call__(self, run: str, kind: str, fields: dict[str, Any] | None) -> None:
        """A listener of :class:`~services.console.state.RunViews` (any thread)."""
        if run == self.run:
            with contextlib.suppress(RuntimeError):     # the loop closed: the stream is gone
                self.loop.call_soon_threadsafe(self._put, kind, fields)

    def _put(self, kind: str, fields: dict[str, Any] | None) -> None:
        if kind == "progress" and fields is not None:
            self.progress.append(fields)
        else:
            self.changed = True
        self.wake.set()

    def poke(self) -> None:
        """Wake the stream (any thread): it looks whether it should end."""
        with contextlib.suppress(RuntimeError):
            self.loop.call_soon_threadsafe(self.wake.set)

    async def wait(self, timeout: float) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.wake.wait(), timeout)
        self.wake.clear()


async def events(console: Console, run: str, alive: Callable[[], bool], streams: Streams
                 ) -> AsyncIterator[bytes]:
    """The event stream of ``run`` until the client goes (Starlette then cancels it),
    ``alive()`` says the session ended or ``streams`` stop."""
    loop = asyncio.get_running_loop()
    feed = Feed(loop, run)
    console.views.listen(feed)
    with streams.lock:
        streams.feeds.add(feed)
    try:
        sent = sse("execution", await run_in_threadpool(console.execution, run))
        yield sent
        last_full = last_tick = loop.time()
        while not streams.stopping:
            now = loop.time()
            due = last_tick + TICK_S if not feed.changed else max(last_full + MIN_FULL_S, now)
            if not feed.progress:
                await feed.wait(max(0.0, due - now))
            while feed.progress:
                yield sse("progress", feed.progress.popleft())
            now = loop.time()
            tick = now >= last_tick + TICK_S
            if tick:
                last_tick = now
                if not alive():
                    yield sse("end", {"reason": "log in again: your session has ended"})
                    return
            if tick or (feed.changed and now >= last_full + MIN_FULL_S):
                feed.changed = False
                last_full = now
                full = sse("execution", await run_in_threadpool(console.execution, run))
                if full != sent:      # (a tick that changed nothing sends nothing)
                    sent = full
                    yield full
        yield sse("end", {"reason": "the console is stopping"})
    finally:
        console.views.unlisten(feed)
        with streams.lock:
            streams.feeds.discard(feed)


class EventStream(StreamingResponse):
    """A streaming answer that calls ``closed`` when it ends, however it ends (the client
    gone, the server stopping, the stream done, or before it started)."""

    def __init__(self, content: AsyncIterator[bytes], closed: Callable[[], None]) -> None:
        super().__init__(content, media_type="text/event-stream",
                         headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})
        self.closed = closed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self.closed()


def event_stream(console: Console, run: str, alive: Callable[[], bool], streams: Streams,
                 session: str | None) -> EventStream:
    """The streaming answer of :func:`events` (never cached, never buffered by a proxy),
    counted in ``streams`` as one of ``session`` while it is open (429 when it would be one
    too many: :meth:`Streams.open`)."""
    closed = streams.open(session)
    return EventStream(events(console, run, alive, streams), closed)
