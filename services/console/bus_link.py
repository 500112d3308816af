"""The console's Zenoh side: the session (reached in the background, so the app is served at
once and tells the operator while the router cannot be reached), the subscriptions that feed
:class:`~services.console.state.RunViews`, and what the console puts on the bus.

Subscriptions (robot ``<robot>``): ``run/*/*`` (a run's Status, Trace, Deviation; the kinds in
``SKIP_KINDS`` are never decoded), the live ``progress``, a replay's observations (shown under
the replay's id, never as the run's) and the services' ``health``.
"""
from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
from typing import Any

from shared import bus, keys
from shared.codec import DecodeError
from shared.envelope import Message
from shared.errors import TransportError
from shared.messages import Alive, Deviation, Progress, Trace
from shared.registry import decode

from services.console.json_body import ApiError
from services.console.state import RunViews

log = logging.getLogger("deltaplan.console")

NAME = "console"
#: the key kinds the console never decodes on its execution subscription (big or not its business)
SKIP_KINDS = frozenset({"request", "segments", "task", "joint", "report", "error", "upload", "execute",
                        "abort"})

_PUT: Any
_BLOCK: Any
try:
    import zenoh as _zenoh
    _PUT = _zenoh.SampleKind.PUT
    _BLOCK = _zenoh.CongestionControl.BLOCK
except Exception:  # pragma: no cover  # noqa: BLE001 - any zenoh without these names
    _PUT = _BLOCK = None


def _version() -> str:
    from shared.service import package_version
    return package_version()


class ConsoleBus:
    """The session of robot ``robot`` at ``endpoint``, feeding ``views``."""

    def __init__(self, robot: str, endpoint: str, views: RunViews) -> None:
        self.robot = robot
        self.endpoint = endpoint
        self.views = views
        self.session: Any = None                      # the zenoh session while connected
        self.bus_error: str | None = None
        self._stop = threading.Event()
        self._stack = contextlib.ExitStack()
        self._watcher: bus.AliveWatcher | None = None
        self._thread: threading.Thread | None = None
        self._connected = threading.Event()
        self._subs: list[Any] = []

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        self._thread = threading.Thread(target=self._connect_loop, name="console-bus", daemon=True)
        self._thread.start()

    def wait_connected(self, timeout: float) -> bool:
        return self._connected.wait(timeout)

    def _connect_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._connect()
                self.bus_error = None
                self._connected.set()
                log.info("connected to the router at %s", self.endpoint)
                return
            except TransportError as exc:
                if self.bus_error != str(exc):
                    log.warning("%s (retrying)", exc)
                self.bus_error = str(exc)
                self._stop.wait(2.0)

    def _connect(self) -> None:
        session = self._stack.enter_context(bus.open_session(self.endpoint))
        name = self.robot
        subs = [
            session.declare_subscriber(f"{keys.ROOT}/{name}/run/*/*", self._on_run_sample),
            bus.subscribe(session, keys.progress_key(name), self._on_progress),
            # a replay's observations (its own key space, its own id): shown as the replay's
            session.declare_subscriber(keys.replay_pattern(name), self._on_replay_sample),
            bus.subscribe(session, keys.health_pattern(name), self._on_health),
        ]
        self._watcher = bus.AliveWatcher(session, name)
        info = Alive(service=NAME, version=_version(), pid=os.getpid(), host=socket.gethostname(),
                     started_ns=time.time_ns(), input_kind="", output_kind="", robot=name, source=NAME)
        subs.append(bus.serve_alive(session, info))
        subs.append(bus.declare_alive(session, name, NAME))
        self._subs = subs
        self.session = session

    def close(self) -> None:
        self._stop.set()
        if self._watcher is not None:
            self._watcher.close()
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        self.session = None
        self._stack.close()

    def require_session(self) -> Any:
        """The session, or a 503 saying why there is none."""
        if self.session is None:
            raise ApiError(503, "The planning services cannot be reached: "
                           + (self.bus_error or f"still connecting to the router at {self.endpoint}"),
                           kind="transport", text="The planning services cannot be reached. Is `deltaplan up` "
                                                  "running?")
        return self.session

    def services(self) -> list[str]:
        """The services alive on the robot (sorted)."""
        return sorted(self._watcher.services(self.robot)) if self._watcher is not None else []

    # ------------------------------------------------------------------ input

    def _on_run_sample(self, sample) -> None:
        try:
            key = str(sample.key_expr)
            kind = key.rsplit("/", 1)[-1]
            if kind in SKIP_KINDS or sample.kind != _PUT:
                return
            msg = decode(sample.payload.to_bytes())
        except DecodeError as exc:
            log.debug("%s: %s", key, exc)
            return
        except Exception:
            log.exception("run sample")
            return
        self.views.observed(key.split("/")[3], msg)

    def _on_replay_sample(self, sample) -> None:
        """A replay's message: into the execution view of the replay's id, never of the run."""
        try:
            rk = keys.parse_replay_key(str(sample.key_expr))
            if rk is None or rk.kind in SKIP_KINDS or sample.kind != _PUT:
                return
            msg = decode(sample.payload.to_bytes())
        except DecodeError as exc:
            log.debug("%s: %s", sample.key_expr, exc)
            return
        except Exception:
            log.exception("replay sample")
            return
        if isinstance(msg, Progress):
            self.views.on_progress(msg.with_envelope(run=rk.replay))
        else:
            self.views.observed(rk.replay, msg)

    def _on_progress(self, _key: str, msg: Message) -> None:
        if isinstance(msg, Progress):
            self.views.on_progress(msg)

    def _on_health(self, key: str, msg: Message) -> None:
        parsed = keys.try_parse_key(key)
        if parsed is None or parsed.service is None:
            return
        self.views.on_health(parsed.service, msg)

    # ------------------------------------------------------------------ output

    def publish(self, msg: Message) -> str:
        """``msg`` on its key (a 503 without a session); the key."""
        return bus.publish(self.require_session(), msg)

    def put_blocking(self, session: Any, key: str, payload: bytes) -> None:
        """A put that waits for a full link rather than drop (a replay's big messages)."""
        session.put(key, payload, congestion_control=_BLOCK)

    def ask_trace(self, run: str, timeout: float = 3.0) -> tuple[Trace | None, Deviation | None]:
        """The gateway's cached Trace and Deviation of ``run`` (``get .../run/<run>/trace``);
        (None, None) without a session."""
        session = self.session
        if session is None:
            return None, None
        return bus.ask_trace(session, self.robot, run, timeout=timeout)
