"""Fixtures for tests with real processes: a Zenoh router on a free loopback port, started as a
process and torn down; a ``spawn`` helper that starts Python processes of the repository and
stops them all at the end of the test (SIGTERM, then SIGKILL)."""
from __future__ import annotations

import atexit
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: the example point tables: tests open them by this path, never relative to the working
#: directory, so that pytest runs from any directory
EXAMPLES = REPO / "examples"
#: the tests' own data files (tests/data/)
DATA = REPO / "tests" / "data"
PY = sys.executable
#: the children's $XDG_STATE_HOME (the gateway's record of executed runs): the test session's own
#: folder, never the developer's or CI's home
STATE_HOME = tempfile.mkdtemp(prefix="deltaplan-test-state-")
atexit.register(shutil.rmtree, STATE_HOME, True)
os.environ["XDG_STATE_HOME"] = STATE_HOME  # also for stacks a test starts in process
#: no cache of the OPC UA standard address space (services/plc_sim/aspace_cache.py) shared between
#: tests, nor the developer's: off for every child; a test of the cache gives its own folder
os.environ["DELTAPLAN_CACHE_DIR"] = "off"


def example(name: str) -> str:
    """The path of ``examples/<name>`` (a str, as ``read_points`` and the command line take it)."""
    return str(EXAMPLES / name)


def child_env(**extra: str) -> dict[str, str]:
    """The environment of a test child: the repo importable, unbuffered, no DELTAPLAN_* leaking
    in from the developer's shell."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DELTAPLAN_")}
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONUNBUFFERED"] = "1"
    env["XDG_STATE_HOME"] = STATE_HOME
    env["DELTAPLAN_CACHE_DIR"] = "off"     # see above
    env.update(extra)
    return env


class Proc:
    """A child process whose stdout and stderr lines are collected by reader threads."""

    def __init__(self, args: list[str], *, env: dict[str, str] | None = None,
                 cwd: Path = REPO, name: str = "") -> None:
        self.args = args
        self.name = name or " ".join(args[:4])
        self.popen = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      stdin=subprocess.DEVNULL, env=env or child_env(),
                                      cwd=str(cwd), text=True, bufsize=1, errors="replace",
                                      start_new_session=True)
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._cond = threading.Condition()
        self._threads = [threading.Thread(target=self._read, args=(self.popen.stdout, self.stdout),
                                          daemon=True),
                         threading.Thread(target=self._read, args=(self.popen.stderr, self.stderr),
                                          daemon=True)]
        for t in self._threads:
            t.start()

    def _read(self, stream, sink: list[str]) -> None:
        for line in stream:
            with self._cond:
                sink.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def wait_line(self, pattern: str, timeout: float = 15.0, stream: str = "any") -> str:
        """The first line matching the regex ``pattern``; fails the test after ``timeout``."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                sinks = {"stdout": [self.stdout], "stderr": [self.stderr],
                         "any": [self.stdout, self.stderr]}[stream]
                for sink in sinks:
                    for line in sink:
                        if rx.search(line):
                            return line
                left = deadline - time.monotonic()
                if left <= 0 or (self.popen.poll() is not None and all(not t.is_alive()
                                                                        for t in self._threads)):
                    raise AssertionError(
                        f"{self.name}: no line matching {pattern!r} within {timeout} s "
                        f"(exit code {self.popen.poll()})\nstdout:\n" + "\n".join(self.stdout)
                        + "\nstderr:\n" + "\n".join(self.stderr))
                self._cond.wait(min(left, 0.1))

    def wait(self, timeout: float = 15.0) -> int:
        code = self.popen.wait(timeout)
        for t in self._threads:
            t.join(2.0)
        return code

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 8.0) -> int:
        if self.popen.poll() is None:
            try:
                self.popen.send_signal(sig)
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(5)
        for t in self._threads:
            t.join(2.0)
        return self.popen.returncode

    def kill_group(self) -> None:
        """SIGKILL whatever is left of this child's process group."""
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


class Spawner:
    def __init__(self) -> None:
        self.procs: list[Proc] = []

    def __call__(self, args: list[str], **kw) -> Proc:
        p = Proc(args, **kw)
        self.procs.append(p)
        return p

    def python(self, *args: str, **kw) -> Proc:
        return self([PY, *args], **kw)

    def close(self) -> None:
        for p in reversed(self.procs):
            p.stop()
            p.kill_group()


def start_router(spawner: Spawner, attempts: int = 5) -> tuple[str, Proc]:
    """A router process on a free loopback port (a new port if the chosen one was taken)."""
    from shared.bus import free_port
    last = ""
    for _ in range(attempts):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        proc = spawner.python("-m", "shared.bus", "router", "--listen", endpoint, name="router")
        try:
            proc.wait_line(r"^router ready", timeout=10, stream="stdout")
            return endpoint, proc
        except AssertionError as exc:
            last = str(exc)
            proc.stop()
    raise RuntimeError(f"could not start a Zenoh router: {last}")


@pytest.fixture
def spawn():
    s = Spawner()
    yield s
    s.close()


@pytest.fixture(scope="session")
def router():
    """Endpoint of a Zenoh router process shared by the session's tests."""
    s = Spawner()
    endpoint, _proc = start_router(s)
    yield endpoint
    s.close()


@pytest.fixture
def own_router(spawn):
    """A router of this test only: ``(endpoint, Proc)``."""
    return start_router(spawn)


@pytest.fixture
def session(router):
    from shared.bus import open_session
    with open_session(router) as s:
        yield s


def wait_until(predicate, timeout: float = 10.0, interval: float = 0.05, what: str = "condition"):
    """Poll ``predicate`` until it returns a truthy value (returned) or fail after ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)
