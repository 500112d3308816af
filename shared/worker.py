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

``DELTAPLAN_WORKER=0`` in the environment (read at import; or :data:`ENABLED` set False) turns the
worker off: every piece runs inline, in order, as before (a one-core machine, or one whose cores
are all busy, where a piece handed over only waits for a core: measured in docs/design-decisions.md).
"""
from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:                       # imported on first use: a command that never plans pays nothing
    import concurrent.futures

T = TypeVar("T")

#: whether :func:`beside` hands work to the worker at all
ENABLED = os.environ.get("DELTAPLAN_WORKER", "1").strip() != "0"
#: (pid that made the pool, pool of one thread)
_POOL: tuple[int, concurrent.futures.ThreadPoolExecutor] | None = None
_LOCK = threading.Lock()
_HERE = threading.local()


def _run(fn: Callable[..., T], *args: Any) -> T:
    _HERE.worker = True
    try:
        return fn(*args)
    finally:
        _HERE.worker = False


def in_worker() -> bool:
    """Whether the calling thread is this process's worker, running a piece."""
    return bool(getattr(_HERE, "worker", False))


def beside(fn: Callable[..., T], *args: Any) -> concurrent.futures.Future[T] | None:
    """``fn(*args)`` in the worker thread, as a future; None when called from the worker or with
    the worker off (:data:`ENABLED`): the caller runs ``fn`` itself.  Whoever gets a future
    waits for it (``result()``, or ``concurrent.futures.wait`` on an error path) before
    returning, so no piece outlives its call."""
    global _POOL
    if not ENABLED or in_worker():
        return None
    with _LOCK:
        if _POOL is None or _POOL[0] != os.getpid():
            from concurrent.futures import ThreadPoolExecutor
            _POOL = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix="deltaplan-worker"))
        return _POOL[1].submit(_run, fn, *args)


def settle(fut: concurrent.futures.Future[Any] | None) -> None:
    """Wait until ``fut`` (of :func:`beside`, or None) has finished, whatever its outcome: on an
    error path, before the arrays the worker reads go (its own error, if any, is dropped: the
    caller's is the one raised)."""
    if fut is not None:
        from concurrent.futures import wait
        wait([fut])
