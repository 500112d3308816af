"""The stack supervisor behind ``deltaplan up``: a router and every service as its own process.

The registry :data:`SERVICES` lists the services in start order.  Adding one is one line::

    Service("segmenter", "services.segmenter"),                       # a Zenoh stage
    Service("plc_sim", "services.plc_sim", args=plc_sim_args, ready="line:plc_sim ready"),

A service whose ``<module>.__main__`` does not exist (yet) is skipped with a warning.  Each runs
as ``python -m <module> <args>``; the default args are ``--endpoint E`` and, when given,
``--robot FILE``.  Readiness: ``ready="alive"`` (default) waits for the liveliness token
``deltaplan/<robot>/alive/<name>``; ``"line:<text>"`` for a line on the process's stdout starting
with ``<text>``; ``"started"`` for the process to be running.  A service that does not use the
bus (``router=False``: the simulated PLC) starts at once, with the router, instead of after it
(with ``--no-router``, all start once the supervisor's session is open).

The supervisor prints exactly one line ``ready`` on stdout once every service is ready (all
other output, its own and the services', goes to stderr).  A service that exits is restarted
after a back-off doubling from 0.5 s to 30 s (reset after 30 s of good running); the router
likewise (clients reconnect by themselves).  SIGINT / SIGTERM stop the services in reverse
order (SIGTERM, up to 5 s, then SIGKILL), the router last.  However the supervisor dies
(SIGKILL included), its children die with it (:mod:`shared.lifetime`): the kernel sends each
SIGTERM (``PR_SET_PDEATHSIG``, set between fork and exec; children are started from the loop
thread only, since the signal follows the starting *thread*), and each also watches
``$DELTAPLAN_PARENT_PID`` and ends itself at most 1.5 s after noticing.  Started by a parent of
its own that sets the variable (``deltaplan demo``), the supervisor watches it likewise.

On a ``tls/`` endpoint the router listens with mutual TLS and the access policy of
:func:`shared.bus.access_policy`, with the certificates in ``$DELTAPLAN_TLS_DIR``; every child
gets ``$DELTAPLAN_IDENTITY`` = its name (the certificate it presents), the supervisor's own
session is ``supervisor`` (docs/security.md).
"""
from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from shared import bus, lifetime
from shared.errors import TransportError

REPO_ROOT = Path(__file__).resolve().parent.parent
ENV_PLC_ENDPOINT = "DELTAPLAN_PLC_ENDPOINT"
DEFAULT_PLC_ENDPOINT = "opc.tcp://127.0.0.1:4840"


@dataclass
class Options:
    """What the services' argument builders may use."""

    endpoint: str
    robot_file: str | None
    robot: str
    recordings: str
    plc_endpoint: str
    plc_insecure: bool = True
    #: the simulated PLC's ``--time-scale`` (None: its default, ``$DELTAPLAN_PLC_TIME_SCALE`` or 1)
    plc_time_scale: float | None = None
    #: the console's own options (``deltaplan up --console-*``); None: the console's default
    console_host: str | None = None
    console_port: int | None = None
    console_password_file: str | None = None
    console_require_login: bool = False
    console_tls_cert: str | None = None
    console_tls_key: str | None = None


def zenoh_args(o: Options) -> list[str]:
    return ["--endpoint", o.endpoint] + (["--robot", o.robot_file] if o.robot_file else [])


def recorder_args(o: Options) -> list[str]:
    return zenoh_args(o) + ["--recordings", o.recordings]


def plc_sim_args(o: Options) -> list[str]:
    out = ["--plc-endpoint", o.plc_endpoint] + (["--robot", o.robot_file] if o.robot_file else [])
    out += ["--time-scale", repr(o.plc_time_scale)] if o.plc_time_scale is not None else []
    return out + (["--insecure"] if o.plc_insecure else [])


def plc_gateway_args(o: Options) -> list[str]:
    return zenoh_args(o) + ["--plc-endpoint", o.plc_endpoint] + \
        (["--insecure"] if o.plc_insecure else [])


def console_args(o: Options) -> list[str]:
    """The console's: the recorder's (endpoint, robot, recordings) and its address, login and
    HTTPS (paths absolute: the children run in the repository)."""
    out = recorder_args(o)
    if o.console_host:
        out += ["--host", o.console_host]
    if o.console_port is not None:
        out += ["--port", str(o.console_port)]
    for flag, path in (("--password-file", o.console_password_file), ("--tls-cert", o.console_tls_cert),
                       ("--tls-key", o.console_tls_key)):
        if path:
            out += [flag, os.path.abspath(path)]
    return out + (["--require-login"] if o.console_require_login else [])


@dataclass(frozen=True)
class Service:
    name: str
    module: str
    args: Callable[[Options], list[str]] = zenoh_args
    ready: str = "alive"
    #: it connects to the Zenoh router, so it starts once the router is ready
    router: bool = True

    def available(self) -> bool:
        try:
            return importlib.util.find_spec(f"{self.module}.__main__") is not None
        except (ImportError, ValueError):
            return False


# Start order; stopped in reverse.  The recorder first, so it sees everything.
SERVICES: list[Service] = [
    Service("recorder", "services.recorder", args=recorder_args),
    Service("segmenter", "services.segmenter"),
    Service("timescaler", "services.timescaler"),
    Service("kinematics", "services.kinematics"),
    Service("plc_sim", "services.plc_sim", args=plc_sim_args, ready="line:plc_sim ready",
            router=False),
    Service("plc_gateway", "services.plc_gateway", args=plc_gateway_args),
    Service("console", "services.console", args=console_args),
]


def _log(msg: str) -> None:
    print(f"up: {msg}", file=sys.stderr, flush=True)


class Child:
    """One supervised process and its restart state."""

    def __init__(self, name: str, argv: list[str], ready: str) -> None:
        self.name, self.argv, self.ready_mode = name, argv, ready
        self.proc: subprocess.Popen | None = None
        self.started = 0.0
        self.failures = 0
        self.restart_at: float | None = None
        self.line_seen = threading.Event()
        self.restarts = 0

    def start(self, env: dict[str, str]) -> subprocess.Popen:
        """Start the child (again); returns its process."""
        # its own identity on a TLS bus (the CN of its certificate), whatever the shell says
        env = {**env, bus.ENV_IDENTITY: self.name}
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                     env=env, cwd=str(REPO_ROOT), start_new_session=True,
                                     text=True, bufsize=1, errors="replace",
                                     preexec_fn=lifetime.die_with_parent())
        self.started = time.monotonic()
        self.restart_at = None
        threading.Thread(target=self._pump, args=(self.proc,), daemon=True,
                         name=f"out-{self.name}").start()
        return self.proc

    def _pump(self, proc: subprocess.Popen) -> None:
        want = self.ready_mode[5:] if self.ready_mode.startswith("line:") else None
        assert proc.stdout is not None
        for line in proc.stdout:
            if want is not None and line.startswith(want):
                self.line_seen.set()
            sys.stderr.write(line if line.startswith(self.name) else f"{self.name}: {line}")
            sys.stderr.flush()

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


class Supervisor:
    def __init__(self, services: Sequence[Service], options: Options, *,
                 start_router: bool = True, out: TextIO | None = None,
                 ready_timeout: float = 60.0, backoff: tuple[float, float] = (0.5, 30.0),
                 stable_after: float = 30.0) -> None:
        self.options = options
        self.services = list(services)
        self.start_router = start_router
        self.out = out or sys.stdout
        self.ready_timeout = ready_timeout
        self.backoff = backoff
        self.stable_after = stable_after
        self.children: list[Child] = []
        self.router: Child | None = None
        self.ready_printed = False
        env = dict(os.environ)
        env.update({"PYTHONUNBUFFERED": "1", bus.ENV_ENDPOINT: options.endpoint,
                    ENV_PLC_ENDPOINT: options.plc_endpoint,
                    "DELTAPLAN_RECORDINGS": options.recordings})
        env["PYTHONPATH"] = os.pathsep.join(
            [str(REPO_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        self.env = lifetime.parent_env(env)

    # ------------------------------------------------------------------ processes

    def _start_router(self) -> None:
        argv = [sys.executable, "-m", "shared.bus", "router", "--listen", self.options.endpoint]
        self.router = Child("router", argv, "line:router ready")
        proc = self.router.start(self.env)
        deadline = time.monotonic() + 15.0
        while not self.router.line_seen.wait(0.05):
            if not self.router.running():
                raise TransportError(f"cannot start the Zenoh router on {self.options.endpoint} "
                                     f"(exit code {proc.returncode}; is the port in use?)")
            if time.monotonic() > deadline:
                self._stop_child(self.router)
                raise TransportError(f"the Zenoh router on {self.options.endpoint} did not "
                                     f"start within 15 s")

    def _schedule_restart(self, child: Child, now: float) -> None:
        code = child.proc.returncode if child.proc else None
        if now - child.started >= self.stable_after:
            child.failures = 0
        delay = min(self.backoff[1], self.backoff[0] * 2 ** child.failures)
        child.failures += 1
        child.restart_at = now + delay
        child.line_seen.clear()
        _log(f"{child.name} exited with code {code}; restarting in {delay:g} s")

    def _stop_child(self, child: Child, timeout: float = 5.0) -> None:
        self._signal([child], signal.SIGTERM)
        self._reap([child], timeout)

    @staticmethod
    def _signal(children: list[Child], sig: int) -> None:
        for c in children:
            if c.proc is not None and c.running():
                try:
                    c.proc.send_signal(sig)
                except ProcessLookupError:  # pragma: no cover
                    pass

    @staticmethod
    def _reap(children: list[Child], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for c in children:
            if c.proc is None:
                continue
            try:
                c.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _log(f"{c.name} did not stop in {timeout:g} s: killing it")
                c.proc.kill()
                c.proc.wait()

    # ------------------------------------------------------------------ main loop

    def _is_ready(self, child: Child, alive: set[str]) -> bool:
        if child.ready_mode == "alive":
            return child.name in alive
        if child.ready_mode.startswith("line:"):
            return child.line_seen.is_set()
        return child.running() and time.monotonic() - child.started > 0.5

    def run(self, stop: bus.StopFlag | threading.Event) -> int:
        opts = self.options
        lifetime.watch_parent(stop)   # a parent's $DELTAPLAN_PARENT_PID, before parent_env's
        for s in self.services:
            if not s.available():
                _log(f"warning: {s.name}: no module {s.module}.__main__ yet: skipped")
                continue
            argv = [sys.executable, "-m", s.module, *s.args(opts)]
            self.children.append(Child(s.name, argv, s.ready))
        off_bus = {s.name for s in self.services if not s.router}
        try:
            # what needs no router starts with the router: the simulated PLC's start-up is the
            # longest.  (On a router of someone else's, all start once it has answered, so an
            # unreachable one fails `up` before anything started.)
            first = [c for c in self.children if c.name in off_bus] if self.start_router else []
            for c in first:
                _log(f"started {c.name} (pid {c.start(self.env).pid})")
            if self.start_router:
                self._start_router()
            with bus.open_session(opts.endpoint, identity="supervisor") as session:
                watcher = bus.AliveWatcher(session, opts.robot)
                for c in self.children:
                    if c not in first:
                        _log(f"started {c.name} (pid {c.start(self.env).pid})")
                t0 = time.monotonic()
                warned = False
                # every 20 ms until ready (`ready` follows the last token at once), then 100 ms
                while not stop.wait(0.1 if self.ready_printed else 0.02):
                    now = time.monotonic()
                    for c in ([self.router] if self.router else []) + self.children:
                        if c.restart_at is None and not c.running():
                            self._schedule_restart(c, now)
                        elif c.restart_at is not None and now >= c.restart_at:
                            c.restarts += 1
                            _log(f"restarted {c.name} (pid {c.start(self.env).pid})")
                    if not self.ready_printed:
                        alive = watcher.services(opts.robot)
                        waiting = [c.name for c in self.children if not self._is_ready(c, alive)]
                        if not waiting:
                            print("ready", file=self.out, flush=True)
                            self.ready_printed = True
                        elif not warned and now - t0 > self.ready_timeout:
                            _log(f"still waiting for: {', '.join(waiting)}")
                            warned = True
                watcher.close()
                _log("stopping")
                for c in self.children:
                    c.restart_at = None
                self._signal(list(reversed(self.children)), signal.SIGTERM)
                self._reap(list(reversed(self.children)), 5.0)
        finally:
            # Whatever happened above, leave no process behind.
            self._signal(self.children, signal.SIGTERM)
            self._reap(self.children, 5.0)
            if self.router is not None:
                self._stop_child(self.router)
        _log("stopped")
        return 0


def select(services: Sequence[Service], only: Sequence[str] = (),
           skip: Sequence[str] = ()) -> list[Service]:
    """The registry filtered by ``--only`` / ``--skip`` names (unknown names are an error)."""
    names = {s.name for s in services}
    for n in list(only) + list(skip):
        if n not in names:
            raise ValueError(f"unknown service {n!r} (known: {', '.join(sorted(names))})")
    return [s for s in services if (not only or s.name in only) and s.name not in skip]
