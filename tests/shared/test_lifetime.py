"""shared.lifetime: a child dies with its parent, however the parent dies (real processes)."""
import os
import signal
import sys
from pathlib import Path

import pytest

from tests.conftest import wait_until
from tests.deltaplan.test_supervisor import _gone

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux prctl")

# A middle process that starts a grandchild, prints its pid, then waits to be killed.
MIDDLE = """
import subprocess, sys, time
from shared import lifetime
kernel = sys.argv[1] == "kernel"
child = subprocess.Popen([sys.executable, "-c", sys.argv[2]],
                         env=lifetime.parent_env(dict(__import__("os").environ)),
                         preexec_fn=lifetime.die_with_parent() if kernel else None,
                         start_new_session=True)
print(child.pid, flush=True)
time.sleep(600)
"""
SLEEPER = "import time; time.sleep(600)"
# ignores the stop it is asked for: only the watch's hard exit ends it
STUBBORN = """
import threading, time
from shared import lifetime
class Ignore:
    def set(self): pass
assert lifetime.watch_parent(Ignore()) is not None
print("watching", flush=True)
time.sleep(600)
"""


def _grandchild(spawn, mode, code):
    middle = spawn.python("-c", MIDDLE, mode, code, name=f"middle {mode}")
    pid = int(middle.wait_line(r"^\d+$", timeout=30, stream="stdout"))
    return middle, pid


def test_the_kernel_signals_the_child_when_its_parent_is_sigkilled(spawn):
    middle, pid = _grandchild(spawn, "kernel", SLEEPER)
    wait_until(lambda: Path(f"/proc/{pid}/cmdline").read_text().startswith(sys.executable),
               timeout=10, what="the grandchild running")
    assert not _gone(pid)
    os.kill(middle.pid, signal.SIGKILL)
    wait_until(lambda: _gone(pid), timeout=10, what="the grandchild gone")


def test_without_the_kernel_the_watch_ends_a_child_that_ignores_the_stop(spawn):
    middle, pid = _grandchild(spawn, "watch", STUBBORN)
    middle.wait_line(r"^watching$", timeout=30, stream="stdout")
    assert not _gone(pid)
    os.kill(middle.pid, signal.SIGKILL)
    # POLL + GRACE = 1.1 s after the death; a generous deadline for a loaded machine
    wait_until(lambda: _gone(pid), timeout=15, what="the grandchild gone")


def test_no_watch_without_the_variable(monkeypatch):
    from shared import lifetime
    monkeypatch.delenv(lifetime.ENV_PARENT, raising=False)
    assert lifetime.watch_parent(object()) is None
