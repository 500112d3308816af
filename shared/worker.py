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
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:                       # imported on first use: a command that never plans pays nothing
    import concurrent.futures

T = TypeVar("T")

#: whether :func:`beside` hands work to the worker: True always, False never, None while a core
#: is free (the load average below the cores this process may use)
ENABLED: bool | None = {"1": True, "0": False}.get(os.environ.get("DELTAPLAN_WORKER", "auto").strip())
#: the cores this process may run on
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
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


def beside(fn: Callable[..., T], *args: Any) -> concurrent.futures.Future[T] | None:
    """``fn(*args)`` in the worker thread, as a future; None when called from the worker or when
    no work is handed over (:func:`wanted`): the caller runs ``fn`` itself.  Whoever gets a future
    waits for it (``result()``, or ``concurrent.futures.wait`` on an error path) before
    returning, so no piece outlives its call."""
    global _POOL
    if in_worker() or not wanted():
        return None
    with _LOCK:
        if _POOL is None or _POOL[0] != os.getpid():
            from concurrent.futures import ThreadPoolExecutor
            _POOL = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix="deltaplan-worker"))
        try:
            return _POOL[1].submit(_run, fn, *args)
        except RuntimeError:            # the interpreter is shutting down (atexit): no new threads
            return None


def settle(fut: concurrent.futures.Future[Any] | None) -> None:
    """Wait until ``fut`` (of :func:`beside`, or None) has finished, whatever its outcome: on an
    error path, before the arrays the worker reads go (its own error, if any, is dropped: the
    caller's is the one raised)."""
    if fut is not None:
        from concurrent.futures import wait
        wait([fut])
