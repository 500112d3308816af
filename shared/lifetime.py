"""Process lifetime: a child process dies with the process that started it, however that dies.

``deltaplan up`` (and ``deltaplan demo``, which starts ``up``) start their children with two
mechanisms, so that a SIGKILLed parent leaves no router or service behind:

1. :func:`die_with_parent`, a ``preexec_fn`` for :class:`subprocess.Popen` (Linux): between fork
   and exec the child asks the kernel, ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, for SIGTERM the
   moment its parent dies (SIGKILL included); it survives the exec.  If the parent is already
   gone by then, the child sends itself that signal.  Mind: the kernel's "parent" is the *thread*
   that started the child, so a child gets the signal when that thread ends, even if the process
   lives on: start children from a thread that lives as long as they should (the supervisor's
   loop thread, the main thread).
2. :func:`watch_parent`, the fallback in the child (other systems, a child started without the
   ``preexec_fn``): with ``$DELTAPLAN_PARENT_PID`` set, a thread polls ``getppid()`` every
   :data:`POLL` s; when the parent is gone it sets the child's stop flag (a clean stop) and, if
   the process is still there :data:`GRACE` s later, ends it with ``os._exit``.  The same thread
   also bounds a stop that SIGTERM began: the parent is gone either way.

So every process of a stack is gone within about ``POLL + GRACE`` = 1.1 s of its parent's death,
usually at once (SIGTERM, then the process's own clean stop): the test is
``tests/deltaplan/test_supervisor.py::test_a_sigkilled_up_leaves_no_process_and_frees_its_port``.
"""
from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

#: set by a parent for its children: the pid they watch
ENV_PARENT = "DELTAPLAN_PARENT_PID"
#: prctl option: the signal a process gets when its parent (thread) dies
PR_SET_PDEATHSIG = 1
#: s between two looks at ``getppid()``
POLL = 0.1
#: s a process has, once its parent is gone, to stop cleanly before ``os._exit``
GRACE = 1.0

log = logging.getLogger("deltaplan.lifetime")


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None] | None:
    """A ``preexec_fn`` making the child get ``sig`` when the calling process (thread) dies, or
    None where the kernel cannot (not Linux, no libc): then only :func:`watch_parent` holds."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes
        prctl = ctypes.CDLL(None, use_errno=True).prctl   # loaded here, not in the child
    except (OSError, AttributeError):  # pragma: no cover - a libc without prctl
        return None
    parent = os.getpid()

    def preexec() -> None:  # pragma: no cover - runs in the child between fork and exec
        prctl(PR_SET_PDEATHSIG, int(sig))
        if os.getppid() != parent:      # the parent died before prctl: too late for the kernel
            os.kill(os.getpid(), sig)
    return preexec


def parent_env(env: dict[str, str]) -> dict[str, str]:
    """``env`` with :data:`ENV_PARENT` = this process's pid (for :func:`watch_parent`)."""
    return {**env, ENV_PARENT: str(os.getpid())}


def watch_parent(stop: Any, *, poll: float = POLL, grace: float = GRACE) -> threading.Thread | None:
    """If ``$DELTAPLAN_PARENT_PID`` is set, a daemon thread that calls ``stop.set()`` when that
    process is gone (``getppid()`` changes: the child was re-parented) and ``os._exit(1)`` if the
    process still runs ``grace`` s later.  ``stop`` is anything with ``set()`` (a
    :class:`shared.bus.StopFlag`, a :class:`threading.Event`, a wrapper that hands it to an event
    loop).  Returns the thread, or None when the variable is not set."""
    text = os.environ.get(ENV_PARENT, "")
    if not text.isdigit():
        return None
    parent = int(text)

    def loop() -> None:
        while os.getppid() == parent:
            time.sleep(poll)
        log.warning("parent process %d is gone: stopping", parent)
        try:
            stop.set()
        except Exception:
            log.exception("stopping failed")
        time.sleep(grace)
        log.error("still running %g s after the parent's death: exiting", grace)
        os._exit(1)

    thread = threading.Thread(target=loop, name="watch-parent", daemon=True)
    thread.start()
    return thread
