"""One worker thread a process, for numpy work that can run beside the caller's.

The plan's stages are numpy end to end, and numpy releases the GIL inside its loops, so two
independent pieces of one plan (the time-optimal bound beside the sampling, one half of the IK
blocks beside the other, the machine map beside the limit checks) overlap on a second core.
Each piece computes exactly what it computed before, so the results are the same bit for bit;
on a machine whose cores are busy the pieces take turns (and the caller may wait for one).

:func:`beside` hands a call to the worker and returns its future; it returns None when called
from the worker itself (the single worker waiting for its own queue would never finish), and the
caller then computes the piece inline.  The pool is made on first use, and anew in a forked
child (which inherits no threads: a pool inherited from the parent would queue work that never
runs).

When to hand work over: a piece handed to the worker helps only if a core is free for it; on a
machine whose cores are all busy it waits for one and the caller waits for it (measured in
docs/design-decisions.md: slower than inline).  So by default (``DELTAPLAN_WORKER`` unset, or
``auto``) :func:`beside` hands work over while the 1-minute load average is below the number of
cores this process may use, and otherwise returns None (inline); ``DELTAPLAN_WORKER=1`` always
hands it over, ``DELTAPLAN_WORKER=0`` never (read at import; :data:`ENABLED` True, False or None
for auto).  The numbers are the same either way: only the wall time differs.
"""
from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from typing import Any, Generic, TypeVar

T = TypeVar("T")

#: whether :func:`beside` hands work to the worker: True always, False never, None while a core
#: is free (the load average below the cores this process may use)
ENABLED: bool | None = {"1": True, "0": False}.get(os.environ.get("DELTAPLAN_WORKER", "auto").strip())
#: the cores this process may run on
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class Piece(Generic[T]):
    """A call handed to the worker: :meth:`result` waits for it and returns its value or raises
    its error.  (Not ``concurrent.futures``: that package imports ``logging``, 20 ms of every
    ``deltaplan plan``; tests/deltaplan/test_cli_imports.py.)"""

    __slots__ = ("_args", "_done", "_error", "_fn", "_value")

    def __init__(self, fn: Callable[..., T], args: tuple[Any, ...]) -> None:
        self._fn: Callable[..., Any] = fn
        self._args = args
        self._done = threading.Event()
        self._value: T | None = None
        self._error: BaseException | None = None

    def run(self) -> None:
        try:
            self._value = self._fn(*self._args)
        except BaseException as exc:  # noqa: BLE001 - handed to whoever waits for the piece
            self._error = exc
        finally:
            self._fn, self._args = _nothing, ()          # the worker keeps no reference to the arrays
            self._done.set()

    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the piece has run (True), or ``timeout`` seconds passed (False)."""
        return self._done.wait(timeout)

    def result(self, timeout: float | None = None) -> T:
        """The piece's value, or its error raised here; TimeoutError after ``timeout`` seconds."""
        if not self._done.wait(timeout):
            raise TimeoutError(f"the worker's piece did not finish within {timeout} s")
        if self._error is not None:
            raise self._error
        return self._value  # type: ignore[return-value]  # set by run() when no error


def _nothing() -> None:
    return None


class _Worker:
    """One daemon thread running the pieces of its queue in order."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[Piece[Any] | None] = queue.SimpleQueue()
        self.closed = False
        self._thread = threading.Thread(target=self._loop, name="deltaplan-worker", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        _HERE.worker = True
        while (piece := self._queue.get()) is not None:
            piece.run()

    def submit(self, fn: Callable[..., T], *args: Any) -> Piece[T]:
        if self.closed:
            raise RuntimeError("the worker is closed (the interpreter is shutting down)")
        piece = Piece(fn, args)
        self._queue.put(piece)
        return piece

    def close(self) -> None:
        """No new pieces; the thread ends after the queued ones."""
        self.closed = True
        self._queue.put(None)


#: (pid that made the worker, the worker)
_POOL: tuple[int, _Worker] | None = None
_LOCK = threading.Lock()
_HERE = threading.local()


def _close_at_shutdown() -> None:
    if _POOL is not None and _POOL[0] == os.getpid():
        _POOL[1].close()


# Before the atexit handlers run (as concurrent.futures does): a plan made by an atexit handler
# runs inline instead of queueing for a thread that is going away.
getattr(threading, "_register_atexit", lambda fn: None)(_close_at_shutdown)


def wanted() -> bool:
    """Whether :func:`beside` hands work over now (:data:`ENABLED`; auto: a core is free)."""
    if ENABLED is not None:
        return ENABLED
    try:
        return os.getloadavg()[0] < CORES
    except OSError:                     # no load average on this system: as if a core were free
        return True


def in_worker() -> bool:
    """Whether the calling thread is this process's worker, running a piece."""
    return bool(getattr(_HERE, "worker", False))


def beside(fn: Callable[..., T], *args: Any) -> Piece[T] | None:
    """``fn(*args)`` in the worker thread, as a :class:`Piece`; None when called from the worker
    or when no work is handed over (:func:`wanted`): the caller runs ``fn`` itself.  Whoever gets
    a piece waits for it (``result()``, or :func:`settle` on an error path) before returning, so
    no piece outlives its call."""
    global _POOL
    if in_worker() or not wanted():
        return None
    with _LOCK:
        try:
            if _POOL is None or _POOL[0] != os.getpid():
                _POOL = (os.getpid(), _Worker())
            return _POOL[1].submit(fn, *args)
        except RuntimeError:            # the interpreter is shutting down: no new work, no new threads
            return None


def settle(piece: Piece[Any] | None) -> None:
    """Wait until ``piece`` (of :func:`beside`, or None) has finished, whatever its outcome: on an
    error path, before the arrays the worker reads go (its own error, if any, is dropped: the
    caller's is the one raised)."""
    if piece is not None:
        piece.wait()
